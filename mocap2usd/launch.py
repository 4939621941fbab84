"""The ``mocap2usd`` console script: SIGTERM is handled from the first line of ours that
runs (before the command line, numpy or the USD library are imported), so a termination at
any moment ends the run with exit 143 and nothing written. Once the command is done the
process ends at once: the interpreter's own teardown (the USD library's is long) would
otherwise run with the default handler back in place, where a late SIGTERM kills it."""

import os
import signal
import sys

__all__ = ["main", "script"]


def main() -> int:
    from .files import defer_termination, on_termination
    defer_termination()                 # noted, not raised, until the imports are done
    try:
        signal.signal(signal.SIGTERM, on_termination)
    except ValueError:                  # not the main thread: leave signals alone
        pass
    try:
        from .cli import main as run
        code = run()
    except SystemExit as e:             # a SIGTERM while the command line was imported
        code = e.code if isinstance(e.code, int) else 1
    return code


def script() -> None:
    """The console script's entry point: run, flush, and end the process with the code."""
    code = main()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


if __name__ == "__main__":
    script()
