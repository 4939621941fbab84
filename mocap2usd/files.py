"""Files: atomic writes next to the target, no silent overwrites, sources untouched."""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import tempfile
from pathlib import Path

from .errors import ConversionError, UsageError

#: Output formats by extension: the Sdf file format used to write the layer.
FORMATS = {".usda": "usda", ".usdc": "usdc", ".usd": "usdc", ".usdz": "usdz"}


def sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def output_format(out) -> str:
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
        raise UsageError(f"{out}: already exists (use --force to overwrite)")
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


def usd_error_text(exc) -> str:
    """The useful part of a ``Tf.ErrorException``: USD's own messages, without C++ paths."""
    import re
    found = re.findall(r": '([^']*)'\s*$", str(exc), flags=re.M)
    return "; ".join(found) if found else str(exc).strip()


def open_stage(path, complete: bool = True):
    """Open a USD file as a stage: FileNotFoundError if it is missing, ConversionError if
    USD cannot read it (USD raises Tf.ErrorException; callers get one clear message) or,
    with ``complete``, if a sublayer in its stack cannot be found."""
    from pxr import Tf, Usd
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(2, "No such file or directory", str(path))
    try:
        stage = Usd.Stage.Open(str(path))
    except Tf.ErrorException as e:
        raise ConversionError(f"{path}: cannot be opened as USD: {usd_error_text(e)}") \
            from None
    if stage is None:
        raise ConversionError(f"{path}: cannot be opened as USD")
    if complete:
        lost = [e["layer"] for e in layer_stack(stage) if e.get("missing")]
        if lost:
            raise ConversionError(f"{path}: its sublayer {lost[0]} cannot be found (was it "
                                  f"moved without the layers it sits on?)")
    return stage


def layer_stack(stage) -> list:
    """Root layer first, each sublayer with its layer offset, strongest to weakest; a
    sublayer that cannot be found is listed with ``missing: True``."""
    from pxr import Sdf
    out = []

    def walk(layer, depth, offset):
        out.append({"layer": layer.realPath or layer.identifier, "depth": depth,
                    "offset": None if offset is None or offset.IsIdentity()
                    else {"offset": offset.offset, "scale": offset.scale}})
        for i, sub in enumerate(layer.subLayerPaths):
            child = Sdf.Layer.FindOrOpenRelativeToLayer(layer, sub)
            if child is not None:
                walk(child, depth + 1, layer.subLayerOffsets[i])
            else:
                out.append({"layer": sub, "depth": depth + 1, "missing": True})
    walk(stage.GetRootLayer(), 0, None)
    return out
