"""Clustering of filter states under ``D`` per (SBM, behaviour) group: the radius rule (leader),
single linkage, and the scikit-learn variants on a circle embedding or precomputed ``D``.

One labelling function per method, named by its row of :data:`rplan.plan.plan_params.CLUSTERING_METHODS`
(the one list of the methods); :func:`labels` calls the row's."""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from sklearn.cluster import DBSCAN, AgglomerativeClustering, KMeans

from rplan.lattice import cspace
from rplan.lattice.nearest import DIST_BOX, FilterIndex, embed
from rplan.plan.plan_params import CLUSTERING_METHODS, ConsolidationParams


# --- geometry helpers -------------------------------------------------------
def _torus_tree(x: np.ndarray, angle_weight: float) -> cKDTree:
    box = np.tile([DIST_BOX, 360.0 * angle_weight], 3)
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


def dense_d(x: np.ndarray, angle_weight: float) -> np.ndarray:
    out = np.empty((len(x), len(x)))
    step = max(1, 4_000_000 // max(len(x), 1))
    for lo in range(0, len(x), step):
        out[lo:lo + step] = cspace.pairwise_distance(x[lo:lo + step], x, angle_weight)
    return out


# --- the methods (one function each, named by their row of CLUSTERING_METHODS) ---------------
# Each labels one (SBM, behaviour) group: states ``x``, supports ``w``; ``n_clusters`` is the group's
# cluster count when the caller fixes it (KMeans' comparison with the radius rule), else ``None``.
def leader_labels(x: np.ndarray, w: np.ndarray, params: ConsolidationParams, n_clusters: int | None,
                  embedding_scale: float) -> np.ndarray:
    """The radius rule: :func:`leader_clusters` at ``rho``."""
    return leader_clusters(x, w, params.rho, params.angle_weight)


def single_labels(x: np.ndarray, w: np.ndarray, params: ConsolidationParams, n_clusters: int | None,
                  embedding_scale: float) -> np.ndarray:
    """Single linkage at ``rho`` (:func:`single_linkage_clusters`)."""
    return single_linkage_clusters(x, params.rho, params.angle_weight)


def kmeans_labels(x: np.ndarray, w: np.ndarray, params: ConsolidationParams, n_clusters: int | None,
                  embedding_scale: float) -> np.ndarray:
    """:class:`sklearn.cluster.KMeans` on :func:`circle_embedding` (times ``embedding_scale``),
    ``sample_weight = support``; ``n_clusters`` defaults to the leader count at ``rho`` (so the two are
    comparable)."""
    n, w, aw = len(x), np.asarray(w, float), params.angle_weight
    if n <= 1:
        return np.zeros(n, np.int64)
    k = n_clusters if n_clusters is not None else int(leader_clusters(x, w, params.rho, aw).max() + 1)
    k = max(1, min(k, n))
    if k == n:
        return np.arange(n, dtype=np.int64)
    emb = circle_embedding(x, aw) * embedding_scale
    km = KMeans(n_clusters=k, n_init=3, random_state=params.seed).fit(emb, sample_weight=w)
    return _relabel_first_seen(km.labels_.astype(np.int64))


def agglomerative_labels(x: np.ndarray, w: np.ndarray, params: ConsolidationParams, n_clusters: int | None,
                         embedding_scale: float) -> np.ndarray:
    """Complete linkage on the precomputed exact ``D``, ``distance_threshold = rho`` (every filter's
    diameter ``<= rho``); groups above ``max_dense`` are sub-sampled (top support) and the rest assigned
    to the nearest sampled member's cluster."""
    n, w, rho = len(x), np.asarray(w, float), params.rho
    if n <= 1:
        return np.zeros(n, np.int64)
    if rho <= 0:
        return np.arange(n, dtype=np.int64)
    samp = np.sort(np.lexsort((np.arange(n), -w))[:params.max_dense]) if n > params.max_dense else np.arange(n)
    dm = dense_d(x[samp], params.angle_weight)
    ag = AgglomerativeClustering(n_clusters=None, metric="precomputed", linkage="complete",
                                 distance_threshold=rho + 1e-9).fit(dm)
    lab_s = ag.labels_.astype(np.int64)
    lab = np.empty(n, np.int64)
    lab[samp] = lab_s
    rest = np.setdiff1d(np.arange(n), samp)
    if len(rest):
        idx = FilterIndex(x[samp], np.arange(len(samp)), np.arange(len(samp)), params.angle_weight)
        b, _, _, _ = idx.query(x[rest])
        lab[rest] = lab_s[b]
    return _relabel_first_seen(lab)


def dbscan_labels(x: np.ndarray, w: np.ndarray, params: ConsolidationParams, n_clusters: int | None,
                  embedding_scale: float) -> np.ndarray:
    """``eps = rho``, ``min_samples = 1`` (no state is dropped as noise) on a sparse precomputed radius
    graph of exact ``D`` (no O(n^2))."""
    n = len(x)
    if n <= 1:
        return np.zeros(n, np.int64)
    i, j, d = pairwise_within(x, params.rho, params.angle_weight)
    # zero distances must be explicit entries; DBSCAN reads stored entries as neighbours
    g = coo_matrix((np.concatenate([d, d]) + 0.0, (np.concatenate([i, j]), np.concatenate([j, i]))),
                   shape=(n, n)).tocsr()
    db = DBSCAN(eps=params.rho + 1e-9, min_samples=1, metric="precomputed").fit(g, sample_weight=np.asarray(w, float))
    return _relabel_first_seen(db.labels_.astype(np.int64))


_ROWS = {m.name: m for m in CLUSTERING_METHODS}


def labels(x: np.ndarray, w: np.ndarray, params: ConsolidationParams, n_clusters: int | None = None,
           embedding_scale: float = 1.0) -> np.ndarray:
    """One group's labels by ``params.method``: the function its row of
    :data:`~rplan.plan.plan_params.CLUSTERING_METHODS` names."""
    return globals()[_ROWS[params.method].labels](x, w, params, n_clusters, embedding_scale)
