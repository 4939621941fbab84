"""Progress on long work: the stage a command is in and a bar with rate and time left, on
stderr, drawn by tqdm.

Library code reports through :func:`stage` (a no-op unless someone asked to see progress),
so a pipeline calling the functions sees nothing unless it opts in with :func:`shown`; the
command line opts in when stderr is a terminal (or with ``--progress``; ``--quiet`` never).
Work is counted in frames (or takes, for batch), a block of frames at a time, so reporting
costs nothing measurable on the hot paths.
"""

from __future__ import annotations

import contextlib
import contextvars
import sys
import threading

__all__ = ["stage", "shown", "active", "Stage", "bar", "width"]

_reporter: contextvars.ContextVar = contextvars.ContextVar("mocap2usd_progress",
                                                           default=None)


class Stage:
    """One stage of a command's work: ``update(n)`` after each block of ``n`` units. A stage
    that counts nothing (no total) shows its name and the time it has taken, redrawn by a
    ticker thread, since no update would draw it."""

    def __init__(self, bar=None, tick: float | None = None):
        self._bar = bar
        self._done = threading.Event()
        if bar is not None and tick is not None:
            threading.Thread(target=self._tick, args=(tick,), daemon=True).start()

    def _tick(self, first: float) -> None:
        wait = first
        while not self._done.wait(wait):
            bar = self._bar
            if bar is None:
                return
            with bar.get_lock():
                bar.refresh(nolock=True)
                # tqdm clears at close only a bar it knows it drew
                bar.last_print_t = bar._time()
            wait = 0.5

    def update(self, n: int = 1) -> None:
        if self._bar is not None:
            self._bar.update(n)

    def close(self) -> None:
        self._done.set()
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class _Reporter:
    def __init__(self, command: str, stream, delay: float):
        import time
        self.command, self.stream, self.delay = command, stream, delay
        self.current: Stage | None = None
        self.clock = time.monotonic
        self.t0 = self.clock()

    def stage(self, name: str, total, unit: str) -> Stage:
        if self.current is not None:
            self.current.close()
        # once the command has run for ``delay``, every stage shows from its start; before,
        # only once the command has run that long (short work shows nothing)
        wait = max(0.0, self.delay - (self.clock() - self.t0))
        counted = total is not None
        shown = bar(self.stream, total=total, desc=f"mocap2usd {self.command}: {name}",
                    unit=f" {unit}", leave=False, delay=wait,
                    unit_scale=counted and total >= 10_000,
                    bar_format=None if counted else "{desc} ({elapsed})")
        self.current = Stage(shown, tick=None if counted else wait)
        return self.current

    def close(self) -> None:
        if self.current is not None:
            self.current.close()
            self.current = None


def bar(stream, **options):
    """A tqdm bar on ``stream`` sized to the terminal (see :func:`width`), redrawn at most
    every 0.2 s; ``options`` are tqdm's (total, desc, unit, leave, delay, ...)."""
    from tqdm import tqdm
    return tqdm(file=stream, ncols=width(), nrows=24, mininterval=0.2, **options)


def width() -> int:
    """The terminal's width, or 80 where it reports none (tqdm draws nothing on a
    pseudo-terminal of 0 columns, or of 0 rows unless told ``nrows``)."""
    import shutil
    return shutil.get_terminal_size((80, 24)).columns


def stage(name: str, total: int | None = None, unit: str = "frames") -> Stage:
    """Start the stage ``name`` of the current command (closing the one before), ``total``
    units long (None: a count with its rate, no time left). Without :func:`shown` around
    the call, a Stage that does nothing."""
    reporter = _reporter.get()
    return reporter.stage(name, total, unit) if reporter is not None else Stage()


def active() -> bool:
    """Whether progress is being shown (a caller may skip work it does only to report)."""
    return _reporter.get() is not None


@contextlib.contextmanager
def shown(command: str, enabled: bool = True, stream=None, delay: float = 0.5):
    """Show the stages of the work done inside the block on ``stream`` (default stderr),
    as ``mocap2usd COMMAND: STAGE`` with a bar; each bar appears only after ``delay``
    seconds (short work shows nothing) and is cleared when its stage ends, so the
    command's own summary is all that stays. ``enabled=False`` shows nothing."""
    if not enabled:
        yield
        return
    reporter = _Reporter(command, stream if stream is not None else sys.stderr, delay)
    token = _reporter.set(reporter)
    # anything the command prints ends the bar first, so no line is written over a bar
    saved = sys.stdout, sys.stderr
    sys.stdout, sys.stderr = _Clearing(sys.stdout, reporter), _Clearing(sys.stderr, reporter)
    try:
        yield
    finally:
        reporter.close()
        sys.stdout, sys.stderr = saved
        _reporter.reset(token)


class _Clearing:
    """A text stream that closes the progress bar before the first text written to it."""

    def __init__(self, stream, reporter):
        self._stream, self._reporter = stream, reporter

    def write(self, text):
        if text:
            self._reporter.close()
        return self._stream.write(text)

    def __getattr__(self, name):
        return getattr(self._stream, name)
