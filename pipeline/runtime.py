"""Process plumbing of the commands that run Prefect flows (``rplan build``, ``rplan validate``).

* **Children die with their parent** (:mod:`pipeline.children`).
  Prefect's temporary API server (a uvicorn subprocess) and the process-pool workers
  ask the kernel for ``SIGKILL`` when the process that started them goes, even by
  ``SIGKILL`` (Linux ``prctl(PR_SET_PDEATHSIG)``; elsewhere a no-op).
* **SIGTERM is a clean stop**: unfinished staging is removed (by the stages'
  ``staging.building``), children are killed, ONE line, exit 143.
* **Quiet console.** While a command runs, Prefect's console handler is
  :class:`QuietConsoleHandler`: every record goes to ``<data>/logs/<time>-<pid>.log``;
  the terminal keeps the flows' own lines and the progress bars (:func:`progress`, in
  :mod:`pipeline.progress`) but not Prefect's per-task lines, errors or tracebacks (the
  command's final ``rplan: error:`` line names the cause and the log).
  ``--verbose`` shows everything on the terminal too.
* **Prefect unreachable** (temporary server too slow, ``PREFECT_API_URL``
  pointing at nothing) becomes one line saying what to do (:func:`describe`).

Nothing here imports Prefect at module level: the CLI sets the environment up
before Prefect is imported (its logging is configured at import).
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

from rich.text import Text

from .children import kill_children, kill_workers, patch_ephemeral_server
from .cli_common import Terminated
from .progress import active_console
from .temp_server import ServerFailed, TemporaryServer

__all__ = ["session", "prepare", "describe", "QuietConsoleHandler"]

LOG_ENV = "RPLAN_LOG_FILE"  # the run's log file; unset: QuietConsoleHandler is Prefect's plain console
VERBOSE_ENV = "RPLAN_VERBOSE"  # "1": the terminal gets every record too
CONSOLE_CLASS_ENV = "PREFECT_LOGGING_HANDLERS_CONSOLE_CLASS"  # Prefect's env override of logging.yml
STARTUP_ENV = "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS"
API_URL_ENV = "PREFECT_API_URL"
KEEP_LOGS = 30  # newest log files kept under <data>/logs
# (log file, verbose) of this process's latest session: still used after it, e.g. by Prefect's atexit
# "Stopping temporary server"; children (no session of their own) read LOG_ENV / VERBOSE_ENV instead
_LAST_SESSION: tuple[str | None, bool] | None = None
STOP_GRACE_S = 30.0  # after SIGTERM, a command still running this long is killed outright (exit 143)
_TERM: dict[str, int | None] = {"signum": None}  # the SIGTERM this process's session received
# log file only: the temporary server's start-up chatter, and failure narratives (the final error line says it)
TERMINAL_HIDDEN = ("Starting temporary server", "Stopping temporary server", "temporary server ready", "Finished in state Failed",
                   "Finished in state Crashed", "Crash detected!")

# Prefect's own INFO lines of every task run: log file only (a stage's progress bar says it better)
TASK_RUN_CHATTER = ("Finished in state", "Created task run", "Submitted task run", "Executing ")


class Unavailable(Exception):
    """The Prefect API cannot be reached; the message is one line saying what to do."""


# --- SIGTERM is a clean stop ------------------------------------------------------
def note_termination(signum: int) -> None:
    """First SIGTERM: remember it, stop the workers now, and make sure the process ends within STOP_GRACE_S."""
    if _TERM["signum"] is not None:
        return
    _TERM["signum"] = signum
    kill_workers()
    threading.Thread(target=_deadline, args=(signum,), name="rplan-stop-deadline", daemon=True).start()


def terminated() -> int | None:
    return _TERM["signum"]


def _deadline(signum: int) -> None:
    time.sleep(STOP_GRACE_S)
    kill_children(grace=2.0)
    with contextlib.suppress(Exception):
        sys.stderr.write(f"rplan: error: stopped by {signal.Signals(signum).name} (forced after {STOP_GRACE_S:.0f} s; "
                         "an unfinished .tmp-* directory is removed by the next run)\n")
        sys.stderr.flush()
    os._exit(128 + signum)


def _on_sigterm(signum, _frame) -> None:
    note_termination(signum)
    raise Terminated(signum)


def _watch_prefect_bridge() -> None:
    """Prefect swaps in its own SIGTERM handler while a flow runs (raising TerminationSignal, which code on
    the way can turn into an ordinary failure): wrap it so the signal is noted (:func:`note_termination`)."""
    try:
        # deferred: Prefect is imported only once the CLI has set its environment (pipeline.runtime)
        from prefect.utilities import engine
    except ImportError:
        return
    bridge = getattr(engine, "_prefect_sigterm_handler", None)
    if bridge is None or getattr(bridge, "rplan_watched", False):
        return

    def watched(sig_num: int, *args):
        note_termination(sig_num)
        return bridge(sig_num, *args)

    watched.rplan_watched = True
    engine._prefect_sigterm_handler = watched


# --- logging ----------------------------------------------------------------------
class QuietConsoleHandler(logging.Handler):
    """Prefect's console handler, quiet: with ``$RPLAN_LOG_FILE`` set, every record is appended there and
    the terminal gets only records below ERROR without a traceback (all of them with ``$RPLAN_VERBOSE=1``).

    Installed through ``PREFECT_LOGGING_HANDLERS_CONSOLE_CLASS``, so Prefect's own
    ``logging.yml`` builds it, in this process and in every child that imports Prefect.
    """

    def __init__(self, level: int | str = logging.NOTSET, console: logging.Handler | None = None, **console_kw):
        super().__init__(level)
        if console is None:
            # deferred: Prefect is imported only once the CLI has set its environment (pipeline.runtime)
            from prefect.logging.handlers import PrefectConsoleHandler

            console = PrefectConsoleHandler(**console_kw)
        self.console = console  # the local engine's is a plain stderr stream (local_logging)

    def setFormatter(self, fmt: logging.Formatter | None) -> None:
        super().setFormatter(fmt)
        self.console.setFormatter(fmt)

    def emit(self, record: logging.LogRecord) -> None:
        path, verbose = _LAST_SESSION or (os.environ.get(LOG_ENV), os.environ.get(VERBOSE_ENV) == "1")
        if path:
            self._append(path, record)
        if not path or verbose or for_terminal(record):
            bar = active_console()  # a progress bar is shown: print above it, not through it
            if bar is None:
                self.console.emit(record)
            else:
                with contextlib.suppress(Exception):
                    bar.print(Text(self.format(record)), highlight=False, soft_wrap=True)

    def _append(self, path: str, record: logging.LogRecord) -> None:
        try:
            text = self.format(record)
            with open(path, "a", encoding="utf-8") as f:
                f.write(f"{text}\n")
        except Exception:  # noqa: BLE001, S110 - a full or vanished disk must not print logging's own traceback
            pass


def for_terminal(record: logging.LogRecord) -> bool:
    """Errors and tracebacks (the final error line names the log), the temporary server's chatter and
    Prefect's per-task INFO lines (a progress bar says it better) stay in the log file."""
    if record.levelno >= logging.ERROR or record.exc_info or record.exc_text:
        return False
    if record.name == "prefect.task_runs" and record.levelno < logging.WARNING \
            and str(record.msg).startswith(TASK_RUN_CHATTER):
        return False
    try:
        text = str(record.getMessage())
    except Exception:  # noqa: BLE001
        return True
    server = _SERVER["server"]
    if server is not None and text.startswith(f"View at {server.address}/"):
        return False  # a UI link into the temporary server, which serves no UI and stops with the command
    return not text.startswith(TERMINAL_HIDDEN)


