"""What every ``rplan`` command shares: the one-line error and how an OS error reads."""

from __future__ import annotations

import errno
from pathlib import Path


class CLIError(Exception):
    """A user-facing failure; its message is one line."""


def os_error(e: OSError, root: Path) -> CLIError:
    text = (e.strerror or str(e).strip().splitlines()[0]) if (e.strerror or str(e).strip()) else type(e).__name__
    if e.errno == errno.ENOSPC or "[errno 28]" in str(e).lower():
        text = "no space left on device"
    return CLIError(f"{e.filename or root}: {text}")
