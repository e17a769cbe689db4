"""The paper's Fig. 7 as a chart: the same starts run by a frozen plan and by the plan grown from it.

One row per environment, one column per plan (the frozen parent on the left, the grown plan on
the right), both on the same axes: the map's border (dashed), the goal (star), the robot's path
(blue) and the box's (brown), the start pose (open circle with its heading, open square) and the
end (filled), and every decision as a dot on the robot's path coloured by its behaviour and
labelled ``SBM.DBM`` (the DBM whose filter state won). :func:`fig7_figure` returns the
:class:`matplotlib.figure.Figure` (``bench/fig7.py`` writes it as PNG), :func:`fig7_chart` the
dashboard's :class:`~dashboards.chart_base.Chart` (SVG).
"""

from __future__ import annotations

import math
from typing import Sequence

from matplotlib.figure import Figure
from matplotlib.patches import Circle, Rectangle

from rplan.lattice.world import BEHAVIOURS
from rplan.physics.configs import MAP_BOUNDS

from .chart_base import BEHAVIOUR_COLOURS, BOX_COLOUR, GOAL_COLOUR, ROBOT_COLOUR, Chart, add_axes, chart, new_figure
from .episodes import TracedEpisode

BOX_SIDE, ROBOT_R, PAD = 16.0, 7.0, 14.0
#: Decisions taken in turn within this distance of each other share one label.
SAME_SPOT_PX = 3.0
#: Runs of labels shown at one spot (a robot stuck deciding in place would fill the panel).
MAX_RUNS = 4


def _extent(eps: Sequence[TracedEpisode]) -> tuple[float, float, float, float]:
    """Axes limits holding the map and every pose of ``eps``."""
    xs = [MAP_BOUNDS[0], MAP_BOUNDS[2]]
    ys = [MAP_BOUNDS[1], MAP_BOUNDS[3]]
    for ep in eps:
        t = ep.trace
        xs += [t.robot_x.min(), t.robot_x.max(), t.box_x.min(), t.box_x.max(), ep.goal[0]]
        ys += [t.robot_y.min(), t.robot_y.max(), t.box_y.min(), t.box_y.max(), ep.goal[1]]
    return min(xs) - PAD, min(ys) - PAD, max(xs) + PAD, max(ys) + PAD


def _decision_labels(d) -> list[tuple[tuple[float, float], list[str]]]:
    """``SBM.DBM`` of the decisions, those taken in turn at one spot (within :data:`SAME_SPOT_PX`) as one label."""
    out: list[tuple[tuple[float, float], list[str]]] = []
    for x, y, s, g in zip(d.robot_x, d.robot_y, d.sbm, d.dbm):
        if out and math.hypot(x - out[-1][0][0], y - out[-1][0][1]) <= SAME_SPOT_PX:
            out[-1][1].append(f"{int(s)}.{int(g)}")
        else:
            out.append(((float(x), float(y)), [f"{int(s)}.{int(g)}"]))
    return out


def _runs(labels: list[str]) -> list[str]:
    """Repeats of one label in a row as ``label×n``."""
    out: list[list] = []
    for s in labels:
        if out and out[-1][0] == s:
            out[-1][1] += 1
        else:
            out.append([s, 1])
    return [s if n == 1 else f"{s}×{n}" for s, n in out]


def _label(labels: list[str]) -> str:
    """The decisions at one spot: their runs, the first :data:`MAX_RUNS` and a count of all beyond that."""
    runs = _runs(labels)
    return " ".join(runs) if len(runs) <= MAX_RUNS else " ".join(runs[:MAX_RUNS]) + f" … ({len(labels)} here)"


