"""What every ``rplan`` command shares: the one-line error, how an OS error reads, the stop by a signal.

Stdlib only (the command line imports it before it knows the command)."""

from __future__ import annotations

import errno
import signal
from pathlib import Path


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


def os_error(e: OSError, root: Path) -> CLIError:
    text = (e.strerror or str(e).strip().splitlines()[0]) if (e.strerror or str(e).strip()) else type(e).__name__
    if e.errno == errno.ENOSPC or "[errno 28]" in str(e).lower():
        text = "no space left on device"
    return CLIError(f"{e.filename or root}: {text}")
