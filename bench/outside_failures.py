"""Issue 27: the grown full plan's outside-the-map failures, the executor's or the plan's (coverage or choice).

    .venv/bin/python bench/outside_failures.py PLAN_DIR [--parent PARENT_DIR] [--seed 1] [--episodes 200]
        [--oracle-successes 20] [--draw 3] [--workers 2] [--json bench/outside_failures.json]
        [--out bench/outside_failures.md] [--png-dir docs]
    .venv/bin/python bench/outside_failures.py --report    # the Markdown from the JSON only

Runs the plan at ``PLAN_DIR`` frozen on the reactive rung (as ``bench/growth_targets.py`` evaluates
it) on ``--episodes`` outside_map starts of tuning seed ``--seed`` (``make_suites``, the episodes
growth_targets' rows run), then reruns every failed start with the **search oracle**
(:class:`SearchOracle`): the same executor, the same rung and episode seed, but every decision
answered by rule (c)'s search instead of the nearest filter state. The perceived state's nearest
lattice configuration is solved exactly in its local world (:func:`rplan.lattice.local_search.search_runs`,
rule (c)'s :class:`~rplan.plan.search_label.SearchLabelParams`), and the oracle answers the first
behaviour of that optimal path with its decision state as the target: what the plan would answer
if rule (c) had labelled that very state. Where the search has no answer (a state at the goal,
or a world too large) the plan answers (counted as ``fallbacks``).

A failure the oracle also fails is the **executor's** (the best lattice answer at every decision
does not get this executor there); one the oracle reaches is the **plan's**: **coverage** when the
plan's own failed episode took a decision farther from every filter state than the parent plan's
covering radius (where rule (c) would search) whose behaviour is not the oracle's, **choice**
otherwise (the plan's states are near but answer another behaviour). The oracle also reruns
``--oracle-successes`` starts the plan reached (the first in suite order), to see whether it is
itself as good there. Each failure's mechanism is read off the plan's trace over its last
``no_progress_s`` seconds (:func:`mechanism`), and ``--draw`` failures are drawn beside the oracle's
run (``docs/outside_failure_<n>.png``, the Fig. 7 chart). Success counts with 95% Wilson intervals.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(HERE.parent))

from bench.growth_levers import eval_suites, pool  # noqa: E402
from dashboards.chart_base import RC  # noqa: E402
from dashboards.charts_fig7 import fig7_figure  # noqa: E402
from dashboards.episodes import TracedEpisode  # noqa: E402
from rplan.lattice import cspace  # noqa: E402
from rplan.lattice.cspace import STATE_COLUMNS  # noqa: E402
from rplan.lattice.local_search import search_runs  # noqa: E402
from rplan.lattice.search.graph import SOLVED  # noqa: E402
from rplan.lattice.world import BEHAVIOURS, World  # noqa: E402
from rplan.physics import training  # noqa: E402
from rplan.physics.ablation import fit_policy, plan_execution  # noqa: E402
from rplan.physics.agents import PlanAgent  # noqa: E402
from rplan.physics.metrics import wilson_interval  # noqa: E402
from rplan.physics.params import PhysicsParams  # noqa: E402
from rplan.physics.rungs import rung  # noqa: E402
from rplan.physics.runs import run_chunk  # noqa: E402
from rplan.plan.io import load_plan  # noqa: E402
from rplan.plan.search_label import SearchLabelParams, assign_dbm, covering_radius  # noqa: E402

SUITE = "outside_map"
#: The executor's reversal guard on (``bench/outside_levers.py``'s ``reversal_guard`` lever).
GUARD = {"no_reversal": "forward"}
CHUNK = 10  # episodes per worker job (the oracle's run is slow: a search per decision)
PNG_DPI = 110


def search_state(state, angle_weight: float, p: SearchLabelParams = SearchLabelParams()) -> tuple:
    """Rule (c)'s search of one perceived state: :func:`rplan.lattice.local_search.search_runs` under ``p``."""
    return search_runs(np.asarray(state, float), p.cell, angle_weight, p.margin_cells, p.max_cells, p.solver,
                       p.tie_tolerance)


