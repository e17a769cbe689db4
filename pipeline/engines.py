"""What runs the stages: the :class:`Engine` protocol :mod:`pipeline.build_steps` and
:mod:`pipeline.plan_steps` / :mod:`pipeline.validation_steps` call, and the task runners' names.

Two engines implement it: :class:`pipeline.local.LocalEngine` (plain calls in the command's
process) and :class:`pipeline.flows.PrefectEngine` (Prefect tasks of a flow run).
"""

from __future__ import annotations

from typing import Any, Literal, Protocol

from .chunks import Job
from .spec import Spec

RunnerKind = Literal["threads", "processes", "dask"]


class Engine(Protocol):
    """What runs the stages: each method is one unit of work (a Prefect task, or a plain call)."""

    name: str

    def info(self, msg: str, *args: Any) -> None: ...
    def search_extract(self, spec: Spec, staging: str) -> list: ...
    def search_chunks(self, jobs: list[Job]) -> list: ...
    def publish_dataset(self, spec: Spec, staging: str, final: str, results: list, started: float) -> str: ...
    def plan(self, spec: Spec, dataset_dir: str, root: str) -> dict: ...
    def prepare_validation(self, staging: str, suites_file: str | None, spec: Spec, suite: str | None) -> int: ...
    def validate_episodes(self, kind: str, workers: int, address: str | None, staging: str, tasks: list,
                          vspec: Any, traces: list) -> list: ...
    def dashboard(self, root: str, preset: str) -> str: ...
    def grow(self, spec: Spec, parent_id: str, parent_preset: str, root: str) -> dict: ...
