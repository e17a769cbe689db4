"""Similarity-filter consolidation of DBMs (the paper's section 3.4).

Back-tracking gives one DBM per distinct (behaviour, start state) within an
SBM, each with a one-state perception filter. Consolidation merges DBMs of
one SBM and one behaviour whose filter states are similar under the
project's distance ``D`` (:func:`rplan.lattice.cspace.distance`: wrap-aware, angles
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
    scikit-learn variants (:mod:`rplan.plan.clustering`), for comparison.

A merged DBM's filter keeps prototype states: the medoid first (the member
minimising the support-weighted sum of ``D`` to the other members), then
farthest-point (max-min ``D``) order, up to ``cap`` states (``None``: every
member, which keeps the nearest-filter policy's choices unchanged while the
DBM count drops). Support is the members' sum.

Radius queries use the Euclidean bound ``E <= D`` on the torus embedding of
:mod:`rplan.lattice.nearest` (a ball of ``E <= rho`` holds every ``D <= rho``), then the
exact ``D``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import BEHAVIOURS
from rplan.plan import clustering
from rplan.plan.plan_params import ConsolidationParams
from rplan.plan.prototypes import condense, prototype_order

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


class _Columns(dict):
    """Named lists of arrays, concatenated at the end."""

    def __init__(self, *names: str) -> None:
        super().__init__({n: [] for n in names})

    def add(self, **arrays) -> None:
        for k, v in arrays.items():
            self[k].append(v)

    def cat(self, name: str, dtype=None, shape=(0,)) -> np.ndarray:
        lst = self[name]
        out = np.concatenate(lst) if lst else np.zeros(shape, dtype or float)
        return out.astype(dtype) if dtype is not None else out


def _group(sbm: int, b: int, grp: pd.DataFrame, lab: np.ndarray, cap: int | None, angle_weight: float,
           D: _Columns, P: _Columns, A: _Columns) -> int:
    """Merge one group's DBMs by ``lab``: append merged DBMs to ``D``, their ordered prototypes to
    ``P``, each source DBM's assignment to ``A``; returns the cluster count."""
    x = grp[list(STATE_COLUMNS)].to_numpy(float)
    w = grp.support.to_numpy(np.int64)
    ids = grp.dbm.to_numpy(np.int64)
    nclu = int(lab.max()) + 1 if len(lab) else 0
    sizes = np.bincount(lab, minlength=nclu)
    order = np.argsort(lab, kind="stable")  # members grouped by cluster, in input (dbm) order
    bounds = np.concatenate([[0], np.cumsum(sizes)])
    first = ids[order[bounds[:-1]]] if nclu else np.zeros(0, np.int64)
    radius, diameter, nproto = np.zeros(nclu), np.zeros(nclu), np.ones(nclu, np.int64)
    single = sizes == 1
    sm = order[bounds[:-1][single]]  # singletons, vectorised
    P.add(sbm=np.full(len(sm), sbm), _first=ids[sm], _rank=np.zeros(len(sm), np.int64), support=w[sm], x=x[sm],
          source_dbm=ids[sm])
    for c in np.flatnonzero(~single):
        mem = order[bounds[c]:bounds[c + 1]]
        po, radius[c], diameter[c] = prototype_order(x[mem], w[mem].astype(float), cap, angle_weight)
        nproto[c] = len(po)
        pm = mem[po]
        P.add(sbm=np.full(len(pm), sbm), _first=np.full(len(pm), first[c]), _rank=np.arange(len(pm)), support=w[pm],
              x=x[pm], source_dbm=ids[pm])
    D.add(sbm=np.full(nclu, sbm), behaviour_code=np.full(nclu, b),
          support=np.bincount(lab, weights=w, minlength=nclu).astype(np.int64), members=sizes, n_prototypes=nproto,
          radius=radius, diameter=diameter, _first=first)
    A.add(sbm=np.full(len(x), sbm), _first=first[lab] if nclu else np.zeros(0, np.int64), source_dbm=ids)
    return nclu


def _index(sbm, first) -> pd.MultiIndex:
    return pd.MultiIndex.from_arrays([np.asarray(sbm, np.int64), np.asarray(first, np.int64)])


def _assemble(D: _Columns, P: _Columns, A: _Columns) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """The merged DBM table (numbered per SBM), the prototypes and the assignment of source DBMs."""
    out = pd.DataFrame({k: D.cat(k) for k in D})
    out = out.sort_values(["sbm", "behaviour_code", "_first"], kind="stable").reset_index(drop=True)
    out["dbm"] = out.groupby("sbm").cumcount().to_numpy() + 1 if len(out) else np.zeros(0, np.int64)
    # (sbm, first source dbm) identifies a merged DBM: source dbm ids are unique within an SBM
    key = pd.Series(out.dbm.to_numpy(), index=_index(out.sbm, out["_first"]))
    xs = P.cat("x", shape=(0, len(STATE_COLUMNS)))
    protos = pd.DataFrame({k: P.cat(k, np.int64) for k in ("sbm", "_first", "_rank", "support", "source_dbm")})
    for i, col in enumerate(STATE_COLUMNS):
        protos[col] = xs[:, i] if len(xs) else np.zeros(0)
    protos["dbm"] = key.reindex(_index(protos.sbm, protos["_first"])).to_numpy(np.int64) if len(protos) else np.zeros(0, np.int64)
    protos = protos.sort_values(["sbm", "dbm", "_rank"], kind="stable").reset_index(drop=True)
    assign = pd.DataFrame({k: A.cat(k, np.int64) for k in ("sbm", "_first", "source_dbm")})
    assign["dbm"] = key.reindex(_index(assign.sbm, assign["_first"])).to_numpy(np.int64) if len(assign) else np.zeros(0, np.int64)
    assign = assign[["sbm", "source_dbm", "dbm"]].sort_values(["sbm", "source_dbm"]).reset_index(drop=True)
    return out, protos, assign


