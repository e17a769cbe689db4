"""A goal's partitions are written with the encodings :func:`rplan.store.dataset.write_options` declares
(the cheapest to write per column), and read back as the same rows by pandas, pyarrow and duckdb."""

import duckdb
import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from rplan.lattice import search, transitions
from rplan.store import dataset


def test_partitions_are_written_as_declared_and_read_back_alike(tmp_path, small_world, small_configs):
    gi, gj = int(small_configs.goal_i.iloc[0]), int(small_configs.goal_j.iloc[0])
    sub = small_configs[(small_configs.goal_i == gi) & (small_configs.goal_j == gj)]
    paths = search.solve(small_world, sub)[0]
    tables = {"transitions": transitions.transitions_table(paths),
              "configurations": transitions.configurations_table(sub, paths, "exact"),
              "paths": transitions.path_steps_table(paths)}
    for name, tab in tables.items():
        f = dataset.write_partition(tab, tmp_path, name, gi, gj)
        opts = dataset.write_options(dataset.SCHEMAS[name])
        rg = pq.ParquetFile(f).metadata.row_group(0)
        for i in range(rg.num_columns):
            col = rg.column(i)
            c = col.path_in_schema
            assert col.compression.lower() == opts["compression"][c], c
            dictionary = c in opts["use_dictionary"]
            assert ("RLE_DICTIONARY" in col.encodings) == dictionary, (c, col.encodings)
            if c in (opts["column_encoding"] or {}):
                assert "DELTA_BINARY_PACKED" in col.encodings, (c, col.encodings)
            assert col.is_stats_set == (c in opts["write_statistics"]), c
        want = dataset.conform(tab, name).to_pandas()
        pd.testing.assert_frame_equal(pd.read_parquet(f), want)
        got = duckdb.sql(f"select * from read_parquet('{f}')").df()
        for c in want.columns:  # duckdb's own dtypes: the values compared
            assert np.array_equal(got[c].astype(str).to_numpy(), want[c].astype(str).to_numpy()), c
