"""Matplotlib charts rendered to inline SVG strings, one module per page section.

:mod:`dashboards.chart_base` holds what they share (:class:`Chart`, colours, the
deterministic SVG output); :mod:`dashboards.charts_plan`,
:mod:`dashboards.charts_transitions`, :mod:`dashboards.charts_validation` and
:mod:`dashboards.charts_episodes` the figures of each section. This module is the
one name :mod:`dashboards.html` calls them by.
"""

from __future__ import annotations

from .chart_base import BEHAVIOUR_COLOURS, Chart, chart
from .charts_episodes import episodes_chart
from .charts_plan import bm_tree, comparison_chart, table1_chart
from .charts_transitions import (
    audit_chart,
    behaviour_mix,
    cost_chart,
    cspace_chart,
    segments_chart,
)
from .charts_validation import (
    failures_chart,
    heatmap_chart,
    history_chart,
    provenance_chart,
    success_chart,
    time_chart,
)

__all__ = ["BEHAVIOUR_COLOURS", "Chart", "audit_chart", "behaviour_mix", "bm_tree", "chart", "comparison_chart",
           "cost_chart", "cspace_chart", "episodes_chart", "failures_chart", "heatmap_chart", "history_chart",
           "provenance_chart", "segments_chart", "success_chart", "table1_chart", "time_chart"]
