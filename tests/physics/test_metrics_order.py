"""A run's metrics rows have one order whatever order its variants came in: a build resumed after a
kill reads its plan set back from disk (keys sorted) where a clean build has them in build order, and
both must write the same bytes (:func:`rplan.physics.metrics.sort_metrics`)."""

import hashlib

import numpy as np
import pandas as pd

from pipeline import validation_steps
from rplan.physics.metrics import sort_metrics
from rplan.physics.runs import METRIC_COLUMNS
from rplan.store.catalog import METRICS, SUITES

VARIANTS = ["radius", "kmeans", "agglomerative", "dbscan"]


def _parts(rng) -> list[pd.DataFrame]:
    rows = [{**dict.fromkeys(METRIC_COLUMNS, 0), "variant": v, "config_index": int(i), "suite": "lattice", "subset": "",
             "success": bool(rng.random() < .5), "kicked": False, "failure": "", "time_s": float(rng.random())}
            for v in VARIANTS for i in range(5)]
    df = pd.DataFrame(rows).sample(frac=1.0, random_state=int(rng.integers(1000)))
    return [df.iloc[:7], df.iloc[7:13], df.iloc[13:]]


def _publish(tmp_path, name: str, plan_ids: dict, parts: list[pd.DataFrame]) -> bytes:
    staging = tmp_path / f".tmp-{name}"
    (staging / validation_steps.WORK).mkdir(parents=True)
    for i, p in enumerate(parts):
        p.to_parquet(staging / validation_steps.WORK / f"metrics-{i}.parquet")
    suites = pd.DataFrame({"config_index": range(5), **{c: 0.0 for c in ("robot_x", "robot_y", "heading_deg", "box_x",
                                                                           "box_y", "goal_x", "goal_y")}})
    suites.to_parquet(staging / SUITES)
    final = validation_steps.publish(staging, tmp_path / name, {"kind": "validation-run", "run_id": name,
                                                                 "plan_id": "p"}, plan_ids)
    return (final / METRICS).read_bytes()


def test_metrics_bytes_do_not_depend_on_the_order_of_the_variants_or_the_chunks(tmp_path):
    rng = np.random.default_rng(0)
    parts = _parts(rng)
    fresh = {v: f"id-{v}" for v in VARIANTS}  # a clean build: the build's order
    read_back = dict(sorted(fresh.items()))  # a resumed build: the plan set file's sorted keys
    a = _publish(tmp_path, "a", fresh, parts)
    b = _publish(tmp_path, "b", read_back, [p.iloc[::-1] for p in reversed(parts)])
    assert hashlib.sha256(a).hexdigest() == hashlib.sha256(b).hexdigest()
    m = pd.read_parquet(tmp_path / "a" / METRICS)
    assert list(m.variant.unique()) == sorted(VARIANTS) and m.groupby("variant").config_index.is_monotonic_increasing.all()


def test_sort_metrics_is_by_variant_name_then_config_index():
    df = pd.DataFrame({"variant": ["b", "a", "b", "a"], "config_index": [2, 9, 1, 3], "x": [1, 2, 3, 4]})
    out = sort_metrics(df)
    assert out[["variant", "config_index"]].values.tolist() == [["a", 3], ["a", 9], ["b", 1], ["b", 2]]
    assert out.index.tolist() == [0, 1, 2, 3]
