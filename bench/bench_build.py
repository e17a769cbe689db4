"""Benchmark of ``rplan build``: a build from nothing, then a re-run with nothing changed.

    .venv/bin/python bench/bench_build.py [--spec paper] [--set KEY=VALUE ...] [--runner threads]
                                          [--data-dir DIR] [--keep]

Both runs are the real command (``python -m pipeline.cli build``) in a fresh
data directory (a temporary one unless ``--data-dir``), so the times include
Python start-up and the Prefect API server (a temporary one unless
PREFECT_API_URL is set). The re-run is what a nightly run does when no input
changed: it must reuse the dataset and take a small fraction of the first run.
Prints the wall times, the stage timings from the manifest and the time
before the flow began (start-up: Python, imports, the temporary server), and
exits 1 if the re-run did not reuse the dataset or its time after start-up was
more than ``--max-ratio`` of the build's (the start-up is a fixed cost of every
command, ~8 s with a temporary server, ~2-3 s with PREFECT_API_URL set).

``--profile-plans DATA_DIR`` instead profiles the plan stage of the paper spec in this process (one worker,
the default variant only, the dataset copied from DATA_DIR, which is only read) and prints each phase's share.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from datetime import datetime
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def run_build(args: argparse.Namespace, data: Path) -> tuple[float, str, str, float | None]:
    cmd = [sys.executable, "-m", "pipeline.cli", "build", "--spec", args.spec, "--data-dir", str(data)]
    for o in args.overrides:
        cmd += ["--set", o]
    if args.runner:
        cmd += ["--runner", args.runner]
    env = {**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": "false"}
    started = datetime.now()
    t0 = time.perf_counter()
    r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        sys.stderr.write(r.stderr[-4000:])
        raise SystemExit(f"bench_build: build failed (exit {r.returncode})")
    return wall, r.stdout, r.stderr, _startup(r.stderr, started)


def _startup(log: str, started: datetime) -> float | None:
    """Seconds from the command's start to Prefect's 'Beginning flow run' line."""
    m = re.search(r"^(\d\d:\d\d:\d\d\.\d{3}) \| INFO .*Beginning flow run", log, re.M)
    if not m:
        return None
    t = datetime.combine(started.date(), datetime.strptime(m.group(1), "%H:%M:%S.%f").time())
    return max(0.0, (t - started).total_seconds())


#: The plan stage's phases, each a function whose cumulative time the profile reads.
PLAN_PHASES = (("back-tracking (streamed)", "backtrack_stream.py", "backtrack_dataset"),
               ("interior states", "backtrack_interior.py", "interior_states"),
               ("re-solving every configuration for the closed loop's optimum", "closedloop.py", "optimal_outcomes"),
               ("consolidation (radius rule)", "consolidation.py", "consolidate"),
               ("  of it: prototypes (nearest queries)", "prototypes.py", "condense"),
               ("closed-loop comparison (10,000 configurations)", "build.py", "comparison_rows"),
               ("numba: loading cached kernels", "caching.py", "load_overload"))


def profile_plans(src: Path) -> None:
    import cProfile
    import pstats

    from pipeline import plan_steps
    from pipeline.spec import load_spec

    spec = load_spec("paper", ["runner.workers=1", "plan.variants=[]"])
    with tempfile.TemporaryDirectory() as tmp:
        shutil.copytree(src / "transitions" / spec.dataset_id(), Path(tmp) / "transitions" / spec.dataset_id())
        prof = cProfile.Profile()
        prof.runcall(plan_steps.build_plan_set, spec, str(Path(tmp) / "transitions" / spec.dataset_id()), tmp, print)
    stats = pstats.Stats(prof).stats
    total = max(v[3] for k, v in stats.items() if k[2] == "build_plan_set")
    print(f"plan stage, one variant, one process: {total:.1f} s (profiled)")
    for label, file, fn in PLAN_PHASES:
        t = sum(v[3] for k, v in stats.items() if k[0].endswith(file) and k[2] == fn)
        print(f"{label}: {t:.1f} s, {t / total:.0%}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default="paper")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--runner", choices=["threads", "processes", "dask"], default=None)
    ap.add_argument("--data-dir", default=None, help="must not hold the dataset yet (default: a temporary dir)")
    ap.add_argument("--keep", action="store_true", help="keep the temporary data dir")
    ap.add_argument("--max-ratio", type=float, default=0.25, help="largest acceptable re-run / build time")
    ap.add_argument("--profile-plans", metavar="DATA_DIR", type=Path, help="profile the plan stage instead")
    args = ap.parse_args(argv)
    if args.profile_plans:
        profile_plans(args.profile_plans)
        return 0

    data = Path(args.data_dir) if args.data_dir else Path(tempfile.mkdtemp(prefix="rplan-bench-"))
    try:
        print(f"spec {args.spec} {' '.join(args.overrides)}  data {data}  "
              f"server {os.environ.get('PREFECT_API_URL') or 'temporary'}", flush=True)
        first, out, err, start1 = run_build(args, data)
        ds = Path(json.loads(out)["transitions"])
        m = json.loads((ds / "manifest.json").read_text())
        if "written" not in err:
            raise SystemExit(f"bench_build: the first run did not build ({ds} already existed?)")
        second, _, err2, start2 = run_build(args, data)
        reused = f"transitions {ds.name}: reused" in err2
        size = sum(p.stat().st_size for p in ds.rglob("*") if p.is_file())
        t = m.get("timings_s", {})
        print(f"dataset {ds.name}: {m['rows'].get('configurations', 0):,} configurations, "
              f"{m['rows'].get('transitions', 0):,} transitions, {size / 2**20:.1f} MiB")
        print(f"build from nothing : {first:8.1f} s wall  (start-up {_f(start1)} s; stages {t.get('wall', 0):.1f} s: "
              f"search {t.get('search', 0):.1f} s, extract {t.get('extract', 0):.1f} s CPU-summed; "
              f"A* audit {m.get('astar_audit', {}).get('seconds', 0):.1f} s)")
        print(f"re-run, unchanged  : {second:8.1f} s wall  (start-up {_f(start2)} s; "
              f"{'reused' if reused else 'NOT reused'}; {second / first:.1%} of the build)")
        # the fixed start-up (Python, Prefect, a temporary server) is the same for both runs: compare the rest
        work1, work2 = first - (start1 or 0.0), second - (start2 or 0.0)
        print(f"after start-up     : build {work1:.1f} s, re-run {work2:.1f} s ({work2 / work1:.1%})")
        ok = reused and work2 <= args.max_ratio * work1
        print("OK" if ok else f"FAIL: the re-run must reuse the dataset and its work after start-up take "
                              f"<= {args.max_ratio:.0%} of the build's")
        return 0 if ok else 1
    finally:
        if not args.data_dir and not args.keep:
            shutil.rmtree(data, ignore_errors=True)


def _f(x: float | None) -> str:
    return "?" if x is None else f"{x:.1f}"


if __name__ == "__main__":
    sys.exit(main())
