"""The Validation section's charts: success with its interval, failures, heat map, times, history."""

from __future__ import annotations

import matplotlib
import numpy as np
from matplotlib.patches import Rectangle

from rplan.physics.configs import MAP_BOUNDS
from rplan.physics.decisions import PROVENANCES

from .chart_base import (
    reused,
    FAILURE_COLOURS,
    VARIANT_COLOURS,
    Chart,
    add_axes,
    chart,
    new_figure,
    variant_colours,
)
from .common import fmt_time, is_baseline, suite_rank
from .svg import Plot, hatch, inches, stacked_h
from .validation_runs import HistoryPoint, SuiteStat


@reused
def success_chart(stats: list[SuiteStat], variants: list[str]) -> Chart:
    suites = list(dict.fromkeys(s.suite for s in stats))
    cols = variant_colours(variants)
    nv = max(len(variants), 1)
    h = 0.8 / nv
    by = {(s.variant, s.suite): s for s in stats}
    shown = [v for v in variants if any((v, su) in by for su in suites)]
    p = Plot(inches(7.0), inches(0.5 + 0.32 * len(suites) * nv + 0.9), "Success rate per suite and plan variant",
             "success rate (% of episodes; whiskers: 95 % Wilson interval)", "suite", (0, 112),
             (len(suites) - 0.5, -0.5), [(x, str(x)) for x in range(0, 101, 20)], list(enumerate(suites)),
             [(cols[v], v + (" (open-loop baseline)" if is_baseline(v) and "baseline" not in v else "")) for v in shown],
             legend_cols=min(4, max(1, len(variants))), ygrid=False)
    f = p.f
    for j, v in enumerate(variants):
        fill = hatch(p.svg, f"success-hatch{j}", cols[v]) if is_baseline(v) else cols[v]
        for i, su in enumerate(suites):
            s = by.get((v, su))
            if s is None:
                continue
            y, x = i - 0.4 + h * (j + 0.5), s.rate * 100
            p.bar_h(y, 0, x, h * 0.9, fill)
            lo, hi = f.x(s.lo * 100), f.x(s.hi * 100)
            p.svg.line(lo, f.y(y), hi, f.y(y), stroke="#222", stroke_width=1.1)
            for e in (lo, hi):
                p.svg.line(e, f.y(y) - 2.7, e, f.y(y) + 2.7, stroke="#222", stroke_width=1.1)
            p.svg.circle(f.x(x), f.y(y), 2.4, fill=cols[v], stroke="#222", stroke_width=0.8)
            p.svg.text(f.x(min(s.hi * 100 + 1.5, 101)), f.y(y) + 3.3, f"{s.k}/{s.n}", size=9.3, anchor="start",
                       fill="#333")
    return Chart("success", p.markup(), "Bars are successes / episodes per suite; whiskers the 95 % Wilson interval. "
                 "Look for plan variants whose interval clears the open-loop baseline, and for suites that lag.")


@reused
def failures_chart(stats: list[SuiteStat], variants: list[str]) -> Chart:
    rows = [s for s in stats if sum(s.failures.values()) > 0] or stats
    reasons = sorted({r for s in rows for r in s.failures}, key=lambda r: (list(FAILURE_COLOURS).index(r)
                                                                              if r in FAILURE_COLOURS else 99, r))
    extra = ["#332288", "#88CCEE", "#44AA99", "#117733", "#999933", "#882255"]
    parts = [(r, FAILURE_COLOURS.get(r, extra[i % len(extra)]), np.array([s.failures.get(r, 0) for s in rows], float))
             for i, r in enumerate(reasons)]
    p = stacked_h([f"{s.suite} · {s.variant}" for s in rows], parts, "Failures by reason",
                 "failed episodes (count)", "suite · variant", legend_cols=min(6, max(1, len(reasons))))
    if not reasons:
        p.svg.text(p.f.left + p.f.width / 2, p.f.top + p.f.height / 2, "no failures", size=12)
    return Chart("failures", p.markup(), "Why episodes failed: no_progress = stuck (wall, corner, circling), lost_box = "
                 "wandered off, timeout = too slow. Look for one reason dominating a suite.")