class SearchOracle:
    """Every decision answered by rule (c)'s search (module docstring); ``policy`` (a fitted
    :class:`~rplan.plan.filter_policy.FilterPolicy`) gives the DBM bookkeeping, the plan's answer
    where the search has none, and the alternatives. ``counts``: ``[decisions, fallbacks]`` per
    episode (one entry per :meth:`reset`)."""

    online = False

    def __init__(self, policy, params: SearchLabelParams = SearchLabelParams()) -> None:
        self.policy, self.params = policy, params
        self.counts: list[list[int]] = []

    def reset(self) -> None:
        self.counts.append([0, 0])

    def answer(self, state) -> tuple[int, np.ndarray, int] | None:
        """``(behaviour code, decision state, runs to go)`` of the search, or None."""
        status, _, runs = search_state(state, float(self.policy.angle_weight_), self.params)
        if status != SOLVED or not len(runs):
            return None
        r = runs.iloc[0]
        return BEHAVIOURS.index(str(r.behaviour)), r[list(STATE_COLUMNS)].to_numpy(float), int(r.segments_to_go)

    def step(self, state) -> tuple[int, dict]:
        self.counts[-1][0] += 1
        found = self.answer(state)
        if found is None:
            self.counts[-1][1] += 1
            return self.policy.step(state)
        b, x, to_go = found
        g = assign_dbm(self.policy, x, b, to_go)
        pol = self.policy
        return b, {"sbm": int(pol.dbm_sbm_[g]), "dbm": int(pol.dbm_dbm_[g]),
                   "distance": float(cspace.distance(x[None, :], np.asarray(state, float), pol.angle_weight_)[0]),
                   "target": tuple(float(v) for v in x), "dbm_index": g, "prototype": -1}

    def nearest_excluding(self, state, behaviours):
        return self.policy.nearest_excluding(state, behaviours)


def rung_params(policy, overrides: dict) -> PhysicsParams:
    """The reactive rung's physics parameters for ``policy``, with ``overrides`` over the rung's own."""
    r = rung(training.TRAINING_RUNG)
    return replace(r, overrides={**r.overrides, **overrides}).params(PhysicsParams(), plan_execution(policy))


def run_job(job: tuple) -> tuple[pd.DataFrame, dict]:
    """``(kind, plan, configs, positions, seed, trace, overrides)``: the reactive rung (with the
    execution ``overrides``) of ``plan`` (kind ``plan``) or of its search oracle (``oracle``) on those
    episodes; metrics (the oracle's with its ``decisions_oracle`` and ``fallbacks``) and traces (if ``trace``)."""
    kind, plan, configs, positions, seed, trace, overrides = job
    policy = fit_policy(plan)
    if kind == "plan":
        return run_chunk(configs, positions, PlanAgent(policy), rung_params(policy, overrides), seed,
                         record_trace_for=trace)
    oracle = SearchOracle(policy)
    m, traces = run_chunk(configs, positions, PlanAgent(oracle), rung_params(policy, overrides), seed,
                          record_trace_for=trace)
    m["decisions_oracle"], m["fallbacks"] = [c[0] for c in oracle.counts], [c[1] for c in oracle.counts]
    return m, traces


def run_all(kind: str, plan, configs: pd.DataFrame, positions: list[int], seed: int, ex, trace: bool,
            overrides: dict | None = None):
    jobs = [(kind, plan, configs, positions[i:i + CHUNK], seed, trace, overrides or {})
            for i in range(0, len(positions), CHUNK)]
    out = list(ex.map(run_job, jobs))
    m = pd.concat([o[0] for o in out], ignore_index=True) if out else pd.DataFrame()
    return m, {k: v for o in out for k, v in o[1].items()}


