"""What ships inside the package: joint maps (``maps/*.json``, ``--map NAME``) and characters
(``characters/*.usdc``, ``--to NAME``), and how a layer records one.

A layer records a shipped file by package, version and name (``{"shipped": NAME, "package":
"mocap2usd", "version": V, "sha256": …}``), never by a path into site-packages, so it stays
valid when mocap2usd is reinstalled elsewhere; a file the user gave is recorded by a path
relative to the layer (``{"path": …, "sha256": …}``).
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ._version import __version__

__all__ = ["shipped_maps", "shipped_characters", "shipped_name", "input_record",
           "recorded_input", "PACKAGE"]

PACKAGE = "mocap2usd"


def _files(folder: str, suffix: str) -> dict:
    root = resources.files(PACKAGE) / folder
    return {Path(str(p)).stem: Path(str(p)) for p in root.iterdir()
            if str(p).endswith(suffix)}


def shipped_maps() -> dict:
    """{name: path} of the joint maps that ship with mocap2usd (``--map NAME``)."""
    return _files("maps", ".json")


def shipped_characters() -> dict:
    """{name: path} of the character assets that ship with mocap2usd (``--to NAME``): each is
    a SkelRoot with a Skeleton and a skinned mesh, Z up, metres (``characters/README.md``
    says how it was made and under which licence)."""
    return _files("characters", ".usdc")


def shipped_name(path: Path, shipped: dict) -> str | None:
    """The name under which ``path`` ships (one of ``shipped``'s), or None."""
    real = Path(path).resolve()
    for name, p in shipped.items():
        if p.resolve() == real:
            return name
    return None


def input_record(path: Path, anchor_dir: Path, digest: str, shipped: dict) -> dict:
    """How a layer in ``anchor_dir`` records the input file ``path`` (sha256 ``digest``):
    by name and package version when it is one of ``shipped``, else by a relative path."""
    from .usd.layering import relative_asset
    name = shipped_name(path, shipped)
    if name is not None:
        return {"shipped": name, "package": PACKAGE, "version": __version__,
                "sha256": digest}
    return {"path": relative_asset(path, anchor_dir), "sha256": digest}


def recorded_input(dep: dict, anchor_dir: Path) -> Path:
    """The file an input record (see :func:`input_record`) names now: the installed
    package's shipped file of that name, or the path relative to ``anchor_dir``. Raises
    KeyError for a record that names neither (or a shipped name this version lacks)."""
    if dep.get("shipped"):
        return {**shipped_maps(), **shipped_characters()}[dep["shipped"]]
    return (Path(anchor_dir) / dep["path"]).resolve()
