"""The paper's Fig. 7: three unseen environments, two with the robot starting beyond the map, run by the
frozen paper-size plan and by the plan grown from it (search-labelled growth), as PNGs in docs/.

    .venv/bin/python bench/fig7.py GROWN_PLAN_DIR [--parent DIR] [--seed 1000] [--scan 50] [--out-dir docs] [--out bench/fig7.md]

``GROWN_PLAN_DIR``: the plan ``bench/search_growth.py --plan-out`` saved (its parent must be the
paper-size plan this script rebuilds). Episodes: ``make_suites`` with suite and episode seed
``--seed`` (held-out), ``--scan`` unseen and ``2 * --scan`` outside_map starts. One environment from
each of the ``unseen`` suite and the two ``outside_map`` subsets (robot outside; robot and box
outside): the first start, in suite order, that the frozen plan fails (the first start if it fails
none), so each picture shows what growth changes where the parent had no answer. The grown plan's
outcome is drawn whatever it is. Writes ``docs/fig7_{unseen,robot_outside,robot_box_outside}.png``
and prints (and writes to ``--out``) a table of the six episodes.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib
import pandas as pd

HERE = Path(__file__).resolve().parent
if str(HERE.parent) not in sys.path:  # run as a script from anywhere
    sys.path.insert(0, str(HERE.parent))

from bench.search_growth import episodes, paper_plan  # noqa: E402
from dashboards.chart_base import RC  # noqa: E402
from dashboards.charts_fig7 import fig7_figure  # noqa: E402
from dashboards.episodes import TracedEpisode  # noqa: E402
from rplan.physics.ablation import Variant  # noqa: E402
from rplan.physics.params import PhysicsParams  # noqa: E402
from rplan.physics.runs import run_chunk  # noqa: E402
from rplan.plan.io import load_plan  # noqa: E402

RUNG = "reactive"
#: (file stem, suite, subset, title) of the three environments.
ENVIRONMENTS = (("unseen", "unseen", "", "unseen start in the map"),
                ("robot_outside", "outside_map", "robot_outside", "robot beyond the map"),
                ("robot_box_outside", "outside_map", "robot_box_outside", "robot and box beyond the map"))
PNG_DPI = 110


def _run(plan, suites: pd.DataFrame, positions, seed: int, trace: bool):
    agent, params = Variant(RUNG, "rung", "", RUNG).make(PhysicsParams(), plan)
    return run_chunk(suites, positions, agent, params, seed,
                     record_trace_for=trace)


def _traced(m: pd.DataFrame, traces: dict, suites: pd.DataFrame, pos: int, variant: str) -> TracedEpisode:
    row, res = suites.iloc[pos], m.iloc[0]
    t = traces[int(row.config_index)]
    arena = (float(row.arena_xmin), float(row.arena_ymin), float(row.arena_xmax), float(row.arena_ymax))
    return TracedEpisode(f"{variant}:{row.suite}:{int(row.config_index)}", variant, int(row.config_index), row.suite,
                         row.subset, bool(res.success), str(res.failure), float(res.time_s),
                         (float(row.goal_x), float(row.goal_y)), arena, t, len(t))


def pick(frozen_metrics: pd.DataFrame, suites: pd.DataFrame, suite: str, subset: str) -> int:
    """Position of the first start of ``suite``/``subset`` the frozen plan fails (else the first)."""
    rows = suites[(suites.suite == suite) & ((suites.subset == subset) if subset else True)]
    ok = frozen_metrics.set_index("config_index").success
    failed = [i for i in rows.index if not ok[int(suites.config_index[i])]]
    return int(failed[0] if failed else rows.index[0])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("grown")
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--scan", type=int, default=50)
    ap.add_argument("--parent", default="", help="the paper-size plan as saved (else it is built)")
    ap.add_argument("--out-dir", default=str(HERE.parent / "docs"))
    ap.add_argument("--out", default=str(HERE / "fig7.md"), help="the table of the six episodes ('' for none)")
    a = ap.parse_args(argv)
    try:
        grown = load_plan(a.grown)
    except (OSError, ValueError) as e:
        raise SystemExit(f"fig7: {e}") from None
    parent = paper_plan(a.parent)
    if grown.provenance.get("parent_plan_id") != parent.plan_id:
        raise SystemExit(f"fig7: {a.grown} was not grown from the paper-size plan {parent.plan_id[:12]}")
    suites = episodes(a.seed, a.scan, 2 * a.scan)
    frozen_m, _ = _run(parent, suites, range(len(suites)), a.seed, False)
    out = ["| environment | start (robot; box; goal, px) | frozen plan | grown plan |", "|---|---|---|---|"]
    for stem, suite, subset, title in ENVIRONMENTS:
        pos = pick(frozen_m, suites, suite, subset)
        pair = [_traced(*_run(p, suites, [pos], a.seed, True), suites, pos, v)
                for p, v in ((parent, "frozen"), (grown, "grown"))]
        fig = fig7_figure([(title, *pair)], "frozen paper-size plan", "grown plan")
        path = Path(a.out_dir) / f"fig7_{stem}.png"
        with matplotlib.rc_context(RC):
            fig.savefig(path, dpi=PNG_DPI, metadata={"Software": None}, bbox_inches="tight", pad_inches=0.08)
        r = suites.iloc[pos]
        cells = [("reached the goal" if e.success else f"failed ({e.failure})") + f", {int(e.trace.decision.sum())} decisions"
                 for e in pair]
        out.append(f"| {title} (#{int(r.config_index)}) | ({r.robot_x:.0f}, {r.robot_y:.0f}, {r.heading_deg:.0f} deg); "
                   f"({r.box_x:.0f}, {r.box_y:.0f}); ({r.goal_x:.0f}, {r.goal_y:.0f}) | {cells[0]} | {cells[1]} |")
        print(f"wrote {path}", file=sys.stderr)
    text = "\n".join([
        "## Fig. 7: the frozen paper-size plan and the grown plan from the same starts\n",
        f"Printed by `bench/fig7.py` (seed {a.seed}, grown plan `{grown.plan_id[:12]}` from `{parent.plan_id[:12]}`; "
        f"the frozen plan fails {int((~frozen_m.success).sum())} of the {len(frozen_m)} starts scanned: the first "
        f"{a.scan} unseen and {2 * a.scan} outside_map).\n", *out, ""])
    print(text)
    if a.out:
        Path(a.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
