"""The Same-Goal-Check's building blocks, shared by the in-memory and the streamed back-tracking.

:func:`rplan.plan.backtrack.backtrack` (one transitions frame) and
:func:`rplan.plan.backtrack_stream.backtrack_dataset` (a dataset, goal
partition by goal partition) both use them:

* :func:`quantise` and :func:`state_ids`: states to integer keys, and keys to
  dense state ids (the hash join);
* :func:`behaviour_codes`: a behaviour column to int8 codes;
* :func:`level_loop`: the level-by-level join on dense state ids;
* :func:`leftover_codes` and :data:`LEFTOVER_REASONS`: why a transition is left over.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from rplan.lattice.world import BEHAVIOURS

# Leftover reasons (one per unmatched transition).
LEFTOVER_INVALID = "invalid state (NaN or infinite feature)"
LEFTOVER_DANGLING = "dangling: next state is no goal and no transition starts there"
LEFTOVER_UPSTREAM = "upstream leftover: next state only starts transitions that are themselves leftovers"
LEFTOVER_MAX_LEVELS = "max_levels reached"
#: Leftover reasons by code (0: matched), as :func:`leftover_codes` numbers them.
LEFTOVER_REASONS = ("", LEFTOVER_INVALID, LEFTOVER_DANGLING, LEFTOVER_UPSTREAM, LEFTOVER_MAX_LEVELS)


def quantise(states: np.ndarray, tolerance: float) -> np.ndarray:
    """Integer keys: each column rounded to a multiple of ``tolerance``.

    Angles are in (-180, 180] already; -180 is mapped to 180 so the two ends
    of the wrap quantise to the same key. Non-finite values give key
    ``INT64_MIN`` (never equal to a real key's neighbourhood but equal to each
    other; callers flag them separately).
    """
    s = np.asarray(states, dtype=float)
    q = np.rint(s * (1.0 / tolerance))
    finite = np.isfinite(q)
    all_finite = bool(finite.all())
    if not all_finite:
        q[~finite] = 0.0
    if q.size and np.abs(q).max() > 2.0**62:
        raise ValueError("state values too large for the quantisation tolerance")
    out = q.astype(np.int64)
    # -180 and 180 are the same angle: give them one key.
    lo, hi = np.int64(np.rint(-180.0 / tolerance)), np.int64(np.rint(180.0 / tolerance))
    ang = out[..., 1::2]
    ang[ang == lo] = hi
    out[..., 1::2] = ang
    if not all_finite:
        out[~finite] = np.iinfo(np.int64).min
    return out


def state_ids(*keys: np.ndarray) -> tuple[list[np.ndarray], int]:
    """Dense ids for quantised state rows, shared across several arrays.

    Each argument is an ``(n_i, 6)`` int64 key array; returns one id array per
    argument (equal rows get equal ids) and the number of distinct rows. The
    hash join is column-wise :func:`pandas.factorize`, combining the running
    id with the next column's codes (exact, no hash collisions).
    """
    sizes = [len(k) for k in keys]
    allk = np.concatenate([np.asarray(k, dtype=np.int64) for k in keys]) if keys else np.zeros((0, 6), np.int64)
    if len(allk) == 0:
        return [np.zeros(0, np.int64) for _ in keys], 0
    code, uniq = pd.factorize(allk[:, 0])
    code = code.astype(np.int64)
    n = len(uniq)
    for c in range(1, allk.shape[1]):
        cc, u = pd.factorize(allk[:, c])
        code, uu = pd.factorize(code * len(u) + cc)
        code = code.astype(np.int64)
        n = len(uu)
    out, o = [], 0
    for s in sizes:
        out.append(code[o : o + s])
        o += s
    return out, n


def behaviour_codes(col) -> np.ndarray:
    """Behaviour column (categorical / str names or int codes) -> int8 codes."""
    s = col if isinstance(col, pd.Series) else pd.Series(col)
    lut = {b: i for i, b in enumerate(BEHAVIOURS)}
    if s.dtype == object or pd.api.types.is_string_dtype(s.dtype):
        s = s.astype("category")
    if isinstance(s.dtype, pd.CategoricalDtype):
        cats = [str(c) for c in s.cat.categories]
        bad = [c for c in cats if c not in lut]
        if bad:
            raise ValueError(f"unknown behaviour name(s): {', '.join(bad[:3])}")
        codes = s.cat.codes.to_numpy()
        if np.any(codes < 0):
            raise ValueError("missing behaviour value(s)")
        return np.array([lut[c] for c in cats], dtype=np.int8)[codes] if cats else np.zeros(len(s), np.int8)
    v = s.to_numpy()
    if len(v) and (np.any(v < 0) or np.any(v >= len(BEHAVIOURS))):
        raise ValueError("behaviour codes must be in 0..2")
    return v.astype(np.int8)


def level_loop(sid: np.ndarray, nid: np.ndarray, valid: np.ndarray, is_goal: np.ndarray, n_states: int,
               max_levels: int | None) -> tuple[np.ndarray, list[int], np.ndarray, bool]:
    """The Same-Goal-Check on dense state ids: ``(level per row, level sizes, still queued, capped)``.

    Row indices are int32 when the rows allow it (half the memory of a big dataset's queue).
    """
    n = len(sid)
    level = np.zeros(n, dtype=np.int16)
    sizes: list[int] = []
    queue = np.flatnonzero(valid)  # indices still queued
    if n < 2**31:
        queue = queue.astype(np.int32)
    k = 1
    stopped_by_cap = False
    frontier = np.zeros(0, dtype=bool)  # the previous level's start states (from level 2 on)
    while True:
        m = is_goal[queue] if k == 1 else frontier[nid[queue]]
        hit = queue[m]
        if hit.size == 0:
            break
        level[hit] = k
        sizes.append(int(hit.size))
        queue = queue[~m]
        if queue.size == 0:
            break
        if max_levels is not None and k >= max_levels:
            stopped_by_cap = True
            break
        frontier = np.zeros(n_states, dtype=bool)
        frontier[sid[hit]] = True
        k += 1
    return level, sizes, queue, stopped_by_cap


def leftover_codes(sid: np.ndarray, nid: np.ndarray, valid: np.ndarray, queue: np.ndarray, stopped_by_cap: bool,
                   n_states: int) -> np.ndarray:
    """Index into :data:`LEFTOVER_REASONS` per row (0: matched)."""
    reason = np.zeros(len(sid), dtype=np.int8)
    reason[~valid] = 1
    if queue.size:
        if stopped_by_cap:
            reason[queue] = 4
        else:
            starts_any = np.zeros(n_states, dtype=bool)
            starts_any[sid[valid]] = True
            dangling = ~starts_any[nid[queue]]
            reason[queue[dangling]] = 2
            reason[queue[~dangling]] = 3
    return reason
