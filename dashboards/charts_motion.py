"""The Validation section's motion chart: where each variant's ticks went, named primitive or executor correction.

The columns are :data:`rplan.physics.motion.MOTION_COLUMNS` of the run's ``metrics.parquet`` (a run
written before they existed has none: no chart).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from rplan.physics.motion import CORRECTION_KINDS, MOTION_KINDS, PRIMITIVE_KINDS
from rplan.store.catalog import METRICS

from .chart_base import Chart, reused
from .common import order_variants, suite_rank
from .svg import stacked_h
from .validation_runs import RunInfo

#: Named primitives in cool colours, corrections in warm ones, idle grey.
MOTION_COLOURS = dict(zip(PRIMITIVE_KINDS + CORRECTION_KINDS + ("idle",),
                          ("#0072B2", "#56B4E9", "#009E73", "#D55E00", "#CC79A7", "#E69F00", "#F0E442", "#882255",
                           "#bbbbbb")))


def motion_shares(run: RunInfo) -> pd.DataFrame | None:
    """Per (variant, suite): the share of all ticks spent on each motion kind; ``None`` without the columns."""
    cols = [f"ticks_{k}" for k in MOTION_KINDS]
    try:
        m = pd.read_parquet(run.dir / METRICS, columns=["variant", "suite", *cols])
    except Exception:  # noqa: BLE001 - an older run (no motion columns) or a damaged one: no chart
        return None
    g = m.groupby(["variant", "suite"], sort=False)[cols].sum()
    g = g.div(g.sum(axis=1).replace(0.0, np.nan), axis=0).fillna(0.0)
    g.columns = list(MOTION_KINDS)
    order = {v: i for i, v in enumerate(order_variants(set(g.index.get_level_values(0))))}
    return g.loc[sorted(g.index, key=lambda k: (order.get(k[0], 99), suite_rank(k[1]), k[1]))]


def motion_chart(run: RunInfo) -> Chart | None:
    """Stacked bars of the tick shares per motion kind, one bar per variant and suite (reused by content)."""
    return _motion_bars(motion_shares(run))


@reused
def _motion_bars(g: pd.DataFrame | None) -> Chart | None:
    if g is None or g.empty:
        return None
    parts = [(k + ("" if k in PRIMITIVE_KINDS or k == "idle" else " (correction)"), MOTION_COLOURS[k],
              (g[k].to_numpy() * 100).tolist()) for k in MOTION_KINDS]
    p = stacked_h([f"{s} · {v}" for v, s in g.index], parts,
                  "Where the motion went: the named behaviour or the executor's corrections",
                  "share of the episodes' ticks (%)", "", x_max=100, xt=[(x, str(x)) for x in range(0, 101, 20)])
    return Chart("motion", p.markup(), "Each bar splits a variant's ticks on a suite into the plan's named primitives "
                 "(forward, turn, push: cool colours) and the corrections the executor adds (warm colours). "
                 "Look for how much of the motion the plan does not name.")
