"""Similarity-filter consolidation of DBMs (the paper's section 3.4).

Back-tracking gives one DBM per distinct (behaviour, start state) within an
SBM, each with a one-state perception filter. Consolidation merges DBMs of
one SBM and one behaviour whose filter states are similar under the
project's distance ``D`` (:func:`rplan.cspace.distance`: wrap-aware, angles
weighted by ``lambda`` px/deg).

Methods (all per (SBM, behaviour) group, deterministic):

``leader`` (default)
    Greedy ball cover: take the unassigned DBM with the largest support
    (ties: earlier DBM), merge every unassigned DBM within ``D <= rho`` of it,
    repeat. Every member lies within ``rho`` of its leader (filter diameter
    ``<= 2 rho``); no chaining.
``single``
    Single linkage: connected components of the graph ``D <= rho``
    (what DBSCAN with ``min_samples=1`` gives). Can chain far beyond ``rho``.
``kmeans`` / ``agglomerative`` / ``dbscan``
    scikit-learn variants (:func:`sklearn_clusters`), for comparison.

A merged DBM's filter keeps prototype states: the medoid first (the member
minimising the support-weighted sum of ``D`` to the other members), then
farthest-point (max-min ``D``) order, up to ``cap`` states (``None``: every
member, which keeps the nearest-filter policy's choices unchanged while the
DBM count drops). Support is the members' sum.

Radius queries use the Euclidean bound ``E <= D`` on the torus embedding of
:mod:`rplan.policy` (a ball of ``E <= rho`` holds every ``D <= rho``), then the
exact ``D``.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np
import pandas as pd
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from . import cspace
from .cspace import STATE_COLUMNS
from .world import BEHAVIOURS

PAPER_TABLE1: tuple[int, ...] = (3, 7, 5, 8, 10, 10, 5, 2)
METHODS = ("leader", "single", "kmeans", "agglomerative", "dbscan")
_MEDOID_MAX = 4096  # medoid / diameter computed exactly up to this many members
_DENSE_MAX = 6000  # precomputed dense D matrices up to this group size


@dataclass(frozen=True)
class ConsolidationParams:
    """Parameters of :func:`consolidate`.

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
    angle_weight: float = 20.0 / 45.0
    method: str = "leader"
    prototypes: str = "condensed"
    seed: int = 0
    max_dense: int = _DENSE_MAX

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


@dataclass
class Consolidated:
    """Result of :func:`consolidate`.

    ``dbms``: one row per merged DBM (``sbm, dbm, behaviour, behaviour_code,
    support, members, n_prototypes, radius, diameter``); ``prototypes``: the
    filter states (``sbm, dbm, support`` + state columns, medoid first);
    ``assignment``: per input DBM (``sbm, source_dbm, dbm``).
    """

    dbms: pd.DataFrame
    prototypes: pd.DataFrame
    assignment: pd.DataFrame
    params: ConsolidationParams
    seconds: float
    group_seconds: pd.DataFrame  # sbm, behaviour_code, n, clusters, seconds
    condense_info: dict = field(default_factory=dict)  # rounds, residual disagreements (condensed prototypes)

    def counts(self) -> pd.Series:
        return self.dbms.groupby("sbm").size().rename("dbms")


# --- geometry helpers -------------------------------------------------------
def _torus_tree(x: np.ndarray, angle_weight: float) -> cKDTree:
    from .policy import _DIST_BOX, embed

    box = np.tile([_DIST_BOX, 360.0 * angle_weight], 3)
    return cKDTree(embed(x, angle_weight), boxsize=box)


