"""The lattice box-pushing world.

Map lattice points ``(i, j)`` sit at ``(i * cell, j * cell)`` px for
``0 <= i < nx_map`` and ``0 <= j < ny_map``. The *world* lattice adds
``margin`` rows and columns on every side: robot and box may stand on any
world point, walls lie beyond. The robot has a heading ``k`` in ``0..7``
(``theta = 45 deg * k``, counter-clockwise from +x).

Behaviours (codes are used project-wide):

* ``0`` forward: one lattice step along the heading (diagonals move by
  ``(+-1, +-1)``); a box on the target point is pushed one step the same way.
  Not applicable if robot or box would leave the world.
* ``1`` turn_left: ``k + 1 mod 8``;  ``2`` turn_right: ``k - 1 mod 8``.

A world *state* (for a fixed goal) is encoded as one integer
``((robot_cell * 8) + k) * n_cells + box_cell`` so that the whole state
graph lives in flat numpy arrays.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from rplan.lattice import cspace

BEHAVIOURS: tuple[str, ...] = ("forward", "turn_left", "turn_right")
FORWARD, TURN_LEFT, TURN_RIGHT = 0, 1, 2
#: The behaviour codes, in tie-break order; STOP: no behaviour (an open loop that ran out, nothing to do).
BEHAVIOUR_CODES: tuple[int, ...] = (FORWARD, TURN_LEFT, TURN_RIGHT)
STOP = -1
N_HEADINGS = 8
HEADING_DEG = 45.0
# Lattice offset of one forward step for each heading k.
STEP_DI = np.array([1, 1, 0, -1, -1, -1, 0, 1], dtype=np.int64)
STEP_DJ = np.array([0, 1, 1, 1, 0, -1, -1, -1], dtype=np.int64)

# The paper's map: 120 x 80 px (its 80 x 120), a 20 px lattice, two steps of open floor beyond it.
PAPER_WIDTH_PX = 120
PAPER_HEIGHT_PX = 80
PAPER_CELL_PX = 20
PAPER_MARGIN = 2
#: The paper's map as (xmin, ymin, xmax, ymax) px.
PAPER_MAP_BOUNDS = (0.0, 0.0, float(PAPER_WIDTH_PX), float(PAPER_HEIGHT_PX))
#: The paper's world (map plus margin) as (xmin, ymin, xmax, ymax) px: the default physics arena.
PAPER_ARENA = (-float(PAPER_MARGIN * PAPER_CELL_PX), -float(PAPER_MARGIN * PAPER_CELL_PX),
               float(PAPER_WIDTH_PX + PAPER_MARGIN * PAPER_CELL_PX), float(PAPER_HEIGHT_PX + PAPER_MARGIN * PAPER_CELL_PX))
@dataclass(frozen=True)
class World:
    """Geometry of the lattice world (all sizes in px)."""

    width_px: int = PAPER_WIDTH_PX
    height_px: int = PAPER_HEIGHT_PX
    cell: int = PAPER_CELL_PX
    margin: int = PAPER_MARGIN

    def __post_init__(self) -> None:
        if self.cell <= 0 or self.width_px <= 0 or self.height_px <= 0:
            raise ValueError("world sizes must be positive")
        if self.width_px % self.cell or self.height_px % self.cell:
            raise ValueError("cell must divide the map width and height")
        if self.margin < 0:
            raise ValueError("margin must be >= 0")

    # --- lattice sizes -------------------------------------------------
    @property
    def nx_map(self) -> int:
        return self.width_px // self.cell + 1

    @property
    def ny_map(self) -> int:
        return self.height_px // self.cell + 1

    @property
    def nx(self) -> int:
        return self.nx_map + 2 * self.margin

    @property
    def ny(self) -> int:
        return self.ny_map + 2 * self.margin

    @property
    def n_cells(self) -> int:
        return self.nx * self.ny

    @property
    def n_states(self) -> int:
        return self.n_cells * N_HEADINGS * self.n_cells

    @property
    def default_angle_weight(self) -> float:
        """The default lambda of the distance D (px per degree): a 45 deg turn weighs like one lattice step."""
        return self.cell / HEADING_DEG

    # --- encoding ------------------------------------------------------
    def cell_index(self, i, j) -> np.ndarray:
        """World-lattice point (i, j) (map units, may be negative) -> cell id."""
        return (np.asarray(i) + self.margin) + self.nx * (np.asarray(j) + self.margin)

    def cell_ij(self, c) -> tuple[np.ndarray, np.ndarray]:
        c = np.asarray(c)
        return c % self.nx - self.margin, c // self.nx - self.margin

    def in_world(self, i, j) -> np.ndarray:
        i = np.asarray(i)
        j = np.asarray(j)
        m = self.margin
        return (i >= -m) & (i < self.nx_map + m) & (j >= -m) & (j < self.ny_map + m)

    def in_map(self, i, j) -> np.ndarray:
        i = np.asarray(i)
        j = np.asarray(j)
        return (i >= 0) & (i < self.nx_map) & (j >= 0) & (j < self.ny_map)

    def encode(self, robot_i, robot_j, heading, box_i, box_j) -> np.ndarray:
        rc = self.cell_index(robot_i, robot_j).astype(np.int64)
        bc = self.cell_index(box_i, box_j).astype(np.int64)
        return (rc * N_HEADINGS + np.asarray(heading, dtype=np.int64)) * self.n_cells + bc

    def decode(self, s) -> tuple[np.ndarray, ...]:
        """state id -> (robot_i, robot_j, heading, box_i, box_j)."""
        s = np.asarray(s, dtype=np.int64)
        bc = s % self.n_cells
        rk = s // self.n_cells
        k = rk % N_HEADINGS
        rc = rk // N_HEADINGS
        ri, rj = self.cell_ij(rc)
        bi, bj = self.cell_ij(bc)
        return ri, rj, k, bi, bj

    @cached_property
    def pose_table(self) -> np.ndarray:
        """``(5, n_states)`` int16 :meth:`decode` of every state id (rows robot_i, robot_j, heading,
        box_i, box_j): gathering from it is cheaper than decoding again."""
        t = np.stack(self.decode(np.arange(self.n_states, dtype=np.int64))).astype(np.int16)
        t.setflags(write=False)
        return t

    # --- dynamics ------------------------------------------------------
    def step(self, robot_i, robot_j, heading, box_i, box_j, action):
        """Apply behaviours to poses, vectorised.

        Returns ``(robot_i, robot_j, heading, box_i, box_j, applicable)``;
        where not applicable the poses are returned unchanged.
        """
        ri, rj, k, bi, bj, a = (np.asarray(x, dtype=np.int64) for x in (robot_i, robot_j, heading, box_i, box_j, action))
        ri, rj, k, bi, bj, a = np.broadcast_arrays(ri, rj, k, bi, bj, a)
        fwd = a == FORWARD
        nri = np.where(fwd, ri + STEP_DI[k], ri)
        nrj = np.where(fwd, rj + STEP_DJ[k], rj)
        push = fwd & (nri == bi) & (nrj == bj)
        nbi = np.where(push, bi + STEP_DI[k], bi)
        nbj = np.where(push, bj + STEP_DJ[k], bj)
        nk = np.where(a == TURN_LEFT, (k + 1) % N_HEADINGS, np.where(a == TURN_RIGHT, (k - 1) % N_HEADINGS, k))
        ok = self.in_world(nri, nrj) & self.in_world(nbi, nbj) & (a >= 0) & (a < 3)
        return (
            np.where(ok, nri, ri),
            np.where(ok, nrj, rj),
            np.where(ok, nk, k),
            np.where(ok, nbi, bi),
            np.where(ok, nbj, bj),
            ok,
        )

    @cached_property
    def successors(self) -> np.ndarray:
        """``(n_states, 3)`` successor state ids; -1 where not applicable or invalid.

        Independent of the goal. Invalid states (robot on the box) have no
        successors.
        """
        s = np.arange(self.n_states, dtype=np.int64)
        ri, rj, k, bi, bj = self.decode(s)
        valid = ~((ri == bi) & (rj == bj))
        out = np.full((self.n_states, 3), -1, dtype=np.int64)
        for a in range(3):
            nri, nrj, nk, nbi, nbj, ok = self.step(ri, rj, k, bi, bj, a)
            ok &= valid
            out[:, a] = np.where(ok, self.encode(nri, nrj, nk, nbi, nbj), -1)
        out.setflags(write=False)
        return out

    @cached_property
    def valid_states(self) -> np.ndarray:
        ri, rj, _, bi, bj = self.decode(np.arange(self.n_states))
        v = ~((ri == bi) & (rj == bj))
        v.setflags(write=False)
        return v

    # --- geometry ------------------------------------------------------
    def px(self, i) -> np.ndarray:
        return np.asarray(i, dtype=float) * self.cell

    def state_features(self, states, goal_i, goal_j) -> np.ndarray:
        """6-D features of world states for a goal map point."""
        ri, rj, k, bi, bj = self.decode(states)
        return cspace.features(
            np.stack([self.px(ri), self.px(rj)], axis=-1),
            k * HEADING_DEG,
            np.stack([self.px(bi), self.px(bj)], axis=-1),
            np.array([goal_i * self.cell, goal_j * self.cell], dtype=float),
        )

    def goal_states(self, goal_i, goal_j) -> np.ndarray:
        """All valid state ids with the box on the goal."""
        bc = int(self.cell_index(goal_i, goal_j))
        rk = np.arange(self.n_cells * N_HEADINGS, dtype=np.int64)
        s = rk * self.n_cells + bc
        return s[self.valid_states[s]]