def new_log_file(root: Path) -> Path | None:
    """``<root>/logs/<UTC time>-<pid>.log`` (not created yet); the oldest beyond KEEP_LOGS are removed."""
    d = root / "logs"
    try:
        d.mkdir(parents=True, exist_ok=True)
        logs = sorted(d.glob("*.log"))
        for old in logs[: max(0, len(logs) - KEEP_LOGS + 1)]:
            old.unlink(missing_ok=True)
    except OSError:
        return None
    return d / f"{time.strftime('%Y%m%dT%H%M%SZ', time.gmtime())}-{os.getpid()}.log"


LOCAL_FORMAT = "%(asctime)s.%(msecs)03d | %(levelname)-7s | %(message)s"


@contextlib.contextmanager
def local_logging(logger: str) -> Iterator[None]:
    """The local engine's logging (no Prefect): ``logger``'s INFO lines and every library's warnings
    go to the session's log file and, filtered as Prefect's are (:func:`for_terminal`), to stderr."""
    handler = QuietConsoleHandler(console=logging.StreamHandler(sys.stderr))
    handler.setFormatter(logging.Formatter(LOCAL_FORMAT, datefmt="%H:%M:%S"))
    root, own = logging.getLogger(), logging.getLogger(logger)
    saved = (root.level, own.level)
    if root.level == logging.NOTSET or root.level > logging.WARNING:
        root.setLevel(logging.WARNING)
    own.setLevel(logging.INFO)
    root.addHandler(handler)
    try:
        yield
    finally:
        root.removeHandler(handler)
        root.setLevel(saved[0])
        own.setLevel(saved[1])


