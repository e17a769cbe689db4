"""Growth table: a whole ``rplan build`` per map size (35, 63, 117 map points).

Run: .venv/bin/python bench/bench_growth.py [--presets paper map-160x120 map-240x160] [--dataset-only]

Per preset, one cold ``rplan build --spec <preset>`` process in a fresh data dir: wall time,
peak memory of the process tree, transition rows, DBMs before / after consolidation,
the closed-loop success of the default plan; then the exponent of time and memory against
the number of map points (least squares on logs). Section ``growth`` of bench/results.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import machine, run_command  # noqa: E402
from _results import record  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def one(preset: str, dataset_only: bool) -> dict:
    with tempfile.TemporaryDirectory() as d:
        cmd = [str(REPO / ".venv" / "bin" / "rplan"), "build", "--spec", preset, "--data-dir", d]
        if dataset_only:
            cmd += ["--set", "plan.enabled=false"]
        r = run_command(cmd, timeout=4 * 3600)
        out = {"preset": preset, "seconds": r["seconds"], "peak_gib": r["peak_rss_gib"], "rc": r["rc"]}
        man = next(Path(d, "transitions").glob("*/manifest.json"), None)
        if man is not None:
            m = json.loads(man.read_text())
            w = m["spec"]["world"]
            out.update(points=(w["width_px"] // w["cell_px"] + 1) * (w["height_px"] // w["cell_px"] + 1),
                       configurations=m["rows"]["configurations"], transitions=m["rows"]["transitions"],
                       dataset_s=m["timings_s"]["wall"])
        sets = sorted(Path(d, "plans", "sets").glob("*.json"))
        if sets:
            s = json.loads(sets[-1].read_text())
            out["dbms_before"] = s["backtrack"].get("dbms")
            radius = [c for c in s["comparison"] if c.get("variant") == "radius"]
            out["dbms_after"] = radius[0].get("dbms") if radius else None
            out["closed_loop_success"] = radius[0].get("closed_loop_success") if radius else None
        if r["rc"]:
            out["error"] = r["stderr_tail"][-300:]
    return out


def exponent(x: list[float], y: list[float]) -> float:
    ok = [(a, b) for a, b in zip(x, y) if a and b]
    if len(ok) < 2:
        return float("nan")
    lx, ly = np.log([a for a, _ in ok]), np.log([b for _, b in ok])
    return float(np.polyfit(lx, ly, 1)[0])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--presets", nargs="+", default=["paper", "map-160x120", "map-240x160"])
    ap.add_argument("--dataset-only", action="store_true", help="plan.enabled=false (the dataset stage alone)")
    a = ap.parse_args()
    mach = machine()
    res = [one(p, a.dataset_only) for p in a.presets]
    rows = []
    for r in res:
        rows.append((f"{r['preset']} ({r.get('points', '?')} points)", f"{r['seconds']:.1f} s, {r['peak_gib']:.2f} GiB",
                     f"rc {r['rc']}; {r.get('transitions', 0):,} transitions; DBMs {r.get('dbms_before')} -> "
                     f"{r.get('dbms_after')}; closed loop {r.get('closed_loop_success')}"))
    pts = [r.get("points") for r in res]
    rows.append(("exponent vs map points", f"time {exponent(pts, [r['seconds'] for r in res]):.2f}",
                 f"memory {exponent(pts, [r['peak_gib'] for r in res]):.2f}; "
                 f"transitions {exponent(pts, [r.get('transitions') for r in res]):.2f}"))
    for row in rows:
        print(" | ".join(row))
    record("growth" + ("-dataset" if a.dataset_only else ""), mach, rows, {"runs": res})


if __name__ == "__main__":
    main()
