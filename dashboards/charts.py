"""Matplotlib charts rendered to inline SVG strings.

Every function takes already aggregated data (see :mod:`dashboards.data`) and
returns a :class:`Chart`: a name, the SVG markup (XML prolog stripped, element
ids prefixed so several SVGs can share one page) and a one-line caption saying
what to look for. Figures are built with :class:`matplotlib.figure.Figure`
directly (no pyplot state, no GUI backend) under a fixed ``svg.hashsalt`` and
no date metadata, so the same data gives byte-identical SVG.
"""

from __future__ import annotations

import io
import math
import re
from dataclasses import dataclass
from typing import Sequence

import matplotlib
import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.patches import Circle, FancyArrowPatch, FancyBboxPatch, Rectangle

from .common import (
    BEHAVIOURS,
    MAP_BOUNDS,
    MAX_PATH_POINTS,
    PAPER_TABLE1,
    fmt_time,
    is_baseline,
    short_id,
    suite_rank,
)
from .datasets import TransitionsView
from .episodes import Episode
from .plans import PlanInfo
from .runs import HistoryPoint, SuiteStat

BEHAVIOUR_COLOURS = {"forward": "#0072B2", "turn_left": "#E69F00", "turn_right": "#009E73", "unknown": "#999999",
                     "stop": "#555555"}
VARIANT_COLOURS = ("#0072B2", "#CC79A7", "#56B4E9", "#D55E00", "#009E73", "#E69F00", "#F0E442")
BASELINE_COLOUR = "#8c8c8c"
FAILURE_COLOURS = {"timeout": "#D55E00", "no_progress": "#E69F00", "lost_box": "#CC79A7", "left_arena": "#56B4E9",
                   "stopped": "#7f7f7f", "unknown": "#bbbbbb"}
ROBOT_COLOUR, BOX_COLOUR, GOAL_COLOUR = "#0072B2", "#A0522D", "#009E73"

RC = {
    "svg.fonttype": "none",  # text stays text: small files, selectable labels
    "svg.hashsalt": "rplan-dashboard",
    "font.family": "DejaVu Sans",  # bundled with matplotlib: same metrics everywhere
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.titleweight": "bold",
    "axes.labelsize": 9,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "legend.fontsize": 8,
    "legend.frameon": False,
    "path.simplify": True,
}


#: Scatter panels with more points than this draw their dots as an embedded bitmap.
RASTER_POINTS = 200
RASTER_DPI = 120


@dataclass
class Chart:
    name: str
    svg: str
    caption: str


def _svg(fig: Figure, name: str) -> str:
    buf = io.StringIO()
    with matplotlib.rc_context(RC):
        fig.savefig(buf, format="svg", metadata={"Date": None}, bbox_inches="tight", pad_inches=0.08, dpi=RASTER_DPI)
    s = buf.getvalue()
    s = s[s.index("<svg"):]
    # unique ids per chart: matplotlib ids are content hashes, but two charts must never share one
    prefix = re.sub(r"[^A-Za-z0-9]", "", name) + "-"
    ids = set(re.findall(r'\sid="([^"]+)"', s))
    if ids:
        pat = re.compile(r'(\sid="|#)(' + "|".join(re.escape(i) for i in sorted(ids, key=len, reverse=True)) + r')(?=["\)])')
        s = pat.sub(lambda m: m.group(1) + prefix + m.group(2), s)
    # scale with the page: keep the viewBox, drop the fixed pt size for a max width
    m = re.search(r'<svg[^>]*?\swidth="([\d.]+)pt"\s+height="([\d.]+)pt"', s)
    if m:
        w = float(m.group(1)) * 4 / 3
        s = s.replace(m.group(0), m.group(0).replace(f'width="{m.group(1)}pt"', 'width="100%"')
                      .replace(f'height="{m.group(2)}pt"', f'style="max-width:{w:.0f}px;height:auto"'), 1)
    s = re.sub(r"<metadata>.*?</metadata>\s*", "", s, flags=re.S)
    return s.strip()


