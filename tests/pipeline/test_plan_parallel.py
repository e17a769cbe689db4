"""The plan stage's variants on a process pool give exactly the plans and comparison table of the serial run.

:func:`rplan.plan.build.build_variants` takes a ``map``; :mod:`pipeline.plan_pool` gives one on spawned
processes (this one takes part). On the session's tiny dataset both runs must agree to the plan id and
the last float of the comparison table, and log the same lines in the same order.
"""

import json
import math
import os
from dataclasses import replace

import pandas as pd
import pytest

from pipeline import plan_pool
from pipeline import plan_steps as ps
from pipeline.spec import load_spec
from rplan.plan import backtrack_stream, consolidation
from rplan.plan import build as pbuild
from rplan.plan.plan_params import BacktrackParams, ConsolidationParams
from rplan.store.set_files import DEFAULT_VARIANT


@pytest.fixture(scope="module")
def tiny_inputs(tiny_data):
    """build_variants' arguments for the tiny build's dataset, as :func:`build_plan_set` makes them."""
    spec = load_spec("tiny")
    (ds,) = [p for p in (tiny_data / "transitions").iterdir() if not p.name.startswith(".")]
    world = spec.world.build()
    bt = backtrack_stream.backtrack_dataset(ds, BacktrackParams(**spec.plan.backtrack))
    base = ConsolidationParams(**{"angle_weight": spec.angle_weight, **spec.plan.consolidation})
    set_id = ps.plan_set_id(spec, ds.name)
    return {"backtracked": bt, "variants": pbuild.variant_params(base, spec.plan.variants, DEFAULT_VARIANT),
            "default": DEFAULT_VARIANT, "cmp": ps._comparison(spec, world),
            "provenance": ps.plan_provenance(spec, ds.name, set_id), "angle_weight": spec.angle_weight,
            "interior": bt.interior_states(world), "set_id": set_id}


def _run(inputs: dict, map_fn):
    logs: list[str] = []
    kw = {k: v for k, v in inputs.items() if k != "set_id"}
    plans, table, seconds = pbuild.build_variants(**kw, log=logs.append, map_fn=map_fn)
    return {n: p.plan_id for n, p in plans.items()}, table, seconds, logs


def test_the_pool_gives_the_serial_plans_table_and_log(tiny_inputs, tiny_data):
    ids, table, seconds, logs = _run(tiny_inputs, map)
    with plan_pool.variant_pool(2) as pool:
        pids, ptable, pseconds, plogs = _run(tiny_inputs, pool.map)
    assert list(ids) == list(tiny_inputs["variants"]) == list(seconds) == list(pseconds)
    assert pids == ids
    pd.testing.assert_frame_equal(ptable, table, check_exact=True)
    assert plogs == logs and [s.split(":")[0] for s in logs] == [f"variant {n}" for n in ids]
    # and the session build (the stage as wired, on min(runner.workers, cores) processes) made the same set
    recorded = json.loads((tiny_data / "plans" / "sets" / f"{tiny_inputs['set_id']}.json").read_text())
    assert recorded["variants"] == ids
    pd.testing.assert_frame_equal(pd.DataFrame(recorded["comparison"])[list(table.columns)], table, check_exact=True,
                                  check_dtype=False)


def test_kmeans_takes_the_leader_cluster_counts(tiny_inputs):
    """No leader consolidation for KMeans' counts: consolidate's default is the same leader clustering."""
    before, interior = tiny_inputs["backtracked"].dbms(), tiny_inputs["interior"]
    prm = tiny_inputs["variants"]["kmeans"]
    leader = consolidation.consolidate(before, replace(prm, method="leader"))
    counts = {(int(r.sbm), int(r.behaviour_code)): int(r.clusters) for r in leader.group_seconds.itertuples(index=False)}
    explicit = consolidation.consolidate(before, prm, n_clusters=counts, interior=interior)
    v = pbuild.consolidate_variant(before, "kmeans", prm, interior)
    pd.testing.assert_frame_equal(v.consolidated.group_seconds.drop(columns="seconds"),
                                  leader.group_seconds.drop(columns="seconds"))
    pd.testing.assert_frame_equal(v.consolidated.dbms, explicit.dbms)
    pd.testing.assert_frame_equal(v.consolidated.prototypes, explicit.prototypes)


def test_the_pool_map_keeps_order_and_raises_a_units_error():
    items = list(range(-5, 6))
    with plan_pool.variant_pool(2) as pool:
        assert pool.submit(divmod, 7, 2).result() == (3, 1)
        assert pool.map(abs, items) == [abs(x) for x in items]
        assert pool.map(abs, [-3]) == [3] and pool.map(abs, []) == []  # one unit: here
        with pytest.raises(ValueError, match="math domain"):
            pool.map(math.sqrt, [4.0, -1.0, 9.0, 16.0])
        assert pool.map(abs, [-1, -2]) == [1, 2]  # still usable


def test_one_worker_runs_here():
    with plan_pool.variant_pool(1) as pool:
        assert pool.map(abs, [-1, 2]) == [1, 2]
        assert pool.submit(os.getpid).result() == os.getpid()
        with pytest.raises(ValueError):
            pool.submit(math.sqrt, -1.0).result()
    spec = load_spec("tiny")
    assert plan_pool.plan_workers(spec) == max(1, min(spec.runner.workers, os.cpu_count() or 1))
    assert plan_pool.plan_workers(spec.model_copy(update={"runner": spec.runner.model_copy(update={"workers": 1})})) == 1
