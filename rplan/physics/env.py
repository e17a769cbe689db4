"""``rplan/BoxPush-v0``: the pymunk world as a Gymnasium environment.

:class:`rplan.physics.episode.Episode` is the tick engine of one episode (the
protocol of :mod:`rplan.physics.bodies`). :class:`BoxPushEnv` exposes it one
*decision* per ``step``: the action, a behaviour (``Discrete(3)``: forward, left, right;
``STOP = -1`` is accepted too), runs to completion at the configured
execution (``"lattice"``: its lattice transition; ``"tick"``: one tick).

* Observation: the perceived 6-D state the policy is given at the next
  decision (``world_poses=True``: ``{"state", "poses"}``, :data:`POSE_COLUMNS`
  in world px); at the end, the true raw state.
* Reward 1 on reaching the goal, else 0. ``terminated``: success,
  ``left_arena``, ``lost_box``; ``truncated``: the other failures.
* ``info``: ``success``, ``failure``, ``t``, ``ticks``, ``decisions``; of the
  last decision ``requested`` / ``behaviour`` (asked / executed),
  ``provenance`` (:func:`rplan.physics.decisions.decide`; the episode's counts per
  provenance are :meth:`~rplan.physics.episode.Episode.stats`' ``prov_<provenance>``), ``sbm``, ``dbm``,
  ``distance`` (the agent's :class:`~rplan.physics.decisions.Decision`), ``clamped``,
  ``blocked``; ``ticks_log`` (trace rows) with ``record_ticks``.
* ``reset(seed=, options={"config": EpisodeConfig | row})``; else the
  constructor's configuration, else a draw from the start distribution
  ``starts`` (``rng -> EpisodeConfig``) with ``np_random`` (which also draws
  the sensor noise). The env knows no suite: ``rplan/BoxPush-v0`` is made by
  :func:`rplan.physics.suites.make_env`, whose default start distribution is
  the ``unseen`` suite.
"""

from __future__ import annotations

import math
from typing import Any, Callable, ClassVar, Mapping

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from rplan.lattice.cspace import features_one, wrap_deg
from rplan.physics.bodies import EpisodeConfig
from rplan.physics.episode import Episode
from rplan.physics.params import PhysicsParams

__all__ = ["ARENA_LIMIT_PX", "POSE_COLUMNS", "TERMINAL_FAILURES", "BoxPushEnv", "StartDistribution", "as_config",
           "frame"]

#: A start distribution: ``rng -> EpisodeConfig`` (the env's ``np_random`` is passed).
StartDistribution = Callable[[np.random.Generator], EpisodeConfig]
TERMINAL_FAILURES = ("left_arena", "lost_box")
POSE_COLUMNS = ("robot_x", "robot_y", "heading_deg", "box_x", "box_y", "goal_x", "goal_y")
#: Arenas must lie within +-ARENA_LIMIT_PX: distances (also lattice-perceived, up to 1.25x) then
#: stay below the observation space's finite bound.
ARENA_LIMIT_PX = 1.0e5
_D = 10.0 * ARENA_LIMIT_PX
_LOW = np.array([0.0, -180.0, 0.0, -180.0, 0.0, -180.0])
_HIGH = np.array([_D, 180.0, _D, 180.0, _D, 180.0])


def as_config(config: EpisodeConfig | Mapping[str, Any]) -> EpisodeConfig:
    """An :class:`EpisodeConfig` from itself or a configuration row (validation column names)."""
    config = config if isinstance(config, EpisodeConfig) else EpisodeConfig.from_mapping(config)
    if not all(abs(x) <= ARENA_LIMIT_PX for x in config.arena):
        raise ValueError(f"arena {config.arena} beyond +-{ARENA_LIMIT_PX:g} px")
    return config