def _fig(w: float = 6.4, h: float = 3.4) -> Figure:
    with matplotlib.rc_context(RC):
        return Figure(figsize=(w, h), layout="constrained")


def _ax(fig: Figure, *args, **kw):
    with matplotlib.rc_context(RC):
        return fig.add_subplot(*args, **kw)


def chart(name: str, fig: Figure, caption: str) -> Chart:
    return Chart(name, _svg(fig, name), caption)


def _variant_colours(variants: Sequence[str]) -> dict[str, str]:
    out, i = {}, 0
    for v in variants:
        if is_baseline(v):
            out[v] = BASELINE_COLOUR
        else:
            out[v] = VARIANT_COLOURS[i % len(VARIANT_COLOURS)]
            i += 1
    return out


def _short(b: str) -> str:
    return {"forward": "fwd", "turn_left": "left", "turn_right": "right"}.get(b, b)


# --------------------------------------------------------------------------
# Plan
# --------------------------------------------------------------------------


def bm_tree(plan: PlanInfo) -> Chart:
    """The BM tree: task root, one node per SBM, its DBMs grouped by behaviour."""
    t1 = plan.table1
    k = max(plan.n_sbms, 1)
    width = min(16.0, max(7.0, 0.62 * k + 1.5))
    fig = _fig(width, 3.9)
    ax = _ax(fig)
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
        x = n_
        sub = d[d.sbm == s]
        ndbm = int(t1.dbms.iloc[n_ - 1])
        ax.add_patch(FancyArrowPatch((k / 2 + 0.5, 3.95), (x, 3.3), arrowstyle="-", color="#999999", lw=0.6,
                                     shrinkA=0, shrinkB=0))
        ax.add_patch(FancyBboxPatch((x - 0.4, 2.75), 0.8, 0.55, boxstyle="round,pad=0.01,rounding_size=0.06",
                                    fc="#f2f2f2", ec="#444444", lw=0.8))
        ax.text(x, 3.12, f"SBM {s}", ha="center", va="center", fontsize=fs + 1, fontweight="bold")
        ax.text(x, 2.88, f"{ndbm} DBM{'s' if ndbm != 1 else ''}", ha="center", va="center", fontsize=fs)
        if n_ > 1:  # execution order: SBM k hands over to SBM k-1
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
            ax.text(x, y + 0.32, f"{_short(b)} ×{len(g)}", ha="center", va="center", fontsize=fs,
                    color="black" if alpha < 0.6 else "white")
            ax.text(x, y + 0.12, f"n={_compact(int(g.support.sum()))}", ha="center", va="center", fontsize=fs - 0.5,
                    color="#333333" if alpha < 0.6 else "white")
    if not sbms:
        ax.text(k / 2 + 0.5, 2, "plan has no SBMs", ha="center")
    ax.set_xticks(range(1, k + 1), [str(s) for s in sbms] if sbms else [""] * k)
    ax.set_yticks([])
    ax.grid(False)
    for sp in ("left", "top", "right"):
        ax.spines[sp].set_visible(False)
    ax.set_xlabel("SBM level (behaviour runs still to go to the goal; SBM 1 ends on the goal)")
    ax.set_title(f"BM tree of plan {short_id(plan.plan_id)}: {plan.n_sbms} SBMs, {plan.n_dbms} DBMs, "
                 f"{_compact(tot_support)} transitions of support")
    handles = [Rectangle((0, 0), 1, 1, fc=BEHAVIOUR_COLOURS.get(b, "#999"), ec="none") for b in behs]
    fig.legend(handles, [f"{b} (×DBMs, n = support)" for b in behs], loc="outside lower center",
               ncols=len(behs), fontsize=7)
    return chart("bm-tree", fig, "Each SBM groups the behaviour runs that many runs from the goal; its DBMs are split "
                 "by behaviour (×count, n = transitions they stand for, darker = more support). Arrows show the "
                 "execution order SBM k → k−1. Look for SBMs that need many DBMs.")


