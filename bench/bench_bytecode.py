"""Benchmark: what keeping Python's compiled modules (.pyc) saves a command, whole processes, paired.

Run: .venv/bin/python bench/bench_bytecode.py [--pairs 7]

Builds a dataset-only ``tiny`` build into a scratch data dir, then runs ``rplan verify`` on it
``--pairs`` times in turn: once as ``make`` runs it (bytecode kept, the venv's ``__pycache__`` read),
once as under ``PYTHONDONTWRITEBYTECODE=1`` in an environment that never kept any (the variable
set, and ``PYTHONPYCACHEPREFIX`` an empty scratch dir, so no cached module is found and none is
written: every import compiles from source, as in a venv that uv synced under that variable).
Prints the medians of wall and CPU time (the process's user + system) and the CPU ratio pair by
pair, and their median; the ratio is what docs/operations.md#installing quotes. Section
``bytecode`` of bench/results.json and bench/results.md.
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _measure import machine  # noqa: E402
from _results import record  # noqa: E402

REPO = HERE.parent
RPLAN = str(REPO / ".venv" / "bin" / "rplan")
BUILD = ["build", "--spec", "tiny", "--set", "plan.enabled=false", "--set", "validation.enabled=false"]


def _run(args: list[str], env: dict) -> tuple[float, float]:
    """Wall and CPU seconds of one whole process (its children's rusage delta)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([RPLAN, *args], env=env, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=7)
    a = ap.parse_args(argv)
    at_start = machine()
    kept = {k: v for k, v in os.environ.items() if k not in ("PYTHONDONTWRITEBYTECODE", "PYTHONPYCACHEPREFIX")}
    with tempfile.TemporaryDirectory(prefix="rplan-bytecode-") as tmp:
        data, empty = Path(tmp) / "data", Path(tmp) / "pycache"
        empty.mkdir()
        uncached = {**kept, "PYTHONDONTWRITEBYTECODE": "1", "PYTHONPYCACHEPREFIX": str(empty)}
        verify = ["verify", "--data-dir", str(data)]
        _run([*BUILD, "--data-dir", str(data)], kept)
        _run(verify, kept)  # the venv's and the tree's .pyc written once, as `make` leaves them
        pairs = [(_run(verify, kept), _run(verify, uncached)) for _ in range(a.pairs)]
        assert not any(empty.iterdir()), "a process wrote bytecode under PYTHONDONTWRITEBYTECODE"
    ratios = [k[1] / u[1] for k, u in pairs]
    med = {f"{side}_{what}": statistics.median(p[i][j] for p in pairs)
           for i, side in enumerate(("kept", "uncached")) for j, what in enumerate(("wall", "cpu"))}
    ratio = statistics.median(ratios)
    rows = [("rplan verify, bytecode kept", f"{med['kept_wall']:.2f} s wall, {med['kept_cpu']:.2f} s CPU",
             f"median of {a.pairs}"),
            ("rplan verify, compiled from source", f"{med['uncached_wall']:.2f} s wall, "
             f"{med['uncached_cpu']:.2f} s CPU", "PYTHONDONTWRITEBYTECODE=1, no cached module"),
            ("CPU ratio kept / from source", f"{ratio:.2f}x",
             f"pair by pair, median; range {min(ratios):.2f}-{max(ratios):.2f}")]
    for r in rows:
        print(" | ".join(r))
    record("bytecode", at_start, rows, {"pairs": [list(map(list, p)) for p in pairs], "ratio": ratio})
    return 0


if __name__ == "__main__":
    sys.exit(main())
