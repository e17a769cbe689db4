"""The manifest's summary taken from the jobs' results is the one summarise reads back from the files,
to the bit, whatever order the goals ran in and however many digits their partition paths have."""

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from pipeline.build_steps import results_summary
from rplan.lattice.world import BEHAVIOURS
from rplan.store import dataset


def test_results_summary_is_summarise_of_the_files(tmp_path):
    rng = np.random.default_rng(0)
    goals = [(12, 3), (2, 11), (1, 0), (10, 1), (2, 2), (0, 10), (0, 9)]
    results = []
    for gi, gj in goals:  # not in path order, as the jobs may finish
        n = int(rng.integers(1, 40))
        cf = pa.table({"status": pa.array(rng.choice(["solved", "no_solution"], n).tolist()),
                       "cost": rng.uniform(0, 1e4, n) / 3.0, "steps": pa.array(rng.integers(0, 99, n), pa.int32()),
                       "segments": pa.array(rng.integers(0, 9, n), pa.int32())})
        p = dataset.partition_path(tmp_path, "configurations", gi, gj)
        p.parent.mkdir(parents=True)
        pq.write_table(cf, p)
        codes = rng.integers(0, 3, int(rng.integers(1, 60))).astype(np.int8)
        t = dataset.partition_path(tmp_path, "transitions", gi, gj)
        t.parent.mkdir(parents=True)
        pq.write_table(pa.table({"behaviour": pa.DictionaryArray.from_arrays(pa.array(codes), pa.array(list(BEHAVIOURS)))}), t)
        rel = dataset.partition_path("", "configurations", gi, gj).as_posix()
        results.append({"summary": [(rel, cf)], "behaviour_counts": np.bincount(codes, minlength=3).tolist()})
    assert results_summary(tmp_path, results) == dataset.summarise(tmp_path)