def _compact(n: int) -> str:
    return f"{n / 1e6:.1f}M" if n >= 1e6 else (f"{n / 1e3:.1f}k" if n >= 1e4 else str(n))


def table1_chart(plan: PlanInfo) -> Chart:
    t = plan.table1
    k = max(len(t), len(PAPER_TABLE1))
    x = np.arange(1, k + 1)
    mine = np.zeros(k)
    mine[: len(t)] = t.dbms.to_numpy(float)
    paper = np.zeros(k)
    paper[: len(PAPER_TABLE1)] = PAPER_TABLE1
    fig = _fig(max(6.4, 0.35 * k + 3), 3.3)
    ax = _ax(fig)
    before = None
    if "dbms_before" in t.columns and (t.dbms_before.to_numpy() != t.dbms.to_numpy()).any():
        before = np.zeros(k)
        before[: len(t)] = t.dbms_before.to_numpy(float)
    w = 0.27 if before is not None else 0.4
    if before is not None:
        ax.bar(x - w, before, w, color="#a6cee3", label=f"back-tracked, before consolidation ({int(before.sum())})")
        ax.bar(x, mine, w, color="#0072B2", label=f"this plan ({int(mine.sum())} DBMs in {len(t)} SBMs)")
        ax.bar(x + w, paper, w, color="#bbbbbb", hatch="///", edgecolor="#777777", lw=0.5,
               label=f"paper, Table 1 ({sum(PAPER_TABLE1)} DBMs in {len(PAPER_TABLE1)} SBMs)")
    else:
        ax.bar(x - w / 2, mine, w, color="#0072B2", label=f"this plan ({int(mine.sum())} DBMs in {len(t)} SBMs)")
        ax.bar(x + w / 2, paper, w, color="#bbbbbb", hatch="///", edgecolor="#777777", lw=0.5,
               label=f"paper, Table 1 ({sum(PAPER_TABLE1)} DBMs in {len(PAPER_TABLE1)} SBMs)")
    top = max(mine.max(initial=0), before.max(initial=0) if before is not None else 0)
    if top > 30 * max(PAPER_TABLE1):
        ax.set_yscale("symlog", linthresh=10)
        ax.set_ylabel("DBMs per SBM (count, symlog)")
    else:
        ax.set_ylabel("DBMs per SBM (count)")
    ax.set_xlabel("SBM level")
    ax.set_xticks(x)
    ax.set_title("Table 1: DBMs per SBM, this plan against the paper")
    fig.legend(loc="outside lower center", ncols=3 if before is not None else 2, fontsize=7)
    return chart("table1", fig, "The paper found 8 SBMs holding 3, 7, 5, 8, 10, 10, 5, 2 DBMs. Look for the number "
                 "of levels and the peak in the middle levels; far more DBMs means consolidation has work to do.")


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
    fig = _fig(6.4, 0.35 * len(labels) + 1.3)
    ax = _ax(fig)
    cols = _variant_colours(labels)
    ax.barh(np.arange(len(labels)), vals, color=[cols[lab] for lab in labels])
    ax.set_yticks(np.arange(len(labels)), labels)
    ax.invert_yaxis()
    unit = "(%)" if "rate" in str(pick).lower() and vals.max(initial=0) > 1 else ("(fraction)" if "rate" in str(pick).lower() else "(count)")
    ax.set_xlabel(f"{pick} {unit}")
    ax.set_ylabel("plan variant")
    ax.set_title(f"Consolidation variants: {pick}")
    return chart("variants", fig, f"One bar per plan variant (radius rule, KMeans, agglomerative, DBSCAN). "
                 f"Look for the variant that keeps {pick} low without losing success.")


# --------------------------------------------------------------------------
# Transitions
# --------------------------------------------------------------------------


