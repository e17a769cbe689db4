"""The Transitions section's charts: behaviour mix, segments, optimal cost, configuration space, A* audit."""

from __future__ import annotations

import base64
import io

import numpy as np
from PIL import Image, ImageDraw

from rplan.lattice.world import BEHAVIOURS

from .chart_base import BEHAVIOUR_COLOURS, RASTER_POINTS, Chart, reused
from .datasets import TransitionsView
from .svg import Plot, Svg, inches, symlog, symlog_ticks, pt, ticks


def _vertical(title: str, xlabel: str, ylabel: str, x: tuple[float, float], y_top: float, xt, yt=None,
              w: float = 4.8) -> Plot:
    """A small chart of vertical bars (3 inches high), its value axis from 0."""
    yt = yt if yt is not None else [(t, f"{t:g}") for t in ticks(0, y_top, 5)]
    return Plot(inches(w), inches(3.0), title, xlabel, ylabel, x, (0, y_top), xt, yt, xgrid=False)


def _mark(p: Plot, x: float, label: str) -> None:
    """A dashed vertical line at ``x`` and its legend entry in the top right corner."""
    f = p.f
    p.svg.line(f.x(x), f.top, f.x(x), f.top + f.height, stroke="#333", stroke_width=1.3, stroke_dasharray="5 2")
    p.svg.line(f.left + f.width - 120, f.top + 12, f.left + f.width - 96, f.top + 12, stroke="#333",
               stroke_width=1.3, stroke_dasharray="5 2")
    p.svg.text(f.left + f.width - 92, f.top + 15.5, label, size=pt(8), anchor="start")


@reused
def behaviour_mix(tv: TransitionsView) -> Chart:
    names = [b for b in BEHAVIOURS if b in tv.behaviour_mix] + sorted(set(tv.behaviour_mix) - set(BEHAVIOURS))
    vals = [float(tv.behaviour_mix[n]) * 100 for n in names]
    top = max(max(vals, default=0) * 1.18, 1)
    p = _vertical("Behaviour mix", "behaviour of the transition (one maximal run)", "share of transitions (%)",
                  (-0.6, len(names) - 0.4), top, list(enumerate(names)), w=4.6)
    for i, (n, v) in enumerate(zip(names, vals)):
        p.bar_v(i, 0, v, 0.8, BEHAVIOUR_COLOURS.get(n, "#999"))
        p.svg.text(p.f.x(i), p.f.y(v) - 3, f"{v:.1f}%", size=pt(8))
    return Chart("behaviour-mix", p.markup(), "Share of behaviour runs by behaviour. Turns left and right should be "
                 "close (the map is symmetric); forward runs are about half.")


@reused
def segments_chart(tv: TransitionsView) -> Chart:
    s = tv.segments
    xs, ns = s.index.to_numpy(float), s.to_numpy(float)
    lo, hi = (float(xs.min()) - 0.6, float(xs.max()) + 0.6) if len(xs) else (0.0, 1.0)
    p = _vertical("Segments per optimal path", "segments per optimal path (behaviour runs)",
                  "configurations (count)", (lo, hi), max(float(ns.max(initial=0)) * 1.05, 1),
                  [(t, f"{t:g}") for t in ticks(lo, hi, 8) if t == int(t)])
    for x, n in zip(xs, ns):
        p.bar_v(x, 0, n, 0.85, "#56B4E9")
    mean = float((xs * ns).sum() / max(ns.sum(), 1))
    _mark(p, mean, f"mean {mean:.2f}")
    return Chart("segments", p.markup(), "How many behaviour runs an optimal plan needs; the right tail bounds how "
                 "many SBM levels back-tracking can find.")


@reused
def cost_chart(tv: TransitionsView) -> Chart:
    counts, edges = (np.asarray(a, float) for a in tv.cost_hist)
    lo, hi = float(edges[0]), float(edges[-1])
    pad = (hi - lo) * 0.05
    p = _vertical(f"Optimal cost distribution ({tv.n_solved:,} solved)",
                  "optimal path cost D (px; angles weighted by λ px/deg)", "configurations (count)",
                  (lo - pad, hi + pad), max(float(counts.max(initial=0)) * 1.05, 1),
                  [(t, f"{t:g}") for t in ticks(lo - pad, hi + pad, 6)])
    f = p.f
    pts = [(f.x(lo), f.y(0))] + [pt for c, a, b in zip(counts, edges[:-1], edges[1:])
                                 for pt in ((f.x(a), f.y(c)), (f.x(b), f.y(c)))] + [(f.x(hi), f.y(0))]
    p.svg.polygon(pts, fill="#CC79A7", fill_opacity=0.8)
    med = tv.summary.cost.median
    if med is not None:
        _mark(p, float(med), f"median {float(med):.0f} px")
    return Chart("cost", p.markup(), "Distribution of the optimal path cost (eq. 1 summed along the path). Look for "
                 "a single smooth hump; spikes or a cut-off tail hint at search caps.")


def _rgb(colour: str) -> tuple[int, int, int]:
    return tuple(int(colour[k:k + 2], 16) for k in (1, 3, 5))


