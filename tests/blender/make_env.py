"""Make the virtual environments Blender's interop tests run in (``bpy`` from PyPI).

    python3 tests/blender/make_env.py [--venv DIR --bpy VERSION]

Two Blenders by default: the current release (``bpy`` 5.0.1, in ``.blender-venv``, where
the tests look unless ``MOCAP2USD_BLENDER_VENV`` says otherwise) and the 4.5 LTS studios
keep (``bpy`` 4.5.18, in ``.blender-venv-4.5``; the README's test command runs the Blender
tests again against it). ``bpy`` carries Blender's own USD importer (and its own USD
libraries), so it lives in a virtual environment of its own and runs in its own process,
never beside usd-core. The wheels exist only for CPython 3.11 (about 370 MB each to
download, 1 GB installed). This script never fails the caller: when it cannot make an
environment (no Python 3.11, no network, no space) it says why and exits 0, and the interop
tests run against it then skip with that reason.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: (environment, bpy release): the current Blender and the LTS studios keep
BLENDERS = ((ROOT / ".blender-venv", "5.0.1"), (ROOT / ".blender-venv-4.5", "4.5.18"))
REASON = "blender-env-unavailable.txt"     # written into the venv folder when it cannot be made


def python311():
    """A CPython 3.11 interpreter: this one, or python3.11 on PATH, or None."""
    if sys.version_info[:2] == (3, 11):
        return sys.executable
    return shutil.which("python3.11")


def venv_python(venv: Path) -> Path:
    return venv / "bin" / "python"


def ready(venv: Path, bpy: str | None = None) -> bool:
    """``venv`` imports bpy (of the release ``bpy==X`` names, when given)."""
    py = venv_python(venv)
    if not py.exists():
        return False
    check = "import bpy, sys; sys.exit(bpy.app.version_string.split()[0] != sys.argv[1])" \
        if bpy else "import bpy"
    args = [bpy.split("==")[1]] if bpy else []
    return subprocess.run([str(py), "-c", check, *args], capture_output=True).returncode == 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--venv", type=Path,
                        help="make one environment here (with --bpy) instead of the two "
                             "defaults: " + ", ".join(f"{v.name} (bpy {b})" for v, b in BLENDERS))
    parser.add_argument("--bpy", metavar="VERSION", help="the bpy release for --venv")
    args = parser.parse_args(argv)
    if (args.venv is None) != (args.bpy is None):
        parser.error("--venv and --bpy go together")
    for venv, version in [(args.venv, args.bpy)] if args.venv else BLENDERS:
        make(venv, f"bpy=={version}")
    return 0


def make(venv: Path, bpy: str) -> None:
    """Make ``venv`` with ``bpy`` (a requirement, ``bpy==X``) installed, or write why not into it."""
    if ready(venv, bpy):
        print(f"blender env: ready at {venv}")
        return

    def give_up(why):
        venv.mkdir(parents=True, exist_ok=True)
        (venv / REASON).write_text(why + "\n")
        print(f"blender env: not made: {why} (the Blender interop tests will skip)")

    py = python311()
    if py is None:
        return give_up(f"{bpy} needs CPython 3.11 and none was found (this is "
                       f"{sys.version.split()[0]}; no python3.11 on PATH)")
    free = shutil.disk_usage(venv.parent if venv.parent.exists() else ROOT).free
    if free < 2 << 30:
        return give_up(f"less than 2 GiB free for the {bpy} environment")
    if venv.exists():
        shutil.rmtree(venv)
    steps = ([py, "-m", "venv", str(venv)],
             [str(venv_python(venv)), "-m", "pip", "install", "-q", bpy])
    for cmd in steps:
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["(no output)"]
            return give_up(f"'{' '.join(cmd[:4])} …' failed: {tail[0]}")
    if not ready(venv, bpy):
        return give_up("bpy installed but does not import")
    print(f"blender env: made at {venv}")


if __name__ == "__main__":
    sys.exit(main())
