"""The Plan section's charts: the BM tree, Table 1 against the paper, the variants comparison."""

from __future__ import annotations

import math

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch, Rectangle

from rplan.lattice.world import BEHAVIOURS
from rplan.plan.model import PAPER_TABLE1

from .chart_base import (
    reused,
    BEHAVIOUR_COLOURS,
    Chart,
    add_axes,
    chart,
    compact,
    new_figure,
    short_behaviour,
    variant_colours,
)
from .common import short_id
from .plans import PlanInfo
from .svg import Plot, hatch, inches, symlog, symlog_ticks, ticks


def _sbm_column(ax, x: int, s, sub, ndbm: int, behs: list[str], k: int, tot_support: int, fs: float) -> None:
    """SBM ``s`` at column ``x``: its node, the arrow from the task root, one box per behaviour of its DBMs."""
    ax.add_patch(FancyArrowPatch((k / 2 + 0.5, 3.95), (x, 3.3), arrowstyle="-", color="#999999", lw=0.6,
                                 shrinkA=0, shrinkB=0))
    ax.add_patch(FancyBboxPatch((x - 0.4, 2.75), 0.8, 0.55, boxstyle="round,pad=0.01,rounding_size=0.06",
                                fc="#f2f2f2", ec="#444444", lw=0.8))
    ax.text(x, 3.12, f"SBM {s}", ha="center", va="center", fontsize=fs + 1, fontweight="bold")
    ax.text(x, 2.88, f"{ndbm} DBM{'s' if ndbm != 1 else ''}", ha="center", va="center", fontsize=fs)
    if x > 1:  # execution order: SBM k hands over to SBM k-1
        ax.add_patch(FancyArrowPatch((x - 0.42, 3.02), (x - 0.58, 3.02), arrowstyle="-|>", mutation_scale=7,
                                     color="#666666", lw=0.7, shrinkA=0, shrinkB=0))
    for j, b in enumerate(behs):
        g = sub[sub.behaviour == b]
        y = 2.05 - 0.62 * j
        share = g.support.sum() / tot_support if len(g) else 0.0
        alpha = 0.15 + 0.85 * min(1.0, math.sqrt(share * k)) if len(g) else 0.0
        ax.add_patch(FancyArrowPatch((x, 2.75), (x, y + 0.48), arrowstyle="-", color="#bbbbbb", lw=0.5,
                                     shrinkA=0, shrinkB=0))
        if len(g) == 0:
            ax.add_patch(Rectangle((x - 0.36, y), 0.72, 0.48, fc="white", ec="#dddddd", lw=0.5, ls="--"))
            continue
        col = BEHAVIOUR_COLOURS.get(b, "#999999")
        ax.add_patch(Rectangle((x - 0.36, y), 0.72, 0.48, fc=matplotlib.colors.to_rgba(col, alpha), ec=col, lw=0.8))
        ax.text(x, y + 0.32, f"{short_behaviour(b)} ×{len(g)}", ha="center", va="center", fontsize=fs,
                color="black" if alpha < 0.6 else "white")
        ax.text(x, y + 0.12, f"n={compact(int(g.support.sum()))}", ha="center", va="center", fontsize=fs - 0.5,
                color="#333333" if alpha < 0.6 else "white")


@reused
def bm_tree(plan: PlanInfo) -> Chart:
    """The BM tree: task root, one node per SBM, its DBMs grouped by behaviour."""
    t1 = plan.table1
    k = max(plan.n_sbms, 1)
    width = min(16.0, max(7.0, 0.62 * k + 1.5))
    fig = new_figure(width, 3.9)
    ax = add_axes(fig)
    d = plan.dbms
    behs = [b for b in BEHAVIOURS if b in set(d.behaviour)] + sorted(set(d.behaviour) - set(BEHAVIOURS))
    if not behs:
        behs = list(BEHAVIOURS)
    tot_support = max(int(d.support.sum()), 1)
    fs = 7 if k <= 14 else (6 if k <= 22 else 5)
    ax.set_xlim(0.45, k + 0.55)
    ax.set_ylim(2.05 - 0.62 * (len(behs) - 1) - 0.12, 4.55)
    root = FancyBboxPatch((k / 2 + 0.5 - 1.6, 3.95), 3.2, 0.5, boxstyle="round,pad=0.02,rounding_size=0.1",
                          fc="#333333", ec="none")
    ax.add_patch(root)
    ax.text(k / 2 + 0.5, 4.2, "task: push the box to the goal", ha="center", va="center", color="white", fontsize=8,
            fontweight="bold")
    sbms = t1.sbm.tolist() if len(t1) else []
    for n_, s in enumerate(sbms, start=1):
        _sbm_column(ax, n_, s, d[d.sbm == s], int(t1.dbms.iloc[n_ - 1]), behs, k, tot_support, fs)
    if not sbms:
        ax.text(k / 2 + 0.5, 2, "plan has no SBMs", ha="center")
    ax.set_xticks(range(1, k + 1), [str(s) for s in sbms] if sbms else [""] * k)
    ax.set_yticks([])
    ax.grid(False)
    for sp in ("left", "top", "right"):
        ax.spines[sp].set_visible(False)
    ax.set_xlabel("SBM level (behaviour runs still to go to the goal; SBM 1 ends on the goal)")
    ax.set_title(f"BM tree of plan {short_id(plan.plan_id)}: {plan.n_sbms} SBMs, {plan.n_dbms} DBMs, "
                 f"{compact(tot_support)} transitions of support")
    handles = [Rectangle((0, 0), 1, 1, fc=BEHAVIOUR_COLOURS.get(b, "#999"), ec="none") for b in behs]
    fig.legend(handles, [f"{b} (×DBMs, n = support)" for b in behs], loc="outside lower center",
               ncols=len(behs), fontsize=7)
    return chart("bm-tree", fig, "Each SBM groups the behaviour runs that many runs from the goal; its DBMs are split "
                 "by behaviour (×count, n = transitions they stand for, darker = more support). Arrows show the "
                 "execution order SBM k → k−1. Look for SBMs that need many DBMs.")


