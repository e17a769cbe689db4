"""What every ``rplan`` command shares: the one-line error, how an OS error reads, the stop by a signal.

Stdlib only (the command line imports it before it knows the command)."""

from __future__ import annotations

import contextlib
import errno
import os
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

#: How long after a swallowed stop the signal comes again (:func:`never_ignored`).
REDELIVER_S = 0.05


class CLIError(Exception):
    """A user-facing failure; its message is one line."""


class Terminated(BaseException):
    """Raised in the main thread by SIGTERM (:func:`pipeline.runtime.session`); like KeyboardInterrupt,
    not an ordinary failure."""

    def __init__(self, signum: int = signal.SIGTERM):
        super().__init__(signum)
        self.signum = signum

    def __str__(self) -> str:
        return signal.Signals(self.signum).name


@contextlib.contextmanager
def never_ignored() -> Iterator[None]:
    """A :class:`Terminated` that Python swallows (the signal landed in a callback whose exceptions it only
    prints as "Exception ignored ...", such as pymunk's ``ffi.gc`` finaliser of a body) is not printed: the
    signal is sent again a moment later, when the main thread is back in code that lets it through."""
    previous, pending = sys.unraisablehook, []

    def hook(args) -> None:
        if isinstance(args.exc_value, Terminated):
            t = threading.Timer(REDELIVER_S, os.kill, (os.getpid(), args.exc_value.signum))
            t.daemon = True
            pending.append(t)
            t.start()
            return
        previous(args)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous
        for t in pending:  # the command is over: no stop may come after its own handler is gone
            t.cancel()


def os_error(e: OSError, root: Path) -> CLIError:
    text = (e.strerror or str(e).strip().splitlines()[0]) if (e.strerror or str(e).strip()) else type(e).__name__
    if e.errno == errno.ENOSPC or "[errno 28]" in str(e).lower():
        text = "no space left on device"
    return CLIError(f"{e.filename or root}: {text}")
