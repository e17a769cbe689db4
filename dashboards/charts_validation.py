"""The Validation section's charts: success with its interval, failures, heat map, times, history."""

from __future__ import annotations

import numpy as np

from rplan.physics.configs import MAP_BOUNDS
from rplan.physics.decisions import PROVENANCES

from .chart_base import (
    reused,
    FAILURE_COLOURS,
    VARIANT_COLOURS,
    Chart,
    variant_colours,
)
from .common import fmt_time, is_baseline, suite_rank
from .svg import Plot, hatch, inches, stacked_h, pt, ticks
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
            p.svg.text(f.x(min(s.hi * 100 + 1.5, 101)), f.y(y) + 3.3, f"{s.k}/{s.n}", size=pt(7), anchor="start",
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
        p.svg.text(p.f.left + p.f.width / 2, p.f.top + p.f.height / 2, "no failures", size=pt(9))
    return Chart("failures", p.markup(), "Why episodes failed: no_progress = stuck (wall, corner, circling), lost_box = "
                 "wandered off, timeout = too slow. Look for one reason dominating a suite.")


#: matplotlib's ``RdYlGn`` colormap: ColorBrewer's 11 colours, evenly spaced from 0 to 1.
RDYLGN = ("#a50026", "#d73027", "#f46d43", "#fdae61", "#fee08b", "#ffffbf", "#d9ef8b", "#a6d96a", "#66bd63",
          "#1a9850", "#006837")
NO_DATA = "#f4f4f4"


def rdylgn(v: float) -> str:
    """The colour of ``v`` in [0, 1] on :data:`RDYLGN`, interpolated linearly."""
    x = min(max(float(v), 0.0), 1.0) * (len(RDYLGN) - 1)
    i = min(int(x), len(RDYLGN) - 2)
    a, b = (tuple(int(c[k:k + 2], 16) for k in (1, 3, 5)) for c in RDYLGN[i:i + 2])
    return "#" + "".join(f"{round(p + (q - p) * (x - i)):02x}" for p, q in zip(a, b))


def _colourbar(p: Plot) -> None:
    """The 0-100 % scale to the right of the axes, its ticks and its label."""
    f, s = p.f, p.svg
    x0, w = f.left + f.width * 1.03, max(f.width * 0.035, 8)
    for k in range(50):
        s.rect(x0, f.top + f.height * (1 - (k + 1) / 50), w, f.height / 50 + 0.3, fill=rdylgn((k + 0.5) / 50))
    s.rect(x0, f.top, w, f.height, fill="none", stroke="#222", stroke_width=0.8)
    for v in range(0, 101, 20):
        y = f.top + f.height * (1 - v / 100)
        s.line(x0 + w, y, x0 + w + 3.5, y, stroke="#333", stroke_width=0.8)
        s.text(x0 + w + 5, y + 3.7, str(v), size=p.TICK, anchor="start", fill="#222")
    cx, cy = x0 + w + 34, f.top + f.height / 2
    s.text(cx, cy, "success rate (%)", size=p.LABEL, transform=f"rotate(-90 {cx:.1f} {cy:.1f})")


@reused
def heatmap_chart(heat: dict, variant: str) -> Chart:
    xe, ye, rate, n = heat["x_edges"], heat["y_edges"], heat["rate"], heat["n"]
    w = min(8.0, max(4.5, 0.32 * len(xe) + 1.5))
    h = max(3.0, w * (ye[-1] - ye[0]) / (xe[-1] - xe[0]) * 0.9 + 0.8)
    x, y = (float(xe[0]), float(xe[-1])), (float(ye[0]), float(ye[-1]))
    p = Plot(inches(w), inches(min(h, 7.0)), f"Success over robot start positions ({variant}, {heat['episodes']} episodes)",
             "robot start x (px)", "robot start y (px)", x, y, [(t, f"{t:g}") for t in ticks(*x, 6)],
             [(t, f"{t:g}") for t in ticks(*y, 5)], xgrid=False, ygrid=False, equal=True, right=96)
    f, s = p.f, p.svg
    for i in range(len(ye) - 1):
        for j in range(len(xe) - 1):
            r = rate[i, j]
            s.rect(f.x(xe[j]), f.y(ye[i + 1]), f.x(xe[j + 1]) - f.x(xe[j]) + 0.3, f.y(ye[i]) - f.y(ye[i + 1]) + 0.3,
                   fill=rdylgn(r) if np.isfinite(r) else NO_DATA)
    if rate.size <= 260:
        xc, yc = (xe[:-1] + xe[1:]) / 2, (ye[:-1] + ye[1:]) / 2
        for i in range(len(yc)):
            for j in range(len(xc)):
                if n[i, j] > 0:
                    dark = np.isfinite(rate[i, j]) and (rate[i, j] < 0.2 or rate[i, j] > 0.85)
                    s.text(f.x(xc[j]), f.y(yc[i]) + 2.8, f"{int(n[i, j])}", size=8,
                           fill="white" if dark else "#222")
    m = MAP_BOUNDS
    s.rect(f.x(m[0]), f.y(m[3]), f.x(m[2]) - f.x(m[0]), f.y(m[1]) - f.y(m[3]), fill="none", stroke="#222",
           stroke_width=1.6, stroke_dasharray="6 3")
    _colourbar(p)
    return Chart("heatmap", p.markup(), "Success rate of the episodes starting in each 20 px cell (numbers: episodes; "
                 "dashed: the paper's 120 x 80 px map). Look for red clusters near walls or outside the map.")


def _box(p: Plot, x: float, d: np.ndarray) -> None:
    """One of matplotlib's boxplots: quartiles, the median (orange), whiskers to 1.5 IQR, fliers beyond."""
    f, s = p.f, p.svg
    q1, med, q3 = np.percentile(d, [25, 50, 75])
    lo_w = d[d >= q1 - 1.5 * (q3 - q1)].min()
    hi_w = d[d <= q3 + 1.5 * (q3 - q1)].max()
    x0, x1 = f.x(x - 0.25), f.x(x + 0.25)
    s.rect(x0, f.y(q3), x1 - x0, f.y(q1) - f.y(q3), fill="none", stroke="black", stroke_width=1.3)
    s.line(x0, f.y(med), x1, f.y(med), stroke="#ff7f0e", stroke_width=1.3)
    for a, b in ((q1, lo_w), (q3, hi_w)):
        s.line(f.x(x), f.y(a), f.x(x), f.y(b), stroke="black", stroke_width=1.3)
        s.line(f.x(x - 0.125), f.y(b), f.x(x + 0.125), f.y(b), stroke="black", stroke_width=1.3)
    for v in d[(d < lo_w) | (d > hi_w)]:
        s.circle(f.x(x), f.y(v), 2, fill="none", stroke="black", stroke_width=0.8)


@reused
def time_chart(m, variant: str) -> Chart | None:
    g = m[(m.variant == variant) & m.success]
    if g.empty or "time_s" not in g:
        return None
    suites = sorted(dict.fromkeys(m.suite), key=lambda s: (suite_rank(s), s))
    data = [g.loc[g.suite == s, "time_s"].to_numpy(float) for s in suites]
    keep = [(s, d[np.isfinite(d)]) for s, d in zip(suites, data) if np.isfinite(d).any()]
    if not keep:
        return None
    lo, hi = min(float(d.min()) for _, d in keep), max(float(d.max()) for _, d in keep)
    pad = max((hi - lo) * 0.05, 0.5)
    p = Plot(inches(6.0), inches(3.0), f"Time to success ({variant})", "suite", "time to success (s, simulated)",
             (0.5, len(keep) + 0.5), (lo - pad, hi + pad), [(i + 1, s) for i, (s, _) in enumerate(keep)],
             [(t, f"{t:g}") for t in ticks(lo - pad, hi + pad, 5)])
    for i, (_, d) in enumerate(keep):
        _box(p, i + 1, d)
    return Chart("time", p.markup(), "Simulated seconds until the box reached the goal, successes only (box: quartiles, "
                 "line: median). A lattice step or turn takes 1 s; look for long tails (detours).")


@reused
def history_chart(history: list[HistoryPoint], variant: str) -> Chart | None:
    if not history:
        return None
    suites = sorted(dict.fromkeys(s.suite for h in history for s in h.stats), key=lambda s: (suite_rank(s), s))
    cols = list(VARIANT_COLOURS)
    lines = []
    for i, su in enumerate(suites):
        pts = []
        for xi, h in enumerate(history):
            st = [s for s in h.stats if s.suite == su and s.variant == variant] or \
                 [s for s in h.stats if s.suite == su and not is_baseline(s.variant)]
            if st:
                pts.append((xi, st[0].rate * 100, st[0].lo * 100, st[0].hi * 100))
        if pts:
            lines.append((su, cols[i % len(cols)], pts))
    step = max(1, len(history) // 8)
    labels = [(x, f"{fmt_time(h.started)[:16]}\n{h.run_id[:10]}") for x, h in enumerate(history)][::step]
    p = Plot(inches(7.0), inches(3.4), f"Success history over {len(history)} validation run{'s' if len(history) != 1 else ''}",
             "validation run (start time UTC, run id), oldest left", "success rate (%)", (-0.5, len(history) - 0.5),
             (-3, 103), labels, [(t, str(t)) for t in range(0, 101, 20)], [(c, su) for su, c, _ in lines],
             legend_cols=min(6, max(1, len(suites))), xlabel_lines=2)
    f, s = p.f, p.svg
    for _, c, pts in lines:
        if len(pts) > 1:
            band = [(f.x(x), f.y(hi)) for x, _, _, hi in pts] + [(f.x(x), f.y(lo)) for x, _, lo, _ in pts[::-1]]
            s.polygon(band, fill=c, fill_opacity=0.12)
        s.polyline([f.x(x) for x, *_ in pts], [f.y(r) for _, r, *_ in pts], stroke=c, stroke_width=2)
        for x, r, *_ in pts:
            s.circle(f.x(x), f.y(r), 2.7, fill=c)
    return Chart("history", p.markup(), "One point per validation run of this preset (band: 95 % interval). A nightly "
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
        pl.svg.text(pl.f.x(101), pl.f.y(i) + 3.3, f"{int(t):,}", size=pt(7), anchor="start", fill="#333")
    return Chart("provenance", pl.markup(), "Every executed behaviour by where it came from: the plan's (or agent's) own "
                 "choice, that choice on a state clamped at the perception range, or a rule that rewrote it "
                 "(reversal guard, blocked alternative); no_counterpart: an oracle agent had no lattice state. "
                 "Look for suites where the rules, not the plan, do the work.")
