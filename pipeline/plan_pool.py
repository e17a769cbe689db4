"""A process-pool ``map`` for the plan stage's variants (:func:`rplan.plan.build.build_variants`).

The variants' units of work (consolidation, plan, closed-loop rows; :func:`rplan.plan.build.run_variant`)
are independent. :func:`variant_pool` runs them on ``workers`` processes: this one and ``workers - 1``
spawned ones (:func:`pipeline.pool.spawned`), which start, and import rplan, at the pool's entry, so
that their start overlaps the caller's work up to the map (back-tracking). In the map
(:func:`pipeline.pool.run_all`) this process, which has everything imported, takes units from the back
of the list while the spawned ones take them from the front, one at a time as each finishes; results
come back in list order. With one worker it is the builtin ``map``: everything runs here, one unit
after the other.

rplan itself stays free of process pools: it only takes a ``map``-like callable.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ProcessPoolExecutor

import rplan.plan.build  # noqa: F401  (imported by the spawned workers at their first task, _warm)

from . import pool


def plan_workers(spec) -> int:
    """The plan stage's processes: ``runner.workers``, at most the machine's cores."""
    return max(1, min(spec.runner.workers, os.cpu_count() or 1))


def _warm() -> None:
    """A spawned worker's first task: importing this module imports :func:`rplan.plan.build.run_variant`'s."""


class VariantPool:
    """The processes of :func:`variant_pool`: :meth:`map` for the variants, :meth:`submit` for one call
    beside this process's own work. Without spawned processes (one worker) both run here, at once."""

    def __init__(self, ex: ProcessPoolExecutor | None, n_proc: int) -> None:
        self._ex, self._n_proc = ex, n_proc

    def submit(self, fn: Callable, *args) -> Future:
        if self._ex is not None:
            return self._ex.submit(fn, *args)
        f: Future = Future()
        try:
            f.set_result(fn(*args))
        except Exception as e:  # noqa: BLE001 (handed over as a process pool would)
            f.set_exception(e)
        return f

    def map(self, fn: Callable, items: Iterable, on_done: Callable[[], None] | None = None) -> list:
        """``[fn(x) for x in items]``: ``fn`` importable (a module-level function), ``items`` picklable.
        The first error of a unit is raised once no unit runs any more; no unit starts after it.
        ``on_done()`` is called as each unit finishes (from a helper thread too: a progress bar's advance)."""
        done = on_done or (lambda: None)
        if self._ex is None:
            out = []
            for x in items:
                out.append(fn(x))
                done()
            return out
        items = list(items)
        # one unit in flight per spawned worker, the next once it is done; this process takes at least one
        return pool.run_all(fn, items, self._ex, 1, min(self._n_proc, len(items) - 1), lambda _r: done())


@contextlib.contextmanager
def variant_pool(workers: int) -> Iterator[VariantPool]:
    """A :class:`VariantPool` of ``workers`` processes (this one and ``workers - 1`` spawned) for this block."""
    with pool.spawned(workers - 1, _warm) as ex:
        yield VariantPool(ex, workers - 1)
