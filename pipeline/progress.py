"""Progress of the long stages a person can read.

    from pipeline.progress import progress

    with progress(len(jobs), "search + extract", unit="goals") as advance:
        for job in jobs:
            ...
            advance()          # or advance(n)

Where it shows:

* **a terminal** (stderr is a tty): a ``rich`` bar with the count, the rate and the ETA;
  the log records that still go to the terminal are printed above it
  (:class:`pipeline.runtime.QuietConsoleHandler` asks :func:`active_console`);
* **a deployment run** (the flow run has a deployment): a Prefect progress artifact
  (``create_progress_artifact`` / ``update_progress_artifact``), updated at most every
  :data:`ARTIFACT_EVERY_S` seconds;
* always: one line at the end, ``<description>: <n>/<total> <unit> in <s> s``, through
  ``log`` when given (the run's log file and, unless hidden, the terminal).

Nested bars are one bar at a time: an inner ``progress`` while another is shown only counts.
Prefect is imported only when a flow run is active (this module may be imported anywhere).
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from collections.abc import Callable, Iterator

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TaskProgressColumn, TextColumn, \
    TimeElapsedColumn, TimeRemainingColumn

ARTIFACT_EVERY_S = 2.0
_ACTIVE: dict[str, Progress | None] = {"bar": None}
_LOCK = threading.Lock()


def active_console() -> Console | None:
    """The console of the bar being shown, if any (log lines go through it, above the bar)."""
    bar = _ACTIVE["bar"]
    return bar.console if bar is not None else None


def _deployment_run() -> bool:
    if "prefect" not in sys.modules:
        return False
    try:
        from prefect.context import FlowRunContext  # deferred: only if Prefect is loaded already

        ctx = FlowRunContext.get()
    except Exception:  # noqa: BLE001 - no context, no artifact
        return False
    return bool(ctx and ctx.flow_run and ctx.flow_run.deployment_id)


class _Artifact:
    """Prefect's progress artifact of the current deployment run (percent done)."""

    def __init__(self, description: str):
        # deferred: Prefect is imported only once the CLI has set its environment (pipeline.runtime)
        from prefect.artifacts import create_progress_artifact

        self.id = create_progress_artifact(progress=0.0, description=description)
        self.last = time.monotonic()

    def update(self, done: int, total: int, final: bool = False) -> None:
        now = time.monotonic()
        if not final and now - self.last < ARTIFACT_EVERY_S:
            return
        # deferred: Prefect is imported only once the CLI has set its environment (pipeline.runtime)
        from prefect.artifacts import update_progress_artifact

        self.last = now
        update_progress_artifact(self.id, progress=100.0 * done / max(1, total))


def _bar(total: int, description: str, unit: str) -> Progress:
    p = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn(unit),
                 TaskProgressColumn(), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn(),
                 console=Console(stderr=True), transient=False, refresh_per_second=4)
    p.add_task(description, total=total)
    return p


@contextlib.contextmanager
def progress(total: int, description: str, unit: str = "", log: Callable[[str], None] | None = None,
             terminal: bool | None = None) -> Iterator[Callable[[int], None]]:
    """Show the progress of ``total`` items; yields ``advance(n=1)`` (thread-safe)."""
    t0 = time.perf_counter()
    state = {"done": 0}
    show = sys.stderr.isatty() if terminal is None else terminal
    bar = None
    with _LOCK:
        if show and _ACTIVE["bar"] is None:
            bar = _ACTIVE["bar"] = _bar(total, description, unit)
    artifact = _Artifact(description) if _deployment_run() else None
    if bar is not None:
        bar.start()

    def advance(n: int = 1) -> None:
        with _LOCK:
            state["done"] += n
            if bar is not None:
                bar.update(bar.task_ids[0], completed=state["done"])
        if artifact is not None:
            artifact.update(state["done"], total)

    try:
        yield advance
    finally:
        if bar is not None:
            bar.stop()
            with _LOCK:
                _ACTIVE["bar"] = None
        if artifact is not None:
            artifact.update(state["done"], total, final=True)
        if log is not None:
            log(f"{description}: {state['done']}/{total} {unit} in {time.perf_counter() - t0:.1f} s".replace("  ", " "))
