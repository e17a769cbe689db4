"""The tuning records (bench/tuning.py): one row per execution parameter, seeds for tuning apart."""

from dataclasses import fields

from bench.tuning import TUNING_SEEDS, tuning_table

from rplan.physics.params import ExecutionParams
from rplan.plan.model import PlanExecution


def test_tuning_table_covers_every_execution_parameter_and_seeds_are_for_tuning_only():
    rows = tuning_table()
    assert [r["parameter"] for r in rows] == [f.name for f in fields(ExecutionParams)] + [
        f"plan.execution.{f.name}" for f in fields(PlanExecution)]
    assert all(r["how"] and r["seeds"] for r in rows)
    assert TUNING_SEEDS == range(0, 1000)  # reported figures use suite seeds 1000 and above
