"""The Episodes section's chart: a grid of episodes, robot and box paths on the arena (the paper's Fig. 7)."""

from __future__ import annotations

import math

import numpy as np
from matplotlib.patches import Circle, Rectangle

from rplan.physics.configs import MAP_BOUNDS

from .chart_base import (
    reused,
    BOX_COLOUR,
    GOAL_COLOUR,
    ROBOT_COLOUR,
    Chart,
    add_axes,
    chart,
    new_figure,
)
from .common import MAX_PATH_POINTS
from .episodes import TracedEpisode


def _thin(a: np.ndarray, k: int = MAX_PATH_POINTS) -> np.ndarray:
    if len(a) <= k:
        return a
    idx = np.unique(np.r_[np.linspace(0, len(a) - 1, k).astype(int), len(a) - 1])
    return a[idx]


def _draw_episode(ax, ep: TracedEpisode, tau: float, box_side: float, robot_r: float) -> None:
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


@reused
def episodes_chart(name: str, eps: list[TracedEpisode], title: str, caption: str, tau: float = 5.0,
                   box_side: float = 16.0, robot_r: float = 7.0, ncols: int = 4) -> Chart:
    n = len(eps)
    ncols = max(1, min(ncols, n))
    nrows = math.ceil(n / ncols)
    fig = new_figure(2.6 * ncols + 0.4, 2.25 * nrows + 0.6)
    for i, ep in enumerate(eps):
        ax = add_axes(fig, nrows, ncols, i + 1)
        _draw_episode(ax, ep, tau, box_side, robot_r)
    fig.suptitle(title, fontweight="bold", fontsize=10)
    fig.supxlabel("x (px)", fontsize=8)
    fig.supylabel("y (px)", fontsize=8)
    return chart(name, fig, caption)
