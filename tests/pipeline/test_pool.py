"""The pipeline's one process pool (pipeline.pool): order, the front/back split, and a failure's stop.

Its users' own tests run it as wired: test_scale (the dataset's jobs), test_plan_parallel (the plan
variants), test_runtime / test_faults (killed and stopped commands leave no worker behind).
"""

import os
import threading
import time
from pathlib import Path

import pytest

from pipeline import pool


def slow_touch(p: str) -> str:
    """A worker's task (module-level, so a spawned worker imports it): a missing folder fails at once."""
    if not Path(p).parent.is_dir():
        raise FileNotFoundError(p)
    time.sleep(0.5)
    Path(p).touch()
    return p


def tagged(x: int) -> tuple[int, int]:
    return x, os.getpid()


def test_this_process_takes_the_back_and_the_workers_the_front():
    done = []
    with pool.spawned(1) as ex:
        out = pool.run_all(tagged, list(range(8)), ex, threads=1, in_flight=1, on_done=done.append)
    assert [x for x, _ in out] == list(range(8)) and sorted(done) == sorted(out)
    here = [x for x, pid in out if pid == os.getpid()]
    there = [x for x, pid in out if pid != os.getpid()]
    assert 7 in here and 0 in there  # the last item here, the first on the worker
    assert max(there) < min(here)  # each side took from its own end
    assert not [t for t in threading.enumerate() if t.name.startswith(pool.THREAD_PREFIX)]


def test_a_workers_failure_stops_the_queue_and_nothing_runs_after(tmp_path):
    """Two tasks in flight on one worker: the first fails, the other runs out, no task is submitted
    after the failure, and none runs once run_all has raised."""
    items = [str(tmp_path / "missing" / "x")] + [str(tmp_path / f"{i}") for i in range(5)]
    with pool.spawned(1) as ex:
        with pytest.raises(FileNotFoundError):
            pool.run_all(slow_touch, items, ex, threads=0, in_flight=2)
        ran = sorted(tmp_path.glob("[0-9]"))
        time.sleep(1.2)
        assert sorted(tmp_path.glob("[0-9]")) == ran == [tmp_path / "0"]
        assert pool.run_all(slow_touch, items[1:2], ex, threads=0, in_flight=1) == items[1:2]  # still usable


def test_a_failure_on_a_thread_stops_the_others_and_is_raised():
    started = []

    def fn(x):
        started.append(x)
        time.sleep(0.02)
        if x == 7:
            raise RuntimeError("item 7")
        return x

    with pytest.raises(RuntimeError, match="item 7"):
        pool.run_all(fn, list(range(20)), threads=2)
    assert 7 in started and len(started) < 20
    assert pool.run_all(pool.starred(divmod), [(7, 2), (9, 4)], threads=1) == [(3, 1), (2, 1)]
    with pytest.raises(ValueError):
        pool.run_all(abs, [1], threads=0)
