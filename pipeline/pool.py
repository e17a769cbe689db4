"""The pipeline's one process pool: spawned workers that die with this process, and a work queue.

:func:`spawned` starts the workers; :func:`run_all` runs a function on every item of a list, this
process's threads taking items from the back of the queue while the workers take them from the
front, so that whatever is imported and compiled here is used and the workers' start-up overlaps it.
Its users differ only in the parameters: the dataset's goals (:func:`pipeline.chunks.run_jobs`: two
threads here, processes beyond, two jobs in flight per process), the plan variants
(:mod:`pipeline.plan_pool`: this thread and spawned processes, one unit in flight per process) and the
validation chunks of the local engine (:mod:`pipeline.local`: spawned processes only, one chunk in
flight per process).

Only the standard library and :mod:`pipeline.children` are imported, so a spawned worker, which
imports this module for its first task, starts quickly.
"""

from __future__ import annotations

import contextlib
import functools
import multiprocessing
import threading
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, ThreadPoolExecutor, wait
from typing import Any

from . import children

THREAD_PREFIX = "rplan-pool"  # the helper threads' names (a test checks that none outlives run_all)


def _started() -> None:
    """A spawned worker's first task: it returns once the worker has started and imported this module."""


@contextlib.contextmanager
def spawned(n: int, first: Callable[[], None] = _started) -> Iterator[ProcessPoolExecutor | None]:
    """``n`` spawned worker processes for this block (``None`` for none), each started now.

    Spawned, never forked: this process may run Prefect's threads. Each is SIGKILLed when this process
    goes (:func:`pipeline.children.die_with_parent`); the kernel sends that when the *thread* that
    started the worker ends, so all ``n`` start here, from the caller's thread, at the first of ``n``
    calls of ``first`` (a module-level function: importing its module warms the worker). They skip
    the parent's ``__main__`` (:func:`pipeline.children.light_spawn`). On leaving the block no task of
    theirs runs any more; on an error the queued ones are cancelled first (by the pool's shutdown).
    """
    if n <= 0:
        yield None
        return
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(n, mp_context=ctx, initializer=children.die_with_parent) as ex:
        with children.light_spawn():  # one process per submit while none is idle
            warm = [ex.submit(first) for _ in range(n)]
        try:
            yield ex
        except BaseException:
            # no task may still write into a staging directory once the caller removes it
            ex.shutdown(wait=True, cancel_futures=True)
            raise
        finally:
            wait(warm)


class WorkQueue:
    """The items not started yet, with their indices: this process takes them from the back, the
    workers from the front. :meth:`stop` (an error, or the caller interrupted) makes it hand out no
    more; the first error is kept for :func:`run_all`. Submitted tasks are never cancelled one by one:
    Python 3.11's pool, broken afterwards (its workers killed), fails on a cancelled future and hangs."""

    def __init__(self, items: Sequence) -> None:
        self._todo = deque(enumerate(items))
        self._lock = threading.Lock()
        self.stopped = False
        self.error: BaseException | None = None

    def take(self, back: bool = True) -> tuple[int, Any] | None:
        with self._lock:
            if self.stopped or not self._todo:
                return None
            return self._todo.pop() if back else self._todo.popleft()

    def submit(self, ex: ProcessPoolExecutor, fn: Callable) -> tuple[Future, int] | None:
        """The front item, submitted to ``ex``; ``None`` once the queue is empty or stopped."""
        with self._lock:
            if self.stopped or not self._todo:
                return None
            i, item = self._todo.popleft()
            return ex.submit(fn, item), i

    def stop(self, error: BaseException | None = None) -> None:
        with self._lock:
            self.stopped = True
            if self.error is None and error is not None:
                self.error = error


def _here(q: WorkQueue, fn: Callable, finish: Callable[[int, Any], None]) -> None:
    """Items from the back of ``q``, on this thread, until none is left."""
    try:
        while (item := q.take()) is not None:
            finish(item[0], fn(item[1]))
    except BaseException as e:
        q.stop(e)
        raise


def _on_workers(q: WorkQueue, fn: Callable, finish: Callable[[int, Any], None], ex: ProcessPoolExecutor,
                in_flight: int) -> None:
    """Items from the front of ``q`` on ``ex``'s workers, ``in_flight`` submitted at a time, until none is left."""
    pending: dict[Future, int] = {}
    try:
        while True:
            while len(pending) < in_flight and (sub := q.submit(ex, fn)) is not None:
                pending[sub[0]] = sub[1]
            if not pending:
                return
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                finish(pending.pop(f), f.result())
    except BaseException as e:
        q.stop(e)
        wait(pending)  # the ones in flight run out
        raise


def run_all(fn: Callable, items: Sequence, ex: ProcessPoolExecutor | None = None, threads: int = 1,
            in_flight: int = 0, on_done: Callable[[Any], None] | None = None) -> list:
    """``[fn(x) for x in items]``, in item order.

    ``threads`` threads of this process (the calling one first; 0: none) take items from the back;
    ``ex``'s workers take them from the front, ``in_flight`` submitted at a time (``fn`` importable and
    ``items`` picklable then; more than the workers keeps each busy while a result travels, and that
    many run out after a failure). ``on_done(result)`` is called in this process as each item finishes, one
    call at a time (a progress bar's advance). The first error stops the queue: no item starts after
    it, and it is raised once none is running; so is an interruption of the caller.
    """
    q = WorkQueue(items)
    out: list = [None] * len(items)
    lock = threading.Lock()

    def finish(i: int, r: Any) -> None:
        with lock:
            out[i] = r
            if on_done:
                on_done(r)

    runners = [functools.partial(_here, q, fn, finish)] * threads
    if ex is not None and in_flight > 0:
        runners.append(functools.partial(_on_workers, q, fn, finish, ex, in_flight))
    if not runners:
        raise ValueError("run_all needs a thread of this process or a worker")
    first, *others = runners
    with ThreadPoolExecutor(max(1, len(others)), thread_name_prefix=THREAD_PREFIX) as helpers:
        started = [helpers.submit(r) for r in others]
        try:
            first()
            wait(started)
        except BaseException as e:  # a failure here, or the caller interrupted while the others run
            q.stop(e)
            raise  # once the helpers' items have ended (the executor waits for them)
    if q.error is not None:
        raise q.error
    return out


def _star(fn: Callable, args: tuple) -> Any:
    return fn(*args)


def starred(fn: Callable) -> Callable[[tuple], Any]:
    """``fn`` of an argument tuple, for :func:`run_all` (picklable when ``fn`` is module-level)."""
    return functools.partial(_star, fn)
