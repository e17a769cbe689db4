"""Does the plan's choice matter? Each rung run by the plan, then by the plan's decisions replaced by probes.

    nice -n 10 .venv/bin/python bench/choice_probes.py PLAN_DIR [--seed 1000] [--episodes 500] [--outside 150] \
        [--workers 2]

On a rung where no rule can rewrite a decision (``reactive``, ``behaviour_faithful_redecide``) every decision is
logged as the plan's own by construction, so a 100% plan-made share says nothing about whether the choice
matters. This script runs the probes that would make it fail (:mod:`rplan.plan.probes`: a random DBM of the
same behaviour, a random filter state of the winning DBM, a random filter state of the plan, the nearest
state outside the winning DBM) on the same unseen held-out episodes as the plan itself (the unseen starts of
``bench/faithful_levers.py``'s held-out suites, drawn with ``--outside`` outside-the-map starts beside them, so
the plan's own rows are the episodes the README's rung figures come from), and prints success
with its 95% Wilson interval beside the plan-made share each row logs. Nothing is tuned here: the probes have
no parameters. Writes Markdown to stdout and ``bench/choice_probes.md``, the summaries to
``bench/choice_probes.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

from executor_levers import md_table, pct, success_cell, suites_frame  # bench/, beside this script
from rplan.physics.ablation import Variant
from rplan.physics.metrics import summarise
from rplan.physics.params import PhysicsParams
from rplan.physics.runs import run_chunk
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.io import load_plan
from rplan.plan.plan_params import PolicyParams
from rplan.plan.probes import PROBE_KINDS, ChoiceProbe

OUT = Path(__file__).with_name("choice_probes.md")
RUNGS = ("reactive", "behaviour_faithful_redecide")
CHUNK = 50
_CACHE: dict = {}


def _policy(plan_dir: str) -> FilterPolicy:
    if plan_dir not in _CACHE:
        _CACHE.clear()
        _CACHE[plan_dir] = FilterPolicy(PolicyParams()).fit(load_plan(plan_dir))
    return _CACHE[plan_dir]


def _chunk(job) -> pd.DataFrame:
    """One chunk of one row's episodes (``job``: plan dir, rung, probe kind or None, episodes, seed, positions)."""
    plan_dir, rung, probe, sizes, seed, positions = job
    base = _policy(plan_dir)
    policy = base if probe is None else ChoiceProbe(base, probe, seed)
    agent, params = Variant(rung, "rung", plan_dir, rung).make(PhysicsParams(), plan=policy)
    m, _ = run_chunk(suites_frame(seed, *sizes, 0), positions, agent, params, seed)
    m.insert(0, "probe", probe or "the plan")
    m.insert(0, "rung", rung)
    return m


def run_rows(plan_dir: str, sizes: tuple[int, int], seed: int, workers: int) -> pd.DataFrame:
    """Every row on the unseen episodes of the suites of ``sizes`` (unseen, outside the map)."""
    unseen = list(np.flatnonzero(suites_frame(seed, *sizes, 0)["suite"].to_numpy() == "unseen"))
    rows = [(r, p) for r in RUNGS for p in (None, *PROBE_KINDS)]
    jobs = [(plan_dir, r, p, sizes, seed, unseen[i:i + CHUNK]) for r, p in rows for i in range(0, len(unseen), CHUNK)]
    with ProcessPoolExecutor(workers) as ex:
        return pd.concat(list(ex.map(_chunk, jobs)), ignore_index=True)


def summaries(m: pd.DataFrame) -> dict:
    keep = ("n", "success_rate", "success_ci95", "plan_decision_share", "failures")
    return {k: {f: s[f] for f in keep} for k, s in summarise(m, by=("rung", "probe")).items()}


def report(rec: dict) -> str:
    body = [[k.split("/")[0], k.split("/")[1], str(s["n"]), success_cell(s), pct(s["plan_decision_share"])]
            for k, s in rec["rows"].items()]
    return "\n".join([
        f"## Choice probes (plan `{rec['plan'][:8]}`, held-out seed {rec['seed']}, {rec['episodes']} unseen starts)",
        "", "Printed by `bench/choice_probes.py`. Every row runs the same episodes; `plan-made decisions` is the "
        "share the run logs as the agent's own (no rule rewrote them), which a probe cannot lower: only success "
        "tells the plan's choice from a worse one.", "",
        md_table(["rung", "decisions by", "n", "success (95% CI)", "plan-made decisions"], body), "",
        f"{rec['seconds']:.0f} s on {rec['workers']} workers.", ""])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan_dir")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--episodes", type=int, default=500, help="unseen starts")
    ap.add_argument("--outside", type=int, default=150, help="outside-the-map starts drawn beside them (not run)")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args(argv)
    t0 = time.perf_counter()
    m = run_rows(a.plan_dir, (a.episodes, a.outside), a.seed, a.workers)
    rec = {"plan": load_plan(a.plan_dir).plan_id, "seed": a.seed, "episodes": a.episodes, "outside": a.outside, "workers": a.workers,
           "seconds": time.perf_counter() - t0, "rows": summaries(m)}
    text = report(rec)
    OUT.write_text(text)
    OUT.with_suffix(".json").write_text(json.dumps(rec, indent=1) + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
