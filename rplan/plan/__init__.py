"""The plan layer: back-tracking, consolidation, the BM-tree model and its storage, policies, closed loops.

Modules: :mod:`~rplan.plan.backtrack` (the paper's Fig. 5), :mod:`~rplan.plan.consolidation`
(the similarity filter and scikit-learn variants), :mod:`~rplan.plan.model` (:class:`Plan`, Table 1),
:mod:`~rplan.plan.io` (``plan.json`` / ``filters.parquet``), :mod:`~rplan.plan.build` (assembling a
plan and its variants), :mod:`~rplan.plan.policy` (nearest-filter selection, eq. 2, from
:mod:`~rplan.plan.filter_policy`, and the BM-tree context policy) and
:mod:`~rplan.plan.closedloop` (lattice closed loops). The names below are the plan's public API.
"""

from rplan.plan.build import build_plan, make_plan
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
