"""Files: atomic writes next to the target, no silent overwrites, sources untouched."""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import tempfile
from pathlib import Path

from .errors import UsageError
from .options import FORMATS

__all__ = ["sha256", "output_format", "check_target", "atomic_output", "scratch_dir"]


def sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def output_format(out) -> str:
    """The Sdf format for ``out`` by its extension (UsageError for an unknown one)."""
    ext = Path(out).suffix.lower()
    if ext not in FORMATS:
        raise UsageError(f"{out}: unknown output extension '{ext or '(none)'}'; "
                         f"use one of {', '.join(FORMATS)}")
    return FORMATS[ext]


def check_target(out, sources=(), force=False) -> Path:
    """Refuse to write over a source (ever) or an existing file (without ``force``)."""
    out = Path(out)
    target = out.resolve()
    for src in sources:
        if src is not None and Path(src).exists() and Path(src).resolve() == target:
            raise UsageError(f"{out}: refusing to write over the source file {src}")
    if out.exists() and not force:
        raise UsageError(f"{out}: already exists (use <<force=True>> to overwrite)")
    if out.exists() and out.is_dir():
        raise UsageError(f"{out}: is a directory")
    if not out.parent.exists():
        raise UsageError(f"{out}: folder {out.parent} does not exist")
    return out


@contextlib.contextmanager
def atomic_output(out):
    """Yield a temporary path beside ``out`` with the same extension; rename on success.

    Anything that raises inside the block leaves no file behind, and ``out`` is replaced
    in one rename, so readers never see a half-written layer.
    """
    out = Path(out)
    fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=f".tmp{out.suffix}",
                               dir=out.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        # mkstemp makes the file private; give it the mode a plain open() would have
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, out)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def scratch_dir(near):
    """A temporary folder beside ``near`` (same file system), removed afterwards."""
    d = tempfile.mkdtemp(prefix=".mocap2usd-", dir=Path(near).parent)
    try:
        yield Path(d)
    finally:
        shutil.rmtree(d, ignore_errors=True)
