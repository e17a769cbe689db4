"""Wrappers of :class:`rplan.physics.env.BoxPushEnv`: per-tick tracing, the lattice observation."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pandas as pd

from rplan.physics.bodies import TRACE_COLUMNS


class RecordEpisode(gym.Wrapper):
    """Keeps the per-tick trace of the current episode (:attr:`trace`).

    Turns on the environment's ``record_ticks`` and collects the rows of
    every step's ``info["ticks_log"]``: one row per control tick, the columns
    of :data:`rplan.physics.bodies.TRACE_COLUMNS` (poses, box velocity, the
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


class LatticeObservation(gym.ObservationWrapper):
    """Adds the executor's perceived lattice configuration to the observation.

    The observation becomes ``{"state": <the env's>, "lattice": array}`` with
    :data:`rplan.physics.oracle.LATTICE_FIELDS`: the perceived robot point and
    heading and the box point on the view's goal-anchored lattice, and the
    perceived goal's world position (px). Needs
    :attr:`rplan.physics.params.ExecutionParams.perceives_lattice` (the frame
    the view is anchored at the goal in).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        p = env.unwrapped.params
        if not p.executor.perceives_lattice:
            raise ValueError("LatticeObservation needs execution = 'lattice' and perception = 'lattice'")
        lattice = gym.spaces.Box(low=-np.inf, high=np.inf, shape=(7,), dtype=np.float64)
        self.observation_space = gym.spaces.Dict({"state": env.observation_space, "lattice": lattice})

    def observation(self, observation):
        v = self.env.unwrapped.episode.view
        lat = (np.array([v.vi, v.vj, v.k, v.bi, v.bj, v.ox, v.oy], dtype=np.float64) if v is not None
               else np.full(7, np.nan))
        return {"state": observation, "lattice": lat}
