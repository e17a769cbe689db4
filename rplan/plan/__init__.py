"""The plan layer: back-tracking, consolidation, the BM-tree model and its storage, policies, closed loops.

Modules: :mod:`~rplan.plan.backtrack` (the paper's Fig. 5), :mod:`~rplan.plan.consolidation`
(the similarity filter and scikit-learn variants), :mod:`~rplan.plan.model` (:class:`Plan`, Table 1),
:mod:`~rplan.plan.io` (``plan.json`` / ``filters.parquet``), :mod:`~rplan.plan.build` (assembling a
plan and its variants), :mod:`~rplan.plan.filter_policy` (nearest-filter selection, eq. 2),
:mod:`~rplan.plan.context_policy` (the BM-tree context policy) and
:mod:`~rplan.plan.closedloop` (lattice closed loops); their parameter dataclasses are in
:mod:`~rplan.plan.plan_params`. The names below are the plan's public API.

``build_plan`` and ``make_plan`` load :mod:`rplan.plan.build` (and so scikit-learn, ~1 s) on first
use: reading and showing a plan does not need it.
"""

import importlib

from rplan.plan.io import (
           FILTERS_FILE,
           INLINE_LIMIT,
           PLAN_FILE,
           load_plan,
           plan_document,
           save_plan,
)
from rplan.plan.model import PAPER_TABLE1, Plan, frame_markdown, jsonable, table1

__all__ = ["FILTERS_FILE", "INLINE_LIMIT", "PAPER_TABLE1", "PLAN_FILE", "Plan", "build_plan", "frame_markdown",
           "jsonable", "load_plan", "make_plan", "plan_document", "save_plan", "table1"]

_BUILD_NAMES = ("build_plan", "make_plan")


def __getattr__(name: str):
    """``rplan.plan.build_plan`` / ``make_plan``, imported from :mod:`rplan.plan.build` when first asked for."""
    if name in _BUILD_NAMES:
        return getattr(importlib.import_module("rplan.plan.build"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
