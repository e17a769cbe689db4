"""Continuous filter states labelled through the lattice plan (issue 10): an experiment, not rplan.

**Tried:** growing the plan's filters with continuous states labelled by the lattice plan (below),
so that a robot perceiving raw states and re-deciding every control tick (the paper's eq. 2 as
written) stops chattering.

**Result: negative** (the figures, and the script that measured them: ``teacher.md`` beside this
module): per tick the grown plan stayed far from usable, and at behaviour completion it succeeded
less often than the plan it grew from; the teacher's labels were good, nearest-filter
generalisation in 6-D under ``D`` was what limited it. So it lives in ``bench/experiments/``
(importable as ``bench.experiments.teacher``); the suite runs its tests
(``tests/project/test_experiments.py``) so that it keeps working against the library.

The back-tracked filters hold *lattice* states only. Perceived raw and
re-decided every control tick (the paper's eq. 2 as written), a robot is
almost never at one: 20 deg into a turn, 5 px into a push, it is nearest to
filters whose behaviour belongs to another situation, and the plan chatters.
This module grows the filters with continuous states, in the spirit of the
paper's online filter growth ("the current state is added to the chosen
filter"), but labelled by the lattice plan, never by an outcome:

* :class:`LatticeTeacher` labels a continuous 6-D state: it sees the state
  on the nearest lattice (origin at the goal, scaled and rotated so that the
  box is a lattice point, the robot snapped to its nearest point and
  heading: the frame rule of the lattice perception, memoryless), asks the
  lattice plan for that lattice state's behaviour ``b*`` and returns the
  behaviour that makes progress on ``b*`` from where the robot really is:
  a turn towards the target heading of a lattice turn; for a lattice
  forward, ``forward`` when its target (a point ahead on the lattice line
  through the robot's point; for a push, the box's next point) lies within
  ``align_deg`` of the heading, else a turn towards it.
* :func:`grow` adds labelled states to the filters of the DBMs of their
  label's behaviour (the nearest such DBM), keeping only the states the
  grown plan would decide differently from the teacher (the condensed
  nearest-neighbour rule of :mod:`rplan.plan.consolidation`).
* :func:`aggregate` is the construction loop: states visited by the teacher,
  then by the grown plan itself, on construction starts (a seed range of its
  own), labelled and condensed, ``rounds`` times. Rollouts are injected (a
  callable), so this layer does not import the physics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np
import pandas as pd

from rplan.lattice import cspace
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.nearest import FilterIndex
from rplan.lattice.world import STEP_DI, STEP_DJ
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.model import Plan
from rplan.plan.plan_params import PolicyParams

FORWARD, TURN_LEFT, TURN_RIGHT = 0, 1, 2
#: Box lattice points the frame may put the box on: on the goal's x axis or its diagonal (the
#: 6-D state has no world orientation, so the frame is fixed by the box-goal vector alone).
_CAND = np.array([(n, 0) for n in range(1, 11)] + [(n, n) for n in range(1, 8)], dtype=float)
_CAND_BIAS = np.where(_CAND[:, 1] == 0, 0.0, 1e-6)  # axis before diagonal on ties
_NEIGH = np.array([(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1) if i or j], dtype=float)


@dataclass(frozen=True)
class TeacherParams:
    """Parameters of :class:`LatticeTeacher`.

    ``cell``: the plan's lattice cell (px); below ``cell_min_frac`` cells
    the box is one small lattice step (at least a quarter cell) from the
    goal; ``align_deg``: a lattice forward is labelled ``forward`` when its
    target lies within this of the heading, else a turn; the target of a
    move is ``lookahead_cells`` ahead on the lattice line through the
    robot's point (of a push: the box's next point).
    """

    cell: float = 20.0
    cell_min_frac: float = 0.8
    align_deg: float = 3.0
    lookahead_cells: float = 1.5


def _polar(d: np.ndarray, a_deg: np.ndarray) -> np.ndarray:
    a = np.radians(a_deg)
    return np.stack([d * np.cos(a), d * np.sin(a)], axis=-1)


def _rot(v: np.ndarray, phi: np.ndarray) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def lattice_frames(states: np.ndarray, p: TeacherParams) -> dict[str, np.ndarray]:
    """The lattice of each state (origin at the goal, the box on its axis or diagonal point nearest in scale), in the robot's frame (robot at the origin, heading 0).

    Returns ``goal``, ``box`` (px), ``phi`` (rad), ``c`` (px), the box's
    lattice point ``bij``, the robot's ``rij`` and heading index ``k``.
    """
    s = np.asarray(states, float)
    box, goal = _polar(s[:, 0], s[:, 1]), _polar(s[:, 2], s[:, 3])
    v = box - goal
    n = np.hypot(v[:, 0], v[:, 1])
    lo = p.cell_min_frac * p.cell
    va = np.arctan2(v[:, 1], v[:, 0])
    cn = np.hypot(_CAND[:, 0], _CAND[:, 1])
    c = n[:, None] / cn[None, :]
    phi = np.remainder(va[:, None] - np.arctan2(_CAND[:, 1], _CAND[:, 0])[None, :] + math.pi, 2 * math.pi) - math.pi
    cost = np.abs(c / p.cell - 1.0) + _CAND_BIAS[None, :]
    best = np.argmin(cost, axis=1)
    r = np.arange(len(s))
    bij, phi_b, c_b = _CAND[best].copy(), phi[r, best], c[r, best]
    small = n < lo  # the box near the goal: one small step along the nearest direction
    if small.any():
        kk = np.round(va[small] / (math.pi / 4)).astype(int) % 8
        d = np.stack([STEP_DI[kk], STEP_DJ[kk]], axis=-1).astype(float)
        bij[small] = d
        phi_b[small] = np.remainder(va[small] - np.arctan2(d[:, 1], d[:, 0]) + math.pi, 2 * math.pi) - math.pi
        c_b[small] = np.maximum(n[small], 0.25 * p.cell) / np.hypot(d[:, 0], d[:, 1])
    x = _rot(-goal, -phi_b) / c_b[:, None]
    rij = np.round(x)
    on_box = np.all(rij == bij, axis=1)
    if on_box.any():
        cand = bij[on_box][:, None, :] + _NEIGH[None, :, :]
        j = np.argmin(((cand - x[on_box][:, None, :]) ** 2).sum(-1), axis=1)
        rij[on_box] = cand[np.arange(on_box.sum()), j]
    k = np.round(np.remainder(-phi_b, 2 * math.pi) / (math.pi / 4)).astype(np.int64) % 8
    return {"goal": goal, "box": box, "phi": phi_b, "c": c_b, "bij": bij, "rij": rij, "k": k}


def lattice_states(f: dict[str, np.ndarray], cell: float) -> np.ndarray:
    """The plan-unit lattice states of :func:`lattice_frames` results."""
    return cspace.features(f["rij"] * cell, f["k"] * 45.0, f["bij"] * cell, np.zeros(2))


class LatticeTeacher:
    """Labels continuous states with behaviours through a lattice plan (see the module docstring)."""

    def __init__(self, plan: Plan, params: TeacherParams = TeacherParams()) -> None:
        self.params = params
        self.lattice_policy = FilterPolicy(PolicyParams()).fit(plan)

    def label(self, states) -> np.ndarray:
        """Behaviour codes for ``(n, 6)`` continuous states."""
        s = np.atleast_2d(np.asarray(states, float))
        out = np.empty(len(s), np.int64)
        for a in range(0, len(s), 4096):
            out[a:a + 4096] = self._label(s[a:a + 4096])
        return out

    def _label(self, s: np.ndarray) -> np.ndarray:
        p = self.params
        f = lattice_frames(s, p)
        bstar = self.lattice_policy.predict(lattice_states(f, p.cell))
        k = f["k"]
        step = np.stack([STEP_DI[k], STEP_DJ[k]], axis=-1).astype(float)
        nxt = f["rij"] + step
        push = np.all(nxt == f["bij"], axis=1)
        c = f["c"][:, None]
        box_target = f["goal"] + _rot((f["bij"] + step) * c, f["phi"])
        # a move: pursue the point lookahead_cells ahead on the lattice line through the robot's point
        p0 = f["goal"] + _rot(f["rij"] * c, f["phi"])
        ang = f["phi"] + k * (math.pi / 4)
        u = np.stack([np.cos(ang), np.sin(ang)], axis=-1)
        t = -(p0 * u).sum(-1, keepdims=True) + p.lookahead_cells * c
        target = np.where(push[:, None], box_target, p0 + t * u)
        e_fwd = np.degrees(np.arctan2(target[:, 1], target[:, 0]))
        turn = np.where(bstar == TURN_LEFT, 1, -1)
        e_turn = np.degrees(np.remainder(f["phi"] + (k + turn) * (math.pi / 4) + math.pi, 2 * math.pi) - math.pi)
        e = np.where(bstar == FORWARD, e_fwd, e_turn)
        side = np.where(e > 0, TURN_LEFT, TURN_RIGHT)
        return np.where((bstar == FORWARD) & (np.abs(e) <= p.align_deg), FORWARD, side).astype(np.int64)

    def step(self, state) -> int:
        """The teacher as a policy (one state)."""
        return int(self.label(np.asarray(state, float)[None, :])[0])

    def reset(self) -> None:
        """No episode state."""


class Recorder:
    """A policy that records the states it is asked about (``step`` protocol).

    With ``explore > 0`` it holds a random behaviour for ``hold`` ticks with
    that probability per tick (drawn from ``rng``): the recorded states then
    include the ones a recovery starts from.
    """

    def __init__(self, policy, explore: float = 0.0, rng: np.random.Generator | None = None, hold: int = 5) -> None:
        self.policy = policy
        self.states: list[np.ndarray] = []
        self.explore, self.hold = float(explore), int(hold)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self._left, self._b = 0, 0

    def reset(self) -> None:
        reset = getattr(self.policy, "reset", None)
        if callable(reset):
            reset()

    def step(self, state):
        self.states.append(np.asarray(state, float).copy())
        if self._left == 0 and self.explore > 0 and self.rng.random() < self.explore:
            self._left, self._b = self.hold, int(self.rng.integers(3))
        if self._left > 0:
            self._left -= 1
            return self._b
        out = self.policy.step(state)
        return out[0] if isinstance(out, tuple) else out


def _nearest_dbm(plan: Plan, states: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Row index into ``plan.dbms`` of the DBM of behaviour ``labels[i]`` whose filter is nearest ``states[i]``."""
    pol = FilterPolicy(PolicyParams()).fit(plan)
    pb = pol.dbm_behaviour_[pol.prototype_dbm_]
    out = np.full(len(states), -1, np.int64)
    for b in np.unique(labels):
        m, rows = pb == b, labels == b
        if not m.any():
            raise ValueError(f"the plan has no DBM of behaviour {b}")
        idx = FilterIndex(pol.prototypes_[m], pol.dbm_rank_[pol.prototype_dbm_[m]], pol.prototype_dbm_[m],
                          pol.angle_weight_)
        bi = idx.query(states[rows], False)[0]
        out[rows] = pol.prototype_dbm_[m][bi]
    return out


