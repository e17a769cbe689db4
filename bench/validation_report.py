"""The ablation ladder on held-out seeds: ``rplan validate --ablation``, then a Markdown report.

    .venv/bin/python bench/validation_report.py --data-dir /tmp/h10a/paper [--plan latest] \
        [--seed 1000] [--episodes 1000] [--suites lattice,unseen,outside_map] [--run DIR]

Runs one ablation validation (every rung of :data:`rplan.physics.rungs.RUNGS` on the same
episodes and per-episode seeds) with suite seed ``--seed``, which must lie outside the tuning
seeds (:data:`bench.tuning.TUNING_SEEDS`), and ``--episodes`` per suite; ``--run DIR``
renders an existing run instead. Writes the report to stdout and ``bench/validation_report.md``:
the ladder per suite (success, 95% Wilson interval, median time of successes, share of decisions
the agent made unchanged), what each row measures, and the tuning table of the execution
parameters.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd

from rplan.physics.rungs import RUNGS
from tuning import TUNING_SEEDS, tuning_table  # bench/tuning.py, beside this script

REPO = Path(__file__).resolve().parent.parent
SUITE_TEXT = {
    "lattice": "lattice starts: sampled training configurations (in-sample: the search solved exactly these)",
    "unseen": "unseen starts: continuous poses inside the map, never searched",
    "outside_map": "outside-map starts: robot (half: and box) up to one map width outside the map",
    "robustness": "robustness: unseen-style starts with noise, mass, friction or a kick",
}


def run_ablation(a) -> Path:
    out = Path(a.out_dir) / f"ablation-seed{a.seed}-n{a.episodes}"
    sizes = {s: (a.episodes if s in a.suites else 0) for s in ("lattice", "unseen", "outside_map")}
    sizes["robustness"] = a.episodes // 6 if "robustness" in a.suites else 0
    sets = [f"validation.seed={a.seed}", "validation.trace_sample=0", "validation.ablation=true",
            *(f"validation.{k}={v}" for k, v in sizes.items())]
    cmd = [sys.executable, "-m", "pipeline.cli", "validate", "--plan", a.plan, "--preset", a.preset, "--ablation",
           "--out", str(out), "--data-dir", a.data_dir, *(x for s in sets for x in ("--set", s))]
    r = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"rplan validate failed: {r.stderr.strip()[-2000:]}")
    return out


def markdown(df: pd.DataFrame) -> str:
    """A GitHub Markdown table of ``df`` (no index)."""
    head = "| " + " | ".join(str(c) for c in df.columns) + " |"
    rule = "|" + "|".join("---" for _ in df.columns) + "|"
    body = ["| " + " | ".join(str(v) for v in row) + " |" for row in df.itertuples(index=False)]
    return "\n".join([head, rule, *body])


def ladder(summary: dict, suite: str) -> pd.DataFrame:
    rows = []
    for r in RUNGS:
        d = summary["variants"].get(r.name, {}).get("suites", {}).get(suite)
        if d is None:
            continue
        lo, hi = d["success_ci95"]
        share = d.get("plan_decision_share")
        nc = (d.get("provenance_shares") or {}).get("no_counterpart")
        rows.append({"rung": r.name, "episodes": d["n"], "success": f"{100 * d['success_rate']:.1f}%",
                     "95% CI": f"{100 * lo:.1f}-{100 * hi:.1f}%",
                     "median time (s)": "-" if d["time_median_s"] is None else f"{d['time_median_s']:.1f}",
                     "agent's decisions unchanged": "-" if share is None else f"{100 * share:.1f}%",
                     "no lattice counterpart": "-" if not nc else f"{100 * nc:.1f}%",
                     "failures": ", ".join(f"{k} {v}" for k, v in sorted(d["failures"].items())) or "-"})
    return pd.DataFrame(rows)


SUITE_SHORT = {"lattice": "lattice starts (in-sample)", "unseen": "unseen starts", "outside_map": "outside-map starts",
               "robustness": "robustness (noise, mass, friction, kick)"}
#: What a robot needs for a rung's figure to count as the plan's own (its headline): every decision the plan's.
TARGETS = {"unseen": 0.90, "outside_map": 0.85, "robustness": 0.85}


def overview(summary: dict, suites: list[str]) -> pd.DataFrame:
    """One row per rung, one column per suite: success (95% CI) and, below 100%, the plan-made share."""
    rows = []
    for i, r in enumerate(RUNGS, 1):
        v = summary["variants"].get(r.name, {}).get("suites", {})
        if not v:
            continue
        row = {"rung": f"{i} `{r.name}`"}
        for s in suites:
            d = v.get(s)
            if d is None:
                row[SUITE_SHORT[s]] = "-"
                continue
            lo, hi = d["success_ci95"]
            cell = f"{100 * d['success_rate']:.1f}% ({100 * lo:.1f}-{100 * hi:.1f})"
            share = d.get("plan_decision_share")
            if share is not None and share < 0.9995:
                cell += f", {100 * share:.1f}% plan-made"
            row[SUITE_SHORT[s]] = cell
        rows.append(row)
    return pd.DataFrame(rows)


def verdicts(summary: dict) -> pd.DataFrame:
    """The reactive rung against its targets: met or missed, by how many points."""
    rows = []
    for s, t in TARGETS.items():
        d = summary["variants"].get("reactive", {}).get("suites", {}).get(s)
        if d is None:
            continue
        lo, hi = d["success_ci95"]
        gap = 100 * (d["success_rate"] - t)
        rows.append({"suite": s, "target": f">= {100 * t:.0f}%",
                     "reactive": f"{100 * d['success_rate']:.1f}% ({100 * lo:.1f}-{100 * hi:.1f})",
                     "verdict": f"met by {gap:.1f} points" if gap >= 0 else f"missed by {-gap:.1f} points"})
    return pd.DataFrame(rows)


#: The farthest box-goal distance the paper map holds (its diagonal, 144 px), rounded up to the range limit.
PLAN_RANGE_PX = 145.0


def failure_ranges(run: Path) -> pd.DataFrame:
    """The reactive rung's failures per suite: how many started with the box beyond the plan's range."""
    m = pd.read_parquet(run / "metrics.parquet", columns=["variant", "suite", "success", "initial_distance"])
    m = m[m.variant == "reactive"]
    rows = []
    for suite, g in m.groupby("suite", sort=False):
        f = g[~g.success.astype(bool)]
        far = int((f.initial_distance > PLAN_RANGE_PX).sum())
        rows.append({"suite": suite, "episodes": len(g), "failures": len(f),
                     f"of them, box started > {PLAN_RANGE_PX:.0f} px from the goal": far,
                     f"episodes with the box > {PLAN_RANGE_PX:.0f} px from the goal":
                         int((g.initial_distance > PLAN_RANGE_PX).sum())})
    return pd.DataFrame(rows)


def report(run: Path) -> str:
    summary = json.loads((run / "summary.json").read_text())
    seed = summary["seed"]
    lines = [f"## Ablation ladder (run `{run.name}`, suite seed {seed}, held out: tuning seeds are "
             f"{TUNING_SEEDS.start}-{TUNING_SEEDS.stop - 1})", "",
             "Every rung runs the same episodes with the same per-episode seeds. Rows:", ""]
    lines += [f"* `{r.name}`: {r.measures}" for r in RUNGS]
    lines += ["", "'agent's decisions unchanged': the share of decisions executed as the agent (plan, sequence or "
              "oracle) chose them on an unclamped state; the rest were rewritten by a rule (reversal guard, blocked "
              "alternative), made on a state clamped at the range limit, or had no lattice counterpart (oracle "
              "rungs: the perceived configuration does not fit the search world; they stand still). "
              "`optimal_lattice` is the execution layer's reach with an exact lattice policy, not a ceiling of the "
              "plan.", ""]
    suites = [s for s in ("lattice", "unseen", "outside_map", "robustness")
              if s in summary["variants"].get("default", {}).get("suites", {})]
    lines += ["### Success by rung and suite", "", markdown(overview(summary, suites)), ""]
    if "reactive" in summary["variants"]:
        lines += ["### The plan in charge against its targets", "", markdown(verdicts(summary)), "",
                  "### Where the plan in charge fails: the box beyond the plan's range", "",
                  f"The paper map's diagonal is 144 px: no filter state holds a box farther than that from the goal.",
                  "", markdown(failure_ranges(run)), ""]
    for s in suites:
        lines += [f"### {SUITE_TEXT[s]}", "", markdown(ladder(summary, s)), ""]
    lines += ["### How the execution parameters were chosen", "",
              markdown(pd.DataFrame(tuning_table())), ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", required=True)
    ap.add_argument("--plan", default="latest")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--episodes", type=int, default=1000, help="episodes per suite")
    ap.add_argument("--suites", type=lambda s: s.split(","), default=["lattice", "unseen", "outside_map"])
    ap.add_argument("--run", default=None, help="render this existing ablation run instead of running one")
    ap.add_argument("--out-dir", default="/tmp/rplan-validation-report")
    ap.add_argument("--md", default=str(REPO / "bench" / "validation_report.md"))
    a = ap.parse_args(argv)
    if a.run is None and a.seed in TUNING_SEEDS:
        raise SystemExit(f"--seed {a.seed} is a tuning seed ({TUNING_SEEDS.start}-{TUNING_SEEDS.stop - 1}); "
                         "report on held-out seeds")
    run = Path(a.run) if a.run else run_ablation(a)
    text = report(run)
    print(text)
    Path(a.md).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
