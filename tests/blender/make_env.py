"""Make the virtual environment Blender's interop tests run in (``bpy`` from PyPI).

    python3 tests/blender/make_env.py [--venv DIR]

``bpy`` carries Blender's own USD importer (and its own USD libraries), so it lives in a
virtual environment of its own and runs in its own process, never beside usd-core. The
wheel exists only for CPython 3.11 (about 370 MB to download, 1 GB installed). This script
never fails the caller: when it cannot make the environment (no Python 3.11, no network,
no space) it says why and exits 0, and the interop tests then skip with that reason.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_VENV = ROOT / ".blender-venv"
BPY = "bpy==5.0.1"
REASON = "blender-env-unavailable.txt"     # written into the venv folder when it cannot be made


def python311():
    """A CPython 3.11 interpreter: this one, or python3.11 on PATH, or None."""
    if sys.version_info[:2] == (3, 11):
        return sys.executable
    return shutil.which("python3.11")


def venv_python(venv: Path) -> Path:
    return venv / "bin" / "python"


def ready(venv: Path) -> bool:
    py = venv_python(venv)
    if not py.exists():
        return False
    return subprocess.run([str(py), "-c", "import bpy"], capture_output=True).returncode == 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--venv", type=Path, default=DEFAULT_VENV,
                        help=f"where to make it (default {DEFAULT_VENV})")
    args = parser.parse_args(argv)
    venv = args.venv
    if ready(venv):
        print(f"blender env: ready at {venv}")
        return 0

    def give_up(why):
        venv.mkdir(parents=True, exist_ok=True)
        (venv / REASON).write_text(why + "\n")
        print(f"blender env: not made: {why} (the Blender interop tests will skip)")
        return 0

    py = python311()
    if py is None:
        return give_up(f"{BPY} needs CPython 3.11 and none was found (this is "
                       f"{sys.version.split()[0]}; no python3.11 on PATH)")
    free = shutil.disk_usage(venv.parent if venv.parent.exists() else ROOT).free
    if free < 2 << 30:
        return give_up(f"less than 2 GiB free for the {BPY} environment")
    if venv.exists():
        shutil.rmtree(venv)
    steps = ([py, "-m", "venv", str(venv)],
             [str(venv_python(venv)), "-m", "pip", "install", "-q", BPY])
    for cmd in steps:
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode != 0:
            tail = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["(no output)"]
            return give_up(f"'{' '.join(cmd[:4])} …' failed: {tail[0]}")
    if not ready(venv):
        return give_up("bpy installed but does not import")
    print(f"blender env: made at {venv}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