def with_states(plan: Plan, states: np.ndarray, labels: np.ndarray, info: dict | None = None) -> Plan:
    """A new plan version whose filters also hold ``states``, each in the nearest DBM of its label."""
    g = _nearest_dbm(plan, states, labels)
    add = pd.DataFrame(states, columns=list(STATE_COLUMNS))
    add.insert(0, "sbm", plan.dbms.sbm.to_numpy()[g])
    add.insert(1, "dbm", plan.dbms.dbm.to_numpy()[g])
    add.insert(2, "support", 0)
    protos = pd.concat([plan.prototypes, add[list(plan.prototypes.columns)]], ignore_index=True)
    order = np.lexsort((np.arange(len(protos)), protos.dbm.to_numpy(), protos.sbm.to_numpy()))
    protos = protos.iloc[order].reset_index(drop=True)
    dbms = plan.dbms.copy()
    counts = protos.groupby(["sbm", "dbm"]).size()
    dbms["n_prototypes"] = counts.reindex(pd.MultiIndex.from_frame(dbms[["sbm", "dbm"]])).fillna(0).astype(np.int64).to_numpy()
    params = dict(plan.params)
    summary = dict(plan.summary)
    prev = summary.get("teacher_states", 0)
    summary["teacher_states"] = int(prev + len(states))
    summary["prototypes"] = int(len(protos))
    if info:
        params["teacher"] = info
    return Plan(dbms, protos, params, dict(plan.provenance), plan.table1.copy(), summary, dict(plan.stats))