def pairwise_within(x: np.ndarray, rho: float, angle_weight: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All pairs ``i < j`` with ``D(x_i, x_j) <= rho`` (exact) and their D."""
    if len(x) < 2:
        z = np.zeros(0, np.int64)
        return z, z, np.zeros(0)
    tree = _torus_tree(x, angle_weight)
    pairs = tree.query_pairs(r=rho * (1 + 1e-12) + 1e-12, output_type="ndarray")
    if len(pairs) == 0:
        z = np.zeros(0, np.int64)
        return z, z, np.zeros(0)
    d = cspace.distance(x[pairs[:, 0]], x[pairs[:, 1]], angle_weight)
    keep = d <= rho + 1e-12
    return pairs[keep, 0].astype(np.int64), pairs[keep, 1].astype(np.int64), d[keep]


def leader_clusters(x: np.ndarray, support: np.ndarray, rho: float, angle_weight: float) -> np.ndarray:
    """Greedy ball cover (see module doc); returns 0-based labels in leader order."""
    from .policy import embed

    n = len(x)
    labels = np.full(n, -1, dtype=np.int64)
    if n == 0:
        return labels
    order = np.lexsort((np.arange(n), -np.asarray(support)))
    if rho <= 0:
        # only exact duplicates could merge; quantised DBM states are distinct
        pairs_i, pairs_j, _ = pairwise_within(x, 0.0, angle_weight)
        if len(pairs_i) == 0:
            labels[order] = np.arange(n)
            return labels
    tree = _torus_tree(x, angle_weight)
    e = embed(x, angle_weight)
    nxt = 0
    r = rho * (1 + 1e-12) + 1e-12
    for i in order:
        if labels[i] >= 0:
            continue
        cand = np.asarray(tree.query_ball_point(e[i], r), dtype=np.int64)
        cand = cand[labels[cand] < 0]
        d = cspace.distance(x[cand], x[i], angle_weight)
        members = cand[d <= rho + 1e-12]
        labels[members] = nxt
        labels[i] = nxt
        nxt += 1
    return labels


def single_linkage_clusters(x: np.ndarray, rho: float, angle_weight: float) -> np.ndarray:
    n = len(x)
    if n == 0:
        return np.zeros(0, np.int64)
    i, j, _ = pairwise_within(x, rho, angle_weight)
    g = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    _, lab = connected_components(g, directed=False)
    return _relabel_first_seen(lab)


def _relabel_first_seen(lab: np.ndarray) -> np.ndarray:
    _, first, inv = np.unique(lab, return_index=True, return_inverse=True)
    rank = np.empty(len(first), np.int64)
    rank[np.argsort(first, kind="stable")] = np.arange(len(first))
    return rank[inv]


def circle_embedding(states: np.ndarray, angle_weight: float) -> np.ndarray:
    """9-D Euclidean embedding ``(d, R cos a, R sin a)`` per sub-space.

    ``R = lambda * 180 / pi`` so that a small angle change ``da`` (deg) moves
    the point by ``lambda * da`` (chord ~ arc); wrap-around is seamless. Its
    Euclidean distance approximates ``E`` (and so ``D`` up to ``[1, sqrt 3]``);
    see :func:`embedding_error`.
    """
    s = np.asarray(states, float)
    R = angle_weight * 180.0 / np.pi
    a = np.radians(s[:, 1::2])
    cols = []
    for k in range(3):
        cols += [s[:, 2 * k], R * np.cos(a[:, k]), R * np.sin(a[:, k])]
    return np.stack(cols, axis=1)


def embedding_error(states: np.ndarray, angle_weight: float, n_pairs: int = 20000,
                    rng: np.random.Generator | None = None, scale: float | None = None) -> dict:
    """Relative error of the circle embedding's Euclidean distance against ``D``.

    On ``n_pairs`` random distinct pairs: ``|s * De - D| / D`` with ``s`` the
    least-squares scale (or ``scale``). Returns max / mean / p95 and ``s``.
    """
    rng = rng or np.random.default_rng(0)
    s = np.asarray(states, float)
    if len(s) < 2:
        return {"pairs": 0, "scale": 1.0, "max_rel_error": 0.0, "mean_rel_error": 0.0, "p95_rel_error": 0.0}
    i = rng.integers(0, len(s), n_pairs)
    j = rng.integers(0, len(s), n_pairs)
    keep = i != j
    i, j = i[keep], j[keep]
    d = cspace.distance(s[i], s[j], angle_weight)
    keep = d > 0
    i, j, d = i[keep], j[keep], d[keep]
    emb = circle_embedding(s, angle_weight)
    de = np.linalg.norm(emb[i] - emb[j], axis=1)
    if scale is None:
        scale = float((de * d).sum() / (de * de).sum()) if len(d) else 1.0
    rel = np.abs(scale * de - d) / d
    return {"pairs": int(len(d)), "scale": scale, "max_rel_error": float(rel.max()) if len(rel) else 0.0,
            "mean_rel_error": float(rel.mean()) if len(rel) else 0.0,
            "p95_rel_error": float(np.quantile(rel, 0.95)) if len(rel) else 0.0}


def _dense_d(x: np.ndarray, angle_weight: float) -> np.ndarray:
    out = np.empty((len(x), len(x)))
    step = max(1, 4_000_000 // max(len(x), 1))
    for lo in range(0, len(x), step):
        out[lo:lo + step] = cspace.pairwise_distance(x[lo:lo + step], x, angle_weight)
    return out


def sklearn_clusters(x: np.ndarray, support: np.ndarray, method: str, rho: float, angle_weight: float,
                     n_clusters: int | None = None, seed: int = 0, max_dense: int = _DENSE_MAX,
                     embedding_scale: float = 1.0) -> np.ndarray:
    """Labels from a scikit-learn clusterer on one (SBM, behaviour) group.

    * ``kmeans``: :class:`sklearn.cluster.KMeans` on :func:`circle_embedding`
      (times ``embedding_scale``), ``sample_weight = support``; ``n_clusters``
      defaults to the leader count at ``rho`` (so the two are comparable).
    * ``agglomerative``: complete linkage on the precomputed exact ``D``,
      ``distance_threshold = rho`` (every filter's diameter ``<= rho``); groups
      above ``max_dense`` are sub-sampled (top support) and the rest assigned
      to the nearest sampled member's cluster.
    * ``dbscan``: ``eps = rho``, ``min_samples = 1`` (no state is dropped as
      noise) on a sparse precomputed radius graph of exact ``D`` (no O(n^2)).
    """
    from sklearn.cluster import DBSCAN, AgglomerativeClustering, KMeans

    n = len(x)
    if n <= 1:
        return np.zeros(n, np.int64)
    w = np.asarray(support, float)
    if method == "kmeans":
        k = n_clusters if n_clusters is not None else int(leader_clusters(x, w, rho, angle_weight).max() + 1)
        k = max(1, min(k, n))
        if k == n:
            return np.arange(n, dtype=np.int64)
        emb = circle_embedding(x, angle_weight) * embedding_scale
        km = KMeans(n_clusters=k, n_init=3, random_state=seed).fit(emb, sample_weight=w)
        return _relabel_first_seen(km.labels_.astype(np.int64))
    if method == "agglomerative":
        if rho <= 0:
            return np.arange(n, dtype=np.int64)
        if n > max_dense:
            samp = np.sort(np.lexsort((np.arange(n), -w))[:max_dense])
        else:
            samp = np.arange(n)
        dm = _dense_d(x[samp], angle_weight)
        ag = AgglomerativeClustering(n_clusters=None, metric="precomputed", linkage="complete",
                                     distance_threshold=rho + 1e-9).fit(dm)
        lab_s = ag.labels_.astype(np.int64)
        lab = np.empty(n, np.int64)
        lab[samp] = lab_s
        rest = np.setdiff1d(np.arange(n), samp)
        if len(rest):
            from .policy import FilterIndex

            idx = FilterIndex(x[samp], np.arange(len(samp)), np.arange(len(samp)), angle_weight)
            b, _, _, _ = idx.query(x[rest])
            lab[rest] = lab_s[b]
        return _relabel_first_seen(lab)
    if method == "dbscan":
        i, j, d = pairwise_within(x, rho, angle_weight)
        # zero distances must be explicit entries; DBSCAN reads stored entries as neighbours
        g = coo_matrix((np.concatenate([d, d]) + 0.0, (np.concatenate([i, j]), np.concatenate([j, i]))),
                       shape=(n, n)).tocsr()
        db = DBSCAN(eps=rho + 1e-9, min_samples=1, metric="precomputed").fit(g, sample_weight=w)
        return _relabel_first_seen(db.labels_.astype(np.int64))
    raise ValueError(f"unknown sklearn method {method!r}")


def _prototype_order(x: np.ndarray, w: np.ndarray, cap: int | None, angle_weight: float) -> tuple[np.ndarray, float, float]:
    """Medoid-first, then farthest-point order; returns (indices, radius, diameter)."""
    n = len(x)
    if n == 1:
        return np.zeros(1, np.int64), 0.0, 0.0
    dm = None
    if n <= _MEDOID_MAX:
        dm = _dense_d(x, angle_weight)
        medoid = int(np.argmin((dm * w[None, :]).sum(axis=1)))
        diameter = float(dm.max())
    else:  # approximate medoid on the top-support members; diameter lower bound via farthest points
        samp = np.sort(np.lexsort((np.arange(n), -w))[:_MEDOID_MAX])
        dm = _dense_d(x[samp], angle_weight)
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


def consolidate(dbms: pd.DataFrame, params: ConsolidationParams = ConsolidationParams(),
                n_clusters: dict | None = None, embedding_scale: float = 1.0,
                interior: pd.DataFrame | None = None) -> Consolidated:
    """Merge similar DBMs per (SBM, behaviour); see the module doc.

    ``dbms`` is :meth:`rplan.backtrack.BacktrackResult.dbms` (columns ``sbm,
    dbm, behaviour_code, support`` and the state columns). ``n_clusters``
    maps ``(sbm, behaviour_code)`` to the KMeans cluster count (default: the
    leader count at ``rho``). ``interior`` (:meth:`rplan.backtrack.BacktrackResult.interior_states`)
    adds the states inside each run to its DBM's candidate filter states
    (``prototypes="condensed"`` only): clusters are still formed on the run
    start states, and condensing keeps the interior states it needs.
    """
    t0 = time.perf_counter()
    if interior is not None and params.prototypes != "condensed":
        raise ValueError("interior states need prototypes='condensed'")
    need = ["sbm", "dbm", "behaviour_code", "support", *STATE_COLUMNS]
    missing = [c for c in need if c not in dbms.columns]
    if missing:
        raise ValueError(f"dbms lack column(s) {', '.join(missing)}")
    aw = params.angle_weight
    D_cols = {k: [] for k in ("sbm", "behaviour_code", "support", "members", "n_prototypes", "radius", "diameter", "_first")}
    P_cols = {k: [] for k in ("sbm", "_first", "_rank", "support", "x", "source_dbm")}
    cap = None if params.prototypes == "condensed" else params.cap
    A_cols = {k: [] for k in ("sbm", "_first", "source_dbm")}
    g_rows = []
    for (sbm, b), grp in dbms.groupby(["sbm", "behaviour_code"], sort=True):
        tg = time.perf_counter()
        grp = grp.sort_values("dbm", kind="stable")
        x = grp[list(STATE_COLUMNS)].to_numpy(float)
        w = grp.support.to_numpy(np.int64)
        ids = grp.dbm.to_numpy(np.int64)
        m = params.method
        if m == "leader":
            lab = leader_clusters(x, w, params.rho, aw)
        elif m == "single":
            lab = single_linkage_clusters(x, params.rho, aw)
        else:
            nc = None if n_clusters is None else n_clusters.get((int(sbm), int(b)))
            lab = sklearn_clusters(x, w, m, params.rho, aw, n_clusters=nc, seed=params.seed,
                                   max_dense=params.max_dense, embedding_scale=embedding_scale)
        nclu = int(lab.max()) + 1 if len(lab) else 0
        sizes = np.bincount(lab, minlength=nclu)
        # members grouped by cluster, in input (dbm) order
        order = np.argsort(lab, kind="stable")
        bounds = np.concatenate([[0], np.cumsum(sizes)])
        first = ids[order[bounds[:-1]]] if nclu else np.zeros(0, np.int64)
        csup = np.bincount(lab, weights=w, minlength=nclu).astype(np.int64)
        radius = np.zeros(nclu)
        diameter = np.zeros(nclu)
        nproto = np.ones(nclu, np.int64)
        single = sizes == 1
        # singletons, vectorised
        sm = order[bounds[:-1][single]]
        P_cols["sbm"].append(np.full(len(sm), int(sbm)))
        P_cols["_first"].append(ids[sm])
        P_cols["_rank"].append(np.zeros(len(sm), np.int64))
        P_cols["support"].append(w[sm])
        P_cols["x"].append(x[sm])
        P_cols["source_dbm"].append(ids[sm])
        for c in np.flatnonzero(~single):
            mem = order[bounds[c]:bounds[c + 1]]
            po, radius[c], diameter[c] = _prototype_order(x[mem], w[mem].astype(float), cap, aw)
            nproto[c] = len(po)
            pm = mem[po]
            P_cols["sbm"].append(np.full(len(pm), int(sbm)))
            P_cols["_first"].append(np.full(len(pm), first[c]))
            P_cols["_rank"].append(np.arange(len(pm)))
            P_cols["support"].append(w[pm])
            P_cols["x"].append(x[pm])
            P_cols["source_dbm"].append(ids[pm])
        for k_, v in (("sbm", np.full(nclu, int(sbm))), ("behaviour_code", np.full(nclu, int(b))), ("support", csup),
                      ("members", sizes), ("n_prototypes", nproto), ("radius", radius), ("diameter", diameter),
                      ("_first", first)):
            D_cols[k_].append(v)
        A_cols["sbm"].append(np.full(len(x), int(sbm)))
        A_cols["_first"].append(first[lab] if nclu else np.zeros(0, np.int64))
        A_cols["source_dbm"].append(ids)
        g_rows.append((int(sbm), int(b), len(x), nclu, time.perf_counter() - tg))

    def cat(lst, dtype=None, shape=(0,)):
        return np.concatenate(lst) if lst else np.zeros(shape, dtype or float)

    out = pd.DataFrame({k: cat(v) for k, v in D_cols.items()})
    out = out.sort_values(["sbm", "behaviour_code", "_first"], kind="stable").reset_index(drop=True)
    out["dbm"] = out.groupby("sbm").cumcount().to_numpy() + 1 if len(out) else np.zeros(0, np.int64)
    # (sbm, first source dbm) identifies a merged DBM: source dbm ids are unique within an SBM
    key = pd.Series(out.dbm.to_numpy(), index=pd.MultiIndex.from_arrays([out.sbm.to_numpy(np.int64), out._first.to_numpy(np.int64)]))
    xs = cat(P_cols["x"], shape=(0, len(STATE_COLUMNS)))
    protos = pd.DataFrame({"sbm": cat(P_cols["sbm"]).astype(np.int64), "_first": cat(P_cols["_first"]).astype(np.int64),
                           "_rank": cat(P_cols["_rank"]).astype(np.int64), "support": cat(P_cols["support"]).astype(np.int64),
                           "source_dbm": cat(P_cols["source_dbm"]).astype(np.int64)})
    for i, col in enumerate(STATE_COLUMNS):
        protos[col] = xs[:, i] if len(xs) else np.zeros(0)
    protos["dbm"] = key.reindex(pd.MultiIndex.from_arrays([protos.sbm, protos._first])).to_numpy(np.int64) if len(protos) else np.zeros(0, np.int64)
    protos = protos.sort_values(["sbm", "dbm", "_rank"], kind="stable").reset_index(drop=True)
    assign = pd.DataFrame({"sbm": cat(A_cols["sbm"]).astype(np.int64), "_first": cat(A_cols["_first"]).astype(np.int64),
                           "source_dbm": cat(A_cols["source_dbm"]).astype(np.int64)})
    assign["dbm"] = key.reindex(pd.MultiIndex.from_arrays([assign.sbm, assign._first])).to_numpy(np.int64) if len(assign) else np.zeros(0, np.int64)
    assign = assign[["sbm", "source_dbm", "dbm"]].sort_values(["sbm", "source_dbm"]).reset_index(drop=True)
    condense_info = {}
    if params.prototypes == "condensed":
        if interior is not None and len(interior):
            extra = interior.rename(columns={"dbm": "source_dbm"})[["sbm", "source_dbm", "support", *STATE_COLUMNS]].copy()
            amap = pd.Series(assign.dbm.to_numpy(), index=pd.MultiIndex.from_arrays([assign.sbm.to_numpy(), assign.source_dbm.to_numpy()]))
            extra["dbm"] = amap.reindex(pd.MultiIndex.from_arrays([extra.sbm.to_numpy(np.int64), extra.source_dbm.to_numpy(np.int64)])).to_numpy()
            if extra.dbm.isna().any():
                raise ValueError("interior states refer to DBMs that are not in dbms")
            extra["dbm"] = extra.dbm.astype(np.int64)
            extra["_rank"] = np.iinfo(np.int32).max
            extra["_first"] = -1
            protos = pd.concat([protos, extra[protos.columns]], ignore_index=True)
            protos = protos.sort_values(["sbm", "dbm", "_rank"], kind="stable").reset_index(drop=True)
        keep, condense_info = condense(protos, out, params.cap, aw)
        protos = protos[keep].reset_index(drop=True)
        npro = protos.groupby(["sbm", "dbm"]).size()
        out["n_prototypes"] = npro.reindex(pd.MultiIndex.from_arrays([out.sbm, out.dbm])).to_numpy(np.int64)
    protos = protos[["sbm", "dbm", "support", *STATE_COLUMNS]]
    out.insert(2, "behaviour", np.asarray(BEHAVIOURS, dtype=object)[out.behaviour_code.to_numpy(np.int64)])
    out = out[["sbm", "dbm", "behaviour", "behaviour_code", "support", "members", "n_prototypes", "radius", "diameter"]]
    out = out.astype({"sbm": np.int64, "dbm": np.int64, "behaviour_code": np.int64, "support": np.int64,
                      "members": np.int64, "n_prototypes": np.int64, "radius": float, "diameter": float})
    gs = pd.DataFrame(g_rows, columns=["sbm", "behaviour_code", "n", "clusters", "seconds"])
    return Consolidated(out, protos, assign, params, time.perf_counter() - t0, gs, condense_info)


def reference_rows(rows: pd.DataFrame) -> np.ndarray:
    """Per distinct state among candidate filter rows, the row the
    unconsolidated plan decides with there: the identical state with the
    lowest ``(sbm, source_dbm)`` (lower SBM first, as the policy's tie-break).
    Returns those row positions (one per distinct quantised state)."""
    from .backtrack import quantise, state_ids

    x = rows[list(STATE_COLUMNS)].to_numpy(float)
    (key,), _ = state_ids(quantise(x, 1e-6))
    order = np.lexsort((rows.source_dbm.to_numpy(), rows.sbm.to_numpy(), key))
    ks = key[order]
    first = np.ones(len(ks), bool)
    first[1:] = ks[1:] != ks[:-1]
    return order[first]


def condense(protos: pd.DataFrame, merged: pd.DataFrame, cap: int | None, angle_weight: float,
             max_rounds: int = 200) -> tuple[np.ndarray, dict]:
    """Condensed prototype selection (see :class:`ConsolidationParams`).

    ``protos`` holds every candidate filter state of every merged DBM
    (``sbm, dbm, _rank`` with the medoid at rank 0, ``source_dbm``); returns
    the boolean mask of kept rows and ``{"rounds", "disagreements"}``
    (distinct states where the result still decides a different SBM or
    behaviour than the unconsolidated plan: only where a filter hit ``cap``).
    """
    from .policy import FilterIndex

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
    keep = protos._rank.to_numpy() == 0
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


def unconsolidated(dbms: pd.DataFrame) -> Consolidated:
    """The back-tracked DBMs as they are (one state per filter)."""
    return consolidate(dbms, ConsolidationParams(rho=0.0, cap=None))


def table1(before: pd.Series | pd.DataFrame, after: pd.Series | pd.DataFrame | None = None) -> pd.DataFrame:
    """Table 1: DBMs per SBM before / after consolidation beside the paper's.

    ``before`` / ``after`` are DBM tables (``sbm`` column) or counts per SBM.
    Returns one row per SBM: ``sbm, dbms_before, dbms_after, paper`` (paper
    is 0 beyond its 8 SBMs; ``dbms_after`` equals ``dbms_before`` if no
    ``after``).
    """
    def counts(x):
        if isinstance(x, pd.DataFrame):
            return x.groupby("sbm").size()
        return pd.Series(x)

    b = counts(before)
    a = counts(after) if after is not None else b
    n = int(max([0, *b.index.tolist(), *a.index.tolist(), len(PAPER_TABLE1)]))
    idx = pd.RangeIndex(1, n + 1, name="sbm")
    out = pd.DataFrame({
        "dbms_before": b.reindex(idx).fillna(0).astype(np.int64),
        "dbms_after": a.reindex(idx).fillna(0).astype(np.int64),
        "paper": pd.Series(PAPER_TABLE1, index=pd.RangeIndex(1, len(PAPER_TABLE1) + 1)).reindex(idx).fillna(0).astype(np.int64),
    })
    return out.reset_index()