def _with_interior(protos: pd.DataFrame, assign: pd.DataFrame, interior: pd.DataFrame) -> pd.DataFrame:
    """The candidate prototypes plus the interior states of each source DBM's runs (ranked last)."""
    extra = interior.rename(columns={"dbm": "source_dbm"})[["sbm", "source_dbm", "support", *STATE_COLUMNS]].copy()
    amap = pd.Series(assign.dbm.to_numpy(), index=_index(assign.sbm, assign.source_dbm))
    extra["dbm"] = amap.reindex(_index(extra.sbm, extra.source_dbm)).to_numpy()
    if extra.dbm.isna().any():
        raise ValueError("interior states refer to DBMs that are not in dbms")
    extra["dbm"] = extra.dbm.astype(np.int64)
    extra["_rank"] = np.iinfo(np.int32).max
    extra["_first"] = -1
    protos = pd.concat([protos, extra[protos.columns]], ignore_index=True)
    return protos.sort_values(["sbm", "dbm", "_rank"], kind="stable").reset_index(drop=True)


def _finish(out: pd.DataFrame) -> pd.DataFrame:
    out.insert(2, "behaviour", np.asarray(BEHAVIOURS, dtype=object)[out.behaviour_code.to_numpy(np.int64)])
    out = out[["sbm", "dbm", "behaviour", "behaviour_code", "support", "members", "n_prototypes", "radius", "diameter"]]
    return out.astype({"sbm": np.int64, "dbm": np.int64, "behaviour_code": np.int64, "support": np.int64,
                       "members": np.int64, "n_prototypes": np.int64, "radius": float, "diameter": float})


def consolidate(dbms: pd.DataFrame, params: ConsolidationParams = ConsolidationParams(),
                n_clusters: dict | None = None, embedding_scale: float = 1.0,
                interior: pd.DataFrame | None = None) -> Consolidated:
    """Merge similar DBMs per (SBM, behaviour); see the module doc.

    ``dbms`` is :meth:`rplan.plan.backtrack.BacktrackResult.dbms` (columns ``sbm,
    dbm, behaviour_code, support`` and the state columns). ``n_clusters``
    maps ``(sbm, behaviour_code)`` to the KMeans cluster count (default: the
    leader count at ``rho``). ``interior`` (:meth:`rplan.plan.backtrack.BacktrackResult.interior_states`)
    adds the states inside each run to its DBM's candidate filter states
    (``prototypes="condensed"`` only): clusters are still formed on the run
    start states, and condensing keeps the interior states it needs.
    """
    t0 = time.perf_counter()
    if interior is not None and params.prototypes != "condensed":
        raise ValueError("interior states need prototypes='condensed'")
    missing = [c for c in ["sbm", "dbm", "behaviour_code", "support", *STATE_COLUMNS] if c not in dbms.columns]
    if missing:
        raise ValueError(f"dbms lack column(s) {', '.join(missing)}")
    cap = None if params.prototypes == "condensed" else params.cap
    D = _Columns("sbm", "behaviour_code", "support", "members", "n_prototypes", "radius", "diameter", "_first")
    P = _Columns("sbm", "_first", "_rank", "support", "x", "source_dbm")
    A = _Columns("sbm", "_first", "source_dbm")
    g_rows = []
    for (sbm, b), grp in dbms.groupby(["sbm", "behaviour_code"], sort=True):
        tg = time.perf_counter()
        grp = grp.sort_values("dbm", kind="stable")
        nc = None if n_clusters is None else n_clusters.get((int(sbm), int(b)))
        lab = clustering.labels(grp[list(STATE_COLUMNS)].to_numpy(float), grp.support.to_numpy(np.int64), params, nc,
                                embedding_scale)
        nclu = _group(int(sbm), int(b), grp, lab, cap, params.angle_weight, D, P, A)
        g_rows.append((int(sbm), int(b), len(grp), nclu, time.perf_counter() - tg))
    out, protos, assign = _assemble(D, P, A)
    condense_info = {}
    if params.prototypes == "condensed":
        if interior is not None and len(interior):
            protos = _with_interior(protos, assign, interior)
        keep, condense_info = condense(protos, out, params.cap, params.angle_weight)
        protos = protos[keep].reset_index(drop=True)
        npro = protos.groupby(["sbm", "dbm"]).size()
        out["n_prototypes"] = npro.reindex(pd.MultiIndex.from_arrays([out.sbm, out.dbm])).to_numpy(np.int64)
    gs = pd.DataFrame(g_rows, columns=["sbm", "behaviour_code", "n", "clusters", "seconds"])
    return Consolidated(_finish(out), protos[["sbm", "dbm", "support", *STATE_COLUMNS]], assign, params,
                        time.perf_counter() - t0, gs, condense_info)

