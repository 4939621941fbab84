"""``python -m mocap2usd`` is the ``mocap2usd`` command."""

from .launch import script

script()