def condense(plan: Plan, states: np.ndarray, labels: np.ndarray, passes: int = 3, info: dict | None = None) -> Plan:
    """Add the labelled states the plan decides differently from their label, re-checking ``passes`` times.

    Each pass adds every still-misdecided state that is not within
    ``1e-9`` of an earlier one (a batch form of Hart's condensed nearest
    neighbour); states the grown plan already decides as labelled stay out.
    """
    states = np.asarray(states, float)
    labels = np.asarray(labels, np.int64)
    for _ in range(passes):
        pred = FilterPolicy(PolicyParams()).fit(plan).predict(states) if len(states) else labels
        wrong = pred != labels
        if not wrong.any():
            break
        _, first = np.unique(np.round(states[wrong], 6), axis=0, return_index=True)
        pick = np.flatnonzero(wrong)[np.sort(first)]
        plan = with_states(plan, states[pick], labels[pick], info)
        keep = np.ones(len(states), bool)
        keep[pick] = False
        states, labels = states[keep], labels[keep]
    return plan


def turned(states: np.ndarray, copies: int, spread_deg: float, rng: np.random.Generator) -> np.ndarray:
    """``states`` plus ``copies`` copies of each with the robot turned in place by a uniform
    angle within ``spread_deg`` (the bearings ``a_rb``, ``a_rg`` shift; ``a_bg`` does not)."""
    if copies <= 0 or not len(states):
        return states
    rep = np.repeat(states, copies, axis=0)
    d = rng.uniform(-spread_deg, spread_deg, len(rep))
    rep[:, 1] = cspace.wrap_deg(rep[:, 1] - d) + 0.0
    rep[:, 3] = np.where(rep[:, 2] > 0, cspace.wrap_deg(rep[:, 3] - d) + 0.0, 0.0)
    return np.concatenate([states, rep])