def mechanism(trace: pd.DataFrame, window_s: float) -> dict:
    """What the robot and the box did over the failed episode's last ``window_s`` seconds."""
    t = trace[trace.t >= trace.t.iloc[-1] - window_s]
    box = np.hypot(np.diff(t.box_x), np.diff(t.box_y)).sum()
    robot = np.hypot(np.diff(t.robot_x), np.diff(t.robot_y)).sum()
    dec = t[t.decision.astype(bool)]
    beh = dec.behaviour.value_counts()
    out = {"box_path_px": float(box), "robot_path_px": float(robot), "decisions": int(len(dec)),
           "d_rb_median": float(t.d_rb.median()), "d_bg_end": float(t.d_bg.iloc[-1]),
           "behaviours": {BEHAVIOURS[int(k)]: int(n) for k, n in beh.items() if int(k) >= 0}}
    return out


#: Robot path (px) in the last window below which the robot counts as standing (it may turn in place).
STILL_PX = 15.0
#: Box path (px) in the last window below which the box counts as untouched.
BOX_STILL_PX = 5.0


def kind_of(d: dict) -> str:
    """The failure's mechanism from :func:`mechanism`'s account of its last window."""
    beh = d["behaviours"]
    if d["box_path_px"] >= BOX_STILL_PX:
        return "pushing without progress"
    if d["robot_path_px"] < STILL_PX:
        if beh.get("forward", 0) == 0:
            return "turning left and right in place (no forward)"
        return "turn and forward in place (the forwards go nowhere)"
    return "driving about, the box untouched"


def decisions_of(trace: pd.DataFrame) -> np.ndarray:
    """The perceived states at which the plan decided, and its behaviour codes (last column)."""
    d = trace[trace.decision.astype(bool)]
    return np.column_stack([d[list(STATE_COLUMNS)].to_numpy(float), d.behaviour.to_numpy(float)])


def coverage_job(job: tuple) -> list[dict]:
    """Per failed episode: its decisions farther than ``radius`` from every filter state, and how many
    of the decisions (near and far) answer another behaviour than the search."""
    plan, per_episode, radius = job
    policy = fit_policy(plan)
    oracle = SearchOracle(policy)
    out = []
    for ci, dec in per_episode:
        s, b = dec[:, :6], dec[:, 6].astype(int)
        far = policy.select_many(s)["distance"] > radius if len(s) else np.zeros(0, bool)
        ans = [oracle.answer(x) for x in s]
        differ = np.array([a is not None and a[0] != bb for a, bb in zip(ans, b)], bool)
        out.append({"config_index": int(ci), "decisions": int(len(s)), "far": int(far.sum()),
                    "far_differ": int((far & differ).sum()), "near_differ": int((~far & differ).sum())})
    return out


def traced(m: pd.DataFrame, traces: dict, configs: pd.DataFrame, ci: int, variant: str) -> TracedEpisode:
    row, res = configs.set_index("config_index").loc[ci], m.set_index("config_index").loc[ci]
    t = traces[ci]
    arena = (float(row.arena_xmin), float(row.arena_ymin), float(row.arena_xmax), float(row.arena_ymax))
    return TracedEpisode(f"{variant}:{SUITE}:{ci}", variant, ci, SUITE, row.subset, bool(res.success), str(res.failure),
                         float(res.time_s), (float(row.goal_x), float(row.goal_y)), arena, t, len(t))


def draw(cis: list[int], plan_run, oracle_run, configs: pd.DataFrame, out_dir: Path, tag: str = "") -> list[str]:
    paths = []
    for n, ci in enumerate(cis, 1):
        pair = [traced(*run, configs, ci, v) for run, v in ((plan_run, "plan"), (oracle_run, "oracle"))]
        fig = fig7_figure([(f"outside_map #{ci}", *pair)], "grown full plan", "search oracle, same executor")
        path = out_dir / f"outside_failure{tag}_{n}.png"
        with matplotlib.rc_context(RC):
            fig.savefig(path, dpi=PNG_DPI, metadata={"Software": None}, bbox_inches="tight", pad_inches=0.08)
        paths.append(str(path.relative_to(HERE.parent)) if path.is_relative_to(HERE.parent) else str(path))
    return paths


