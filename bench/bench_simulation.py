"""Benchmark of the pymunk validation world: episodes of 60 simulated s per minute.

Every episode runs the full 60 s (success, no_progress and lost_box are
disabled) so the number is episodes-of-60-s per wall-clock minute. Target:
>= 3,000 per minute on 2 processes (issue 12). Writes section ``simulation`` of bench/results.json.

    .venv/bin/python bench/bench_simulation.py [--episodes 240] [--workers 2] [--plan DIR]
                                               [--execution lattice|tick]

Prints a table: single process and ``--workers`` processes (run_chunk over
a ProcessPoolExecutor), for a numpy-vectorised and a pure-Python cheap
policy and, with ``--plan``, the plan's FilterPolicy and ContextPolicy
(rplan.plan.context_policy; about 50-100 us per query), then a per-episode cost
breakdown (physics steps, state features, policy call, the rest of the
loop). With the default lattice execution the policy is queried once per
completed behaviour (~2 per simulated second), not every tick.
"""

from __future__ import annotations

import argparse
import functools
import math
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from _measure import machine  # noqa: E402
from _results import record  # noqa: E402

from rplan.lattice.cspace import features  # noqa: E402
from rplan.physics.agents import run_episode  # noqa: E402
from rplan.physics.bodies import EpisodeConfig, build_world  # noqa: E402
from rplan.physics.params import PhysicsParams  # noqa: E402
from rplan.physics.runs import run_chunk  # noqa: E402
from rplan.physics.suites import unseen_suite  # noqa: E402

# Full-length episodes: tau = 0 (never exactly on the goal), no early stops.
BENCH_PARAMS = PhysicsParams(tau=0.0, no_progress_s=math.inf, lost_box_margin=math.inf)
# The plan's policies are timed on real episodes (default success and terminations): a plan
# that has put the box on the goal has nothing sensible left to do. Throughput is then
# simulated seconds per wall second, reported as 60 s episodes per minute like the rest.
PLAN_PARAMS = PhysicsParams()


class ChaseBoxNumpy:
    """Face the box, then drive: pushes it around (numpy ``predict``)."""

    def predict(self, states: np.ndarray) -> np.ndarray:
        a = np.asarray(states, dtype=float)[:, 1]
        return np.where(a > 10.0, 1, np.where(a < -10.0, 2, 0)).astype(np.int64)


class ChaseBoxPython:
    """The same policy through ``step`` with plain Python floats."""

    def step(self, state):
        a = float(state[1])
        return (1 if a > 10.0 else 2 if a < -10.0 else 0), None


POLICIES = {"chase_numpy": ChaseBoxNumpy, "chase_python": ChaseBoxPython}
PLAN_DIR: str | None = None


@functools.lru_cache(maxsize=4)
def _plan_policy(kind: str):
    """Loaded and fitted once per process (a plan has ~19,000 filter states)."""
    from rplan import plan as planmod
    from rplan.plan.filter_policy import FilterPolicy
    from rplan.plan.context_policy import ContextPolicy

    p = planmod.load_plan(PLAN_DIR)
    return (ContextPolicy() if kind == "context" else FilterPolicy()).fit(p)


def make_policy(name: str):
    if name in POLICIES:
        return POLICIES[name]()
    return _plan_policy(name.split("_", 1)[1])  # "plan_filter", "plan_context"


def _worker(args):
    configs, idx, policy_name, params, plan_dir = args
    global PLAN_DIR
    PLAN_DIR = plan_dir
    c0 = time.process_time()
    m, _ = run_chunk(configs, idx, make_policy(policy_name), params, seed=0)
    return len(m), float(m["time_s"].sum()), time.process_time() - c0


def bench_serial(configs, policy_name, params=None):
    params = params or BENCH_PARAMS
    pol = make_policy(policy_name)
    t0 = time.perf_counter()
    c0 = time.process_time()
    m, _ = run_chunk(configs, range(len(configs)), pol, params, seed=0)
    wall = time.perf_counter() - t0
    return len(m), float(m["time_s"].sum()), wall, time.process_time() - c0


def bench_parallel(configs, policy_name, workers, params=None):
    params = params or BENCH_PARAMS
    n = len(configs)
    chunks = [list(range(i, n, workers * 4)) for i in range(workers * 4)]
    ctx = multiprocessing.get_context("fork")
    t0 = time.perf_counter()
    with ProcessPoolExecutor(workers, mp_context=ctx) as ex:
        out = list(ex.map(_worker, [(configs, c, policy_name, params, PLAN_DIR) for c in chunks]))
    wall = time.perf_counter() - t0
    return sum(o[0] for o in out), sum(o[1] for o in out), wall, sum(o[2] for o in out)