def aggregate(plan: Plan, rollout: Callable[[object, int], None], starts: Iterable[int], rounds: int = 3,
              params: TeacherParams = TeacherParams(), log=None, copies: int = 0, spread_deg: float = 30.0,
              seed: int = 0, explore: float = 0.0) -> Plan:
    """Grow ``plan`` with teacher-labelled states (see the module docstring).

    ``rollout(policy, start)`` runs one episode of ``policy`` (``step``
    protocol) from construction start ``start``; round 0 runs the teacher,
    rounds ``1..rounds`` the grown plan. Every visited state, and ``copies``
    turned copies of it (:func:`turned`, angles drawn from
    ``default_rng(seed)``, which also draws the ``explore`` behaviours of
    :class:`Recorder`), is labelled by :class:`LatticeTeacher` on the
    *original* lattice plan.
    """
    rng = np.random.default_rng(seed)
    teacher = LatticeTeacher(plan, params)
    info = {"teacher": "lattice", "rounds": int(rounds), "copies": int(copies), "spread_deg": float(spread_deg),
            "seed": int(seed), "explore": float(explore), **{k: float(v) for k, v in params.__dict__.items()}}
    starts = list(starts)
    grown = plan
    for r in range(rounds + 1):
        rec = Recorder(teacher if r == 0 else FilterPolicy(PolicyParams()).fit(grown), explore, rng)
        for s in starts:
            rollout(rec, s)
        states = turned(np.asarray(rec.states), copies, spread_deg, rng)
        labels = teacher.label(states)
        grown = condense(grown, states, labels, info=info)
        if log is not None:
            log(f"round {r}: {len(states)} states visited, filters {len(grown.prototypes)}")
    return grown
