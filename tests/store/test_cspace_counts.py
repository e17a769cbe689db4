"""cspace_stats.cspace_counts groups like a plain pandas groupby, whatever the spread of the values."""

import numpy as np
import pandas as pd
import pytest

from rplan.store import cspace_stats


def _columns(rng, n, wide):
    cols = {}
    for dc, ac in cspace_stats.PAIRS.values():
        if wide:  # too many distinct states for the 16-bit key
            cols[dc], cols[ac] = rng.uniform(0, 300, n), rng.uniform(-180, 180, n)
        else:
            cols[dc] = rng.choice([0.0, 20.0, 28.2842712475, 1e5, 123.4564999], n)
            cols[ac] = rng.choice([0.0, -0.0001, 45.0, -135.0, 180.0, 26.565051177, -179.9996], n)
    return cols


@pytest.mark.parametrize("n, wide", [(0, False), (1, False), (5000, False), (20000, True)])
def test_counts_are_a_groupby_of_the_rounded_states(n, wide):
    rng = np.random.default_rng(n)
    codes = rng.integers(0, 3, n).astype(np.int8)
    cols = _columns(rng, n, wide)
    got = cspace_stats.cspace_counts(codes, cols)
    assert list(got.columns) == ["a", "d", "b", "n", "pair"]
    for key, (dc, ac) in cspace_stats.PAIRS.items():
        df = pd.DataFrame({"a": cols[ac].round(3), "d": cols[dc].round(3), "b": codes})
        want = df.groupby(["a", "d", "b"], sort=True).size().reset_index(name="n")
        mine = got[got.pair == key].drop(columns="pair").reset_index(drop=True)
        pd.testing.assert_frame_equal(mine, want, check_exact=True, check_dtype=False)
    assert got.n.sum() == 3 * n


@pytest.mark.parametrize("n, wide", [(0, False), (1, False), (5000, False), (20000, True)])
def test_counts_of_states_are_those_of_their_rows(n, wide):
    """Counting per distinct (state, behaviour) and weighting gives the counts of the rows, to the row."""
    rng = np.random.default_rng(n + 1)
    n_states = max(1, n // 4)
    state_cols = _columns(rng, n_states, wide)
    states = rng.integers(0, n_states, n)
    codes = rng.integers(0, 3, n).astype(np.int8)
    rows = {c: col[states] for c, col in state_cols.items()}
    pd.testing.assert_frame_equal(cspace_stats.cspace_counts_of_states(codes, states, state_cols),
                                  cspace_stats.cspace_counts(codes, rows), check_exact=True)