# --- the session of one command ------------------------------------------------------
@contextlib.contextmanager
def session(root: Path, verbose: bool = False) -> Iterator[Path | None]:
    """Environment, signals and children of one flow-running command; yields the log file's path.

    On SIGTERM / Ctrl-C every child is killed before the exception goes on; the
    environment and the SIGTERM handler are restored on the way out.
    """
    global _LAST_SESSION
    log = new_log_file(root)
    _LAST_SESSION = (str(log) if log else None, verbose)
    saved = {k: os.environ.get(k) for k in (LOG_ENV, VERBOSE_ENV, CONSOLE_CLASS_ENV)}
    os.environ.setdefault(CONSOLE_CLASS_ENV, f"{__name__}.QuietConsoleHandler")
    _set_env(LOG_ENV, str(log) if log else None)
    _set_env(VERBOSE_ENV, "1" if verbose else None)
    in_main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGTERM, _on_sigterm) if in_main else None
    _TERM["signum"] = None
    try:
        yield log
    except BaseException as e:
        if isinstance(e, (Terminated, KeyboardInterrupt)) or terminated() or type(e).__name__ == "TerminationSignal":
            kill_children(keep_server=True)
        if terminated() and not isinstance(e, Terminated):
            raise Terminated(terminated()) from e  # whatever the signal turned into on its way up
        raise
    else:
        if terminated():
            kill_children(keep_server=True)
            raise Terminated(terminated())
    finally:
        if in_main and old is not None:
            signal.signal(signal.SIGTERM, old)
        for k, v in saved.items():
            _set_env(k, v)


def _set_env(key: str, value: str | None) -> None:
    if value is None:
        os.environ.pop(key, None)
    else:
        os.environ[key] = value


_SERVER: dict[str, TemporaryServer | None] = {"server": None}  # this command's temporary server (api_server)


@contextlib.contextmanager
def api_server() -> Iterator[None]:
    """The command's temporary Prefect API server (:mod:`pipeline.temp_server`), started now unless
    ``PREFECT_API_URL`` names a server or this process has one running already.

    Enter it before importing Prefect: the server starts on the other core meanwhile, and Prefect
    and the workers see ``PREFECT_API_URL`` while the block runs; :func:`prepare` waits until it
    answers. As Prefect's own, the server stops when the process exits (``atexit``, registered
    before Prefect's, so after Prefect has sent its last queued logs and events), or dies with it.
    """
    if os.environ.get(API_URL_ENV, "").strip():
        yield
        return
    server = _SERVER["server"]
    if server is None or server.process.poll() is not None:
        server = _SERVER["server"] = TemporaryServer().start()
        atexit.register(server.stop)
    os.environ[API_URL_ENV] = server.api_url
    try:
        yield
    finally:
        os.environ.pop(API_URL_ENV, None)


