"""The open-loop baseline policy: a fixed behaviour-code sequence, replayed without looking at the state.

:class:`OpenLoopPolicy` speaks the policy protocol of
:mod:`rplan.physics.bodies` (``reset()``, ``step(state) -> (code, info)``) and
is timed for either execution of :class:`rplan.physics.params.ExecutionParams`.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from rplan.lattice.world import BEHAVIOUR_CODES, FORWARD, STOP, TURN_LEFT
from rplan.physics.params import PhysicsParams


class OpenLoopPolicy:
    """Replays a fixed behaviour-code sequence, ignoring perception.

    ``params`` must be the episode's parameters. With ``execution =
    "lattice"`` (``per_decision``) the policy returns one lattice behaviour
    per decision and the controller executes each exactly as for a plan (the
    same motion layer: the baseline differs only in not looking at the
    state when choosing). With ``execution = "tick"`` each lattice behaviour
    is held for the time of one lattice action: forward ``cell / v``
    seconds, a turn ``turn_deg / omega_deg`` seconds, rounded to whole
    control ticks. After the sequence the policy returns :data:`STOP` (the
    episode then ends with ``stopped`` after ``params.stop_s`` unless the
    box is on the goal).

    Tick mode only: the lattice world (:mod:`rplan.lattice.world`) moves a diagonal
    forward by ``(+-1, +-1)``, i.e. ``cell * sqrt(2)``. Pass
    ``initial_heading_deg`` (a multiple of ``turn_deg``) to replay that
    faithfully: the policy then tracks the lattice heading through the
    sequence and a forward at a diagonal heading lasts ``cell * sqrt(2) / v``
    (rounded to ticks). Without it every forward lasts ``cell / v``. The
    tick counts are ``ticks_per_forward``, ``ticks_per_diagonal``,
    ``ticks_per_turn`` and ``duration_s`` whatever the mode.
    """

    def __init__(
        self,
        behaviours: Sequence[int],
        params: PhysicsParams | None = None,
        cell: float = 20.0,
        turn_deg: float = 45.0,
        initial_heading_deg: float | None = None,
    ) -> None:
        params = params or PhysicsParams()
        codes = [int(b) for b in behaviours]
        bad = [b for b in codes if b not in BEHAVIOUR_CODES]
        if bad:
            raise ValueError(f"OpenLoopPolicy: unknown behaviour codes {sorted(set(bad))}")
        n_fwd = max(1, int(round(cell / params.body.v * params.body.control_hz)))
        n_diag = max(1, int(round(cell * math.sqrt(2.0) / params.body.v * params.body.control_hz)))
        n_turn = max(1, int(round(turn_deg / params.body.omega_deg * params.body.control_hz)))
        k = None
        if initial_heading_deg is not None:
            q = initial_heading_deg / turn_deg
            if abs(q - round(q)) > 1e-9:
                raise ValueError("OpenLoopPolicy: initial_heading_deg must be a multiple of turn_deg")
            k = int(round(q))
        schedule: list[int] = []
        index: list[int] = []
        for i, b in enumerate(codes):
            if b == FORWARD:
                n = n_diag if (k is not None and k % 2 == 1) else n_fwd
            else:
                n = n_turn
                if k is not None:
                    k += 1 if b == TURN_LEFT else -1
            schedule.extend([b] * n)
            index.extend([i] * n)
        self.behaviours = tuple(codes)
        self.ticks_per_forward = n_fwd
        self.ticks_per_diagonal = n_diag
        self.ticks_per_turn = n_turn
        self.duration_s = len(schedule) / params.body.control_hz
        self.per_decision = params.executor.decides_per_behaviour
        if self.per_decision:  # the executor runs one lattice action per decision
            schedule, index = list(codes), list(range(len(codes)))
        self._schedule = tuple(schedule)
        self._index = tuple(index)
        self._k = 0

    def reset(self) -> None:
        self._k = 0

    def step(self, state: np.ndarray) -> tuple[int, dict[str, Any]]:
        k = self._k
        self._k += 1
        if k < len(self._schedule):
            return self._schedule[k], {"plan_index": self._index[k]}
        return STOP, {"plan_index": len(self.behaviours)}
