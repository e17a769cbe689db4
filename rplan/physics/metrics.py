"""Summaries of validation metrics: success with its 95% Wilson interval, times, decisions."""

from __future__ import annotations

import math
from statistics import NormalDist
from typing import Any, Sequence

import numpy as np
import pandas as pd

from rplan.physics.decisions import PROVENANCES
from rplan.physics.motion import CORRECTION_KINDS, MOTION_KINDS

#: The two-sided normal quantile ``scipy.special.ndtri(0.5 + 0.5 * c)`` of the confidences the project uses,
#: to the last bit (tests/physics/test_suites.py checks them against scipy): a dataset-only build, which
#: summarises its A* audit, then never imports scipy (about a second of start-up). Any other confidence
#: takes the standard library's quantile (``statistics.NormalDist``), a few ulps from scipy's.
NORMAL_QUANTILES = {0.95: 1.959963984540054, 0.99: 2.5758293035489004}


def _quantile(confidence: float) -> float:
    z = NORMAL_QUANTILES.get(confidence)
    if z is None:
        z = NormalDist().inv_cdf(0.5 + 0.5 * confidence)
    return z


def wilson_interval(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion; ``(0, 1)`` when ``n == 0``.

    The formula of ``scipy.stats.binomtest(k, n).proportion_ci(method="wilson")`` (Newcombe 1998), written out in
    the same operations so the bounds are the same floats (tests/physics/test_suites.py compares them)."""
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"wilson_interval: need 0 <= successes <= n, got {successes}, {n}")
    if n == 0:
        return (0.0, 1.0)
    if not 0 < confidence < 1:
        raise ValueError(f"wilson_interval: need 0 < confidence < 1, got {confidence}")
    k, n = int(successes), int(n)
    z = _quantile(confidence)
    p = k / n
    denom = 2 * (n + z ** 2)
    center = (2 * n * p + z ** 2) / denom
    delta = z / denom * math.sqrt(4 * n * p * (1 - p) + z ** 2)
    lo = 0.0 if k == 0 else center - delta
    hi = 1.0 if k == n else center + delta
    return (float(lo), float(hi))


def provenance_shares(m: pd.DataFrame) -> dict[str, Any]:
    """Decisions of the episodes of ``m``: total, and the share of each provenance (``prov_<p>`` columns)."""
    cols = [f"prov_{p}" for p in PROVENANCES if f"prov_{p}" in m]
    if "decisions" not in m or not cols:
        return {}
    total = int(m["decisions"].sum())
    counts = {c[5:]: int(m[c].sum()) for c in cols}
    return {"decisions": total, "decisions_per_episode_median": float(m["decisions"].median()) if len(m) else None,
            "provenance_counts": counts,
            "provenance_shares": {p: (k / total if total else None) for p, k in counts.items()},
            "plan_decision_share": (counts.get("plan", 0) / total) if total else None}


def motion_shares(m: pd.DataFrame) -> dict[str, Any]:
    """Where the motion of the episodes of ``m`` went (``ticks_<kind>``, ``dist_<kind>``, ``beh_<kind>``
    columns of :mod:`rplan.physics.motion`): each kind's share of all ticks and of the robot's path,
    its mean ticks per episode, and for each correction the share of forward behaviours that contained it."""
    if not all(f"ticks_{k}" in m for k in MOTION_KINDS) or not len(m):
        return {}
    ticks = {k: float(m[f"ticks_{k}"].sum()) for k in MOTION_KINDS}
    dist = {k: float(m[f"dist_{k}"].sum()) for k in MOTION_KINDS}
    tt, dd, fw = sum(ticks.values()), sum(dist.values()), int(m["forwards"].sum())
    return {"tick_shares": {k: (v / tt if tt else None) for k, v in ticks.items()},
            "dist_shares": {k: (v / dd if dd else None) for k, v in dist.items()},
            "ticks_per_episode": {k: v / len(m) for k, v in ticks.items()},
            "forwards": fw,
            "forwards_with": {k: (int(m[f"beh_{k}"].sum()) / fw if fw else None) for k in CORRECTION_KINDS}}


def _nan_to_none(x: float) -> float | None:
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)


def _summary(m: pd.DataFrame) -> dict[str, Any]:
    ok = m["success"].to_numpy(dtype=bool)  # an object column would turn ~ into integer negation
    n = int(len(m))
    k = int(ok.sum())
    lo, hi = wilson_interval(k, n)
    t = m["time_s"].to_numpy(dtype=float)[ok]
    fails = m["failure"][~ok].value_counts()
    return {
        "n": n,
        "successes": k,
        "success_rate": (k / n) if n else None,
        "success_ci95": [lo, hi],
        "time_median_s": _nan_to_none(float(np.median(t))) if len(t) else None,
        "time_p95_s": _nan_to_none(float(np.percentile(t, 95))) if len(t) else None,
        "robot_path_median_px": float(m["robot_path_px"].median()) if n else None,
        "box_path_median_px": float(m["box_path_px"].median()) if n else None,
        "final_distance_median_px": float(m["final_distance"].median()) if n else None,
        "switches_median": float(m["switches"].median()) if n else None,
        "failures": {str(r): int(c) for r, c in fails.items()},
        **provenance_shares(m),
        **({"motion": motion_shares(m)} if "forwards" in m else {}),
    }


def summarise(metrics: pd.DataFrame, by: Sequence[str] = ("suite",)) -> dict[str, dict[str, Any]]:
    """Per-group summary (JSON-serialisable).

    Groups by ``by`` (default per suite; ``("suite", "subset")`` keys as
    ``"suite/subset"``); a frame without those columns is one group ``"all"``.
    Each value: ``n``, ``successes``, ``success_rate``, ``success_ci95``
    (Wilson), ``time_median_s`` / ``time_p95_s`` over successes (``None``
    without successes), median robot and box path lengths, median final
    distance, median switches and ``failures`` counted by reason; with the
    decision columns also :func:`provenance_shares` (``decisions``,
    ``decisions_per_episode_median``, ``provenance_counts``,
    ``provenance_shares``, ``plan_decision_share``); with the motion columns ``motion``
    (:func:`motion_shares`).
    """
    by = [c for c in by if c in metrics]
    if not by:
        return {"all": _summary(metrics)}
    out: dict[str, dict[str, Any]] = {}
    for key, grp in metrics.groupby(by, sort=False):
        key = key if isinstance(key, tuple) else (key,)
        out["/".join(str(k) for k in key)] = _summary(grp)
    return out


def sort_metrics(metrics: pd.DataFrame) -> pd.DataFrame:
    """A run's metrics rows in their one order, by (variant name, config_index): the same bytes whatever
    order the variants ran or were listed in (a build resumed after a kill reads its plan set back)."""
    return metrics.sort_values(["variant", "config_index"], kind="stable").reset_index(drop=True)


def summarise_by_variant(metrics: pd.DataFrame) -> dict[str, Any]:
    """A run's ``summary.json`` ``variants``: per variant, per suite (:func:`summarise`), plus per robustness subset."""
    out: dict[str, Any] = {}
    for v, m in metrics.groupby("variant", sort=True):
        out[v] = {"suites": summarise(m, by=("suite",)),
                  "subsets": summarise(m, by=("suite", "subset"))}
    return out
