"""The page's first screen: what the plan achieves, before the BM tree.

:func:`first_screen_context` gives the success per suite of the plan in charge (the ``reactive`` rung
of the latest validation run of the preset's default plan, with its 95% Wilson interval), the grown
plans beside their parents (:func:`dashboards.charts_growth.growth_context`) with a chart of both and
the learning curves, and the paper's Fig. 7 (:mod:`dashboards.charts_fig7`) for the newest grown plan.

Fig. 7 is drawn from the build's artefacts, never from physics run while the page draws (the
dashboard may not import the pipeline's suite generator, and a page draw stays a read): the starts
both the grown plan's newest run and a run of its parent with the same seed traced, the same
episode (same suite, index and start pose) in both, one per environment kind where the runs have
one (an unseen start, the robot beyond the map, robot and box beyond it), those the parent failed
first. With no such pair of runs there is no figure and the page says why.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from rplan.store.catalog import Catalog

from .chart_base import VARIANT_COLOURS, Chart, add_axes, chart, new_figure, reused
from .charts_fig7 import fig7_chart
from .charts_growth import SHOWN_SUITES, SHOWN_VARIANT, growth_context, latest_success
from .common import is_baseline
from .data import PresetView
from .episodes import TracedEpisode, load_episode, trace_index
from .tables import pct
from .validation_runs import RunInfo, load_metrics, run_info

#: (suite, subset, title) of Fig. 7's three environments, in the paper's order.
FIG7_ENVIRONMENTS = (("unseen", None, "unseen start in the map"),
                     ("outside_map", "robot_outside", "robot beyond the map"),
                     ("outside_map", "robot_box_outside", "robot and box beyond the map"))
START_COLUMNS = ("robot_x", "robot_y", "heading_deg", "box_x", "box_y", "goal_x", "goal_y")
#: Grown plans drawn in the grown-beside-parent chart (newest first).
MAX_GROWN_SHOWN = 3


def in_charge(pv: PresetView) -> dict | None:
    """Success per suite of the plan in charge in the latest run of the default plan (``None``: no run)."""
    if pv.run is None:
        return None
    stats = pv.run.stats()
    names = list(dict.fromkeys(s.variant for s in stats))
    variant = SHOWN_VARIANT if SHOWN_VARIANT in names else next((n for n in names if not is_baseline(n)), None)
    if variant is None:
        return None
    cards = [{"suite": s.suite, "rate": pct(s.rate), "interval": f"{pct(s.lo)} – {pct(s.hi)}", "k": s.k, "n": s.n}
             for s in stats if s.variant == variant]
    return {"variant": variant, "run_id": pv.run.run_id, "seed": pv.run.manifest.seed, "cards": cards,
            "fallback": variant != SHOWN_VARIANT}


@reused
def grown_chart(rows: list[dict]) -> Chart:
    """Per suite, each grown plan's success beside its parent's (frozen, newest run), with 95% intervals."""
    fig = new_figure(6.4, 2.9)
    ax = add_axes(fig, 1, 1, 1)
    width = 0.8 / (2 * len(rows))
    for i, r in enumerate(rows):
        for j, (key, who) in enumerate((("parent_success", "parent"), ("grown", "grown"))):
            xs, ys, err = [], [], [[], []]
            for si, s in enumerate(SHOWN_SUITES):
                v = r[key].get(s)
                if v is not None:
                    xs.append(si - 0.4 + width * (2 * i + j + 0.5))
                    ys.append(100 * v.rate)
                    err[0].append(100 * (v.rate - v.lo))
                    err[1].append(100 * (v.hi - v.rate))
            colour = "#999999" if j == 0 else VARIANT_COLOURS[i % len(VARIANT_COLOURS)]
            ax.bar(xs, ys, width * 0.95, yerr=err, color=colour, capsize=2, label=f"{who} of {r['rule']} {r['plan'][:8]}")
    ax.set_xticks(np.arange(len(SHOWN_SUITES)), SHOWN_SUITES)
    ax.set_ylim(0, 100)
    ax.set_ylabel(f"success ({SHOWN_VARIANT}, %)")
    ax.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), ncols=2, fontsize=7, frameon=False)
    return chart("grown-vs-parent", fig, "Each grown plan (colour) beside its parent (grey), both frozen, in their "
                                         "newest validation runs; bars: 95% Wilson interval. Growth helps where the "
                                         "coloured bar clears the grey one's interval.")


def _run_with_seed(cat: Catalog, plan_id: str, seed: int | None) -> RunInfo | None:
    """The newest complete run of ``plan_id`` with ``seed`` whose summary has the :data:`SHOWN_VARIANT`."""
    for e in sorted((e for e in cat.runs(plan_id) if e.manifest is not None and e.manifest.seed == seed),
                    key=lambda e: e.manifest.started or "", reverse=True):
        r = run_info(cat, e)
        if r.summary is not None and SHOWN_VARIANT in r.summary.variants:
            return r
    return None


def _traced(run: RunInfo) -> pd.DataFrame:
    """The run's :data:`SHOWN_VARIANT` metrics rows that have a trace, with its relative path (``rel``)."""
    m, _ = load_metrics(run)
    if m is None:
        return pd.DataFrame()
    idx = trace_index(run)
    m = m[m.variant == SHOWN_VARIANT].copy()
    m["rel"] = [idx.get((SHOWN_VARIANT, int(c))) for c in m.config_index]
    return m[m.rel.notna()]