def behaviour_mix(tv: TransitionsView) -> Chart:
    names = [b for b in BEHAVIOURS if b in tv.behaviour_mix] + sorted(set(tv.behaviour_mix) - set(BEHAVIOURS))
    vals = np.array([tv.behaviour_mix[n] for n in names], float) * 100
    fig = _fig(4.6, 3.0)
    ax = _ax(fig)
    bars = ax.bar(names, vals, color=[BEHAVIOUR_COLOURS.get(n, "#999") for n in names])
    for b_, v in zip(bars, vals):
        ax.text(b_.get_x() + b_.get_width() / 2, v, f"{v:.1f}%", ha="center", va="bottom", fontsize=8)
    ax.set_ylim(0, max(vals.max(initial=0) * 1.18, 1))
    ax.set_xlabel("behaviour of the transition (one maximal run)")
    ax.set_ylabel("share of transitions (%)")
    ax.set_title("Behaviour mix")
    return chart("behaviour-mix", fig, "Share of behaviour runs by behaviour. Turns left and right should be close "
                 "(the map is symmetric); forward runs are about half.")


def segments_chart(tv: TransitionsView) -> Chart:
    s = tv.segments
    fig = _fig(4.8, 3.0)
    ax = _ax(fig)
    ax.bar(s.index.to_numpy(), s.to_numpy(), color="#56B4E9", width=0.85)
    mean = float((s.index.to_numpy() * s.to_numpy()).sum() / max(s.sum(), 1))
    ax.axvline(mean, color="#333", lw=1, ls="--", label=f"mean {mean:.2f}")
    ax.legend()
    ax.set_xlabel("segments per optimal path (behaviour runs)")
    ax.set_ylabel("configurations (count)")
    ax.set_title("Segments per optimal path")
    return chart("segments", fig, "How many behaviour runs an optimal plan needs; the right tail bounds how many "
                 "SBM levels back-tracking can find.")


def cost_chart(tv: TransitionsView) -> Chart:
    counts, edges = tv.cost_hist
    fig = _fig(4.8, 3.0)
    ax = _ax(fig)
    ax.stairs(counts, edges, fill=True, color="#CC79A7", alpha=0.8)
    med = tv.summary.cost.median
    if med is not None:
        ax.axvline(float(med), color="#333", lw=1, ls="--", label=f"median {float(med):.0f} px")
        ax.legend()
    ax.set_xlabel("optimal path cost D (px; angles weighted by λ px/deg)")
    ax.set_ylabel("configurations (count)")
    ax.set_title(f"Optimal cost distribution ({tv.n_solved:,} solved)")
    return chart("cost", fig, "Distribution of the optimal path cost (eq. 1 summed along the path). Look for a "
                 "single smooth hump; spikes or a cut-off tail hint at search caps.")


