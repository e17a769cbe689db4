"""The dataset's configuration-space summary: per sub-space (robot-box, robot-goal, box-goal) and distinct
start state, how many transitions start there and their most frequent behaviour.

Counted per goal partition where the transitions are extracted (:func:`cspace_counts`), summed over
partitions (:func:`merge_cspace_counts`) and written as ``cspace_summary.parquet``
(:data:`CSPACE_SUMMARY`), which :func:`check_cspace_summary` holds to the dataset's transitions.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from rplan.lattice.world import BEHAVIOURS
from rplan.store import artefact

#: Per sub-space and distinct start state, the transitions there and their main behaviour (small; the dashboard's chart).
CSPACE_SUMMARY = "cspace_summary.parquet"
#: The three 2-D sub-spaces of the 6-D state: (distance column, angle column).
PAIRS = {"rb": ("d_rb", "a_rb"), "rg": ("d_rg", "a_rg"), "bg": ("d_bg", "a_bg")}
CSPACE_COLUMNS = ("pair", "a", "d", "behaviour", "count", "share")
_STR = pd.Series(list(PAIRS)).dtype  # what pandas makes of a column of str: cspace_counts' pair


def check_cspace_summary(p: Path, transitions: int) -> None:
    """A configuration-space summary counts each transition once per sub-space: its ``count`` column
    sums to the dataset's transitions in every one (what a forged, re-sealed summary cannot keep)."""
    try:
        sums = pq.read_table(p, columns=["pair", "count"]).to_pandas().groupby("pair")["count"].sum()
    except Exception as e:  # noqa: BLE001 - any parse failure is a corrupt file
        raise ValueError(f"{p}: corrupt Parquet file ({type(e).__name__})") from None
    for pair in PAIRS:
        n = int(sums.get(pair, 0))
        if n != transitions:
            raise ValueError(f"{p}: counts {n:,} transitions in sub-space {pair}, the dataset has {transitions:,}")


def _dense_rank(x: np.ndarray) -> np.ndarray:
    """Each value's rank among the distinct values of ``x`` (hashing ``x``; only the distinct values are sorted)."""
    codes, uniq = pd.factorize(x, sort=False)
    rank = np.empty(len(uniq), np.int64)
    rank[np.argsort(uniq)] = np.arange(len(uniq))
    return rank[codes]


def _pair_counts(a: np.ndarray, d: np.ndarray, b: np.ndarray,
                 weights: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Of rows ``(a, d, b)`` (multiples of 1e-3): each group's first row and row count (the sum of
    ``weights`` when given: rows that stand for that many), groups in (a, d, b) order."""
    # one int64 key ordered as (a, d): rint(1000 x) is exact; then its dense rank (few distinct states),
    # so that the key with b mostly fits 16 bits and sorts by radix
    ai, di = np.rint(a * 1000).astype(np.int64), np.rint(d * 1000).astype(np.int64)
    k = _dense_rank((ai - ai.min(initial=0)) * (di.max(initial=0) - di.min(initial=0) + 1) + di - di.min(initial=0))
    k = k * 4 + b
    if len(k) and k.max() < 1 << 16:
        k = k.astype(np.uint16)
    order = np.argsort(k, kind="stable")  # a group's first row comes first
    sk = k[order]
    new = np.ones(len(order), bool)
    new[1:] = sk[1:] != sk[:-1]
    starts = np.flatnonzero(new)
    if weights is not None:
        return order[new], np.add.reduceat(np.asarray(weights, np.int64)[order], starts) if len(starts) else starts
    return order[new], np.diff(np.append(starts, len(order))).astype(np.int64)


def cspace_counts(behaviour_codes: np.ndarray, columns, weights: np.ndarray | None = None) -> pd.DataFrame:
    """Per sub-space, transitions per (start state rounded to 1e-3, behaviour code): columns
    ``pair, a, d, b, n``. Counts add up over partitions (:func:`merge_cspace_counts`), so each goal's
    share is computed where it is extracted and the summary never needs the whole table. With
    ``weights``, each row stands for that many transitions (:func:`cspace_counts_of_states`)."""
    b = np.asarray(behaviour_codes, np.int8)
    parts = []
    for dc, ac in PAIRS.values():
        a, d = np.asarray(columns[ac], float).round(3), np.asarray(columns[dc], float).round(3)
        first, n = _pair_counts(a, d, b, weights)
        parts.append((a[first], d[first], b[first], n))
    a, d, b, n = (np.concatenate(c) for c in zip(*parts))
    pair = pd.Series(np.repeat(np.array(list(PAIRS), dtype=object), [len(p[3]) for p in parts]), dtype=_STR)
    return pd.DataFrame({"a": a, "d": d, "b": b, "n": n, "pair": pair})


def cspace_counts_of_states(behaviour_codes: np.ndarray, states: np.ndarray, state_columns: dict) -> pd.DataFrame:
    """:func:`cspace_counts` of transitions given by their start state (an index into the arrays of
    ``state_columns``, the features of every state) and behaviour: counted per distinct (state,
    behaviour) first, so the rounding and grouping run on those rather than on every transition."""
    b = np.asarray(behaviour_codes, np.int64)
    n_b = len(BEHAVIOURS)
    per = np.bincount(np.asarray(states, np.int64) * n_b + b)
    key = np.flatnonzero(per)
    s = key // n_b
    return cspace_counts(key % n_b, {c: np.asarray(col)[s] for c, col in state_columns.items()}, per[key])


def merge_cspace_counts(counts: list[pd.DataFrame]) -> pd.DataFrame:
    """Sum the :func:`cspace_counts` of several partitions."""
    df = pd.concat(counts, ignore_index=True)
    return df.groupby(["pair", "a", "d", "b"], sort=True)["n"].sum().reset_index()


def summary_from_counts(counts: pd.DataFrame) -> pd.DataFrame:
    """The :func:`cspace_summary` of summed :func:`cspace_counts`."""
    parts = []
    for key in PAIRS:
        g = counts[counts.pair == key][["a", "d", "b", "n"]].sort_values(["a", "d", "b"], kind="stable")
        g = g.reset_index(drop=True)
        tot = g.groupby(["a", "d"], sort=True)["n"].transform("sum")
        g = g.assign(count=tot, share=g["n"] / tot)
        g = (g.sort_values(["a", "d", "n", "b"], ascending=[True, True, False, True], kind="stable")
             .drop_duplicates(["a", "d"]))
        parts.append(pd.DataFrame({"pair": key, "a": g.a, "d": g.d,
                                   "behaviour": np.asarray(BEHAVIOURS, dtype=object)[g.b.to_numpy()],
                                   "count": g["count"].astype(np.int64), "share": g["share"].astype(float)}))
    return pd.concat(parts, ignore_index=True)[list(CSPACE_COLUMNS)]


def cspace_summary(tr: pd.DataFrame) -> pd.DataFrame:
    """One row per (sub-space, distinct start state rounded to 1e-3): how many transitions start
    there (``count``), their most frequent behaviour and its ``share`` (columns :data:`CSPACE_COLUMNS`)."""
    codes = pd.Categorical(tr["behaviour"].astype(str), categories=list(BEHAVIOURS)).codes
    return summary_from_counts(cspace_counts(codes, tr))


def write_cspace_counts(counts: pd.DataFrame, out: str | Path) -> Path:
    """Write :func:`summary_from_counts` of ``counts`` to ``out`` (atomically)."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with artefact.atomic_file(out) as tmp:
        pq.write_table(pa.Table.from_pandas(summary_from_counts(counts), preserve_index=False), tmp)
    return out
