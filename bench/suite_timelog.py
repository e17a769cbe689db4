"""A pytest plugin for bench/bench_tests.py: each test's wall and CPU seconds, appended to ``$TIMELOG``.

CPU is this process's plus its reaped children's (the ``rplan`` commands a test runs), so a loaded
machine, which stretches the wall time, leaves it about the same. One JSON line per test,
``[nodeid, wall_s, cpu_s, worker]``, written by the process that ran it (an xdist worker, or the
only process without xdist; the xdist controller only relays reports and writes nothing).
"""

from __future__ import annotations

import json
import os
import resource
import time

_start: dict[str, tuple[float, float]] = {}
_state = {"runs_tests": True}


def _cpu() -> float:
    a, b = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def pytest_configure(config):
    _state["runs_tests"] = bool(os.environ.get("PYTEST_XDIST_WORKER")) or not getattr(config.option, "tx", None)


def pytest_runtest_logstart(nodeid, location):
    _start[nodeid] = (time.monotonic(), _cpu())


def pytest_runtest_logfinish(nodeid, location):
    t0, c0 = _start.pop(nodeid, (None, None))
    path = os.environ.get("TIMELOG")
    if t0 is None or not path or not _state["runs_tests"]:
        return
    with open(path, "a") as f:
        f.write(json.dumps([nodeid, round(time.monotonic() - t0, 2), round(_cpu() - c0, 2),
                            os.environ.get("PYTEST_XDIST_WORKER", "main")]) + "\n")