def cspace_chart(tv: TransitionsView) -> Chart:
    fig = _fig(12.0, 3.6)
    titles = {"rb": "(a) robot–box: d_rb against a_rb", "rg": "(b) robot–goal: d_rg against a_rg",
              "bg": "(c) box–goal: d_bg against a_bg"}
    axes = [_ax(fig, 1, 3, i + 1) for i in range(3)]
    notes = []
    for ax, key in zip(axes, ("rb", "rg", "bg")):
        c = tv.cspace.get(key)
        ax.set_title(titles[key], fontsize=9)
        if not c:
            ax.text(0.5, 0.5, "no data", ha="center", transform=ax.transAxes)
            continue
        size = 3 + 9 * np.log10(c["count"]) / max(np.log10(c["count"].max()), 1)
        # thousands of vector dots would make megabytes of SVG: the dot layer becomes an embedded
        # bitmap (axes, ticks and labels stay vector) once a panel has more than a few hundred
        raster = len(c["x"]) > RASTER_POINTS
        for b in [*BEHAVIOURS, *sorted(set(c["behaviour"]) - set(BEHAVIOURS))]:
            sel = c["behaviour"] == b
            if sel.any():
                rgba = np.tile(matplotlib.colors.to_rgba(BEHAVIOUR_COLOURS.get(b, "#999")), (int(sel.sum()), 1))
                rgba[:, 3] = 0.3 + 0.6 * c["share"][sel]  # paler: other behaviours also start there
                ax.scatter(c["x"][sel], c["y"][sel], s=size[sel], c=rgba, linewidths=0, label=b, rasterized=raster)
        ax.set_xlim(-185, 185)
        ax.set_xticks([-180, -90, 0, 90, 180])
        ax.set_xlabel(f"{c['x_col']} (deg)")
        ax.set_ylabel(f"{c['y_col']} (px)")
        notes.append(f"({'abc'[len(notes)]}) {c['n_distinct']:,}" + (f" ({len(c['x']):,} shown)" if c["sampled"] else ""))
    axes[0].legend(loc="upper left", markerscale=2)
    fig.suptitle("Configuration space of the transitions' start states (the paper's Fig. 3)", fontweight="bold",
                 fontsize=10)
    n_rows = next((c["n_rows"] for c in tv.cspace.values()), 0)
    return chart("cspace", fig, f"Each dot is a distinct start state (size ~ log of how many of the {n_rows:,} "
                 f"transitions start there; distinct states {', '.join(notes)}, a seeded sample where large), "
                 "coloured by its most frequent behaviour (paler: mixed). Look for behaviour regions: forward "
                 "near a_rb = 0, turns elsewhere.")


def audit_chart(tv: TransitionsView) -> Chart | None:
    e = tv.audit_excess
    if e is None or len(e) == 0:
        return None
    pct = np.clip(np.asarray(e, float), 0, None) * 100
    fig = _fig(4.8, 3.0)
    ax = _ax(fig)
    top = max(pct.max(), 1e-3)
    ax.hist(pct, bins=np.linspace(0, top * 1.0001, 21), color="#D55E00", alpha=0.85)
    ax.set_yscale("symlog", linthresh=1)
    ax.set_xlabel("A* cost above the optimum (% of the optimal cost)")
    ax.set_ylabel("audited configurations (count, symlog)")
    a = tv.audit
    ax.set_title(f"Paper's A* heuristic: {a.suboptimal} of {a.n or len(e)} suboptimal"
                 + (f" ({a.suboptimal_rate:.1%})" if a.suboptimal_rate is not None else ""))
    return chart("astar-audit", fig, "The paper's heuristic is not admissible: the bar at 0 % are configurations "
                 "where A* found the optimum; anything to its right is a suboptimal plan (how much costlier).")


# --------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------


def success_chart(stats: list[SuiteStat], variants: list[str]) -> Chart:
    suites = list(dict.fromkeys(s.suite for s in stats))
    cols = _variant_colours(variants)
    nv = max(len(variants), 1)
    h = 0.8 / nv
    fig = _fig(7.0, 0.5 + 0.32 * len(suites) * nv + 0.9)
    ax = _ax(fig)
    by = {(s.variant, s.suite): s for s in stats}
    for j, v in enumerate(variants):
        ys, xs, lo, hi, labels = [], [], [], [], []
        for i, su in enumerate(suites):
            s = by.get((v, su))
            if s is None:
                continue
            ys.append(i - 0.4 + h * (j + 0.5))
            xs.append(s.rate * 100)
            lo.append((s.rate - s.lo) * 100)
            hi.append((s.hi - s.rate) * 100)
            labels.append(f"{s.k}/{s.n}")
        if not ys:
            continue
        base = is_baseline(v)
        ax.barh(ys, xs, h * 0.9, color=cols[v], hatch="///" if base else None, edgecolor="white" if base else None,
                label=v + (" (open-loop baseline)" if base and "baseline" not in v else ""))
        ax.errorbar(xs, ys, xerr=[lo, hi], fmt="o", ms=3.5, color=cols[v], mec="#222", mew=0.6, ecolor="#222",
                    elinewidth=0.8, capsize=2)
        for y, x, lab, hh in zip(ys, xs, labels, hi):
            ax.text(min(x + hh + 1.5, 101), y, lab, va="center", fontsize=7, color="#333")
    ax.set_yticks(range(len(suites)), suites)
    ax.invert_yaxis()
    ax.set_xlim(0, 112)
    ax.set_xticks([0, 20, 40, 60, 80, 100])
    ax.set_xlabel("success rate (% of episodes; whiskers: 95 % Wilson interval)")
    ax.set_ylabel("suite")
    ax.set_title("Success rate per suite and plan variant")
    fig.legend(loc="outside lower center", ncols=min(4, max(1, len(variants))), fontsize=7)
    return chart("success", fig, "Bars are successes / episodes per suite; whiskers the 95 % Wilson interval. "
                 "Look for plan variants whose interval clears the open-loop baseline, and for suites that lag.")