@reused
def heatmap_chart(heat: dict, variant: str) -> Chart:
    xe, ye, rate, n = heat["x_edges"], heat["y_edges"], heat["rate"], heat["n"]
    w = min(8.0, max(4.5, 0.32 * len(xe) + 1.5))
    h = max(3.0, w * (ye[-1] - ye[0]) / (xe[-1] - xe[0]) * 0.9 + 0.8)
    fig = new_figure(w, min(h, 7.0))
    ax = add_axes(fig)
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


@reused
def time_chart(m, variant: str) -> Chart | None:
    g = m[(m.variant == variant) & m.success]
    if g.empty or "time_s" not in g:
        return None
    suites = sorted(dict.fromkeys(m.suite), key=lambda s: (suite_rank(s), s))
    data = [g.loc[g.suite == s, "time_s"].to_numpy(float) for s in suites]
    keep = [(s, d) for s, d in zip(suites, data) if len(d)]
    fig = new_figure(6.0, 3.0)
    ax = add_axes(fig)
    ax.boxplot([d for _, d in keep], tick_labels=[s for s, _ in keep], widths=0.5, showfliers=True,
               flierprops={"markersize": 3})
    ax.set_xlabel("suite")
    ax.set_ylabel("time to success (s, simulated)")
    ax.set_title(f"Time to success ({variant})")
    return chart("time", fig, "Simulated seconds until the box reached the goal, successes only (box: quartiles, "
                 "line: median). A lattice step or turn takes 1 s; look for long tails (detours).")


@reused
def history_chart(history: list[HistoryPoint], variant: str) -> Chart | None:
    if not history:
        return None
    suites = sorted(dict.fromkeys(s.suite for h in history for s in h.stats), key=lambda s: (suite_rank(s), s))
    fig = new_figure(7.0, 3.4)
    ax = add_axes(fig)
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


#: Where an executed behaviour came from: the plan's own choice (blue), a rule or a limit (warm), no counterpart (grey).
PROVENANCE_COLOURS = {"plan": "#0072B2", "perception_clamp": "#56B4E9", "reversal_guard": "#E69F00",
                      "blocked_alternative": "#D55E00", "no_counterpart": "#999999"}


@reused
def provenance_chart(stats: list[SuiteStat]) -> Chart | None:
    """Share of executed behaviours by provenance, one stacked bar per (suite, variant) that counted any."""
    rows = [s for s in stats if s.provenance and sum(s.provenance.values()) > 0]
    if not rows:
        return None
    seen = {p for s in rows for p, k in s.provenance.items() if k}
    names = [p for p in PROVENANCES if p in seen] + sorted(seen - set(PROVENANCES))
    total = np.array([sum(s.provenance.values()) for s in rows], float)
    parts = [("plan-made" if p == "plan" else p, PROVENANCE_COLOURS.get(p, "#bbbbbb"),
              np.array([s.provenance.get(p, 0) for s in rows], float) / total * 100) for p in names]
    pl = stacked_h([f"{s.suite} · {s.variant}" for s in rows], parts,
                  "Who made the decisions: the plan or a rewriting rule",
                  "share of executed behaviours (%; right of the bar: decisions counted)", "suite · variant",
                  x_max=112, xt=[(x, str(x)) for x in range(0, 101, 20)], legend_cols=min(5, len(names)))
    for i, t in enumerate(total):
        pl.svg.text(pl.f.x(101), pl.f.y(i) + 3.3, f"{int(t):,}", size=9.3, anchor="start", fill="#333")
    return Chart("provenance", pl.markup(), "Every executed behaviour by where it came from: the plan's (or agent's) own "
                 "choice, that choice on a state clamped at the perception range, or a rule that rewrote it "
                 "(reversal guard, blocked alternative); no_counterpart: an oracle agent had no lattice state. "
                 "Look for suites where the rules, not the plan, do the work.")
