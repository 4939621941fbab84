"""Files: atomic writes next to the target, no silent overwrites, sources untouched.

Temporary files are named ``.<stem>.<pid>.<random>.tmp<ext>`` beside their target: the
process id says whose they are, so a run removes its own and those of dead runs (killed
with SIGKILL, say) and never a live concurrent run's. Without ``force`` the final step is a
hard link, which fails if the target appeared meanwhile: a file that was not checked is
never replaced.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import re
import shutil
import tempfile
from pathlib import Path

from .errors import ConversionError, UsageError
from .options import FORMATS

__all__ = ["sha256", "output_format", "check_target", "atomic_output", "scratch_dir",
           "sweep_dead_temporaries", "TEMP_PATTERN", "return_freed_memory", "trim_heap",
           "on_termination", "check_terminated", "defer_termination", "deferred_termination",
           "WRITE_ERRNOS", "sniff"]

#: Our temporary files: ``.<stem>.<pid>.<random>.tmp<ext>``, the USD library's own while
#: it saves one of them (``.<stem>.<pid>.<random>.tmp.XXXXXX``: the extension replaced by
#: six random letters and digits), and scratch folders.
TEMP_PATTERN = re.compile(r"^\.(?:.*)\.(\d+)\.[^.]+\.tmp(\.[A-Za-z0-9]+)?$|"
                          r"^\.mocap2usd-(\d+)-[^.]+$")


#: errno values that mean a file could not be written (not: could not be read).
WRITE_ERRNOS = {errno.ENOSPC, errno.EROFS, errno.EDQUOT, errno.EFBIG}

#: The signals that asked this process to end (SIGTERM): a handler that raises may be
#: swallowed by code it interrupts (the USD library's module loader catches what an import
#: raises), so the request is also kept here and checked before any output is put in place.
_TERMINATED: list = []


_DEFERRED = [False]


def on_termination(signum, frame=None):
    """A SIGTERM handler: note the request, then unwind like Ctrl-C (every temporary file
    is removed on the way out), unless termination is deferred (see
    :func:`deferred_termination`)."""
    _TERMINATED.append(signum)
    if not _DEFERRED[0]:
        raise SystemExit(128 + signum)


def defer_termination() -> None:
    """From now on a SIGTERM is only noted, until :func:`deferred_termination` ends."""
    _DEFERRED[0] = True


@contextlib.contextmanager
def deferred_termination():
    """A block a SIGTERM must not interrupt with an exception (importing the USD library,
    whose module loader would swallow it and print a traceback): the signal is noted, and
    the process ends with it (SystemExit 128 + signal) as soon as the block is done."""
    _DEFERRED[0] = True
    try:
        yield
    finally:
        _DEFERRED[0] = False
        check_terminated()


def check_terminated() -> None:
    """SystemExit(128 + signal) if this process was asked to end, even where the handler's
    own exception was swallowed."""
    if _TERMINATED:
        raise SystemExit(128 + _TERMINATED[0])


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
    if out.is_dir():
        raise UsageError(f"{out}: is a directory")
    if (out.exists() or out.is_symlink()) and not force:
        raise UsageError(f"{out}: already exists (use <<force=True>> to overwrite)")
    parent = out.parent
    if not parent.exists():
        raise UsageError(f"{out}: folder {parent} does not exist")
    if not parent.is_dir():
        raise UsageError(f"{out}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{out}: folder {parent} is not writable")
    return out


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:           # someone else's live process
        return True
    return True


def sweep_dead_temporaries(folder, recursive: bool = False) -> int:
    """Remove our temporary files (and scratch folders) in ``folder`` whose process is
    gone; a live process's are left alone. Returns how many were removed."""
    folder = Path(folder)
    removed = 0
    try:
        entries = folder.rglob(".*") if recursive else folder.glob(".*")
        for p in list(entries):
            m = TEMP_PATTERN.match(p.name)
            if not m:
                continue
            pid = int(m.group(1) or m.group(3))
            if _alive(pid):
                continue
            with contextlib.suppress(OSError):
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p)
                else:
                    p.unlink()
                removed += 1
    except OSError:
        pass
    return removed