def failures_chart(stats: list[SuiteStat], variants: list[str]) -> Chart:
    rows = [s for s in stats if sum(s.failures.values()) > 0] or stats
    reasons = sorted({r for s in rows for r in s.failures}, key=lambda r: (list(FAILURE_COLOURS).index(r)
                                                                              if r in FAILURE_COLOURS else 99, r))
    fig = _fig(7.0, 0.6 + 0.3 * len(rows) + 0.9)
    ax = _ax(fig)
    y = np.arange(len(rows))
    left = np.zeros(len(rows))
    extra = ["#332288", "#88CCEE", "#44AA99", "#117733", "#999933", "#882255"]
    for i, r in enumerate(reasons):
        v = np.array([s.failures.get(r, 0) for s in rows], float)
        ax.barh(y, v, left=left, color=FAILURE_COLOURS.get(r, extra[i % len(extra)]), label=r)
        left += v
    ax.set_yticks(y, [f"{s.suite} · {s.variant}" for s in rows])
    ax.invert_yaxis()
    ax.set_xlabel("failed episodes (count)")
    ax.set_ylabel("suite · variant")
    ax.set_title("Failures by reason")
    if reasons:
        fig.legend(loc="outside lower center", ncols=min(6, len(reasons)), fontsize=7)
    else:
        ax.text(0.5, 0.5, "no failures", transform=ax.transAxes, ha="center")
    return chart("failures", fig, "Why episodes failed: no_progress = stuck (wall, corner, circling), lost_box = "
                 "wandered off, timeout = too slow. Look for one reason dominating a suite.")


def heatmap_chart(heat: dict, variant: str) -> Chart:
    xe, ye, rate, n = heat["x_edges"], heat["y_edges"], heat["rate"], heat["n"]
    w = min(8.0, max(4.5, 0.32 * len(xe) + 1.5))
    h = max(3.0, w * (ye[-1] - ye[0]) / (xe[-1] - xe[0]) * 0.9 + 0.8)
    fig = _fig(w, min(h, 7.0))
    ax = _ax(fig)
    masked = np.ma.masked_invalid(rate * 100)
    cmap = matplotlib.colormaps["RdYlGn"].with_extremes(bad="#f4f4f4")
    mesh = ax.pcolormesh(xe, ye, masked, cmap=cmap, vmin=0, vmax=100, shading="flat")
    if rate.size <= 260:
        xc, yc = (xe[:-1] + xe[1:]) / 2, (ye[:-1] + ye[1:]) / 2
        for i in range(len(yc)):
            for j in range(len(xc)):
                if n[i, j] > 0:
                    dark = np.isfinite(rate[i, j]) and (rate[i, j] < 0.2 or rate[i, j] > 0.85)
                    ax.text(xc[j], yc[i], f"{int(n[i, j])}", ha="center", va="center", fontsize=6,
                            color="white" if dark else "#222")
    ax.add_patch(Rectangle((MAP_BOUNDS[0], MAP_BOUNDS[1]), MAP_BOUNDS[2] - MAP_BOUNDS[0], MAP_BOUNDS[3] - MAP_BOUNDS[1],
                           fill=False, ec="#222", lw=1.2, ls="--"))
    ax.set_aspect("equal")
    ax.grid(False)
    cb = fig.colorbar(mesh, cax=ax.inset_axes([1.03, 0.0, 0.035, 1.0]))
    cb.set_label("success rate (%)")
    ax.set_xlabel("robot start x (px)")
    ax.set_ylabel("robot start y (px)")
    ax.set_title(f"Success over robot start positions ({variant}, {heat['episodes']} episodes)")
    return chart("heatmap", fig, "Success rate of the episodes starting in each 20 px cell (numbers: episodes; "
                 "dashed: the paper's 120 x 80 px map). Look for red clusters near walls or outside the map.")


