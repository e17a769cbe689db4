"""Wrappers of :class:`rplan.physics.env.BoxPushEnv`."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd

from rplan.simulation import TRACE_COLUMNS


class RecordEpisode(gym.Wrapper):
    """Keeps the per-tick trace of the current episode (:attr:`trace`).

    Turns on the environment's ``record_ticks`` and collects the rows of
    every step's ``info["ticks_log"]``: one row per control tick, the columns
    of :data:`rplan.simulation.TRACE_COLUMNS` (poses, box velocity, the
    perceived state, the behaviour, the DBM, whether a decision was taken,
    the perceived lattice).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        env.unwrapped.record_ticks = True
        self._rows: list[tuple] = []

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self._rows = list(info.get("ticks_log", ()))
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._rows.extend(info.get("ticks_log", ()))
        return obs, reward, terminated, truncated, info

    @property
    def trace(self) -> pd.DataFrame:
        """The episode so far, one row per control tick."""
        cols = {c: [r[j] for r in self._rows] for j, c in enumerate(TRACE_COLUMNS)}
        trace = pd.DataFrame(cols, columns=list(TRACE_COLUMNS))
        trace["behaviour"] = trace["behaviour"].astype(np.int64)
        trace["decision"] = trace["decision"].astype(bool)
        return trace
