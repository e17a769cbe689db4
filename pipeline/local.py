"""The local engine: :mod:`pipeline.build_steps`'s stages called in this process, with no Prefect server.

What ``rplan build`` and ``rplan validate`` run when no server is configured (``--engine auto``
without ``PREFECT_API_URL``; ``docs/operations.md`` says when each engine runs and what a Prefect
user sees). The stages, their arguments and their artefacts are the Prefect flows' own
(:mod:`pipeline.flows`); only the bookkeeping differs: no flow or task runs, no Prefect
artifacts, and the log lines go to the run's log file and the terminal through the standard
``logging`` module. Prefect is never imported here.
"""

from __future__ import annotations

import logging
from typing import Any

from . import build_steps, chunks, pool
from .engines import RunnerKind
from .data_dir import data_root
from .presets import DEFAULT_PRESET
from .progress import progress
from .spec import Spec, load_spec

LOGGER = "rplan.build"  # the stages' own lines (Prefect's engine logs them through its run loggers)


class LocalEngine:
    """:class:`pipeline.engines.Engine` as plain calls; validation episodes on spawned processes."""

    name = "local"

    def __init__(self) -> None:
        self.log = logging.getLogger(LOGGER)

    def info(self, msg: str, *args: Any) -> None:
        self.log.info(msg, *args)

    def search_extract(self, spec: Spec, staging: str) -> list:
        return build_steps.search_extract(spec, staging, self.info)

    def search_chunks(self, jobs: list[chunks.Job]) -> list:
        raise ValueError("the dask runner needs the Prefect engine (--engine prefect)")

    def publish_dataset(self, spec: Spec, staging: str, final: str, results: list, started: float) -> str:
        return build_steps.publish_dataset(spec, staging, final, results, started)

    def plan(self, spec: Spec, dataset_dir: str, root: str) -> dict:
        from . import plan_steps  # deferred: scikit-learn and the plan builder only for a build that makes plans

        return plan_steps.build_plan_set(spec, dataset_dir, root, self.info)

    def prepare_validation(self, staging: str, suites_file: str | None, spec: Spec, suite: str | None) -> int:
        from . import validation_steps  # deferred: pymunk and the physics only for a build that validates

        return validation_steps.prepare_validation(staging, suites_file, spec, suite)

    def validate_episodes(self, kind: str, workers: int, address: str | None, staging: str, tasks: list,
                          vspec: Any, traces: list) -> list:
        if kind == "dask":
            raise ValueError("the dask runner needs the Prefect engine (--engine prefect)")
        from . import validation_steps  # deferred: pymunk and the physics only for a build that validates

        total = sum(len(idx) for _, idx in tasks)
        args = [(staging, v, idx, vspec, traces) for v, idx in tasks]
        with progress(total, "validation", unit="episodes", log=self.info) as advance:
            if kind == "threads" or workers <= 1 or len(args) <= 1:
                out = []
                for a in args:
                    out.append(r := validation_steps.stage_validate_chunk(*a))
                    advance(r["episodes"])
                return out
            # one chunk in flight per worker (none queued to run out after a failure), none run here
            n = min(workers, len(args))
            with pool.spawned(n) as ex:
                return pool.run_all(pool.starred(validation_steps.stage_validate_chunk), args, ex, 0, n,
                                    lambda r: advance(r["episodes"]))

    def dashboard(self, root: str, preset: str) -> str:
        return build_steps.dashboard(root, preset)

    def grow(self, spec: Spec, parent_id: str, parent_preset: str, root: str) -> dict:
        from . import grow_steps  # deferred: the physics and the plan builder only for a run that grows

        return grow_steps.grow(spec, parent_id, parent_preset, root, self.info)


def build_plan(spec: str = "paper", overrides: dict[str, Any] | None = None, data_dir: str | None = None,
               runner: RunnerKind | None = None, dask_address: str | None = None) -> dict[str, Any]:
    """:func:`pipeline.flows.build_plan` without Prefect: the same stages, result and build record."""
    s = load_spec(spec, overrides or {})
    result = build_steps.build_stages(LocalEngine(), s, str(data_root(data_dir)), runner or s.runner.kind,
                                dask_address or s.runner.address)
    return build_steps.record_build(spec, overrides, data_dir, s, result)


def grow_plan(spec: str = DEFAULT_PRESET, overrides: dict[str, Any] | None = None,
              data_dir: str | None = None) -> dict[str, Any]:
    """:func:`pipeline.flows.grow_plan` without Prefect."""
    return build_steps.grow_stages(LocalEngine(), load_spec(spec, overrides or {}), str(data_root(data_dir)))


def validate_plan(plan: str = "latest", preset: str = DEFAULT_PRESET, spec: str | None = None,
                  overrides: dict[str, Any] | None = None, suite: str | None = None, configs: str | None = None,
                  out: str | None = None, data_dir: str | None = None, runner: RunnerKind | None = None,
                  ablation: bool | None = None) -> dict[str, Any]:
    """:func:`pipeline.flows.validate_plan` without Prefect."""
    from . import validation_steps  # deferred: as in LocalEngine.validate_episodes

    return validation_steps.validate(LocalEngine(), plan, preset, spec, overrides, suite, configs, out, data_dir,
                                     runner, ablation)[0]
