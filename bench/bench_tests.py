"""Benchmark: ``make test`` in a fresh clone, with each test's wall and CPU seconds.

    .venv/bin/python bench/bench_tests.py [--workers auto]     # clone HEAD, install, make test (~10 min)
    .venv/bin/python bench/bench_tests.py --summarise LOG      # the table of a log, even a partial run's

Clones this repository's HEAD into a temporary directory, installs it (``make .venv/.installed-stamp``),
then runs ``make test`` there with the :mod:`suite_timelog` plugin (``bench/suite_timelog.py``) and
``--durations=40``. Prints the suite's wall and CPU seconds (the process tree's: what a loaded machine
stretches and what it does not), the CPU a 2-core machine would spread over its cores
(CPU / 2), and the test files that take the most CPU. Writes section ``tests`` of bench/results.json
and .md (not with --summarise).
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import machine  # noqa: E402
from _results import record  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def summarise(log: Path, top: int = 15) -> dict:
    """Tests, their summed wall and CPU seconds, and the files with the most CPU (from a TIMELOG)."""
    rows = [json.loads(x) for x in log.read_text().splitlines() if x.strip()]
    by = collections.defaultdict(lambda: [0, 0.0, 0.0])
    for nodeid, wall, cpu, _worker in rows:
        f = by[nodeid.split("::")[0]]
        f[0] += 1
        f[1] += wall
        f[2] += cpu
    files = sorted(by.items(), key=lambda kv: -kv[1][2])[:top]
    out = {"tests": len(rows), "wall_s": round(sum(r[1] for r in rows), 1), "cpu_s": round(sum(r[2] for r in rows), 1),
           "files": [[name, n, round(w, 1), round(c, 1)] for name, (n, w, c) in files]}
    print(f"  {out['tests']} tests: {out['cpu_s']:.1f} CPU s in the tests (their own processes and what they ran)")
    for name, n, w, c in out["files"]:
        print(f"  {name:<50} {n:5d} tests  cpu {c:7.1f} s  wall {w:7.1f} s")
    return out


def _children_cpu() -> float:
    u = resource.getrusage(resource.RUSAGE_CHILDREN)
    return u.ru_utime + u.ru_stime


def _timed(cmd: list[str], env: dict) -> tuple[int, float, float]:
    cpu, t = _children_cpu(), time.perf_counter()
    rc = subprocess.run(cmd, env=env).returncode
    return rc, round(time.perf_counter() - t, 1), round(_children_cpu() - cpu, 1)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", default="auto", help="make test's TEST_WORKERS")
    ap.add_argument("--summarise", type=Path, metavar="LOG", help="only print the table of this TIMELOG")
    a = ap.parse_args(argv)
    if a.summarise:
        summarise(a.summarise)
        return 0
    mach = machine()
    tmp = Path(tempfile.mkdtemp(prefix="rplan-tests-"))
    clone, log = tmp / "rplan", tmp / "timelog.jsonl"
    try:
        subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True)
        env = {**os.environ, "TIMELOG": str(log), "PYTHONPATH": str(clone / "bench"),
               "PYTEST_ADDOPTS": "-p suite_timelog --durations=40"}
        make = ["make", "-C", str(clone), f"TEST_WORKERS={a.workers}"]
        rc, install_s, install_cpu = _timed([*make, ".venv/.installed-stamp"], env)
        wall = cpu = 0.0
        if rc == 0:
            rc, wall, cpu = _timed([*make, "test"], env)
        out = summarise(log) if log.exists() else {}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    rows = [("make test (fresh clone, venv installed)", f"{wall:.1f} s", f"CPU {cpu:.1f} s = {cpu / 2:.1f} s on each "
             f"of 2 cores; {out.get('tests', 0)} tests; -n {a.workers}; exit {rc}; target <= 480 s"),
            ("install before it", f"{install_s:.1f} s", f"CPU {install_cpu:.1f} s")]
    for r in rows:
        print(f"  {r[0]:<40} {r[1]:>10}  {r[2]}")
    record("tests", mach, rows, {"wall_s": wall, "cpu_s": cpu, "install_s": install_s, "rc": rc, **out})
    return rc


if __name__ == "__main__":
    sys.exit(main())
