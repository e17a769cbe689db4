"""How long ``rplan build --spec tiny`` takes from nothing, and where the time goes, with and without a busy core.

    .venv/bin/python bench/bench_tiny.py [--busy N] [--runs K] [--spec tiny]

Each run is the real command (``python -m pipeline.cli build``, local engine) into a fresh temporary
data dir. ``--busy N`` keeps N other processes spinning (``yes > /dev/null``) for the whole run,
the "busy two-core machine" of issue 29. Prints per run the wall time, the CPU seconds of the
command and its children (user + system), and each stage's line with its own time from the build's
log; then the median wall time. Measured figures are printed here only (docs/testing.md quotes them).
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
#: The build's log lines that close a stage, with the seconds they report.
STAGE = re.compile(r"\| INFO +\| (.*?(?:in|written \(|\() ?([0-9.]+) s\)?.*)$")


def one_build(spec: str) -> tuple[float, float, list[str]]:
    """(wall s, CPU s of the command and its children, the stage lines) of one build from nothing."""
    with tempfile.TemporaryDirectory(prefix="bench-tiny-") as tmp:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        r = subprocess.run([sys.executable, "-m", "pipeline.cli", "build", "--spec", spec, "--data-dir",
                            str(Path(tmp) / "data")], cwd=REPO, capture_output=True, text=True,
                           env={k: v for k, v in os.environ.items() if k != "PREFECT_API_URL"})
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if r.returncode != 0:
        sys.exit(f"build failed:\n{r.stderr[-3000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    stages = [m.group(1) for ln in (r.stdout + r.stderr).splitlines() if (m := STAGE.search(ln))]
    return wall, cpu, stages


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--busy", type=int, default=0, help="processes kept spinning meanwhile (default 0)")
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--spec", default="tiny")
    a = ap.parse_args(argv)
    hogs = [subprocess.Popen(["yes"], stdout=subprocess.DEVNULL) for _ in range(a.busy)]
    try:
        walls = []
        print(f"rplan build --spec {a.spec}, {a.busy} busy process(es), load average before "
              f"{os.getloadavg()[0]:.1f}, {os.cpu_count()} CPUs")
        for i in range(a.runs):
            wall, cpu, stages = one_build(a.spec)
            walls.append(wall)
            print(f"run {i + 1}: {wall:.1f} s wall, {cpu:.1f} s CPU (command and children)")
            for s in stages:
                print(f"    {s}")
        print(f"median wall {statistics.median(walls):.1f} s over {a.runs} run(s); load average after "
              f"{os.getloadavg()[0]:.1f}")
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