class BoxPushEnv(gym.Env):
    """The box-pushing world, one behaviour per step (see the module docstring).

    ``config``: a fixed configuration (``EpisodeConfig`` or row) for every
    reset, else ``starts`` (:data:`StartDistribution`) is drawn from. ``params``: the
    :class:`PhysicsParams`. ``world_poses``: add the world poses to the
    observation. ``render_mode="rgb_array"``: :meth:`render` returns a frame.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, config: EpisodeConfig | Mapping[str, Any] | None = None, params: PhysicsParams | None = None,
                 starts: StartDistribution | None = None, world_poses: bool = False,
                 render_mode: str | None = None, record_ticks: bool = False) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}")
        if starts is not None and not callable(starts):
            raise ValueError(f"starts must be a callable rng -> EpisodeConfig, got {type(starts).__name__}")
        self.params = params or PhysicsParams()
        self.config = None if config is None else as_config(config)
        self.starts = starts
        self.world_poses, self.render_mode, self.record_ticks = bool(world_poses), render_mode, bool(record_ticks)
        self.action_space = spaces.Discrete(3)
        state_space = spaces.Box(low=_LOW, high=_HIGH, dtype=np.float64)
        self.observation_space = state_space
        if self.world_poses:
            poses = spaces.Box(low=-_D, high=_D, shape=(len(POSE_COLUMNS),), dtype=np.float64)
            self.observation_space = spaces.Dict({"state": state_space, "poses": poses})
        self.episode: Episode | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        if options.get("config") is not None:
            config = as_config(options["config"])
        elif self.config is not None:
            config = self.config
        elif self.starts is not None:
            config = as_config(self.starts(self.np_random))
        else:
            raise ValueError("BoxPushEnv.reset: no configuration (pass config, starts or options={'config': ...})")
        ep = self.episode = Episode(config, self.params, self.np_random, self.record_ticks)
        ep.advance()
        return self._obs(), self._info()

    def step(self, action):
        ep = self.episode
        if ep is None:
            raise RuntimeError("BoxPushEnv.step before reset")
        if ep.over:
            raise RuntimeError("BoxPushEnv.step after the episode ended: call reset")
        ep.rows = []
        ep.act(action)
        ep.advance()
        terminated = ep.success or ep.failure in TERMINAL_FAILURES
        truncated = bool(ep.failure) and not terminated
        return self._obs(), 1.0 if ep.success else 0.0, bool(terminated), bool(truncated), self._info()

    def _obs(self):
        ep = self.episode
        c = ep.config
        if ep.over:
            state = features_one(ep.rx, ep.ry, math.degrees(ep.world.robot.angle), ep.bx, ep.by, c.goal_x, c.goal_y)
        else:
            state = ep.obs
        state = np.asarray(state, dtype=np.float64)
        if not self.world_poses:
            return state
        heading = float(wrap_deg(math.degrees(ep.world.robot.angle)))
        poses = np.array([ep.rx, ep.ry, heading, ep.bx, ep.by, c.goal_x, c.goal_y], dtype=np.float64)
        return {"state": state, "poses": poses}

    def _info(self) -> dict[str, Any]:
        ep = self.episode
        inf = ep.info or {}
        out = {"success": bool(ep.success), "failure": ep.failure, "t": ep.step_i * self.params.body.dt,
               "ticks": ep.tick, "decisions": ep.decisions, "requested": ep.requested,
               "behaviour": ep.b if ep.decisions else None, "provenance": ep.provenance,
               "sbm": inf.get("sbm"), "dbm": inf.get("dbm"), "distance": inf.get("distance"),
               "clamped": ep.view.clamped if ep.view is not None else (),
               "blocked": bool(ep.ex.blocked) if ep.ex is not None else False}
        if self.record_ticks:
            out["ticks_log"] = list(ep.rows)
        return out

    def episode_stats(self) -> dict[str, Any]:
        """The current episode's :class:`rplan.physics.bodies.EpisodeResult` fields."""
        if self.episode is None:
            raise RuntimeError("BoxPushEnv.episode_stats before reset")
        return self.episode.stats()

    def render(self):
        if self.render_mode != "rgb_array" or self.episode is None:
            return None
        return frame(self.episode)


_COLOURS = {"floor": (245, 245, 240), "wall": (90, 90, 90), "goal": (60, 170, 80), "box": (180, 120, 50),
            "robot": (50, 90, 200), "nose": (250, 250, 250)}


def frame(ep: Episode, scale: float = 3.0) -> np.ndarray:
    """An RGB frame (uint8, H x W x 3, y up) of the episode's world: walls, goal, box, robot."""
    p, c, w = ep.params, ep.config, ep.world
    m = p.body.wall_margin_px + p.body.wall_thickness
    xmin, ymin, xmax, ymax = c.arena
    xmin, ymin, xmax, ymax = xmin - m, ymin - m, xmax + m, ymax + m
    width, height = int(math.ceil((xmax - xmin) * scale)), int(math.ceil((ymax - ymin) * scale))
    xs = xmin + (np.arange(width) + 0.5) / scale
    ys = ymax - (np.arange(height) + 0.5) / scale
    X, Y = np.meshgrid(xs, ys)
    img = np.empty((height, width, 3), dtype=np.uint8)
    img[:] = _COLOURS["wall"]
    inner = p.body.wall_margin_px
    img[(X >= c.arena[0] - inner) & (X <= c.arena[2] + inner) & (Y >= c.arena[1] - inner)
        & (Y <= c.arena[3] + inner)] = _COLOURS["floor"]
    img[np.hypot(X - c.goal_x, Y - c.goal_y) <= max(p.limits.tau, 1.0 / scale)] = _COLOURS["goal"]
    b = w.box
    ca, sa = math.cos(b.angle), math.sin(b.angle)
    u, v = (X - b.position.x) * ca + (Y - b.position.y) * sa, -(X - b.position.x) * sa + (Y - b.position.y) * ca
    img[(np.abs(u) <= p.body.box_side / 2) & (np.abs(v) <= p.body.box_side / 2)] = _COLOURS["box"]
    r = w.robot
    img[np.hypot(X - r.position.x, Y - r.position.y) <= p.body.robot_radius] = _COLOURS["robot"]
    rr = p.body.robot_radius
    nose = (r.position.x + 0.6 * rr * math.cos(r.angle), r.position.y + 0.6 * rr * math.sin(r.angle))
    img[np.hypot(X - nose[0], Y - nose[1]) <= 0.3 * p.body.robot_radius] = _COLOURS["nose"]
    return img