def breakdown(n_episodes: int = 20, params: PhysicsParams | None = None) -> dict[str, float]:
    """Seconds per 60 s episode of each component, measured in isolation."""
    p = params or BENCH_PARAMS
    cfg = EpisodeConfig(10.0, 10.0, 30.0, 60.0, 40.0, 100.0, 20.0)
    n_steps = int(round(p.limits.time_limit_s / p.body.dt))
    n_ticks = int(round(p.limits.time_limit_s * p.body.control_hz))
    res = {}
    t0 = time.perf_counter()
    for _ in range(n_episodes):
        build_world(cfg, p)
    res["build world"] = (time.perf_counter() - t0) / n_episodes
    w = build_world(cfg, p)
    w.control.velocity = (p.body.v, 0.0)
    step = w.space.step
    t0 = time.perf_counter()
    for _ in range(n_episodes):
        for _ in range(n_steps):
            step(p.body.dt)
    res[f"space.step x{n_steps}"] = (time.perf_counter() - t0) / n_episodes
    state = features((10.0, 10.0), 30.0, (60.0, 40.0), (100.0, 20.0))
    t0 = time.perf_counter()
    for _ in range(n_episodes):
        for _ in range(n_ticks):
            features((10.0, 10.0), 30.0, (60.0, 40.0), (100.0, 20.0))
    res[f"cspace.features x{n_ticks}"] = (time.perf_counter() - t0) / n_episodes
    for name, cls in POLICIES.items():
        pol = cls()
        call = (lambda s, pol=pol: pol.predict(s[None, :])[0]) if hasattr(pol, "predict") else pol.step
        t0 = time.perf_counter()
        for _ in range(n_episodes):
            for _ in range(n_ticks):
                call(state)
        res[f"policy {name} x{n_ticks}"] = (time.perf_counter() - t0) / n_episodes
    t0 = time.perf_counter()
    for _ in range(n_episodes):
        run_episode(cfg, ChaseBoxNumpy(), p)
    res["run_episode total (chase_numpy)"] = (time.perf_counter() - t0) / n_episodes
    return res


def main(argv=None) -> None:
    global PLAN_DIR
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=240)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3, help="runs per row (the median is reported)")
    ap.add_argument("--plan", default=None, help="a saved plan directory: also time its FilterPolicy and ContextPolicy")
    ap.add_argument("--execution", default="lattice", choices=("lattice", "tick"))
    args = ap.parse_args(argv)
    PLAN_DIR = args.plan
    params = PhysicsParams(**{**BENCH_PARAMS.to_dict(), "execution": args.execution})
    configs = unseen_suite(np.random.default_rng(0), args.episodes)
    print(f"pymunk world benchmark: {args.episodes} episodes of {params.limits.time_limit_s:g} simulated s, "
          f"dt = {params.body.dt:.4g} s, {params.body.control_hz:g} Hz control, {params.executor.execution} execution, "
          f"{os.cpu_count()} CPUs")
    print("episodes/min = wall-clock throughput; per-CPU = episodes per CPU-minute of the workers "
          "(insensitive to other load on the machine); x N = per-CPU * N dedicated cores")
    print(f"{'policy':<14} {'procs':>5} {'episodes':>8} {'wall s':>7} {'CPU s':>7} {'sim s/wall s':>12} "
          f"{'episodes/min':>12} {'per-CPU/min':>11} {'x N procs':>9}")
    names = list(POLICIES) + (["plan_filter", "plan_context"] if args.plan else [])
    rows, data = [], []
    mach = machine()
    for name in names:
        for workers in (1, args.workers):
            prm = params if name in POLICIES else PhysicsParams(**{**PLAN_PARAMS.to_dict(), "execution": args.execution})
            runs = [bench_serial(configs, name, prm) if workers == 1 else bench_parallel(configs, name, workers, prm)
                    for _ in range(args.repeat)]
            n, sim = runs[0][0], runs[0][1]
            wall, cpu = float(np.median([r[2] for r in runs])), float(np.median([r[3] for r in runs]))
            eps = sim / params.limits.time_limit_s
            print(f"{name:<14} {workers:>5} {n:>8} {wall:>7.2f} {cpu:>7.2f} {sim / wall:>12.0f} "
                  f"{eps / wall * 60:>12.0f} {eps / cpu * 60:>11.0f} {eps / cpu * 60 * workers:>9.0f}")
            rows.append((f"{name}, {workers} process{'es' if workers > 1 else ''}",
                         f"{eps / wall * 60:,.0f} episodes/min", f"{n} episodes of 60 s in {wall:.1f} s wall (median of {args.repeat}); "
                         f"{eps / cpu * 60:,.0f} per CPU-minute" + ("; target >= 3,000 on 2" if workers > 1 else "")))
            data.append({"policy": name, "workers": workers, "episodes": n, "wall_s": wall, "cpu_s": cpu,
                         "per_min": eps / wall * 60, "per_cpu_min": eps / cpu * 60})
    print()
    print("per-episode cost breakdown (ms per 60 s episode, single process)")
    res = breakdown(params=params)
    total = res["run_episode total (chase_numpy)"]
    for k, v in res.items():
        print(f"  {k:<34} {v * 1e3:8.2f} ms  {100 * v / total:5.1f} %")
    record("simulation", mach, rows, {"runs": data, "breakdown_ms": {k: v * 1e3 for k, v in res.items()},
                                      "execution": args.execution})


if __name__ == "__main__":
    main()
