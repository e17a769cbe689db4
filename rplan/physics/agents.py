"""Agents for :class:`rplan.physics.env.BoxPushEnv`, and :func:`run_episode`.

An agent maps an observation to an action: :class:`PolicyAgent` wraps any
policy of the protocols below and answers :class:`rplan.physics.decisions.Decision`
(the behaviour, the DBM that fired and the plan's alternatives);
:class:`PlanAgent` is one on a plan; :class:`RandomAgent` draws behaviours.
"""

from __future__ import annotations

from typing import Any, Mapping

import gymnasium as gym
import numpy as np

from rplan.lattice.world import BEHAVIOUR_CODES
from rplan.physics import ENV_ID
from rplan.physics.bodies import EpisodeConfig, EpisodeResult
from rplan.physics.decisions import Decision, alternative_behaviour
from rplan.physics.params import PhysicsParams
from rplan.physics.wrappers import LatticeObservation, RecordEpisode
from rplan.plan import Plan
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.plan_params import PolicyParams

_INFO_KEYS = ("behaviour", "sbm", "dbm", "distance", "target")


def policy_mode(policy: Any) -> str:
    """Which protocol ``policy`` speaks (see :class:`PolicyAgent`)."""
    if callable(getattr(policy, "step", None)):
        return "step"
    if callable(getattr(policy, "predict_context", None)) and callable(getattr(policy, "init_context", None)):
        return "context"
    if callable(getattr(policy, "select", None)):
        return "select"
    if callable(getattr(policy, "predict", None)):
        return "predict"
    raise TypeError(
        f"policy {type(policy).__name__} has none of step(state), predict_context(states, ctx), "
        "select(state), predict(states)"
    )


def _as_info(info: Any) -> Mapping[str, Any]:
    """A policy's info as a mapping: dicts pass, dataclass-like objects give their attributes."""
    if info is None:
        return {}
    if isinstance(info, Mapping):
        return info
    return {k: getattr(info, k) for k in _INFO_KEYS if hasattr(info, k)}


def _state_of(obs: Any) -> np.ndarray:
    return obs["state"] if isinstance(obs, Mapping) else obs


class PolicyAgent:
    """Any policy as an agent, by the first method it has:

    1. ``step(state) -> (behaviour, info)`` (stateful; ``info`` may carry
       ``sbm``, ``dbm``, ``distance``);
    2. ``init_context(1)`` once per episode, then ``predict_context(states
       (1, 6), ctx) -> (codes, ctx)`` (the :mod:`rplan.plan.closedloop` protocol);
    3. ``select(state) -> dict`` with ``behaviour`` (else ``predict`` gives
       it) and optionally ``sbm``, ``dbm``, ``distance``, ``target`` (the
       filter state that won: see :mod:`rplan.physics.targets`);
    4. ``predict(states (1, 6))[0]``.

    :meth:`reset` (call it at each episode start) calls the policy's
    ``reset()`` when present. :meth:`act` returns a
    :class:`~rplan.physics.decisions.Decision` whose alternatives are the plan's
    nearest filters of other behaviours (none unless the policy offers
    ``nearest_excluding``, see :func:`rplan.physics.decisions.alternative_behaviour`).

    Online growth (the paper's 3.4, a policy whose ``online`` is true): after each decision the
    agent adds the perceived state to the chosen filter, ``policy.partial_fit(state, dbm_index,
    prototype)`` with the ``dbm_index`` and ``prototype`` (its target's row) of the step's info
    (:meth:`rplan.plan.filter_policy.FilterPolicy.partial_fit`).
    """

    def __init__(self, policy: Any) -> None:
        self.policy = policy
        self.mode = policy_mode(policy)
        self.online = bool(getattr(policy, "online", False))
        if self.online and (self.mode != "step" or not callable(getattr(policy, "partial_fit", None))):
            raise TypeError(f"online policy {type(policy).__name__} needs step(state) and partial_fit(...)")
        self._ctx = None

    def reset(self) -> None:
        reset = getattr(self.policy, "reset", None)
        if callable(reset):
            reset()
        self._ctx = self.policy.init_context(1) if self.mode == "context" else None

    def act(self, obs: Any) -> Decision:
        state = _state_of(obs)
        policy, mode, info = self.policy, self.mode, None
        if mode == "step":
            out = policy.step(state)
            if isinstance(out, tuple):
                b, info = out[0], _as_info(out[1])
            else:
                b = out
        elif mode == "context":
            codes, self._ctx = policy.predict_context(state[None, :], self._ctx)
            b = codes[0]
        elif mode == "select":
            info = _as_info(policy.select(state))
            b = info["behaviour"] if info.get("behaviour") is not None else policy.predict(state[None, :])[0]
        else:
            b = policy.predict(state[None, :])[0]
        if self.online:
            policy.partial_fit(state[None, :], [info["dbm_index"]], [info["prototype"]])
        return Decision(int(b), info, lambda exclude: alternative_behaviour(policy, state, exclude))