def time_chart(m, variant: str) -> Chart | None:
    g = m[(m.variant == variant) & m.success]
    if g.empty or "time_s" not in g:
        return None
    suites = sorted(dict.fromkeys(m.suite), key=lambda s: (suite_rank(s), s))
    data = [g.loc[g.suite == s, "time_s"].to_numpy(float) for s in suites]
    keep = [(s, d) for s, d in zip(suites, data) if len(d)]
    fig = _fig(6.0, 3.0)
    ax = _ax(fig)
    ax.boxplot([d for _, d in keep], tick_labels=[s for s, _ in keep], widths=0.5, showfliers=True,
               flierprops={"markersize": 3})
    ax.set_xlabel("suite")
    ax.set_ylabel("time to success (s, simulated)")
    ax.set_title(f"Time to success ({variant})")
    return chart("time", fig, "Simulated seconds until the box reached the goal, successes only (box: quartiles, "
                 "line: median). A lattice step or turn takes 1 s; look for long tails (detours).")


def history_chart(history: list[HistoryPoint], variant: str) -> Chart | None:
    if not history:
        return None
    suites = sorted(dict.fromkeys(s.suite for h in history for s in h.stats), key=lambda s: (suite_rank(s), s))
    fig = _fig(7.0, 3.4)
    ax = _ax(fig)
    x = np.arange(len(history))
    cols = list(VARIANT_COLOURS)
    for i, su in enumerate(suites):
        r, lo, hi, xs = [], [], [], []
        for xi, h in zip(x, history):
            st = [s for s in h.stats if s.suite == su and s.variant == variant] or \
                 [s for s in h.stats if s.suite == su and not is_baseline(s.variant)]
            if st:
                s = st[0]
                xs.append(xi)
                r.append(s.rate * 100)
                lo.append(s.lo * 100)
                hi.append(s.hi * 100)
        if not xs:
            continue
        c = cols[i % len(cols)]
        ax.plot(xs, r, marker="o", ms=4, color=c, label=su)
        ax.fill_between(xs, lo, hi, color=c, alpha=0.12, lw=0)
    labels = [f"{fmt_time(h.started)[:16]}\n{h.run_id[:10]}" for h in history]
    step = max(1, len(history) // 8)
    ax.set_xticks(x[::step], labels[::step], fontsize=6)
    ax.set_xlim(-0.5, len(history) - 0.5)
    ax.set_ylim(-3, 103)
    ax.set_xlabel("validation run (start time UTC, run id), oldest left")
    ax.set_ylabel("success rate (%)")
    ax.set_title(f"Success history over {len(history)} validation run{'s' if len(history) != 1 else ''}")
    fig.legend(loc="outside lower center", fontsize=7, ncols=min(6, max(1, len(suites))))
    return chart("history", fig, "One point per validation run of this preset (band: 95 % interval). A nightly "
                 "regression shows as a drop on a line; a band that widens means fewer episodes.")


# --------------------------------------------------------------------------
# Episodes
# --------------------------------------------------------------------------


def _thin(a: np.ndarray, k: int = MAX_PATH_POINTS) -> np.ndarray:
    if len(a) <= k:
        return a
    idx = np.unique(np.r_[np.linspace(0, len(a) - 1, k).astype(int), len(a) - 1])
    return a[idx]


def _draw_episode(ax, ep: Episode, tau: float, box_side: float, robot_r: float) -> None:
    t = ep.trace
    xa0, ya0, xa1, ya1 = ep.arena
    ax.add_patch(Rectangle((xa0, ya0), xa1 - xa0, ya1 - ya0, fill=False, ec="#444", lw=1.0))
    ax.add_patch(Rectangle((MAP_BOUNDS[0], MAP_BOUNDS[1]), MAP_BOUNDS[2] - MAP_BOUNDS[0], MAP_BOUNDS[3] - MAP_BOUNDS[1],
                           fill=False, ec="#999", lw=0.6, ls="--"))
    if ep.goal:
        ax.add_patch(Circle(ep.goal, tau, fc=GOAL_COLOUR, alpha=0.25, ec=GOAL_COLOUR, lw=0.6))
        ax.plot(*ep.goal, marker="*", ms=8, color=GOAL_COLOUR, mec="white", mew=0.4)
    rx, ry = _thin(t.robot_x.to_numpy(float)), _thin(t.robot_y.to_numpy(float))
    bx, by = _thin(t.box_x.to_numpy(float)), _thin(t.box_y.to_numpy(float))
    ax.plot(rx, ry, color=ROBOT_COLOUR, lw=1.0, alpha=0.9)
    ax.plot(bx, by, color=BOX_COLOUR, lw=1.4, alpha=0.9)
    if len(t):
        r0 = t.iloc[0]
        ax.add_patch(Circle((r0.robot_x, r0.robot_y), robot_r, fc="white", ec=ROBOT_COLOUR, lw=1.0))
        hd = math.radians(float(r0.heading_deg))
        ax.plot([r0.robot_x, r0.robot_x + 1.6 * robot_r * math.cos(hd)],
                [r0.robot_y, r0.robot_y + 1.6 * robot_r * math.sin(hd)], color=ROBOT_COLOUR, lw=1.2)
        ax.add_patch(Rectangle((r0.box_x - box_side / 2, r0.box_y - box_side / 2), box_side, box_side, fc="white",
                               ec=BOX_COLOUR, lw=1.0))
        r1 = t.iloc[-1]
        ax.add_patch(Rectangle((r1.box_x - box_side / 2, r1.box_y - box_side / 2), box_side, box_side,
                               fc=BOX_COLOUR, alpha=0.6, ec=BOX_COLOUR, lw=0.8))
        ax.add_patch(Circle((r1.robot_x, r1.robot_y), robot_r, fc=ROBOT_COLOUR, alpha=0.6, ec="none"))
    ax.set_xlim(xa0 - 4, xa1 + 4)
    ax.set_ylim(ya0 - 4, ya1 + 4)
    ax.set_aspect("equal")
    ax.grid(False)
    ax.tick_params(labelsize=6, length=2)
    res = f"✓ {ep.time_s:.1f} s" if ep.success and ep.time_s is not None else ("✓" if ep.success else f"✗ {ep.failure}")
    ax.set_title(f"{ep.suite} #{ep.config_index} · {ep.variant}\n{res}", fontsize=7,
                 color="#1a7f37" if ep.success else "#b42318", fontweight="normal")


def episodes_chart(name: str, eps: list[Episode], title: str, caption: str, tau: float = 5.0, box_side: float = 16.0,
                   robot_r: float = 7.0, ncols: int = 4) -> Chart:
    n = len(eps)
    ncols = max(1, min(ncols, n))
    nrows = math.ceil(n / ncols)
    fig = _fig(2.6 * ncols + 0.4, 2.25 * nrows + 0.6)
    for i, ep in enumerate(eps):
        ax = _ax(fig, nrows, ncols, i + 1)
        _draw_episode(ax, ep, tau, box_side, robot_r)
    fig.suptitle(title, fontweight="bold", fontsize=10)
    fig.supxlabel("x (px)", fontsize=8)
    fig.supylabel("y (px)", fontsize=8)
    return chart(name, fig, caption)
