"""What every chart module shares: colours, matplotlib settings, :class:`Chart` and SVG output.

Every chart function (:mod:`dashboards.charts_plan`, :mod:`dashboards.charts_transitions`,
:mod:`dashboards.charts_validation`, :mod:`dashboards.charts_episodes`) takes already
aggregated data (see :mod:`dashboards.data`) and returns a :class:`Chart`: a name, the
SVG markup (XML prolog stripped, element ids prefixed so several SVGs can share one
page) and a one-line caption saying what to look for. Figures are built with
:class:`matplotlib.figure.Figure` directly (no pyplot state, no GUI backend) under a
fixed ``svg.hashsalt`` and no date metadata, so the same data gives byte-identical SVG.
"""

from __future__ import annotations

import io
import re
from dataclasses import dataclass
from typing import Sequence

import matplotlib
from matplotlib.figure import Figure

from .common import is_baseline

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


def to_svg(fig: Figure, name: str) -> str:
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


def new_figure(w: float = 6.4, h: float = 3.4) -> Figure:
    with matplotlib.rc_context(RC):
        return Figure(figsize=(w, h), layout="constrained")


def add_axes(fig: Figure, *args, **kw):
    with matplotlib.rc_context(RC):
        return fig.add_subplot(*args, **kw)


def chart(name: str, fig: Figure, caption: str) -> Chart:
    return Chart(name, to_svg(fig, name), caption)


def variant_colours(variants: Sequence[str]) -> dict[str, str]:
    out, i = {}, 0
    for v in variants:
        if is_baseline(v):
            out[v] = BASELINE_COLOUR
        else:
            out[v] = VARIANT_COLOURS[i % len(VARIANT_COLOURS)]
            i += 1
    return out


def short_behaviour(b: str) -> str:
    return {"forward": "fwd", "turn_left": "left", "turn_right": "right"}.get(b, b)


def compact(n: int) -> str:
    return f"{n / 1e6:.1f}M" if n >= 1e6 else (f"{n / 1e3:.1f}k" if n >= 1e4 else str(n))
