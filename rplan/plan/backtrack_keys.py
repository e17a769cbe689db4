"""Exact 64-bit keys for quantised 6-D states, and small sorted-table helpers.

A quantised state (:func:`rplan.plan.backtrack_levels.quantise`) is six int64s: too
wide to pack into one int64. Its three sub-space pairs (robot-box,
robot-goal, box-goal: ``(d, a)`` each) take few distinct values on a lattice
(324, 404 and 1,517 on the paper's 7 x 5 map), so :class:`StateKeys` gives
each distinct pair a dense code (a growing dictionary, exact) and packs the
three codes into 21 bits each. Equal keys mean equal quantised states and
back: no hashing, no collisions. A dictionary that outgrows 21 bits, or a
quantised value outside +-2**31, is a ``ValueError``, never a wrong key.

Codes depend on the order states are first seen, so keys are comparable
only within one :class:`StateKeys`; the back-tracking results never depend
on their values (ids are ranked by first appearance in the data).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

PAIR_BITS = 21
_HALF = np.int64(2**31)
_SENTINEL = np.iinfo(np.int64).min  # quantise()'s key for non-finite values


def sorted_lookup(table: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(index, found)`` of ``x`` in the sorted unique array ``table``."""
    idx = np.searchsorted(table, x)
    if len(table) == 0:
        return idx, np.zeros(len(x), bool)
    found = table[np.minimum(idx, len(table) - 1)] == x
    return idx, found


def _pair_keys(q: np.ndarray) -> np.ndarray:
    """``(n, 3)`` exact int64s, one per ``(d, a)`` pair of ``(n, 6)`` quantised ints (sentinel kept distinct)."""
    q = np.asarray(q, np.int64)
    bad = q == _SENTINEL
    has_bad = bool(bad.any())
    if has_bad:
        q = np.where(bad, 0, q)
    if q.size and (q.min() <= -_HALF or q.max() >= _HALF):
        raise ValueError("quantised state values beyond +-2**31: use a larger tolerance")
    v = (q + _HALF).view(np.uint64)  # 1 .. 2**32 - 1
    if has_bad:
        v[bad] = 0
    return ((v[:, 0::2] << np.uint64(32)) | v[:, 1::2]).view(np.int64)


class Dictionary:
    """Dense codes for int64 values, numbered in order of first sight (a growing, exact dictionary)."""

    def __init__(self, limit: int, what: str) -> None:
        self.limit, self.what = limit, what
        self._vals = np.zeros(0, np.int64)  # sorted values
        self._codes = np.zeros(0, np.int64)  # their codes

    def __len__(self) -> int:
        return len(self._vals)

    def codes(self, values: np.ndarray) -> np.ndarray:
        """Codes of ``values`` (int64), new values getting the next free ones."""
        local, u = pd.factorize(values)
        u = np.asarray(u, np.int64)
        idx, found = sorted_lookup(self._vals, u)
        if not found.all():
            new = u[~found]  # in order of first appearance
            n = len(self._vals)
            if n + new.size > self.limit:
                raise ValueError(f"more than {self.limit} distinct {self.what}: no exact key")
            vals = np.concatenate([self._vals, new])
            codes = np.concatenate([self._codes, np.arange(n, n + new.size, dtype=np.int64)])
            o = np.argsort(vals, kind="stable")
            self._vals, self._codes = vals[o], codes[o]
            idx, _ = sorted_lookup(self._vals, u)
        return self._codes[idx][local]


class StateKeys:
    """Exact int64 keys of quantised 6-D states (three pair dictionaries)."""

    def __init__(self) -> None:
        self._pairs = [Dictionary(2**PAIR_BITS, f"values of state pair {p}") for p in range(3)]

    def keys(self, q: np.ndarray) -> np.ndarray:
        """Keys of an ``(n, 6)`` array of quantised states."""
        pk = _pair_keys(q)
        out = np.zeros(len(pk), np.int64)
        for p, d in enumerate(self._pairs):
            out = (out << np.int64(PAIR_BITS)) | d.codes(np.ascontiguousarray(pk[:, p]))
        return out


def first_rows(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(distinct keys, index of each one's first row, rows each)`` in order of first appearance
    (hashing, O(n))."""
    codes, u = pd.factorize(keys)
    if not len(codes):
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64)
    cm = np.maximum.accumulate(codes)  # codes are numbered by first appearance: a new one is the running max + 1
    first = np.flatnonzero(np.diff(cm, prepend=-1) == 1)
    return np.asarray(u, np.int64), first, np.bincount(codes, minlength=len(u)).astype(np.int64)


def first_by_key(keys, order: np.ndarray, counts: np.ndarray | None = None):
    """Per distinct key: the position of its smallest ``order`` and its summed ``counts``.

    ``keys`` is one int64 array or a tuple of them (a composite key, first most
    significant). Returns ``(unique keys (same form), index of the first row, summed counts)``
    (counts of 1 per row when ``None``), unique keys ascending.
    """
    cols = keys if isinstance(keys, tuple) else (keys,)
    o = np.lexsort((order, *reversed(cols)))
    ks = [k[o] for k in cols]
    n = len(o)
    change = np.zeros(n, bool)
    if n:
        change[0] = True
        for k in ks:
            change[1:] |= k[1:] != k[:-1]
    start = np.flatnonzero(change)
    c = np.ones(n, np.int64) if counts is None else np.asarray(counts, np.int64)[o]
    total = np.add.reduceat(c, start) if n else np.zeros(0, np.int64)
    u = tuple(k[start] for k in ks)
    return (u if isinstance(keys, tuple) else u[0]), o[start], total