@contextlib.contextmanager
def atomic_output(out, force: bool = True):
    """Yield a temporary path beside ``out`` with the same extension; put it in place when
    the block succeeds.

    Anything that raises inside the block (KeyboardInterrupt and SystemExit too) leaves no
    file behind. With ``force`` ``out`` is replaced in one rename; without, the file is
    linked into place only if ``out`` still does not exist (no check-then-replace race).
    Dead runs' temporary files beside ``out`` are removed first.
    """
    out = Path(out)
    sweep_dead_temporaries(out.parent)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}.{os.getpid()}.",
                                   suffix=f".tmp{out.suffix}", dir=out.parent)
    except OSError as e:
        raise ConversionError(f"{out}: cannot write there: {e.strerror}") from None
    os.close(fd)
    tmp = Path(tmp)
    try:
        try:
            yield tmp
        except OSError as e:
            if e.errno in WRITE_ERRNOS:    # a full disk names the file it could not write
                raise ConversionError(f"{out}: cannot write it: {e.strerror}") from None
            raise
        check_terminated()          # a SIGTERM swallowed on the way: nothing is written
        # mkstemp makes the file private; give it the mode a plain open() would have
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        _put_in_place(tmp, out, force)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def _put_in_place(tmp: Path, out: Path, force: bool):
    try:
        if force:
            os.replace(tmp, out)
            return
        try:
            os.link(tmp, out)              # fails if ``out`` exists: never replaces
        except FileExistsError:
            raise UsageError(f"{out}: appeared while this run was writing it; left as it "
                             f"is (use <<force=True>> to overwrite)") from None
        except OSError as e:
            if e.errno not in (errno.EPERM, errno.EXDEV, errno.ENOTSUP, errno.EOPNOTSUPP):
                raise
            if out.exists():               # no hard links here: check as late as we can
                raise UsageError(f"{out}: appeared while this run was writing it; left as "
                                 f"it is (use <<force=True>> to overwrite)") from None
            os.replace(tmp, out)
            return
        tmp.unlink()
    except OSError as e:
        raise ConversionError(f"{out}: cannot write: {e.strerror}") from None


@contextlib.contextmanager
def scratch_dir(near):
    """A temporary folder beside ``near`` (same file system), removed afterwards."""
    d = tempfile.mkdtemp(prefix=f".mocap2usd-{os.getpid()}-", dir=Path(near).parent)
    try:
        yield Path(d)
    finally:
        shutil.rmtree(d, ignore_errors=True)


def _libc():
    import ctypes
    import ctypes.util
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")


def trim_heap() -> None:
    """Give the heap's free pages back to the system (glibc ``malloc_trim``; nothing
    elsewhere). Between writing a long take and reading it back, the freed samples of the
    written layer would otherwise stay counted against the process."""
    try:
        _libc().malloc_trim(0)
    except (OSError, AttributeError, TypeError):
        pass


def return_freed_memory() -> bool:
    """For a process of our own (the command line, a batch worker): have glibc serve every
    allocation of 1 MiB or more from its own mapping, so that it goes back to the system
    when freed. By default glibc raises that threshold after the first large free, and a
    long take's temporaries then pile up on the heap: converting 100,000 frames peaked at
    616 MiB that way and at 452 MiB this way. True if set (False off glibc)."""
    try:
        return bool(_libc().mallopt(-3, 1 << 20))        # M_MMAP_THRESHOLD, in bytes
    except (OSError, AttributeError, TypeError):
        return False


def sniff(path) -> str | None:
    """What a file holds, from its first bytes, whatever its name: "bvh", "asf", "amc",
    "usda", "usdc", "usdz", "fbx", or None (unknown, or unreadable)."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return None
    if head.startswith(b"PXR-USDC"):
        return "usdc"
    if head.startswith(b"PK\x03\x04"):
        return "usdz"
    if head.startswith(b"Kaydara FBX Binary"):
        return "fbx"
    text = head.decode("latin-1").lstrip("\ufeff")
    if text.startswith("#usda"):
        return "usda"
    if text.lstrip().startswith("; FBX") or "FBXHeaderExtension:" in text:
        return "fbx"
    words = [ln.strip() for ln in text.splitlines()
             if ln.strip() and not ln.strip().startswith("#")]
    if not words:
        return None
    first = words[0].upper()
    if first.startswith("HIERARCHY"):
        return "bvh"
    if first.startswith((":VERSION", ":NAME", ":UNITS", ":DOCUMENTATION", ":ROOT",
                         ":BONEDATA")):
        return "asf"
    if first.startswith((":FULLY-SPECIFIED", ":DEGREES", ":RADIANS")) or \
            words[0].isdigit():
        return "amc"
    return None