@reused
def table1_chart(plan: PlanInfo) -> Chart:
    t = plan.table1
    k = max(len(t), len(PAPER_TABLE1))
    x = np.arange(1, k + 1)
    mine = np.zeros(k)
    mine[: len(t)] = t.dbms.to_numpy(float)
    paper = np.zeros(k)
    paper[: len(PAPER_TABLE1)] = PAPER_TABLE1
    before = None
    if "dbms_before" in t.columns and (t.dbms_before.to_numpy() != t.dbms.to_numpy()).any():
        before = np.zeros(k)
        before[: len(t)] = t.dbms_before.to_numpy(float)
    w = 0.27 if before is not None else 0.4
    ours = ("#0072B2", f"this plan ({int(mine.sum())} DBMs in {len(t)} SBMs)")
    theirs = ("#bbbbbb", f"paper, Table 1 ({sum(PAPER_TABLE1)} DBMs in {len(PAPER_TABLE1)} SBMs)")
    series = ([(before, "#a6cee3", f"back-tracked, before consolidation ({int(before.sum())})")] if before is not None
              else []) + [(mine, *ours), (paper, *theirs)]
    top = max(mine.max(initial=0), before.max(initial=0) if before is not None else 0)
    log = top > 30 * max(PAPER_TABLE1)
    peak = max(top, max(PAPER_TABLE1)) * 1.05
    pos = (lambda v: symlog(v, 10)) if log else float
    p = Plot(inches(max(6.4, 0.35 * k + 3)), inches(3.3), "Table 1: DBMs per SBM, this plan against the paper",
             "SBM level", "DBMs per SBM (count, symlog)" if log else "DBMs per SBM (count)", (0.4, k + 0.6),
             (0, pos(peak)), [(i, str(i)) for i in x],
             symlog_ticks(peak, 10) if log else [(v, f"{v:g}") for v in ticks(0, peak, 5)],
             [(c, lab) for _, c, lab in series], legend_cols=len(series), xgrid=False)
    fill = hatch(p.svg, "table1-hatch", "#bbbbbb", "#777777")
    for j, (vals, colour, _) in enumerate(series):
        off = (j - (len(series) - 1) / 2) * w
        for xi, v in zip(x, vals):
            if v > 0:
                p.bar_v(xi + off, 0, pos(float(v)), w, fill if j == len(series) - 1 else colour)
    return Chart("table1", p.markup(), "The paper found 8 SBMs holding 3, 7, 5, 8, 10, 10, 5, 2 DBMs. Look for the "
                 "number of levels and the peak in the middle levels; far more DBMs means consolidation has work to do.")


@reused
def comparison_chart(df) -> Chart | None:
    """Variants comparison (a numeric column per metric, one row per variant), when it has one to chart."""
    if df is None or df.empty:
        return None
    vcol = next((c for c in df.columns if str(c).lower() in ("variant", "method", "name", "policy")), None)
    # pandas' own dtype test: numpy's issubdtype cannot interpret pandas extension dtypes (the str columns)
    num = [c for c in df.columns if c != vcol and pd.api.types.is_numeric_dtype(df[c])
           and not pd.api.types.is_bool_dtype(df[c])]
    pick = next((c for c in num if "dbm" in str(c).lower() or "filter" in str(c).lower() or "prototype" in str(c).lower()),
                None) or next((c for c in num if "success" in str(c).lower()), None)
    if pick is None:
        return None
    labels = df[vcol].astype(str).tolist() if vcol else [str(i) for i in df.index]
    vals = df[pick].to_numpy(float)
    cols = variant_colours(labels)
    unit = "(%)" if "rate" in str(pick).lower() and vals.max(initial=0) > 1 else ("(fraction)" if "rate" in str(pick).lower() else "(count)")
    top = max(float(np.nanmax(vals, initial=0)) * 1.05, 1e-9)
    p = Plot(inches(6.4), inches(0.35 * len(labels) + 1.3), f"Consolidation variants: {pick}", f"{pick} {unit}",
             "plan variant", (0, top), (len(labels) - 0.5, -0.5), [(t, f"{t:g}") for t in ticks(0, top, 6)],
             list(enumerate(labels)), ygrid=False)
    for i, (lab, v) in enumerate(zip(labels, vals)):
        if np.isfinite(v):
            p.bar_h(i, 0, float(v), 0.8, cols[lab])
    return Chart("variants", p.markup(), f"One bar per plan variant (radius rule, KMeans, agglomerative, DBSCAN). "
                 f"Look for the variant that keeps {pick} low without losing success.")
