"""The typed models of the data dir's manifests and summaries, and reading one (:func:`read_model`).

Pure (stdlib and pydantic only). The models name the fields the stages write
(:func:`pipeline.build_steps.stage_publish`, :func:`pipeline.plan_steps.build_plan_set`,
:func:`pipeline.validation_steps.publish`) and allow extra ones, so a stage
adding a field breaks no reader. Where each file lives is
:mod:`rplan.store.catalog`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ConfigDict, Field, ValidationError


class _Model(BaseModel):
    model_config = ConfigDict(extra="allow")


class Stats(_Model):
    """``mean, min, median, p95, max`` of a column (empty when nothing was solved)."""

    mean: float | None = None
    min: float | None = None
    median: float | None = None
    p95: float | None = None
    max: float | None = None


class DatasetSummary(_Model):
    configurations: int = 0
    solved: int = 0
    status: dict[str, int] = Field(default_factory=dict)
    transitions: int = 0
    behaviour_mix: dict[str, float] = Field(default_factory=dict)
    segments_per_path: Stats = Field(default_factory=Stats)
    steps_per_path: Stats = Field(default_factory=Stats)
    cost: Stats = Field(default_factory=Stats)


class AstarAudit(_Model):
    n: int = 0
    suboptimal: int = 0
    suboptimal_rate: float | None = None
    max_excess: float | None = None
    mean_excess_when_suboptimal: float | None = None
    mean_expansions: float | None = None
    seconds: float | None = None


class DatasetManifest(_Model):
    kind: Literal["transitions-dataset"] = "transitions-dataset"
    dataset_id: str
    spec: dict[str, Any] = Field(default_factory=dict)
    spec_hash: str | None = None
    dataset_key: dict[str, Any] = Field(default_factory=dict)
    code_version: str | None = None
    rows: dict[str, int] = Field(default_factory=dict)
    files: dict[str, dict[str, Any]] = Field(default_factory=dict)
    astar_audit: AstarAudit = Field(default_factory=AstarAudit)
    summary: DatasetSummary = Field(default_factory=DatasetSummary)
    timings_s: dict[str, float] = Field(default_factory=dict)
    created: str | None = None

    @property
    def preset(self) -> str | None:
        return self.spec.get("name")


class PlanManifest(_Model):
    kind: Literal["plan"] = "plan"
    plan_id: str
    variant: str | None = None
    preset: str | None = None
    dataset_id: str | None = None
    plan_set: str | None = None
    code_version: str | None = None
    rows: dict[str, int] = Field(default_factory=dict)
    files: dict[str, dict[str, Any]] = Field(default_factory=dict)
    created: str | None = None


class PlanSet(_Model):
    set_id: str | None = None
    preset: str | None = None
    dataset_id: str | None = None
    default: str
    variants: dict[str, str] = Field(default_factory=dict)
    key: dict[str, Any] = Field(default_factory=dict)
    created: str = ""
    seconds: float | None = None
    backtrack: dict[str, Any] = Field(default_factory=dict)
    comparison: list[dict[str, Any]] = Field(default_factory=list)

    def variant_of(self, plan_id: str) -> str | None:
        """The variant name under which this set lists ``plan_id`` (``None`` if it does not)."""
        return next((name for name, pid in self.variants.items() if pid == plan_id), None)


class ValidationManifest(_Model):
    kind: Literal["validation-run"] = "validation-run"
    run_id: str
    plan_id: str
    key: str | None = None
    preset: str | None = None
    plan_set: str | None = None
    plan_ids: dict[str, str] = Field(default_factory=dict)
    validation_spec: dict[str, Any] = Field(default_factory=dict)
    seed: int | None = None
    suite: str | None = None
    configs: str | None = None
    spec_hash: str | None = None
    code_version: str | None = None
    started: str | None = None
    finished: str | None = None
    episodes_run: int | None = None
    seconds: float | None = None
    rows: dict[str, int] = Field(default_factory=dict)
    traces: list[str] = Field(default_factory=list)
    files: dict[str, dict[str, Any]] = Field(default_factory=dict)


class SuiteSummary(_Model):
    """One (variant, suite) of ``summary.json`` (:func:`rplan.physics.metrics.summarise`)."""

    n: int
    successes: int = 0
    success_rate: float | None = None
    success_ci95: tuple[float, float] | None = None
    time_median_s: float | None = None
    time_p95_s: float | None = None
    failures: dict[str, int] = Field(default_factory=dict)
    #: executed behaviours by provenance (:data:`rplan.physics.decisions.PROVENANCES`); absent in older runs
    decisions: int | None = None
    decisions_per_episode_median: float | None = None
    provenance_counts: dict[str, int] | None = None
    provenance_shares: dict[str, float | None] | None = None
    plan_decision_share: float | None = None


class VariantSummary(_Model):
    suites: dict[str, SuiteSummary] = Field(default_factory=dict)
    subsets: dict[str, SuiteSummary] = Field(default_factory=dict)


class ValidationSummary(_Model):
    plan_ids: dict[str, str] = Field(default_factory=dict)
    variants: dict[str, VariantSummary] = Field(default_factory=dict)
    spec: dict[str, Any] | None = None
    seed: int | None = None
    code_version: str | None = None
    started: str | None = None
    finished: str | None = None
    #: an ablation run (``rplan validate --ablation``): its variants are the rungs, described in ``rungs``
    ablation: bool | None = None
    rungs: list[dict[str, Any]] | None = None


M = TypeVar("M", bound=BaseModel)


def _one_line(e: Exception) -> str:
    if isinstance(e, ValidationError):
        err = e.errors()[0]
        loc = ".".join(str(x) for x in err["loc"]) or "(top level)"
        return f"{loc}: {err['msg']}"
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def parse_model(obj: Any, model: type[M], where: Path | str) -> M:
    """``obj`` (parsed JSON, read from ``where``) as ``model``; a one-line ``ValueError`` naming ``where`` otherwise."""
    try:
        return model.model_validate(obj)
    except (ValueError, RecursionError) as e:
        raise ValueError(f"{where}: not a valid {model.__name__} ({_one_line(e)})") from None


def read_model(path: Path, model: type[M]) -> M:
    """``path`` parsed as ``model``; a one-line ``ValueError`` naming the file otherwise."""
    try:
        obj = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ValueError(f"{path}: missing") from None
    except (OSError, UnicodeDecodeError, ValueError, RecursionError) as e:
        raise ValueError(f"{path}: not a valid {model.__name__} ({_one_line(e)})") from None
    return parse_model(obj, model, path)