def classify(fail: pd.DataFrame, oracle: pd.DataFrame, cover: list[dict]) -> pd.DataFrame:
    """One row per failed start: the oracle's outcome and the verdict (module docstring)."""
    o = oracle.set_index("config_index")
    c = pd.DataFrame(cover).set_index("config_index") if cover else pd.DataFrame()
    rows = []
    for r in fail.itertuples():
        ok = bool(o.success[r.config_index])
        far_differ = int(c.far_differ[r.config_index]) if len(c) else 0
        verdict = "executor" if not ok else "coverage" if far_differ else "choice"
        rows.append({"config_index": int(r.config_index), "subset": r.subset, "plan_failure": r.failure,
                     "oracle_success": ok, "oracle_failure": str(o.failure[r.config_index]),
                     "oracle_fallbacks": int(o.fallbacks[r.config_index]), "verdict": verdict,
                     **({k: int(c.loc[r.config_index, k]) for k in c.columns} if len(c) else {})})
    return pd.DataFrame(rows)


def measure(a) -> dict:
    plan = load_plan(a.plan)
    parent = load_plan(a.parent) if a.parent else None
    configs = eval_suites(a.seed, a.episodes, World(120, 80, 20, 2))
    configs = configs[configs.suite == SUITE].reset_index(drop=True)
    everything = list(range(len(configs)))
    window = PhysicsParams().limits.no_progress_s
    radius = covering_radius(fit_policy(parent if parent is not None else plan))
    with pool(a.workers) as ex:
        ov = GUARD if a.reversal_guard else {}
        pm, ptr = run_all("plan", plan, configs, everything, a.seed, ex, True, ov)
        failed = [int(i) for i in np.flatnonzero(~pm.success.to_numpy(bool))]
        reached = [int(i) for i in np.flatnonzero(pm.success.to_numpy(bool))][:a.oracle_successes]
        print(f"plan: {pm.success.sum()}/{len(pm)}; oracle on {len(failed)} failed, {len(reached)} reached", flush=True)
        om, otr = run_all("oracle", plan, configs, failed + reached, a.seed, ex, True, ov)
        per = [(int(pm.config_index[i]), decisions_of(ptr[int(pm.config_index[i])])) for i in failed]
        cover = [x for part in ex.map(coverage_job, [(plan, per[i:i + 3], radius) for i in range(0, len(per), 3)])
                 for x in part]
        par = run_all("plan", parent, configs, failed, a.seed, ex, False, ov)[0] if parent is not None else None
    fail = pm.iloc[failed]
    table = classify(fail, om, cover)
    table["detail"] = [mechanism(ptr[ci], window) for ci in table.config_index]
    if par is not None:
        table["parent_success"] = par.set_index("config_index").success.reindex(table.config_index).to_numpy(bool)
    okc = om.set_index("config_index").success
    drawn = draw([int(ci) for ci in table.config_index[:a.draw]], (pm, ptr), (om, otr), configs, Path(a.png_dir),
                 "_guard" if a.reversal_guard else "")
    return {"plan": plan.plan_id, "plan_states": int(len(plan.prototypes)),
            "parent": parent.plan_id if parent is not None else None, "seed": a.seed, "episodes": int(len(configs)),
            "radius": radius, "window_s": window, "overrides": ov, "plan_k": int(pm.success.sum()),
            "subsets": {s: [int(pm.success[pm.subset == s].sum()), int((pm.subset == s).sum())]
                        for s in sorted(set(pm.subset))},
            "oracle_on_reached": [int(okc.reindex([int(pm.config_index[i]) for i in reached]).sum()), len(reached)],
            "failures": table.to_dict(orient="records"), "drawn": drawn}


def ci_text(k: int, n: int) -> str:
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} = {100 * k / n:.1f}% ({100 * lo:.1f}-{100 * hi:.1f})" if n else "-"