def _wait_for_server(server: TemporaryServer) -> None:
    timeout = float(os.environ.get(STARTUP_ENV) or 150)
    logging.getLogger("prefect.rplan").info("Starting temporary server on http://127.0.0.1:%s "
                                             "(rplan's, started with the command)", server.port)
    waited = time.monotonic()
    try:
        server.wait_ready(timeout)
        logging.getLogger("prefect.rplan").info(
            "temporary server ready: %.1f s after its start, %.1f s waited for (the command's imports ran meanwhile)",
            time.monotonic() - server.started, time.monotonic() - waited)
    except ServerFailed as e:
        raise Unavailable(f"Prefect's temporary API server did not start within {timeout:g} s ({e}); raise "
                          f"{STARTUP_ENV}, or run 'make server' and set {API_URL_ENV}=http://127.0.0.1:4200/api") from None


def prepare(timeout: float = 10.0) -> None:
    """Before a flow: wait for this command's temporary server, or check ``PREFECT_API_URL`` answers, or
    (no URL, no :func:`api_server`) make Prefect's own temporary server die with us."""
    _watch_prefect_bridge()
    server = _SERVER["server"]
    if server is not None and os.environ.get(API_URL_ENV) == server.api_url:
        _wait_for_server(server)
        return
    url = os.environ.get(API_URL_ENV, "").strip().rstrip("/")
    if not url:
        patch_ephemeral_server()
        return
    import httpx  # deferred: CLI start-up (0.2 s), only for a command that checks a Prefect server

    try:
        httpx.get(f"{url}/health", timeout=timeout)
    except httpx.TransportError as e:
        raise Unavailable(_unreachable(url, f"{type(e).__name__}: {e}")) from None
    except httpx.InvalidURL as e:
        raise Unavailable(f"{API_URL_ENV}={url!r} is not a valid URL ({e})") from None


def _unreachable(url: str, why: str) -> str:
    return (f"cannot reach the Prefect server at {url} ({why.splitlines()[0] if why else 'no answer'}); "
            f"start it ('make server') or unset {API_URL_ENV} to use a temporary one")


def describe(e: BaseException, what: str, log: Path | None = None) -> str:
    """One line for a failed flow-running command: Prefect's start-up / connection failures say what to do."""
    text = (str(e).strip().splitlines() or [""])[0]
    if isinstance(e, Unavailable):
        msg = text
    elif "ephemeral Prefect API server" in text:
        code = text.split("exited with code", 1)[1].split(".")[0].strip() if "exited with code" in text else ""
        msg = (f"Prefect's temporary API server did not start within {os.environ.get(STARTUP_ENV, '?')} s"
               + (f" (it exited with code {code})" if code else "")
               + f"; raise {STARTUP_ENV}, or run 'make server' and set {API_URL_ENV}=http://127.0.0.1:4200/api")
    elif text.startswith("Failed to reach API at") or _is_transport_error(e):
        msg = _unreachable(os.environ.get(API_URL_ENV, "") or "its temporary server", f"{type(e).__name__}: {text}")
    else:
        msg = f"{what} failed: {type(e).__name__}" + (f": {text}" if text else "")
    return msg + log_hint(log)


def log_hint(log: Path | None) -> str:
    return f" (log: {log})" if log is not None and log.is_file() and log.stat().st_size else ""


def _is_transport_error(e: BaseException) -> bool:
    httpx = sys.modules.get("httpx")
    return httpx is not None and isinstance(e, httpx.TransportError)
