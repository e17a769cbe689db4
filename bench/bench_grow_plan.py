"""The growth stage's throughput: training episodes per minute of ``rplan grow``, rule by rule, as a user runs it.

    .venv/bin/python bench/bench_grow_plan.py [--rules R,...] [--episodes N] [--parent-data DIR]
        [--set growth.key=value ...] [--no-record]

The paper-size parent (``paper-sample:radius``, 8 SBMs, 50 DBMs before consolidation) is built once,
``rplan build --spec paper-sample --set validation.enabled=false`` into a temporary data dir (or taken
from ``--parent-data DIR``, which is only read). Then per rule the data dir is copied to a fresh one
(the parent built, no grown plan to reuse) and the real command is timed as a subprocess:
``rplan grow --spec paper-sample --rule R`` at the spec's ``[growth]`` defaults (``--episodes`` and
``--set`` change them for every rule). Printed per rule: the command's wall time and episodes per
minute over it (start-up, parent lookup, pool, publishing included), the stage's own training
seconds and episodes per minute (the grown plan's manifest), the grown plan's filter and added
states, and its id; the load average before and after. Section ``grow-plan`` of bench/results.json
and bench/results.md (unless ``--no-record``); docs/benchmarks.md quotes it.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _measure import machine, run_command  # noqa: E402
from _results import record  # noqa: E402

REPO = HERE.parent
RPLAN = str(REPO / ".venv" / "bin" / "rplan")  # the console script a user types
SPEC = "paper-sample"
RULES = ("literal", "success_gated", "success_capped", "success_forgetting", "search_labelled")
TARGET = 2000  # training episodes per minute (issue 27)


def build_parent(root: Path) -> None:
    """The paper-size parent plan set in ``root`` (no validation: only the grow stage is timed)."""
    r = run_command([RPLAN, "build", "--spec", SPEC, "--data-dir", str(root), "--set", "validation.enabled=false"])
    if r["rc"] != 0:
        raise SystemExit(f"building the parent failed (exit {r['rc']}):\n{r['stderr_tail']}")
    print(f"parent built in {r['seconds']:.0f} s", flush=True)


def grow_once(parent_data: Path, work: Path, rule: str, sets: list[str]) -> dict:
    """``rplan grow`` of ``rule`` in a fresh copy of ``parent_data``: its figures."""
    data = work / rule
    shutil.copytree(parent_data, data, symlinks=True, ignore=shutil.ignore_patterns("logs", "dashboard"))
    cmd = [RPLAN, "grow", "--spec", SPEC, "--data-dir", str(data), "--rule", rule]
    for s in sets:
        cmd += ["--set", s]
    r = run_command(cmd)
    if r["rc"] != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {r['rc']}:\n{r['stderr_tail']}")
    out = json.loads(r["stdout"])
    manifest = json.loads((Path(out["dir"]) / "manifest.json").read_text())
    t = out["training"]
    shutil.rmtree(data)
    return {"rule": rule, "plan_id": out["plan_id"], "parent_plan_id": out["parent_plan_id"],
            "episodes": t["episodes"], "successes": t["successes"], "stage_seconds": t["seconds"],
            "stage_episodes_per_min": t["episodes_per_min"], "command_seconds": r["seconds"],
            "command_episodes_per_min": round(60 * t["episodes"] / r["seconds"], 1),
            "filter_states": manifest["rows"]["filter_states"], "added_states": manifest["rows"]["added_states"],
            "peak_rss_gib": r["peak_rss_gib"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rules", default=",".join(RULES))
    ap.add_argument("--episodes", type=int, default=None, help="training episodes (default: the spec's)")
    ap.add_argument("--parent-data", default=None, help="a data dir holding the paper-sample plans (read only)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="growth.key=value")
    ap.add_argument("--no-record", action="store_true", help="print only, leave bench/results.* alone")
    a = ap.parse_args(argv)
    rules = [r for r in a.rules.split(",") if r]
    sets = a.sets + ([f"growth.episodes={a.episodes}"] if a.episodes is not None else [])
    m = machine()
    print(f"rplan grow --spec {SPEC} {' '.join('--set ' + s for s in sets)}; {m['nproc']} CPUs, "
          f"load average {m['loadavg']}", flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-grow-") as tmp:
        parent = Path(a.parent_data) if a.parent_data else Path(tmp) / "parent"
        if not a.parent_data:
            build_parent(parent)
        for rule in rules:
            rows.append(grow_once(parent, Path(tmp), rule, sets))
            r = rows[-1]
            print(f"{rule:20s} {r['episodes']:6d} episodes  command {r['command_seconds']:7.1f} s "
                  f"{r['command_episodes_per_min']:7.1f}/min  stage {r['stage_seconds']:7.1f} s "
                  f"{r['stage_episodes_per_min']:7.1f}/min  filter states {r['filter_states']:6d} "
                  f"(+{r['added_states']})  plan {r['plan_id'][:12]}  load {os.getloadavg()[0]:.1f}", flush=True)
    after = [round(x, 2) for x in os.getloadavg()]
    print(f"load average after {after}")
    if not a.no_record:
        table = [(f"rplan grow {r['rule']}: training episodes/min (stage; command)",
                  f"{r['stage_episodes_per_min']:.0f}; {r['command_episodes_per_min']:.0f}",
                  f"target >= {TARGET}; {r['episodes']} episodes, {r['filter_states']} filter states "
                  f"(+{r['added_states']}), plan {r['plan_id'][:12]}") for r in rows]
        record("grow-plan", m, table, {"rows": rows, "sets": sets, "loadavg_after": after})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
