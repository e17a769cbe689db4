"""Benchmark of the pymunk validation world: episodes of 60 simulated s per minute.

Every episode runs the full 60 s (success, no_progress and lost_box are
disabled) so the number is episodes-of-60-s per wall-clock minute. Target:
>= 1,000 per minute on 2 cores.

    .venv/bin/python bench/bench_simulation.py [--episodes 240] [--workers 2]

Prints a table: single process and ``--workers`` processes (run_chunk over
a ProcessPoolExecutor), for a numpy-vectorised and a pure-Python cheap
policy, then a per-episode cost breakdown (physics steps, state features,
policy call, the rest of the loop).
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from rplan.cspace import features  # noqa: E402
from rplan.simulation import EpisodeConfig, PhysicsParams, build_world, run_episode  # noqa: E402
from rplan.validation import run_chunk, unseen_suite  # noqa: E402

# Full-length episodes: tau = 0 (never exactly on the goal), no early stops.
BENCH_PARAMS = PhysicsParams(tau=0.0, no_progress_s=math.inf, lost_box_margin=math.inf)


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


def _worker(args):
    configs, idx, policy_name = args
    c0 = time.process_time()
    m, _ = run_chunk(configs, idx, POLICIES[policy_name](), BENCH_PARAMS, seed=0)
    return len(m), float(m["time_s"].sum()), time.process_time() - c0


def bench_serial(configs, policy_name):
    t0 = time.perf_counter()
    c0 = time.process_time()
    m, _ = run_chunk(configs, range(len(configs)), POLICIES[policy_name](), BENCH_PARAMS, seed=0)
    wall = time.perf_counter() - t0
    return len(m), float(m["time_s"].sum()), wall, time.process_time() - c0


def bench_parallel(configs, policy_name, workers):
    n = len(configs)
    chunks = [list(range(i, n, workers * 4)) for i in range(workers * 4)]
    ctx = multiprocessing.get_context("fork")
    t0 = time.perf_counter()
    with ProcessPoolExecutor(workers, mp_context=ctx) as ex:
        out = list(ex.map(_worker, [(configs, c, policy_name) for c in chunks]))
    wall = time.perf_counter() - t0
    return sum(o[0] for o in out), sum(o[1] for o in out), wall, sum(o[2] for o in out)


def breakdown(n_episodes: int = 20) -> dict[str, float]:
    """Seconds per 60 s episode of each component, measured in isolation."""
    p = BENCH_PARAMS
    cfg = EpisodeConfig(10.0, 10.0, 30.0, 60.0, 40.0, 100.0, 20.0)
    n_steps = int(round(p.time_limit_s / p.dt))
    n_ticks = int(round(p.time_limit_s * p.control_hz))
    res = {}
    t0 = time.perf_counter()
    for _ in range(n_episodes):
        build_world(cfg, p)
    res["build world"] = (time.perf_counter() - t0) / n_episodes
    w = build_world(cfg, p)
    w.control.velocity = (p.v, 0.0)
    step = w.space.step
    t0 = time.perf_counter()
    for _ in range(n_episodes):
        for _ in range(n_steps):
            step(p.dt)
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
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=240)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    configs = unseen_suite(np.random.default_rng(0), args.episodes)
    print(f"pymunk world benchmark: {args.episodes} episodes of {BENCH_PARAMS.time_limit_s:g} simulated s, "
          f"dt = {BENCH_PARAMS.dt:.4g} s, {BENCH_PARAMS.control_hz:g} Hz control, {os.cpu_count()} CPUs")
    print("episodes/min = wall-clock throughput; per-CPU = episodes per CPU-minute of the workers "
          "(insensitive to other load on the machine); x N = per-CPU * N dedicated cores")
    print(f"{'policy':<14} {'procs':>5} {'episodes':>8} {'wall s':>7} {'CPU s':>7} {'sim s/wall s':>12} "
          f"{'episodes/min':>12} {'per-CPU/min':>11} {'x N procs':>9}")
    for name in POLICIES:
        for workers in (1, args.workers):
            if workers == 1:
                n, sim, wall, cpu = bench_serial(configs, name)
            else:
                n, sim, wall, cpu = bench_parallel(configs, name, workers)
            eps = sim / BENCH_PARAMS.time_limit_s
            print(f"{name:<14} {workers:>5} {n:>8} {wall:>7.2f} {cpu:>7.2f} {sim / wall:>12.0f} "
                  f"{eps / wall * 60:>12.0f} {eps / cpu * 60:>11.0f} {eps / cpu * 60 * workers:>9.0f}")
    print()
    print("per-episode cost breakdown (ms per 60 s episode, single process)")
    res = breakdown()
    total = res["run_episode total (chase_numpy)"]
    for k, v in res.items():
        print(f"  {k:<34} {v * 1e3:8.2f} ms  {100 * v / total:5.1f} %")


if __name__ == "__main__":
    main()
