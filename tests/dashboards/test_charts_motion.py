"""The motion chart: tick shares per motion kind from a run's metrics, none for a run without the columns."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pandas as pd

from dashboards.charts_motion import motion_chart, motion_shares
from rplan.physics.motion import MOTION_COLUMNS, MOTION_KINDS
from rplan.store.catalog import METRICS


def _run(tmp_path, with_motion: bool):
    rng = np.random.default_rng(0)
    m = pd.DataFrame({"variant": ["reactive"] * 4 + ["behaviour_faithful"] * 4, "suite": ["unseen", "outside_map"] * 4})
    if with_motion:
        for c in MOTION_COLUMNS:
            m[c] = rng.uniform(0, 50, len(m))
        m["ticks_heading"] = np.where(m.variant == "reactive", m.ticks_heading, 0.0)
    m.to_parquet(tmp_path / METRICS)
    return SimpleNamespace(dir=tmp_path)


def test_motion_shares_add_up_per_variant_and_suite(tmp_path):
    g = motion_shares(_run(tmp_path, True))
    assert list(g.columns) == list(MOTION_KINDS) and len(g) == 4
    assert np.allclose(g.sum(axis=1), 1.0)
    assert (g.loc["behaviour_faithful", "heading"] == 0).all() and (g.loc["reactive", "heading"] > 0).all()
    c = motion_chart(_run(tmp_path, True))
    assert c.name == "motion" and "<svg" in c.svg and "heading (correction)" in c.svg


def test_a_run_without_motion_columns_has_no_motion_chart(tmp_path):
    assert motion_chart(_run(tmp_path, False)) is None