def _with_decisions(ep: TracedEpisode, run: RunInfo, rel: str) -> TracedEpisode:
    """``ep`` with its trace's ``decision`` column (the ticks a behaviour was chosen), which Fig. 7 marks."""
    ep.trace["decision"] = pd.read_parquet(run.dir / rel, columns=["decision"]).decision.fillna(False).to_numpy(bool)
    return ep


def fig7_pairs(parent: RunInfo, grown: RunInfo) -> list[tuple[str, TracedEpisode, TracedEpisode]]:
    """Up to three (title, parent episode, grown episode) of the same start, traced in both runs."""
    a, b = _traced(parent), _traced(grown)
    if a.empty or b.empty:
        return []
    both = a.merge(b, on=["suite", "subset", "config_index"], suffixes=("_p", "_g"))
    same = np.all([np.isclose(both[f"{c}_p"], both[f"{c}_g"], equal_nan=True) for c in START_COLUMNS], axis=0)
    both = both[same].sort_values(["success_p", "suite", "config_index"], kind="stable")  # parent failures first
    out = []
    for suite, subset, title in FIG7_ENVIRONMENTS:
        rows = both[(both.suite == suite) & ((both.subset == subset) if subset else True)]
        if len(rows):
            r = rows.iloc[0]
            pick = [(run, r[f"rel_{k}"], pd.Series({c: r[f"{c}_{k}"] for c in ("time_s", "goal_x", "goal_y", "success",
                                                                                 "failure")} | {
                "variant": SHOWN_VARIANT, "suite": suite, "subset": r.subset, "config_index": r.config_index}))
                for run, k in ((parent, "p"), (grown, "g"))]
            eps = [_with_decisions(load_episode(run, rel, row), run, rel) for run, rel, row in pick]
            out.append((f"{title} (#{int(r.config_index)})", *eps))
    return out


@reused
def fig7_panel(rows: list[tuple[str, TracedEpisode, TracedEpisode]], parent: str, grown: str) -> Chart:
    """Fig. 7 of the page: :func:`dashboards.charts_fig7.fig7_chart` kept by content digest."""
    return fig7_chart("fig7", rows, f"The same starts run by the parent plan {parent[:8]} (left) and the grown plan "
                                    f"{grown[:8]} (right), from their validation runs' traces (same seed). Each "
                                    "dot is a decision, labelled SBM.DBM; dashed: the paper's map.",
                      f"parent {parent[:8]} (frozen)", f"grown {grown[:8]}")


def fig7_context(root: Path, growth: dict) -> dict:
    """The newest grown plan's Fig. 7, or why there is none."""
    cat = Catalog(root)
    r = growth["rows"][0]
    entry, _ = latest_success(cat, r["plan_id"])
    if entry is None:
        return {"chart": None, "why": f"grown plan {r['plan'][:8]} has no validation run with the {SHOWN_VARIANT} rung "
                                      f"yet (rplan validate --plan {r['plan_id']})."}
    grown = run_info(cat, entry)
    parent = _run_with_seed(cat, r["parent_id"], entry.manifest.seed)
    if parent is None:
        return {"chart": None, "why": f"the parent {r['parent'][:8]} has no run with seed {entry.manifest.seed} to "
                                      "set beside the grown plan's."}
    rows = fig7_pairs(parent, grown)
    if not rows:
        return {"chart": None, "why": "no start is traced in both the parent's and the grown plan's runs."}
    return {"chart": fig7_panel(rows, r["parent_id"], r["plan_id"]), "why": None}


def first_screen_context(pv: PresetView, root: Path) -> dict:
    """What the first screen shows: the plan in charge, the grown plans beside their parents, Fig. 7."""
    growth = growth_context(root, pv.name)
    if growth is not None:
        shown = [r for r in growth["rows"][:MAX_GROWN_SHOWN] if r["grown"] or r["parent_success"]]
        growth["charts"] = ([grown_chart(shown)] if shown else []) + growth["charts"]
        growth["fig7"] = fig7_context(root, growth)
    return {"in_charge": in_charge(pv), "growth": growth}
