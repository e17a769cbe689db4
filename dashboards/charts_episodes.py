"""The Episodes section's chart: a grid of episodes, robot and box paths on the arena (the paper's Fig. 7).

Written as plain SVG (:mod:`dashboards.svg`): the panels have a fixed size, and drawing up to 44 of them
with matplotlib was most of a page's time.
"""

from __future__ import annotations

import math

import numpy as np

from rplan.physics.configs import MAP_BOUNDS

from .chart_base import BOX_COLOUR, GOAL_COLOUR, ROBOT_COLOUR, Chart, reused
from .common import MAX_PATH_POINTS
from .episodes import TracedEpisode
from .svg import Frame, Svg, axes, pt, ticks

#: One panel's size and margins (px): the title's two lines above, the ticks' labels left and below.
CELL_W, CELL_H, TITLE_H, LEFT, BOTTOM = 250.0, 216.0, 30.0, 30.0, 18.0
#: The figure's margins (px): its title above, the axis names left and below.
TOP, MARGIN_L, MARGIN_B = 30.0, 22.0, 24.0
OK_COLOUR, FAIL_COLOUR = "#1a7f37", "#b42318"


def _thin(a: np.ndarray, k: int = MAX_PATH_POINTS) -> np.ndarray:
    if len(a) <= k:
        return a
    idx = np.unique(np.r_[np.linspace(0, len(a) - 1, k).astype(int), len(a) - 1])
    return a[idx]


def _star(cx: float, cy: float, r: float) -> list[tuple[float, float]]:
    return [(cx + (r if i % 2 == 0 else r * 0.42) * math.sin(math.pi * i / 5),
             cy - (r if i % 2 == 0 else r * 0.42) * math.cos(math.pi * i / 5)) for i in range(10)]


def _path(s: Svg, f: Frame, xs: np.ndarray, ys: np.ndarray, **kw) -> None:
    ok = np.isfinite(xs) & np.isfinite(ys)
    xs, ys = _thin(xs[ok]), _thin(ys[ok])
    if len(xs) > 1:
        s.polyline((f.x(v) for v in xs), (f.y(v) for v in ys), stroke_linejoin="round", **kw)


def _square(s: Svg, f: Frame, x: float, y: float, side: float, **kw) -> None:
    s.rect(f.x(x - side / 2), f.y(y + side / 2), side * f.scale(), side * f.scale(), **kw)


def _poses(s: Svg, f: Frame, ep: TracedEpisode, box_side: float, robot_r: float) -> None:
    """Start pose hollow (with the heading), end pose filled."""
    t = ep.trace
    r0, r1 = t.iloc[0], t.iloc[-1]
    rr = robot_r * f.scale()
    s.circle(f.x(r0.robot_x), f.y(r0.robot_y), rr, fill="white", stroke=ROBOT_COLOUR, stroke_width=1.3)
    hd = math.radians(float(r0.heading_deg))
    s.line(f.x(r0.robot_x), f.y(r0.robot_y), f.x(r0.robot_x + 1.6 * robot_r * math.cos(hd)),
           f.y(r0.robot_y + 1.6 * robot_r * math.sin(hd)), stroke=ROBOT_COLOUR, stroke_width=1.6)
    _square(s, f, r0.box_x, r0.box_y, box_side, fill="white", stroke=BOX_COLOUR, stroke_width=1.3)
    _square(s, f, r1.box_x, r1.box_y, box_side, fill=BOX_COLOUR, fill_opacity=0.6, stroke=BOX_COLOUR,
            stroke_width=1.1)
    s.circle(f.x(r1.robot_x), f.y(r1.robot_y), rr, fill=ROBOT_COLOUR, fill_opacity=0.6)


def _draw_episode(s: Svg, clip: str, left: float, top: float, ep: TracedEpisode, tau: float, box_side: float,
                  robot_r: float) -> None:
    """One panel: the title, the arena and the paper's map, the goal, both paths, the start and end poses."""
    xa0, ya0, xa1, ya1 = ep.arena
    f = Frame.equal(xa0 - 4, xa1 + 4, ya0 - 4, ya1 + 4, left + LEFT, top + TITLE_H, CELL_W - LEFT - 8,
                    CELL_H - TITLE_H - BOTTOM)
    res = f"✓ {ep.time_s:.1f} s" if ep.success and ep.time_s is not None else ("✓" if ep.success else f"✗ {ep.failure}")
    s.text(f.left + f.width / 2, top + 11, f"{ep.suite} #{ep.config_index} · {ep.variant}\n{res}", size=pt(7),
           fill=OK_COLOUR if ep.success else FAIL_COLOUR)
    s.parts.append(f'<clipPath id="{clip}"><rect x="{f.left:.2f}" y="{f.top:.2f}" width="{f.width:.2f}" '
                   f'height="{f.height:.2f}"/></clipPath><g clip-path="url(#{clip})">')
    s.rect(f.x(xa0), f.y(ya1), (xa1 - xa0) * f.scale(), (ya1 - ya0) * f.scale(), fill="none", stroke="#444",
           stroke_width=1.3)
    m = MAP_BOUNDS
    s.rect(f.x(m[0]), f.y(m[3]), (m[2] - m[0]) * f.scale(), (m[3] - m[1]) * f.scale(), fill="none", stroke="#999",
           stroke_width=0.8, stroke_dasharray="4 2")
    if ep.goal and all(map(math.isfinite, ep.goal)):
        gx, gy = f.x(ep.goal[0]), f.y(ep.goal[1])
        s.circle(gx, gy, tau * f.scale(), fill=GOAL_COLOUR, fill_opacity=0.25, stroke=GOAL_COLOUR, stroke_width=0.8)
        s.polygon(_star(gx, gy, 5.5), fill=GOAL_COLOUR, stroke="white", stroke_width=0.5)
    t = ep.trace
    _path(s, f, t.robot_x.to_numpy(float), t.robot_y.to_numpy(float), stroke=ROBOT_COLOUR, stroke_width=1.3,
          stroke_opacity=0.9)
    _path(s, f, t.box_x.to_numpy(float), t.box_y.to_numpy(float), stroke=BOX_COLOUR, stroke_width=1.9,
          stroke_opacity=0.9)
    if len(t):
        _poses(s, f, ep, box_side, robot_r)
    s.parts.append("</g>")
    axes(s, f, ticks(f.x0, f.x1, 4), ticks(f.y0, f.y1, 4), size=8)


@reused
def episodes_chart(name: str, eps: list[TracedEpisode], title: str, caption: str, tau: float = 5.0,
                   box_side: float = 16.0, robot_r: float = 7.0, ncols: int = 4) -> Chart:
    n = len(eps)
    ncols = max(1, min(ncols, n))
    nrows = math.ceil(n / ncols)
    s = Svg(MARGIN_L + CELL_W * ncols, TOP + CELL_H * nrows + MARGIN_B)
    s.text(s.width / 2, 18, title, size=pt(10), font_weight="bold")
    for i, ep in enumerate(eps):
        _draw_episode(s, f"{name}-clip{i}", MARGIN_L + CELL_W * (i % ncols), TOP + CELL_H * (i // ncols), ep, tau,
                      box_side, robot_r)
    s.text(s.width / 2, s.height - 6, "x (px)", size=pt(8))
    s.text(12, TOP + CELL_H * nrows / 2, "y (px)", size=pt(8), transform=f"rotate(-90 12 {TOP + CELL_H * nrows / 2:.1f})")
    return Chart(name, s.markup(), caption)