def _draw(ax, ep: TracedEpisode, extent, label: str) -> None:
    t = ep.trace
    m0, m1 = MAP_BOUNDS[:2], MAP_BOUNDS[2:]
    ax.add_patch(Rectangle(m0, m1[0] - m0[0], m1[1] - m0[1], fill=False, ec="#777", lw=0.9, ls="--"))
    ax.plot(*ep.goal, marker="*", ms=11, color=GOAL_COLOUR, mec="white", mew=0.5, zorder=4)
    ax.plot(t.robot_x, t.robot_y, color=ROBOT_COLOUR, lw=1.0, alpha=0.85)
    ax.plot(t.box_x, t.box_y, color=BOX_COLOUR, lw=1.6, alpha=0.85)
    r0, r1 = t.iloc[0], t.iloc[-1]
    ax.add_patch(Circle((r0.robot_x, r0.robot_y), ROBOT_R, fc="white", ec=ROBOT_COLOUR, lw=1.0, zorder=3))
    hd = math.radians(float(r0.heading_deg))
    ax.plot([r0.robot_x, r0.robot_x + 1.8 * ROBOT_R * math.cos(hd)],
            [r0.robot_y, r0.robot_y + 1.8 * ROBOT_R * math.sin(hd)], color=ROBOT_COLOUR, lw=1.3, zorder=3)
    ax.add_patch(Rectangle((r0.box_x - BOX_SIDE / 2, r0.box_y - BOX_SIDE / 2), BOX_SIDE, BOX_SIDE, fc="white",
                           ec=BOX_COLOUR, lw=1.0, zorder=3))
    ax.add_patch(Rectangle((r1.box_x - BOX_SIDE / 2, r1.box_y - BOX_SIDE / 2), BOX_SIDE, BOX_SIDE, fc=BOX_COLOUR,
                           alpha=0.6, ec=BOX_COLOUR, lw=0.8, zorder=3))
    ax.add_patch(Circle((r1.robot_x, r1.robot_y), ROBOT_R, fc=ROBOT_COLOUR, alpha=0.6, ec="none", zorder=3))
    d = t[t.decision]
    for x, y, b in zip(d.robot_x, d.robot_y, d.behaviour):
        name = BEHAVIOURS[int(b)] if 0 <= int(b) < len(BEHAVIOURS) else "unknown"
        ax.plot(x, y, "o", ms=3.2, color=BEHAVIOUR_COLOURS[name], mec="white", mew=0.3, zorder=5)
    for (x, y), labels in _decision_labels(d):
        ax.annotate(_label(labels), (x, y), xytext=(2.5, 2.5), textcoords="offset points", fontsize=5.5,
                    color="#333", zorder=6)
    ax.set_xlim(extent[0], extent[2])
    ax.set_ylim(extent[1], extent[3])
    ax.set_aspect("equal")
    ax.grid(False)
    ax.tick_params(labelsize=6, length=2)
    res = f"reached the goal, {ep.time_s:.1f} s" if ep.success and ep.time_s is not None else (
        "reached the goal" if ep.success else f"failed: {ep.failure}")
    ax.set_title(f"{label}\n{len(d)} decisions, {res}", fontsize=7.5, fontweight="normal",
                 color="#1a7f37" if ep.success else "#b42318")


def fig7_figure(rows: Sequence[tuple[str, TracedEpisode, TracedEpisode]], frozen_label: str = "frozen plan",
                grown_label: str = "grown plan", title: str = "") -> Figure:
    """``rows``: ``(environment title, frozen episode, grown episode)`` of the same start, one figure row each."""
    fig = new_figure(7.4, 3.0 * len(rows) + 0.5)
    for i, (env, frozen, grown) in enumerate(rows):
        extent = _extent([frozen, grown])
        for j, (ep, label) in enumerate(((frozen, frozen_label), (grown, grown_label))):
            ax = add_axes(fig, len(rows), 2, 2 * i + j + 1)
            _draw(ax, ep, extent, f"{env}\n{label}")
    handles = [ax.plot([], [], "o", ms=4, color=BEHAVIOUR_COLOURS[b], label=b)[0] for b in BEHAVIOURS]
    handles += [ax.plot([], [], color=ROBOT_COLOUR, label="robot")[0], ax.plot([], [], color=BOX_COLOUR, label="box")[0]]
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize=7)
    if title:
        fig.suptitle(title, fontweight="bold", fontsize=10)
    return fig


def fig7_chart(name: str, rows: Sequence[tuple[str, TracedEpisode, TracedEpisode]], caption: str,
               frozen_label: str = "frozen plan", grown_label: str = "grown plan", title: str = "") -> Chart:
    """:func:`fig7_figure` as a dashboard chart (SVG)."""
    return chart(name, fig7_figure(rows, frozen_label, grown_label, title), caption)

