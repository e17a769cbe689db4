"""The Plan section's charts: the BM tree, Table 1 against the paper, the variants comparison."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from rplan.lattice.world import BEHAVIOURS
from rplan.plan.model import PAPER_TABLE1

from .chart_base import (
    reused,
    BEHAVIOUR_COLOURS,
    Chart,
    compact,
    short_behaviour,
    variant_colours,
)
from .common import short_id
from .plans import PlanInfo
from .svg import Plot, hatch, inches, symlog, symlog_ticks, pt, ticks


def _box(p: Plot, x0: float, y0: float, w: float, h: float, **kw) -> None:
    """A box of data width ``w`` and height ``h`` from its lower left corner (``x0``, ``y0``)."""
    f = p.f
    p.svg.rect(f.x(x0), f.y(y0 + h), f.x(x0 + w) - f.x(x0), f.y(y0) - f.y(y0 + h), **kw)


def _sbm_column(p: Plot, x: int, s, sub, ndbm: int, behs: list[str], k: int, tot_support: int, fs: float) -> None:
    """SBM ``s`` at column ``x``: its node, the line from the task root, one box per behaviour of its DBMs."""
    f, g_ = p.f, p.svg
    px = fs * 4 / 3
    g_.line(f.x(k / 2 + 0.5), f.y(3.95), f.x(x), f.y(3.3), stroke="#999999", stroke_width=0.8)
    _box(p, x - 0.4, 2.75, 0.8, 0.55, fill="#f2f2f2", stroke="#444444", stroke_width=1.1, rx=3)
    g_.text(f.x(x), f.y(3.12) + px * 0.4, f"SBM {s}", size=px + 1.3, font_weight="bold")
    g_.text(f.x(x), f.y(2.88) + px * 0.35, f"{ndbm} DBM{'s' if ndbm != 1 else ''}", size=px)
    if x > 1:  # execution order: SBM k hands over to SBM k-1
        y = f.y(3.02)
        g_.line(f.x(x - 0.42), y, f.x(x - 0.58) + 4, y, stroke="#666666", stroke_width=0.9)
        g_.polygon([(f.x(x - 0.58), y), (f.x(x - 0.58) + 5, y - 2.5), (f.x(x - 0.58) + 5, y + 2.5)], fill="#666666")
    for j in range(len(behs)):  # the connectors first: under every box
        g_.line(f.x(x), f.y(2.75), f.x(x), f.y(2.05 - 0.62 * j + 0.48), stroke="#bbbbbb", stroke_width=0.7)
    for j, b in enumerate(behs):
        g = sub[sub.behaviour == b]
        y = 2.05 - 0.62 * j
        share = g.support.sum() / tot_support if len(g) else 0.0
        alpha = 0.15 + 0.85 * min(1.0, math.sqrt(share * k)) if len(g) else 0.0
        if len(g) == 0:
            _box(p, x - 0.36, y, 0.72, 0.48, fill="white", stroke="#dddddd", stroke_width=0.7, stroke_dasharray="3 2")
            continue
        col = BEHAVIOUR_COLOURS.get(b, "#999999")
        _box(p, x - 0.36, y, 0.72, 0.48, fill=col, fill_opacity=f"{alpha:.3f}", stroke=col, stroke_width=1.1)
        ink = "black" if alpha < 0.6 else "white"
        g_.text(f.x(x), f.y(y + 0.32) + px * 0.35, f"{short_behaviour(b)} ×{len(g)}", size=px, fill=ink)
        g_.text(f.x(x), f.y(y + 0.12) + px * 0.35, f"n={compact(int(g.support.sum()))}", size=px - 0.7,
                fill="#333333" if alpha < 0.6 else "white")


@reused
def bm_tree(plan: PlanInfo) -> Chart:
    """The BM tree: task root, one node per SBM, its DBMs grouped by behaviour."""
    t1 = plan.table1
    k = max(plan.n_sbms, 1)
    d = plan.dbms
    behs = [b for b in BEHAVIOURS if b in set(d.behaviour)] + sorted(set(d.behaviour) - set(BEHAVIOURS))
    if not behs:
        behs = list(BEHAVIOURS)
    tot_support = max(int(d.support.sum()), 1)
    fs = 7 if k <= 14 else (6 if k <= 22 else 5)
    sbms = t1.sbm.tolist() if len(t1) else []
    p = Plot(inches(min(16.0, max(7.0, 0.62 * k + 1.5))), inches(3.9),
             f"BM tree of plan {short_id(plan.plan_id)}: {plan.n_sbms} SBMs, {plan.n_dbms} DBMs, "
             f"{compact(tot_support)} transitions of support",
             "SBM level (behaviour runs still to go to the goal; SBM 1 ends on the goal)", "", (0.45, k + 0.55),
             (2.05 - 0.62 * (len(behs) - 1) - 0.12, 4.55),
             [(i, str(s)) for i, s in zip(range(1, k + 1), sbms or [""] * k)], [],
             [(BEHAVIOUR_COLOURS.get(b, "#999"), f"{b} (×DBMs, n = support)") for b in behs], legend_cols=len(behs),
             xgrid=False, ygrid=False, spines=("bottom",))
    f = p.f
    _box(p, k / 2 + 0.5 - 1.6, 3.95, 3.2, 0.5, fill="#333333", rx=4)
    p.svg.text(f.x(k / 2 + 0.5), f.y(4.2) + 4, "task: push the box to the goal", size=pt(8), fill="white",
               font_weight="bold")
    for n_, s in enumerate(sbms, start=1):
        _sbm_column(p, n_, s, d[d.sbm == s], int(t1.dbms.iloc[n_ - 1]), behs, k, tot_support, fs)
    if not sbms:
        p.svg.text(f.x(k / 2 + 0.5), f.y(2), "plan has no SBMs", size=pt(9))
    return Chart("bm-tree", p.markup(), "Each SBM groups the behaviour runs that many runs from the goal; its DBMs are "
                 "split by behaviour (×count, n = transitions they stand for, darker = more support). Arrows show the "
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
