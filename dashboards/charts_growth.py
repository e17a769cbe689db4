"""The grown plans of a preset beside their parents, and the learning curve per rule.

:func:`growth_context` is the preset page's hook: every plan the ``grow`` stage published for the
preset (a plan manifest with ``parent_plan_id``), its rule, size, training figures and the latest
reactive-rung validation of it and of its parent, and :func:`learning_curve_chart`: training success
per block of training episodes with its 95% interval, one line per grown plan. Artefacts are read
through :class:`rplan.store.catalog.Catalog` only.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from rplan.physics import integrity
from rplan.store.catalog import LEARNING_CURVE, Catalog, Entry

from .chart_base import VARIANT_COLOURS, Chart, add_axes, chart, new_figure, reused

#: The validation variant whose success the table shows (the plan in charge).
SHOWN_VARIANT = "reactive"
SHOWN_SUITES = ("unseen", "outside_map")


@dataclass(frozen=True)
class Success:
    """One suite's success in a run's ``summary.json``: successes of episodes, rate and 95% Wilson interval."""
    k: int
    n: int
    rate: float
    lo: float
    hi: float
    seed: int | None

    @property
    def text(self) -> str:
        return f"{100 * self.rate:.1f}% ({100 * self.lo:.1f}-{100 * self.hi:.1f}), {self.k} of {self.n}, seed {self.seed}"


def _sound(directory: Path) -> bool:
    """Whether the artefact passes the readers' one check (a damaged one is listed under the page's
    "Artefacts left out", never shown)."""
    try:
        integrity.check(directory)
    except ValueError:
        return False
    return True


def latest_success(cat: Catalog, plan_id: str) -> tuple[Entry | None, dict[str, Success]]:
    """The newest readable run of ``plan_id`` with the :data:`SHOWN_VARIANT` and its success per suite."""
    runs = sorted((e for e in cat.runs(plan_id, verify=integrity.check) if e.manifest is not None), key=lambda e: e.manifest.started or "")
    for e in reversed(runs):
        try:
            v = cat.run_summary(e.path).variants.get(SHOWN_VARIANT)
        except ValueError:
            continue
        if v is None:
            continue
        out = {}
        for s in SHOWN_SUITES:
            x = v.suites.get(s)
            if x is not None and x.success_rate is not None and x.success_ci95:
                out[s] = Success(x.successes, x.n, x.success_rate, *x.success_ci95, e.manifest.seed)
        return e, out
    return None, {}


@reused
def learning_curve_chart(curves: dict[str, pd.DataFrame]) -> Chart:
    """Training success per block (95% Wilson band), one line per grown plan."""
    fig = new_figure(6.4, 3.0)
    ax = add_axes(fig, 1, 1, 1)
    for i, (label, c) in enumerate(curves.items()):
        x = c["last"].to_numpy() + 1
        colour = VARIANT_COLOURS[i % len(VARIANT_COLOURS)]
        ax.plot(x, 100 * c["rate"], marker="o", ms=3, color=colour, label=label)
        ax.fill_between(x, 100 * c["lo"], 100 * c["hi"], color=colour, alpha=0.15, lw=0)
    ax.set_xlabel("training episodes")
    ax.set_ylabel("success per block (%)")
    ax.set_ylim(0, 100)
    ax.legend(loc="lower right")
    return chart("learning-curve", fig, "Success over the training episodes themselves, per block, with the 95% "
                                        "interval: a rule that learns rises; the frozen figures are in the table.")


def growth_context(root: Path, preset: str) -> dict | None:
    """The grown plans of ``preset`` (newest first) and their learning curves; ``None`` when it has none."""
    cat = Catalog(root)
    rows, curves = [], {}
    grown = [e for e in cat.plans() if e.manifest is not None and e.manifest.preset == preset
             and getattr(e.manifest, "parent_plan_id", None) and _sound(e.path)]
    for e in sorted(grown, key=lambda e: e.manifest.created or "", reverse=True):
        m = e.manifest
        parent = str(m.parent_plan_id)
        training = dict(getattr(m, "training", None) or {})
        label = f"{m.growth_rule} {m.plan_id[:8]}"
        if (e.path / LEARNING_CURVE).is_file():
            curves[label] = pd.read_parquet(e.path / LEARNING_CURVE)
        rows.append({"plan": m.plan_id[:12], "parent": parent[:12], "rule": getattr(m, "growth_rule", ""),
                     "filter_states": m.rows.get("filter_states"), "added": m.rows.get("added_states"),
                     "episodes": training.get("episodes"), "per_min": training.get("episodes_per_min"),
                     "grown": latest_success(cat, m.plan_id)[1], "parent_success": latest_success(cat, parent)[1],
                     "plan_id": m.plan_id, "parent_id": parent})
    if not rows:
        return None
    return {"rows": rows, "suites": SHOWN_SUITES, "charts": [learning_curve_chart(curves)] if curves else []}
