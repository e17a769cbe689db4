"""The Transitions section's charts: behaviour mix, segments, optimal cost, configuration space, A* audit."""

from __future__ import annotations

import matplotlib
import numpy as np

from rplan.lattice.world import BEHAVIOURS

from .chart_base import (
    reused,
    BEHAVIOUR_COLOURS,
    RASTER_POINTS,
    Chart,
    add_axes,
    chart,
    new_figure,
)
from .datasets import TransitionsView


@reused
def behaviour_mix(tv: TransitionsView) -> Chart:
    names = [b for b in BEHAVIOURS if b in tv.behaviour_mix] + sorted(set(tv.behaviour_mix) - set(BEHAVIOURS))
    vals = np.array([tv.behaviour_mix[n] for n in names], float) * 100
    fig = new_figure(4.6, 3.0)
    ax = add_axes(fig)
    bars = ax.bar(names, vals, color=[BEHAVIOUR_COLOURS.get(n, "#999") for n in names])
    for b_, v in zip(bars, vals):
        ax.text(b_.get_x() + b_.get_width() / 2, v, f"{v:.1f}%", ha="center", va="bottom", fontsize=8)
    ax.set_ylim(0, max(vals.max(initial=0) * 1.18, 1))
    ax.set_xlabel("behaviour of the transition (one maximal run)")
    ax.set_ylabel("share of transitions (%)")
    ax.set_title("Behaviour mix")
    return chart("behaviour-mix", fig, "Share of behaviour runs by behaviour. Turns left and right should be close "
                 "(the map is symmetric); forward runs are about half.")


@reused
def segments_chart(tv: TransitionsView) -> Chart:
    s = tv.segments
    fig = new_figure(4.8, 3.0)
    ax = add_axes(fig)
    ax.bar(s.index.to_numpy(), s.to_numpy(), color="#56B4E9", width=0.85)
    mean = float((s.index.to_numpy() * s.to_numpy()).sum() / max(s.sum(), 1))
    ax.axvline(mean, color="#333", lw=1, ls="--", label=f"mean {mean:.2f}")
    ax.legend()
    ax.set_xlabel("segments per optimal path (behaviour runs)")
    ax.set_ylabel("configurations (count)")
    ax.set_title("Segments per optimal path")
    return chart("segments", fig, "How many behaviour runs an optimal plan needs; the right tail bounds how many "
                 "SBM levels back-tracking can find.")


@reused
def cost_chart(tv: TransitionsView) -> Chart:
    counts, edges = tv.cost_hist
    fig = new_figure(4.8, 3.0)
    ax = add_axes(fig)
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


@reused
def cspace_chart(tv: TransitionsView) -> Chart:
    fig = new_figure(12.0, 3.6)
    titles = {"rb": "(a) robot–box: d_rb against a_rb", "rg": "(b) robot–goal: d_rg against a_rg",
              "bg": "(c) box–goal: d_bg against a_bg"}
    axes = [add_axes(fig, 1, 3, i + 1) for i in range(3)]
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


@reused
def audit_chart(tv: TransitionsView) -> Chart | None:
    e = tv.audit_excess
    if e is None or len(e) == 0:
        return None
    pct = np.clip(np.asarray(e, float), 0, None) * 100
    fig = new_figure(4.8, 3.0)
    ax = add_axes(fig)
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
