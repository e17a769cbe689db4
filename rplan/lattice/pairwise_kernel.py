"""Each state's distance ``D`` to its nearest other state, compiled: rule (c)'s covering radius.

:func:`nearest_other` does :func:`rplan.lattice.cspace.distance`'s float operations on each pair, in
its order (difference, wrap, weight, ``sqrt(dd*dd + da*da)``, the three terms summed left to right;
no fast-math, so no fused or reordered operation), so each distance, and the least of them, is
numpy's to the bit, without the ``(chunk, n, 6)`` temporaries of a pairwise matrix: the full plan's
19,590 filter states took seconds per process in numpy.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, inline="always")
def _term(dd, da, angle_weight):
    da = (da - 360.0 * math.ceil((da - 180.0) / 360.0)) * angle_weight
    return math.sqrt(dd * dd + da * da)


@njit(cache=True, nogil=True)
def nearest_other(s, angle_weight):
    """``(n,)`` per row of ``s`` ``(n, 6)`` the least ``D`` to another row (inf for a lone row; NaN if
    any of its distances is NaN, as numpy's ``min``)."""
    n = s.shape[0]
    out = np.full(n, np.inf)
    for i in range(n):
        best = np.inf
        for j in range(n):
            if j == i:
                continue
            d0 = _term(s[i, 0] - s[j, 0], s[i, 1] - s[j, 1], angle_weight)
            d1 = _term(s[i, 2] - s[j, 2], s[i, 3] - s[j, 3], angle_weight)
            d2 = _term(s[i, 4] - s[j, 4], s[i, 5] - s[j, 5], angle_weight)
            d = d0 + d1 + d2
            if d < best or d != d:
                best = d
                if d != d:
                    break
        out[i] = best
    return out