def report(r: dict) -> str:
    t = pd.DataFrame(r["failures"])
    if len(t):
        t["mechanism"] = [kind_of(d) for d in t.detail]
    n, k = r["episodes"], r["plan_k"]
    over = "".join(f", {k_} = {v}" for k_, v in r.get("overrides", {}).items())
    title = " with the reversal guard" if r.get("overrides") else ""
    out = [f"## The grown full plan's outside-the-map failures{title}: the executor's or the plan's", "",
           f"Printed by `bench/outside_failures.py` (plan `{r['plan'][:8]}`, {r['plan_states']:,} filter states, "
           f"parent `{(r['parent'] or '-')[:8]}`; tuning seed {r['seed']}, the {n} outside_map starts of "
           f"`growth_targets.py --eval-episodes {n}`; reactive rung{over}). The search oracle runs the same executor "
           f"with every decision answered by rule (c)'s search; covering radius {r['radius']:.1f} "
           f"(the parent's, rule (c)'s).", "",
           f"Plan: {ci_text(k, n)} reached the goal. Search oracle on the first {r['oracle_on_reached'][1]} "
           f"starts the plan reached: {ci_text(*r['oracle_on_reached'])}.", "",
           "### Classification of the failed starts", "",
           "| verdict | what it means | failed starts | robot and box outside | robot outside | share of failures |",
           "|---|---|---|---|---|---|"]
    means = {"executor": "the search oracle fails too, on the same executor",
             "coverage": "the oracle reaches the goal; the plan decided beyond the covering radius, not as the search",
             "choice": "the oracle reaches the goal; every plan decision that differs from the search was near a filter state"}
    for v in ("executor", "coverage", "choice"):
        s = t[t.verdict == v] if len(t) else t
        sub = lambda name: int((s.subset == name).sum()) if len(s) else 0  # noqa: E731
        out.append(f"| {v} | {means[v]} | {len(s)} | {sub('robot_box_outside')} | {sub('robot_outside')} | "
                   f"{ci_text(len(s), len(t))} |")
    out += ["", "### Each failed start", "",
            "| start | subset | plan | search oracle (fallbacks) | parent frozen | plan decisions (beyond radius; "
            "differing from the search near / far) | last 15 s: box path, robot path, median d_rb (px) | last 15 s: decisions "
            "| mechanism | verdict |", "|---|---|---|---|---|---|---|---|---|---|"]
    for x in r["failures"]:
        d = x["detail"]
        beh = ", ".join(f"{k} {n}" for k, n in sorted(d["behaviours"].items()))
        par = "-" if "parent_success" not in x else ("reached" if x["parent_success"] else "failed")
        out.append(f"| #{x['config_index']} | {x['subset']} | {x['plan_failure']} | "
                   f"{'reached' if x['oracle_success'] else x['oracle_failure']} ({x['oracle_fallbacks']}) | {par} | "
                   f"{x.get('decisions', '-')} ({x.get('far', '-')}; {x.get('near_differ', '-')} / "
                   f"{x.get('far_differ', '-')}) | {d['box_path_px']:.0f}, {d['robot_path_px']:.0f}, "
                   f"{d['d_rb_median']:.0f} | {beh} | {kind_of(d)} | {x['verdict']} |")
    mech = t.groupby(["mechanism", "verdict"]).size() if len(t) else pd.Series(dtype=int)
    out += ["", "### Mechanism (the plan's last 15 s) by verdict", "", "| mechanism | verdict | failed starts |",
            "|---|---|---|", *[f"| {m} | {v} | {c} |" for (m, v), c in mech.items()], ""]
    if r["drawn"]:
        out += ["Drawn (plan left, oracle right): " + ", ".join(f"`{p}`" for p in r["drawn"]) + ".", ""]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan", nargs="?")
    ap.add_argument("--parent", default="")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--oracle-successes", type=int, default=20)
    ap.add_argument("--draw", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--png-dir", default=str(HERE.parent / "docs"))
    ap.add_argument("--json", default=str(HERE / "outside_failures.json"))
    ap.add_argument("--out", default=str(HERE / "outside_failures.md"))
    ap.add_argument("--reversal-guard", action="store_true", help="plan and oracle with the executor's reversal "
                    "guard on (bench/outside_levers.py's lever)")
    ap.add_argument("--report", action="store_true")
    a = ap.parse_args(argv)
    if not a.report:
        if a.seed >= 1000:
            ap.error("a tuning seed (< 1000): this is a diagnosis, not a reported figure")
        Path(a.json).write_text(json.dumps(measure(a), indent=1, default=str) + "\n")
    text = report(json.loads(Path(a.json).read_text()))
    Path(a.out).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