class PlanAgent(PolicyAgent):
    """A plan as an agent: a :class:`rplan.plan.Plan` (run by a
    :class:`rplan.plan.filter_policy.FilterPolicy` with ``policy_params``) or an already
    fitted policy (``FilterPolicy``, ``ContextPolicy``, ...)."""

    def __init__(self, plan: Any, policy_params: PolicyParams | None = None) -> None:
        if isinstance(plan, Plan):
            plan = FilterPolicy(policy_params or PolicyParams()).fit(plan)
        super().__init__(plan)


class RandomAgent:
    """Uniformly random behaviours (forward, turn left, turn right), seeded."""

    def __init__(self, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        """No episode state."""

    def act(self, obs: Any) -> int:
        return int(BEHAVIOUR_CODES[int(self.rng.integers(len(BEHAVIOUR_CODES)))])


def as_agent(policy_or_agent: Any) -> Any:
    """An agent (``reset()`` and ``act(obs)``) as it is, any policy as a :class:`PolicyAgent`."""
    a = policy_or_agent
    if callable(getattr(a, "act", None)) and callable(getattr(a, "reset", None)):
        return a
    return PolicyAgent(a)


def run_episode(
    config: EpisodeConfig,
    policy: Any,
    params: PhysicsParams | None = None,
    rng: np.random.Generator | None = None,
    record_trace: bool = False,
) -> EpisodeResult:
    """Simulate one episode of ``policy`` (any :class:`PolicyAgent` protocol) in ``rplan/BoxPush-v0``.

    The state the policy gets is the perceived one (see
    :mod:`rplan.physics.env`). ``rng`` draws the sensor noise (required only
    when noise is on; one draw per tick). Behaviour codes: 0 forward, 1 turn
    left, 2 turn right, -1 (:data:`~rplan.physics.bodies.STOP`) stand still;
    anything else raises ``ValueError``. Deterministic for equal inputs.
    ``record_trace``: the per-tick trace (:class:`RecordEpisode`).
    """
    return run_agent_episode(config, as_agent(policy), params, rng, record_trace)


def run_agent_episode(
    config: EpisodeConfig,
    agent: Any,
    params: PhysicsParams | None = None,
    rng: np.random.Generator | None = None,
    record_trace: bool = False,
) -> EpisodeResult:
    """:func:`run_episode` of an agent (``reset()``, ``act(obs)``); an agent with
    ``needs_lattice_view`` gets the :class:`~rplan.physics.wrappers.LatticeObservation`."""
    params = params or PhysicsParams()
    config.validate(params)
    sd = params.limits.noise_dist_px if config.noise_dist_px is None else config.noise_dist_px
    sa = params.limits.noise_angle_deg if config.noise_angle_deg is None else config.noise_angle_deg
    if (sd > 0 or sa > 0) and rng is None:
        raise ValueError("run_episode: sensor noise is on but no rng was given")
    agent.reset()
    env = gym.make(ENV_ID, config=config, params=params, disable_env_checker=True)
    if getattr(agent, "needs_lattice_view", False):
        env = LatticeObservation(env)
    if record_trace:
        env = RecordEpisode(env)
    if rng is not None:
        env.unwrapped.np_random = rng
    obs, info = env.reset()
    done = info["success"] or bool(info["failure"])
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(obs))
        done = terminated or truncated
    trace = env.trace if record_trace else None
    return EpisodeResult(**env.unwrapped.episode_stats(), trace=trace)
