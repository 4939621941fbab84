"""The package version, in one place (pyproject.toml reads it; no module imports ``__init__``)."""

__version__ = "0.1.0"
