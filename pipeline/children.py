"""Child processes that die with their parent, and killing the ones still running.

Prefect's temporary API server (a uvicorn subprocess) and the process-pool
workers ask the kernel for ``SIGKILL`` when the process that started them
goes, even by ``SIGKILL`` (Linux ``prctl(PR_SET_PDEATHSIG)``; elsewhere a
no-op). The kernel sends it when the *thread* that started the child ends:
the server is started from the main thread, the pool workers from Prefect's
resolver threads, which are shut down only after the workers. The rest of a
command's process plumbing (signals, logging, the session) is
:mod:`pipeline.runtime`.

Nothing here imports Prefect at module level (see :mod:`pipeline.runtime`).
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib.machinery
import multiprocessing
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

PR_SET_PDEATHSIG = 1

# run in the temporary server's interpreter before uvicorn: die with the parent, then become uvicorn
DEATHSIG_SHIM = (
    "import ctypes, os, sys\n"
    f"ctypes.CDLL(None).prctl({PR_SET_PDEATHSIG}, {int(signal.SIGKILL)}, 0, 0, 0)\n"
    "os.getppid() == int(sys.argv[1]) or os._exit(1)\n"
    "os.execv(sys.argv[2], sys.argv[2:])\n"
)


def _libc():
    if not sys.platform.startswith("linux"):
        return None
    try:
        return ctypes.CDLL(None, use_errno=True)
    except OSError:
        return None


def deathsig_supported() -> bool:
    """Whether children can ask for PR_SET_PDEATHSIG here (Linux)."""
    return _libc() is not None


def die_with_parent() -> None:
    """In a child process: be SIGKILLed when the parent goes; exit now if it is already gone.

    The process-pool initializer (:func:`pipeline.flows.task_runner`).
    """
    libc = _libc()
    if libc is None:
        return
    libc.prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    parent = multiprocessing.parent_process()
    if parent is not None and os.getppid() != parent.pid:
        os._exit(1)


@contextlib.contextmanager
def light_spawn() -> Iterator[None]:
    """Processes spawned in this block do not re-run the parent's ``__main__`` (for ``rplan`` that is the
    CLI and its imports: 2.5 s per worker on a loaded core, before any work). Only for workers whose
    functions live in importable modules (:func:`pipeline.chunks.run_jobs`).

    ``multiprocessing.spawn`` skips the main module when its spec is named ``__main__``.
    """
    main = sys.modules.get("__main__")
    if main is None or getattr(main, "__spec__", None) is not None:
        yield
        return
    main.__spec__ = importlib.machinery.ModuleSpec("__main__", None)
    try:
        yield
    finally:
        main.__spec__ = None


class _DieWithParentPopen(subprocess.Popen):
    """``subprocess.Popen`` whose Python children (the uvicorn server) get PR_SET_PDEATHSIG first."""

    def __init__(self, args, *a, **kw):
        if isinstance(args, (list, tuple)) and list(args[:1]) == [sys.executable] and "uvicorn" in args:
            args = [sys.executable, "-c", DEATHSIG_SHIM, str(os.getpid()), *map(str, args)]
        super().__init__(args, *a, **kw)


class _ServerSubprocess:
    """What ``prefect.server.api.server`` sees as ``subprocess``: the module, with our Popen."""

    Popen = _DieWithParentPopen

    def __getattr__(self, name: str):
        return getattr(subprocess, name)


def patch_ephemeral_server() -> None:
    """Make Prefect's temporary API server die with this process (it is started without a preexec hook)."""
    if _libc() is None:
        return
    # deferred: Prefect is imported only once the CLI has set its environment (pipeline.runtime)
    from prefect.server.api import server

    if not isinstance(getattr(server, "subprocess", None), _ServerSubprocess):
        server.subprocess = _ServerSubprocess()


def descendants(pid: int | None = None) -> list[int]:
    """PIDs of every live process below ``pid`` (default: this one), from /proc; [] where there is no /proc."""
    out: list[int] = []
    todo = [pid or os.getpid()]
    while todo:
        for f in Path(f"/proc/{todo.pop()}/task").glob("*/children"):
            try:
                kids = [int(x) for x in f.read_text().split()]
            except (OSError, ValueError):
                continue
            new = [k for k in kids if k not in out]
            out += new
            todo += new
    return [p for p in out if alive(p)]


def alive(pid: int) -> bool:
    """Running (not a zombie waiting to be reaped)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")


def kill_children(grace: float = 3.0, keep_server: bool = False) -> None:
    """SIGTERM every descendant, SIGKILL what is left after ``grace`` seconds.

    ``keep_server``: spare Prefect's temporary API server, which Prefect stops at exit after
    flushing its logs to it, and multiprocessing's resource tracker, which exits when this
    process does (both die with this process in any case).
    """
    for sig in (signal.SIGTERM, signal.SIGKILL):
        pids = [p for p in descendants() if not (keep_server and _exits_with_us(p))]
        for p in pids:
            with contextlib.suppress(OSError):
                os.kill(p, sig)
        deadline = time.monotonic() + grace
        while pids and time.monotonic() < deadline:
            pids = [p for p in pids if alive(p)]
            time.sleep(0.05)


def _exits_with_us(pid: int) -> bool:
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return False
    return b"uvicorn" in cmd or b"multiprocessing.resource_tracker" in cmd


def kill_workers() -> None:
    """SIGKILL the multiprocessing workers (not the API server, which Prefect still reports the crash to)."""
    for p in descendants():
        with contextlib.suppress(OSError):
            if b"multiprocessing.spawn" in Path(f"/proc/{p}/cmdline").read_bytes():
                os.kill(p, signal.SIGKILL)
