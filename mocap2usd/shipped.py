"""What ships inside the package: joint maps (``maps/*.json``, ``--map NAME``), characters
(``characters/*.usdc``, ``--to NAME``) and the Blender add-on (``blender/``), and how a layer
records a map or a character.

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
           "recorded_input", "blender_addon", "write_blender_addon", "PACKAGE"]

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


#: The Blender add-on's file name (Blender names the add-on's module after it).
BLENDER_ADDON = "mocap2usd_usd_import.py"


def blender_addon() -> Path:
    """The Blender add-on that ships with mocap2usd (a single file to install in Blender:
    it keys contacts and root motion on USD import and sets the scene's frame rate)."""
    return Path(str(resources.files(PACKAGE) / "blender" / BLENDER_ADDON))


def write_blender_addon(out=".", force: bool = False) -> Path:
    """Write a copy of :func:`blender_addon` to ``out`` (a folder, where it keeps its name,
    or a ``.py`` file whose name is a Python module name), atomically; the path written.
    An existing file is replaced only with ``force``."""
    from .errors import UsageError
    from .files import atomic_output, check_target
    out = Path(out)
    if out.is_dir():
        out = out / BLENDER_ADDON
    elif out.suffix != ".py" or not out.stem.isidentifier():
        raise UsageError(f"{out}: the add-on is a .py file named as a Python module "
                         f"(e.g. {BLENDER_ADDON}), or give a folder")
    check_target(out, force=force)
    with atomic_output(out, force=force) as tmp:
        tmp.write_bytes(blender_addon().read_bytes())
    return out
