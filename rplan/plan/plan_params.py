"""The plan layer's parameter dataclasses, in a module light enough for spec validation.

:class:`BacktrackParams` (:mod:`rplan.plan.backtrack`), :class:`ConsolidationParams` (with
:data:`METHODS` and :data:`DENSE_MAX`; :mod:`rplan.plan.consolidation`, :mod:`rplan.plan.clustering`),
:class:`ClosedLoopParams` (:mod:`rplan.plan.closedloop`), :class:`ContextParams`
(:mod:`rplan.plan.context_policy`) and :class:`PolicyParams` (:mod:`rplan.plan.filter_policy`). They live
here, not beside the code they parametrise, so that :mod:`pipeline.spec` can check a spec's
``[plan.*]`` tables against them without importing scikit-learn, scipy.spatial or numba (those
modules' dependencies, ~1-2 s): this module imports the standard library, numpy and
:mod:`rplan.lattice.world` only.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from rplan.lattice.world import World

__all__ = ["DENSE_MAX", "METHODS", "BacktrackParams", "ClosedLoopParams", "ConsolidationParams", "ContextParams",
           "PolicyParams"]

METHODS = ("leader", "single", "kmeans", "agglomerative", "dbscan")
DENSE_MAX = 6000  # precomputed dense D matrices up to this group size


@dataclass(frozen=True)
class BacktrackParams:
    """Parameters of :func:`~rplan.plan.backtrack.backtrack`.

    tolerance
        Quantisation step (state units: px and degrees) for matching states.
        Two states match when every column rounds to the same multiple of it.
        1e-6 makes lattice states compare exactly (features carry 9 decimals)
        while staying far above float noise.
    goal_tolerance
        A next state is a goal state when ``|d_bg| <= goal_tolerance`` (box on
        the goal). Defaults to half a quantisation step, i.e. quantised 0.
    max_levels
        Stop after this many SBMs (``None``: until nothing more matches).
    """

    tolerance: float = 1e-6
    goal_tolerance: float | None = None
    max_levels: int | None = None

    def __post_init__(self) -> None:
        if not (self.tolerance > 0 and np.isfinite(self.tolerance)):
            raise ValueError(f"tolerance must be a positive number, got {self.tolerance!r}")
        if self.goal_tolerance is not None and not self.goal_tolerance >= 0:
            raise ValueError(f"goal_tolerance must be >= 0, got {self.goal_tolerance!r}")
        if self.max_levels is not None and self.max_levels < 1:
            raise ValueError(f"max_levels must be >= 1, got {self.max_levels!r}")


@dataclass(frozen=True)
class ConsolidationParams:
    """Parameters of :func:`~rplan.plan.consolidation.consolidate`.

    rho
        Merge radius in units of ``D`` (px; 1 cell = 20 px, 45 deg = 20 px at
        the default lambda). ``0`` merges nothing.
    cap
        Most prototype states a merged filter keeps (``None``: all members).
    angle_weight
        lambda of ``D`` in px per degree; the paper world's ``cell / 45``.
    method
        One of :data:`METHODS`.
    prototypes
        How a merged filter's states are chosen. ``"condensed"`` (default):
        start from each filter's medoid and add, round by round, the member
        states at which the plan would otherwise choose a different SBM or
        behaviour than the unconsolidated plan (Hart's condensed nearest
        neighbour, farthest-point order, at most ``cap`` per filter): the
        consolidated plan then decides like the unconsolidated one on every
        back-tracked state, with far fewer states. ``"maximin"``: medoid, then
        farthest-point order, the first ``cap`` members.
    seed
        For the stochastic scikit-learn variants (KMeans init, sub-sampling).
    max_dense
        Groups larger than this are sub-sampled (top support) for the
        O(n^2)-memory variants (agglomerative); the rest join the nearest
        sampled member's cluster.
    """

    rho: float = 40.0
    cap: int | None = None
    angle_weight: float = World().default_angle_weight  # the paper's world
    method: str = "leader"
    prototypes: str = "condensed"
    seed: int = 0
    max_dense: int = DENSE_MAX

    def __post_init__(self) -> None:
        if not (self.rho >= 0 and np.isfinite(self.rho)):
            raise ValueError(f"rho must be a finite number >= 0, got {self.rho!r}")
        if self.cap is not None and self.cap < 1:
            raise ValueError(f"cap must be >= 1 or None, got {self.cap!r}")
        if not self.angle_weight > 0:
            raise ValueError(f"angle_weight must be > 0, got {self.angle_weight!r}")
        if self.prototypes not in ("condensed", "maximin"):
            raise ValueError(f"unknown prototypes {self.prototypes!r} (expected 'condensed' or 'maximin')")
        if self.method not in METHODS:
            raise ValueError(f"unknown method {self.method!r} (expected one of {', '.join(METHODS)})")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class ClosedLoopParams:
    """Parameters of :func:`~rplan.plan.closedloop.run`.

    step_factor, step_slack
        Step budget ``step_factor * optimal_steps + step_slack`` (the issue's
        "3x optimal steps + 20").
    angle_weight
        lambda of :func:`rplan.lattice.cspace.distance` for the cost (``None``: the
        world's ``cell / 45``, as the search).
    sample
        ``None`` runs every configuration given; an int runs a seeded sample of
        that many (``seed``).
    stop_on_revisit
        ``None``: end an episode at its first revisit only for memoryless
        policies (where it is certain to loop); True / False force it.
    """

    step_factor: float = 3.0
    step_slack: int = 20
    angle_weight: float | None = None
    sample: int | None = None
    seed: int = 0
    stop_on_revisit: bool | None = None


@dataclass(frozen=True)
class ContextParams:
    """Parameters of :class:`~rplan.plan.context_policy.ContextPolicy`.

    margin
        Filters within ``margin`` (px of ``D``) of the nearest one count as
        candidates (``0``: exact ties only, within ``tie_tolerance``). The
        default 1 px (a twentieth of a cell) only re-decides near-ties.
    prefer
        Order of preference among candidates, relative to the SBM ``c`` the
        robot is working in: ``"current-then-lower"`` ranks SBM ``c`` (keep the
        running DBM's task), then ``c - 1`` (where a run of SBM ``c`` ends),
        then the rest; ``"lower"`` (default: measured best on the paper world)
        ranks ``c - 1`` before ``c``. Within a rank the nearer filter wins,
        then the lower SBM / DBM.
    """

    margin: float = 1.0
    prefer: str = "lower"

    def __post_init__(self) -> None:
        if not self.margin >= 0:
            raise ValueError("margin must be >= 0")
        if self.prefer not in ("current-then-lower", "lower"):
            raise ValueError(f"unknown prefer {self.prefer!r} (expected 'current-then-lower' or 'lower')")


@dataclass(frozen=True)
class PolicyParams:
    """Parameters of :class:`~rplan.plan.filter_policy.FilterPolicy`.

    online
        Add each perceived state to the chosen filter (the paper's 3.4).
    online_cap
        Most states a filter may hold in online mode (prototypes included);
        a full filter takes no more. Bounds memory and query time.
    k_candidates
        First number of Euclidean candidates per query (grown x4 where needed;
        exactness does not depend on it, speed does).
    tie_tolerance
        Distances within this are ties (lower SBM, then lower DBM, wins).
    rebuild_every
        Online additions are searched brute force until this many accumulate,
        then merged into the KD-tree.
    """

    online: bool = False
    online_cap: int = 64
    k_candidates: int = 8
    tie_tolerance: float = 1e-9
    rebuild_every: int = 256

    def __post_init__(self) -> None:
        if self.online_cap < 1:
            raise ValueError("online_cap must be >= 1")
        if self.k_candidates < 1:
            raise ValueError("k_candidates must be >= 1")
        if not self.tie_tolerance >= 0:
            raise ValueError("tie_tolerance must be >= 0")
