"""Which member states a merged DBM's filter keeps: medoid-then-farthest-point order (``maximin``)
or Hart's condensed nearest neighbour against the unmerged plan (``condensed``)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from rplan.lattice import cspace
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.nearest import FilterIndex
from rplan.plan.backtrack_levels import quantise, state_ids
from rplan.plan.clustering import dense_d

_MEDOID_MAX = 4096  # medoid / diameter computed exactly up to this many members


def prototype_order(x: np.ndarray, w: np.ndarray, cap: int | None, angle_weight: float) -> tuple[np.ndarray, float, float]:
    """Medoid-first, then farthest-point order; returns (indices, radius, diameter)."""
    n = len(x)
    if n == 1:
        return np.zeros(1, np.int64), 0.0, 0.0
    dm = None
    if n <= _MEDOID_MAX:
        dm = dense_d(x, angle_weight)
        medoid = int(np.argmin((dm * w[None, :]).sum(axis=1)))
        diameter = float(dm.max())
    else:  # approximate medoid on the top-support members; diameter lower bound via farthest points
        samp = np.sort(np.lexsort((np.arange(n), -w))[:_MEDOID_MAX])
        dm = dense_d(x[samp], angle_weight)
        medoid = int(samp[np.argmin((dm * w[samp][None, :]).sum(axis=1))])
        dm = None
        diameter = float("nan")
    dmed = dm[medoid].copy() if dm is not None else cspace.distance(x, x[medoid], angle_weight)
    radius = float(dmed.max())
    if np.isnan(diameter):
        far = int(np.argmax(dmed))
        diameter = float(cspace.distance(x, x[far], angle_weight).max())  # lower bound, >= radius
    k = n if cap is None else min(cap, n)
    chosen = [medoid]
    mind = dmed.copy()
    mind[medoid] = -1.0
    for _ in range(k - 1):
        # farthest from the chosen set; ties -> larger support, then lower index
        cand = np.flatnonzero(mind >= mind.max() - 1e-12)
        j = int(cand[np.lexsort((cand, -w[cand]))[0]])
        chosen.append(j)
        dj = dm[j] if dm is not None else cspace.distance(x, x[j], angle_weight)
        mind = np.minimum(mind, dj)
        mind[np.asarray(chosen)] = -1.0
    return np.asarray(chosen, np.int64), radius, diameter


def reference_rows(rows: pd.DataFrame) -> np.ndarray:
    """Per distinct state among candidate filter rows, the row the
    unconsolidated plan decides with there: the identical state with the
    lowest ``(sbm, source_dbm)`` (lower SBM first, as the policy's tie-break).
    Returns those row positions (one per distinct quantised state)."""
    x = rows[list(STATE_COLUMNS)].to_numpy(float)
    (key,), _ = state_ids(quantise(x, 1e-6))
    order = np.lexsort((rows.source_dbm.to_numpy(), rows.sbm.to_numpy(), key))
    ks = key[order]
    first = np.ones(len(ks), bool)
    first[1:] = ks[1:] != ks[:-1]
    return order[first]


def condense(protos: pd.DataFrame, merged: pd.DataFrame, cap: int | None, angle_weight: float,
             max_rounds: int = 200) -> tuple[np.ndarray, dict]:
    """Condensed prototype selection (see :class:`~rplan.plan.plan_params.ConsolidationParams`).

    ``protos`` holds every candidate filter state of every merged DBM
    (``sbm, dbm, _rank`` with the medoid at rank 0, ``source_dbm``); returns
    the boolean mask of kept rows and ``{"rounds", "disagreements"}``
    (distinct states where the result still decides a different SBM or
    behaviour than the unconsolidated plan: only where a filter hit ``cap``).
    """
    if len(protos) == 0:
        return np.zeros(0, bool), {"rounds": 0, "disagreements": 0}
    mkey = pd.Series(np.arange(len(merged)), index=pd.MultiIndex.from_arrays([merged.sbm.to_numpy(np.int64), merged.dbm.to_numpy(np.int64)]))
    p_m = mkey.reindex(pd.MultiIndex.from_arrays([protos.sbm.to_numpy(np.int64), protos.dbm.to_numpy(np.int64)])).to_numpy(np.int64)
    m_sbm = merged.sbm.to_numpy(np.int64)
    m_beh = merged.behaviour_code.to_numpy(np.int64)
    m_rank = np.arange(len(merged))  # merged is sorted by (sbm, dbm)
    x = protos[list(STATE_COLUMNS)].to_numpy(float)
    target = reference_rows(protos)
    want_sbm, want_beh = m_sbm[p_m[target]], m_beh[p_m[target]]
    keep = protos["_rank"].to_numpy() == 0
    count = np.bincount(p_m[keep], minlength=len(merged))
    limit = np.iinfo(np.int64).max if cap is None else cap
    rounds = 0
    bad = np.zeros(0, np.int64)
    while rounds < max_rounds:
        rounds += 1
        kept = np.flatnonzero(keep)
        idx = FilterIndex(x[kept], m_rank[p_m[kept]], p_m[kept], angle_weight, dedupe=True)
        b, d, _, _ = idx.query(x[target])
        got = p_m[kept[b]]
        bad = np.flatnonzero((m_sbm[got] != want_sbm) | (m_beh[got] != want_beh))
        if bad.size == 0:
            break
        # add the farthest wrongly decided states of each filter that still has
        # room: one per filter, or a quarter of its wrong states when many
        sel = ~keep[target[bad]]
        cand = target[bad][sel]
        dist = d[bad][sel]
        fil = p_m[cand]
        order = np.lexsort((cand, -dist, fil))
        cand, fil = cand[order], fil[order]
        start = np.searchsorted(fil, fil, side="left")
        pos = np.arange(len(fil)) - start  # rank within its filter, farthest first
        nwrong = np.bincount(fil, minlength=len(merged))
        quota = np.minimum(np.maximum(1, nwrong // 4), limit - count)
        add = cand[pos < quota[fil]]
        if add.size == 0:
            break
        keep[add] = True
        count += np.bincount(p_m[add], minlength=len(merged))
    return keep, {"rounds": rounds, "disagreements": int(bad.size)}
