"""Training episodes that grow a plan: :func:`grow` runs them in physics and feeds a growth rule.

A growth run (the paper's 3.4; the rules are :mod:`rplan.plan.growth`'s) draws a training suite
(:func:`training_suite`, seeds in :data:`rplan.plan.growth.TUNING_SEEDS`, never a reporting seed),
runs each episode on the ``reactive`` rung (:mod:`rplan.physics.rungs`: raw perception, a decision at
each behaviour's completion, each behaviour a closed loop to its winning filter state) and hands its
decisions, with their ticks, to :class:`rplan.plan.growth.Growth`.

Order of learning. A sequential rule (``literal``) runs one episode at a time on everything learnt
before it. A batched rule (``success_gated`` and the rules built on it) runs ``batch`` episodes
against a frozen snapshot of the policy (on ``map_fn``'s workers, e.g. a process pool), then learns
from them in episode order: the batch size is a parameter of the run (``batch = 1`` is sequential),
and the result depends on it, never on the number of workers. Episode ``i``'s rng is
:func:`rplan.physics.runs.episode_seed` of the run's episode seed and ``i``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pandas as pd

from rplan.physics import ENV_ID
from rplan.physics.agents import PolicyAgent
from rplan.physics.bodies import EpisodeConfig
from rplan.physics.configs import CELL, MAP_BOUNDS
from rplan.physics.metrics import wilson_interval
from rplan.physics.params import PhysicsParams
from rplan.physics.rungs import rung
from rplan.physics.runs import episode_seed
from rplan.physics.suites import lattice_suite, outside_map_suite, unseen_suite
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.growth import TUNING_SEEDS, EpisodeDecisions, GrowthRule
from rplan.plan.growth_policy import Growth
from rplan.plan.model import PlanExecution
from rplan.plan.plan_params import PolicyParams

#: The suites a training run may draw from.
TRAINING_SUITES = ("unseen", "outside_map", "lattice")
#: The rung the training episodes run on.
TRAINING_RUNG = "reactive"
#: Spawn key that keeps a training suite's draw apart from a validation suite of the same seed.
_STREAM = 27
#: Starts drawn at a time per training suite (each chunk its own rng, so every run is a prefix of a longer one).
SUITE_CHUNK = 32
#: Parts a batch is split into per worker: episodes differ in length, so smaller parts, taken one at
#: a time as each worker finishes, keep every worker busy to the batch's end.
PARTS_PER_WORKER = 4
#: The columns of :attr:`GrowthResult.curve`.
CURVE_COLUMNS = ("first", "last", "episodes", "successes", "rate", "lo", "hi", "filter_states")


def training_suite(suites: Sequence[str], episodes: int, seed: int, map_bounds=MAP_BOUNDS,
                   cell: float = CELL) -> pd.DataFrame:
    """``episodes`` training starts, the named suites taking turns (episode ``i`` is of suite ``i % k``).

    ``seed`` must be a tuning seed (:data:`TUNING_SEEDS`): reported figures use the others. Each suite
    is drawn in chunks of :data:`SUITE_CHUNK` starts, chunk ``c`` of the ``j``-th suite named from
    ``default_rng([seed, 27, j, c])`` (not the validation suite of the same seed), so a run of ``n``
    episodes is the first ``n`` of any longer run: a checkpoint of a long run is the run of its length.
    """
    if seed not in TUNING_SEEDS:
        raise ValueError(f"training seed {seed}: must be a tuning seed ({TUNING_SEEDS.start}-{TUNING_SEEDS.stop - 1}); "
                         "seeds from 1000 are for reported figures")
    bad = [s for s in suites if s not in TRAINING_SUITES]
    if bad or not suites:
        raise ValueError(f"training suites {list(suites)}: choose from {', '.join(TRAINING_SUITES)}")
    k = len(suites)
    parts = []
    for j, name in enumerate(suites):
        n = len(range(j, episodes, k))
        chunks = [_suite_chunk(name, np.random.default_rng([seed, _STREAM, j, c]), map_bounds, cell)
                  for c in range(max(1, -(-n // SUITE_CHUNK)))]
        df = pd.concat(chunks, ignore_index=True).iloc[:n]
        parts.append(df.assign(_order=np.arange(n) * k + j))
    out = pd.concat(parts, ignore_index=True).sort_values("_order", kind="stable").drop(columns="_order")
    out.insert(0, "config_index", np.arange(len(out), dtype=np.int64))
    return out.reset_index(drop=True)


def _suite_chunk(name: str, rng: np.random.Generator, map_bounds, cell: float) -> pd.DataFrame:
    """:data:`SUITE_CHUNK` starts of suite ``name`` (outside_map's two subsets taking turns)."""
    n = SUITE_CHUNK
    if name == "unseen":
        return unseen_suite(rng, n, map_bounds=map_bounds)
    if name == "outside_map":
        return _alternate(outside_map_suite(rng, n - n // 2, n // 2, map_bounds=map_bounds), n - n // 2)
    return lattice_suite(rng, n, cell=cell, map_bounds=map_bounds)


def _alternate(df: pd.DataFrame, first: int) -> pd.DataFrame:
    """``df``'s rows with its first ``first`` rows (one subset) and the rest (another) taking turns, so
    that every prefix of a training run (a batch, a checkpoint) holds both subsets in proportion."""
    order = np.empty(len(df), dtype=np.int64)
    order[0::2], order[1::2] = np.arange(first), np.arange(first, len(df))
    return df.iloc[order].reset_index(drop=True)


class _Recorder:
    """A :class:`FilterPolicy`'s ``step`` that records each decision's state, DBM and target row."""

    def __init__(self, policy: FilterPolicy) -> None:
        self.base_ = policy  # rplan.physics.decisions.alternative_behaviour reads the fitted policy here
        self.rows: list[tuple[np.ndarray, int, int, float]] = []

    def step(self, state) -> tuple[int, dict]:
        s = np.asarray(state, float).reshape(1, -1)
        r = self.base_.select_many(s)
        g, j = int(r["dbm_index"][0]), int(r["prototype"][0])
        self.rows.append((s[0].copy(), g, j, float(r["distance"][0])))
        target = tuple(float(v) for v in self.base_.prototypes_[j]) if j >= 0 else None
        return int(r["behaviour"][0]), {"sbm": int(r["sbm"][0]), "dbm": int(r["dbm"][0]),
                                        "distance": float(r["distance"][0]), "target": target}


def run_training_episode(config: EpisodeConfig, policy: FilterPolicy, params: PhysicsParams,
                         rng: np.random.Generator, episode: int) -> EpisodeDecisions:
    """One episode of ``policy`` in ``rplan/BoxPush-v0`` (as :func:`rplan.physics.agents.run_episode`
    runs it) and its decisions, each with the control tick it was taken at."""
    rec = _Recorder(policy)
    agent = PolicyAgent(rec)
    agent.reset()
    env = gym.make(ENV_ID, config=config, params=params, disable_env_checker=True)
    env.unwrapped.np_random = rng
    obs, info = env.reset()
    ticks: list[int] = []
    done = info["success"] or bool(info["failure"])
    while not done:
        ticks.append(int(info["ticks"]))
        obs, _, terminated, truncated, info = env.step(agent.act(obs))
        done = terminated or truncated
    n = len(rec.rows)
    return EpisodeDecisions(
        episode=int(episode), success=bool(info["success"]), ticks=np.asarray(ticks, np.int64),
        states=np.asarray([r[0] for r in rec.rows], float).reshape(n, 6),
        dbm_index=np.asarray([r[1] for r in rec.rows], np.int64),
        target_index=np.asarray([r[2] for r in rec.rows], np.int64),
        distance=np.asarray([r[3] for r in rec.rows], float))


def run_batch(job: tuple) -> list[EpisodeDecisions]:
    """``(policy, rule, configs, params, seed)``: the episode of each row of ``configs``, each with
    what ``rule`` prepares of it (:meth:`GrowthRule.prepare`) against the same ``policy`` (picklable:
    a worker's unit, so it carries only its own rows of the training suite)."""
    policy, rule, configs, params, seed = job
    out = []
    for pos in range(len(configs)):
        row = configs.iloc[pos]
        ci = int(row["config_index"])
        rng = np.random.default_rng(episode_seed(seed, ci))
        ep = run_training_episode(EpisodeConfig.from_mapping(row), policy, params, rng, ci)
        out.append(rule.prepare(policy, ep))
    return out


@dataclass
class GrowthResult:
    """A growth run: the grown policy, the additions, the learning curve and each episode's outcome."""

    policy: FilterPolicy
    additions: pd.DataFrame   # rplan.plan.growth.ADDITION_COLUMNS
    curve: pd.DataFrame       # CURVE_COLUMNS: successes per block of training episodes, 95% Wilson interval
    episodes: pd.DataFrame    # episode, suite, success, decisions, filter_states (after its batch learnt)
    candidates: int           # decision states the rule offered to partial_fit


def training_params(base: PhysicsParams, plan) -> PhysicsParams:
    """The training episodes' physics: ``base`` on the training rung with the plan's execution parameters."""
    return rung(TRAINING_RUNG).params(base, PlanExecution.of(plan.params))


def _split(positions: range, parts: int) -> list[list[int]]:
    return [c.tolist() for c in np.array_split(np.asarray(positions), max(1, min(parts, len(positions)))) if len(c)]


def grow(plan, rule: GrowthRule, configs: pd.DataFrame, params: PhysicsParams, rng: np.random.Generator,
         policy_params: PolicyParams = PolicyParams(), batch: int = 1, block: int = 100, workers: int = 1,
         map_fn: Callable[[Callable, Iterable], Iterable] = map,
         on_batch: Callable[[int], None] | None = None) -> GrowthResult:
    """Grow ``plan`` by ``rule`` over the training episodes ``configs`` (:func:`training_suite`).

    ``params``: the run's physics (:func:`training_params` puts them on the training rung);
    ``rng``: the run's generator (the episodes' seed, and rule (c)'s labeller); ``batch``: episodes
    per frozen snapshot (1 for a sequential rule, whatever is asked); ``workers``: the processes behind
    ``map_fn`` (a batch is split into ``PARTS_PER_WORKER`` parts per worker; 1: no ``map_fn``);
    ``on_batch(n)``: called with each batch's episode count.
    """
    growth = Growth(plan, rule, policy_params)
    run_params = training_params(params, plan)
    seed = int(rng.integers(2**31))
    step = max(1, int(batch)) if rule.batched else 1
    rows = []
    for start in range(0, len(configs), step):
        part = range(start, min(start + step, len(configs)))
        if len(part) == 1 or workers <= 1:
            done = run_batch((growth.policy, rule, configs.iloc[list(part)], run_params, seed))
        else:
            jobs = [(growth.policy, rule, configs.iloc[p], run_params, seed)
                    for p in _split(part, workers * PARTS_PER_WORKER)]
            done = [ep for res in map_fn(run_batch, jobs) for ep in res]
        growth.learn(done, rng)
        rows += [(ep.episode, str(configs.suite.iat[ep.episode]), ep.success, len(ep), growth.filter_states)
                 for ep in done]
        if on_batch is not None:
            on_batch(len(part))
    episodes = pd.DataFrame(rows, columns=["episode", "suite", "success", "decisions", "filter_states"])
    return GrowthResult(growth.policy, growth.additions(), learning_curve(episodes, block), episodes,
                        growth.candidates)


def learning_curve(episodes: pd.DataFrame, block: int) -> pd.DataFrame:
    """Successes per block of ``block`` training episodes, with the 95% Wilson interval and the
    filter states held at the block's end."""
    out = []
    for first in range(0, len(episodes), block):
        part = episodes.iloc[first:first + block]
        k, n = int(part.success.sum()), len(part)
        lo, hi = wilson_interval(k, n)
        out.append((first, first + n - 1, n, k, k / n, lo, hi, int(part.filter_states.iat[-1])))
    return pd.DataFrame(out, columns=list(CURVE_COLUMNS))