def _dots(p: Plot, c: dict, scale: float = 2.0) -> None:
    """The panel's dots in :data:`BEHAVIOURS` order, paler where other behaviours also start there; beyond
    :data:`RASTER_POINTS` as one embedded PNG (``scale`` x the page's pixels): thousands of vector dots would
    make megabytes of SVG."""
    f = p.f
    raster = len(c["x"]) > RASTER_POINTS
    k = scale if raster else 1.0
    img = Image.new("RGBA", (max(1, round(f.width * k)), max(1, round(f.height * k))), (255, 255, 255, 0))
    draw = ImageDraw.Draw(img, "RGBA")
    # marker area in pt^2 as matplotlib's scatter (3 to 12), its radius in page px
    radius = np.sqrt(3 + 9 * np.log10(c["count"]) / max(np.log10(c["count"].max()), 1)) / 2 * 4 / 3 * k
    for b in [*BEHAVIOURS, *sorted(set(c["behaviour"]) - set(BEHAVIOURS))]:
        colour = BEHAVIOUR_COLOURS.get(b, "#999999")
        for i in np.flatnonzero(c["behaviour"] == b):
            x, y, r, a = f.x(c["x"][i]), f.y(c["y"][i]), radius[i], 0.3 + 0.6 * c["share"][i]
            if not raster:
                p.svg.circle(x, y, r, fill=colour, fill_opacity=f"{a:.2f}")
                continue
            x, y = (x - f.left) * k, (y - f.top) * k
            draw.ellipse((x - r, y - r, x + r, y + r), fill=(*_rgb(colour), round(255 * a)))
    if not raster:
        return
    buf = io.BytesIO()
    img.save(buf, format="PNG", optimize=False)
    p.svg.parts.append(f'<image x="{f.left:.2f}" y="{f.top:.2f}" width="{f.width:.2f}" height="{f.height:.2f}" '
                       f'preserveAspectRatio="none" href="data:image/png;base64,{base64.b64encode(buf.getvalue()).decode()}"/>')


def _cspace_panel(s: Svg, left: float, c: dict | None, title: str, legend: bool) -> str | None:
    """One panel of the configuration space, drawn into ``s`` at ``left``; its note for the caption."""
    w, top, h = s.width / 3, 30.0, s.height - 30.0
    if not c:
        s.text(left + w / 2, top + 14, title, size=pt(9), font_weight="bold")
        s.text(left + w / 2, top + h / 2, "no data", size=pt(9))
        return None
    y = np.asarray(c["y"], float)
    lo, hi = (float(y.min()), float(y.max())) if len(y) else (0.0, 1.0)
    pad = max((hi - lo) * 0.05, 0.5)
    p = Plot(w, h, title, f"{c['x_col']} (deg)", f"{c['y_col']} (px)", (-185, 185), (lo - pad, hi + pad),
             [(t, str(t)) for t in (-180, -90, 0, 90, 180)], [(t, f"{t:g}") for t in ticks(lo - pad, hi + pad, 5)],
             title_size=pt(9))
    _dots(p, c)
    if legend:
        for k, b in enumerate(b for b in BEHAVIOURS if (c["behaviour"] == b).any()):
            yk = p.f.top + 12 + 14 * k
            p.svg.circle(p.f.left + 10, yk - 3.5, 4, fill=BEHAVIOUR_COLOURS[b], fill_opacity=0.8)
            p.svg.text(p.f.left + 19, yk, b, size=pt(8), anchor="start")
    s.place(p.finish(), left, top)
    return f"{c['n_distinct']:,}" + (f" ({len(c['x']):,} shown)" if c["sampled"] else "")


@reused
def cspace_chart(tv: TransitionsView) -> Chart:
    s = Svg(inches(12.0), inches(3.6))
    s.text(s.width / 2, 18, "Configuration space of the transitions' start states (the paper's Fig. 3)", size=pt(10),
           font_weight="bold")
    titles = {"rb": "(a) robot–box: d_rb against a_rb", "rg": "(b) robot–goal: d_rg against a_rg",
              "bg": "(c) box–goal: d_bg against a_bg"}
    notes = []
    for i, key in enumerate(("rb", "rg", "bg")):
        note = _cspace_panel(s, s.width / 3 * i, tv.cspace.get(key), titles[key], legend=i == 0)
        if note is not None:
            notes.append(f"({'abc'[len(notes)]}) {note}")
    n_rows = next((c["n_rows"] for c in tv.cspace.values()), 0)
    return Chart("cspace", s.markup(), f"Each dot is a distinct start state (size ~ log of how many of the {n_rows:,} "
                 f"transitions start there; distinct states {', '.join(notes)}, a seeded sample where large), "
                 "coloured by its most frequent behaviour (paler: mixed). Look for behaviour regions: forward "
                 "near a_rb = 0, turns elsewhere.")


@reused
def audit_chart(tv: TransitionsView) -> Chart | None:
    e = tv.audit_excess
    if e is None or len(e) == 0:
        return None
    pct = np.clip(np.asarray(e, float), 0, None) * 100
    top = max(float(pct.max()), 1e-3)
    counts, edges = np.histogram(pct, bins=np.linspace(0, top * 1.0001, 21))
    y_top = symlog(float(counts.max()) * 1.6, 1)
    a = tv.audit
    p = _vertical(f"Paper's A* heuristic: {a.suboptimal} of {a.n or len(e)} suboptimal"
                  + (f" ({a.suboptimal_rate:.1%})" if a.suboptimal_rate is not None else ""),
                  "A* cost above the optimum (% of the optimal cost)", "audited configurations (count, symlog)",
                  (-top * 0.05, top * 1.05), y_top, [(t, f"{t:g}") for t in ticks(0, top, 5)],
                  symlog_ticks(float(counts.max()) * 1.6, 1))
    for c, l, r in zip(counts, edges[:-1], edges[1:]):
        if c > 0:
            p.bar_v((l + r) / 2, 0, symlog(float(c), 1), r - l, "#D55E00", fill_opacity=0.85)
    return Chart("astar-audit", p.markup(), "The paper's heuristic is not admissible: the bar at 0 % are "
                 "configurations where A* found the optimum; anything to its right is a suboptimal plan (how much "
                 "costlier).")
