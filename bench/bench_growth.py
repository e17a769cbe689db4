"""Growth table: the real ``rplan build`` per map size (35, 63 and, with --big, 117 map points).

Run: .venv/bin/python bench/bench_growth.py [--big] [--presets paper map-160x120 ...] [--keep DIR]

Per preset, in a fresh data dir, two cold processes of the real command, each timed with the
peak memory of its process tree (RSS summed over processes, sampled every 0.2 s):

1. ``rplan build --spec P --set validation.enabled=false --set plan.enabled=false``: the dataset stage;
2. the same without ``plan.enabled=false``: the dataset is found and checked (its SHA-256s: part of
   this process's time), then back-tracking, consolidation and the closed-loop check run.

Validation is off: its suite sizes are set by the spec, not by the map. The manifests of the
artefacts give the rows, the stage timings, the DBMs before and after consolidation and the
closed-loop success of the default plan. The exponents are least-squares slopes of log(time) and
log(memory) against log(map points). Prints Markdown; writes ``bench/growth.json`` and section
``growth`` of bench/results.json.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import machine, run_command
from _results import record

REPO = Path(__file__).resolve().parent.parent
OUT = Path(__file__).resolve().parent / "growth.json"
SMALL, BIG = ["paper", "map-160x120"], "map-240x160"


def _build(preset: str, data: Path, plan: bool, extra: list[str]) -> dict:
    cmd = [str(REPO / ".venv" / "bin" / "rplan"), "build", "--spec", preset, "--data-dir", str(data),
           "--set", "validation.enabled=false", *extra]
    if not plan:
        cmd += ["--set", "plan.enabled=false"]
    return run_command(cmd, timeout=4 * 3600)


def _dataset_facts(data: Path) -> dict:
    man = next(Path(data, "transitions").glob("*/manifest.json"), None)
    if man is None:
        return {}
    m = json.loads(man.read_text())
    w = m["spec"]["world"]
    return {"points": (w["width_px"] // w["cell_px"] + 1) * (w["height_px"] // w["cell_px"] + 1),
            "configurations": m["rows"]["configurations"], "transitions": m["rows"]["transitions"],
            "dataset_stage_s": m["timings_s"]["wall"]}


def _plan_facts(data: Path) -> dict:
    sets = sorted(Path(data, "plans", "sets").glob("*.json"))
    if not sets:
        return {}
    s = json.loads(sets[-1].read_text())
    summary = json.loads((data / "plans" / s["default"] / "plan.json").read_text())["summary"]
    radius = [c for c in s["comparison"] if c.get("variant") == "radius"]
    return {"plan_stage_s": s["seconds"], "backtrack_s": s["backtrack"]["seconds"],
            "consolidation_s": s["consolidation_seconds"].get("radius"), "plan_id": s["default"],
            "dbms_before": summary["dbms_before"], "dbms_after": summary["dbms_after"],
            "interior_states": summary.get("interior_states"),
            "closed_loop_success": radius[0]["closed_loop_success"] if radius else None}


def one(preset: str, keep: Path | None, extra: list[str]) -> dict:
    """Both processes of one preset and what their artefacts say."""
    data = Path(tempfile.mkdtemp(prefix=f"growth-{preset}-", dir=keep))
    try:
        out = {"preset": preset}
        for stage, plan in (("dataset", False), ("plan", True)):
            r = _build(preset, data, plan, extra)
            out.update({f"{stage}_process_s": r["seconds"], f"{stage}_peak_gib": r["peak_rss_gib"],
                        f"{stage}_rc": r["rc"]})
            if r["rc"]:
                out["error"] = r["stderr_tail"][-300:]
                break
        out.update(_dataset_facts(data))
        out.update(_plan_facts(data))
        out["total_s"] = round(out.get("dataset_process_s", 0) + out.get("plan_process_s", 0), 2)
        out["peak_gib"] = max(out.get("dataset_peak_gib", 0), out.get("plan_peak_gib", 0))
        return out
    finally:
        if keep is None:
            shutil.rmtree(data, ignore_errors=True)


def exponent(x: list, y: list) -> float:
    ok = [(a, b) for a, b in zip(x, y) if a and b]
    if len(ok) < 2:
        return float("nan")
    return float(np.polyfit(np.log([a for a, _ in ok]), np.log([b for _, b in ok]), 1)[0])


COLUMNS = [("preset", "preset"), ("points", "map points"), ("configurations", "configurations"),
           ("transitions", "transitions"), ("dataset_process_s", "dataset s"), ("dataset_peak_gib", "dataset GiB"),
           ("plan_process_s", "plan s"), ("backtrack_s", "back-track s"), ("plan_peak_gib", "plan GiB"),
           ("total_s", "total s"), ("dbms_before", "DBMs before"), ("dbms_after", "DBMs after"),
           ("closed_loop_success", "closed loop")]
FITTED = ["configurations", "transitions", "dataset_process_s", "dataset_peak_gib", "plan_process_s", "backtrack_s",
          "plan_peak_gib", "total_s", "dbms_before", "dbms_after"]


def _cell(v) -> str:
    if isinstance(v, float):
        return f"{v:.4f}" if v < 1 else f"{v:.2f}" if v < 100 else f"{v:,.1f}"
    return f"{v:,}" if isinstance(v, int) else str(v if v is not None else "")


def markdown(res: list[dict], exps: dict, mach: dict, mach_end: dict) -> str:
    head = (f"{mach['nproc']} cores, {mach['cpu']}, {mach['mem_gib']} GiB; load average {mach['loadavg']} at start, "
            f"{mach_end['loadavg']} at end")
    lines = [head, "", "| " + " | ".join(h for _, h in COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(_cell(r.get(k)) for k, _ in COLUMNS) + " |" for r in res]
    lines.append("| exponent vs map points | | " + " | ".join(
        f"{exps[k]:.2f}" if k in exps else "" for k, _ in COLUMNS[2:]) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", nargs="+", default=None, help=f"default: {' '.join(SMALL)} (+ {BIG} with --big)")
    ap.add_argument("--big", action="store_true", help=f"add {BIG} (117 map points; about half an hour)")
    ap.add_argument("--no-variants", action="store_true",
                    help="plan.variants=[] for every preset (paper builds 3 scikit-learn variants by default, the map presets none)")
    ap.add_argument("--keep", type=Path, default=None, help="keep the data dirs under this directory")
    a = ap.parse_args(argv)
    presets = a.presets or SMALL + ([BIG] if a.big else [])
    if a.keep:
        a.keep.mkdir(parents=True, exist_ok=True)
    mach = machine()
    res = []
    for p in presets:
        res.append(one(p, a.keep, ["--set", "plan.variants=[]"] if a.no_variants else []))
        print(json.dumps(res[-1]), flush=True)
    mach_end = machine()
    pts = [r.get("points") for r in res]
    exps = {k: exponent(pts, [r.get(k) for r in res]) for k in FITTED}
    md = markdown(res, exps, mach, mach_end)
    print(md)
    OUT.write_text(json.dumps({"machine": mach, "machine_end": mach_end, "no_variants": a.no_variants, "runs": res,
                               "exponents": exps},
                              indent=2, sort_keys=True) + "\n")
    rows = [(r["preset"], f"{r.get('total_s', 0):.1f} s, {r.get('peak_gib', 0):.2f} GiB",
             (f"{r.get('transitions', 0):,} transitions; DBMs {r.get('dbms_before')} -> {r.get('dbms_after')}; "
              f"closed loop {r.get('closed_loop_success')}")) for r in res]
    rows.append(("exponent vs map points", f"time {exps['total_s']:.2f}",
                 (f"memory {exps['plan_peak_gib']:.2f} (plan), {exps['dataset_peak_gib']:.2f} (dataset); "
                  f"transitions {exps['transitions']:.2f}")))
    record("growth", mach, rows, {"runs": res, "exponents": exps})
    return 0 if all(r.get("plan_rc") == 0 for r in res) else 1


if __name__ == "__main__":
    sys.exit(main())
