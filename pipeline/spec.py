"""Declarative pipeline specs (TOML), validated at the boundary.

A spec is one TOML file per preset (``pipeline/specs/<name>.toml``; ``paper``
is the default) or any path. :func:`load_spec` returns a validated
:class:`Spec` or raises :class:`SpecError` with ONE line naming the field and
the reason. Overrides (``--set search.solver=astar``) are applied before
validation, so they are checked the same way.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from rplan import artefact, configurations
from rplan.world import World

SPEC_DIR = Path(__file__).resolve().parent / "specs"
DEFAULT_PRESET = "paper"


class SpecError(ValueError):
    """A spec that cannot be used; the message is one line."""


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class WorldSpec(_Section):
    width_px: int = Field(120, gt=0, description="map width (px); the paper's 120")
    height_px: int = Field(80, gt=0, description="map height (px); the paper's 80")
    cell_px: int = Field(20, gt=0, description="lattice step (px)")
    margin: int = Field(2, ge=0, description="extra lattice rows/columns of open floor around the map")

    @model_validator(mode="after")
    def _divides(self):
        if self.width_px % self.cell_px or self.height_px % self.cell_px:
            raise ValueError(f"cell_px {self.cell_px} must divide width_px {self.width_px} and height_px {self.height_px}")
        return self

    def build(self) -> World:
        return World(self.width_px, self.height_px, self.cell_px, self.margin)


class ConfigurationsSpec(_Section):
    mode: Literal["all", "sample", "file", "paper-sample"] = "all"
    n: int | None = Field(None, gt=0, description="sample size (mode = sample)")
    seed: int = Field(0, ge=0, description="sampling seed (mode = sample)")
    file: str | None = Field(None, description="CSV/Parquet with robot_i, robot_j, heading, box_i, box_j, goal_i, goal_j")

    @model_validator(mode="after")
    def _mode_fields(self):
        if self.mode == "sample" and self.n is None:
            raise ValueError("mode 'sample' needs n")
        if self.mode == "file" and not self.file:
            raise ValueError("mode 'file' needs file")
        return self


class SearchSpec(_Section):
    solver: Literal["exact", "astar"] = "exact"
    angle_weight: float | None = Field(None, gt=0, description="lambda, px per degree; default cell_px / 45")
    heuristic: Literal["paper", "zero"] = "paper"
    tie_tolerance: float = Field(1e-7, ge=0)
    max_expansions: int = Field(500_000, gt=0, description="A* expansion cap per configuration")
    astar_audit: int = Field(150, ge=0, description="configurations re-solved with the paper's A* to measure its suboptimality")
    astar_audit_seed: int = Field(0, ge=0)
    chunk_goals: int = Field(5, gt=0, description="goals per search/extract task")


class ExtractSpec(_Section):
    path_steps: bool = Field(False, description="also write the per-step path table")


def _dataclass_check(cls_path: str, values: dict, where: str) -> None:
    """Construct a domain parameter dataclass so its own checks apply at the boundary."""
    import importlib

    mod, name = cls_path.rsplit(".", 1)
    cls = getattr(importlib.import_module(mod), name)
    try:
        cls(**values)
    except TypeError as e:
        bad = str(e).split("argument")[-1].strip(" '\"")
        raise ValueError(f"{where}: unknown key {bad!r}") from None
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from None


class PlanSpec(_Section):
    """Back-tracking, consolidation, policy and the lattice closed-loop check.

    Each table passes through to the rplan dataclass of the same role
    (``rplan.backtrack.BacktrackParams``, ``rplan.consolidation.ConsolidationParams``,
    ``rplan.policy.PolicyParams`` / ``ContextParams``, ``rplan.closedloop.ClosedLoopParams``).
    """

    enabled: bool = True
    interior_states: bool = Field(True, description="offer the states inside each behaviour run to its DBM's filter")
    backtrack: dict = Field(default_factory=dict)
    consolidation: dict = Field(default_factory=dict)
    variants: list[Literal["kmeans", "agglomerative", "dbscan", "single"]] = Field(
        default_factory=lambda: ["kmeans", "agglomerative", "dbscan"],
        description="scikit-learn (and single-linkage) plan variants built beside the radius rule")
    policy: dict = Field(default_factory=dict)
    context: dict = Field(default_factory=dict)
    closed_loop: dict = Field(default_factory=lambda: {"sample": 10000, "seed": 0})

    @model_validator(mode="after")
    def _params(self):
        _dataclass_check("rplan.backtrack.BacktrackParams", self.backtrack, "backtrack")
        _dataclass_check("rplan.consolidation.ConsolidationParams", self.consolidation, "consolidation")
        _dataclass_check("rplan.policy.PolicyParams", self.policy, "policy")
        _dataclass_check("rplan.policy.ContextParams", self.context, "context")
        _dataclass_check("rplan.closedloop.ClosedLoopParams", self.closed_loop, "closed_loop")
        return self


class ValidationSpec(_Section):
    """Physics validation: suite sizes, seed, physics parameters, variants."""

    enabled: bool = True
    seed: int = Field(0, ge=0, description="suite generation and per-episode seeds")
    lattice: int = Field(500, ge=0, description="episodes of the lattice suite")
    unseen: int = Field(500, ge=0, description="episodes of the unseen (continuous, in-map) suite")
    outside_map: int = Field(500, ge=0, description="episodes starting outside the map (half robot, half robot and box)")
    robustness: int = Field(50, ge=0, description="episodes per robustness subset (3 noise levels, mass, friction, kick)")
    variant_fraction: float = Field(0.4, ge=0, le=1, description="share of the episodes run for the plan variants and open loop")
    open_loop: bool = Field(True, description="run the open-loop baseline (replayed optimal lattice sequence)")
    context_policy: bool = Field(True, description="also validate the BM-tree context policy")
    online: bool = Field(False, description="online filter learning during episodes")
    trace_sample: int = Field(20, ge=0, description="episodes per variant traced besides every failure")
    chunk_episodes: int = Field(40, gt=0, description="episodes per validation task")
    workers: int = Field(2, gt=0, description="processes for the episodes")
    physics: dict = Field(default_factory=dict, description="overrides of rplan.simulation.PhysicsParams")

    @model_validator(mode="after")
    def _physics(self):
        _dataclass_check("rplan.simulation.PhysicsParams", self.physics, "physics")
        return self


class RunnerSpec(_Section):
    kind: Literal["threads", "processes", "dask"] = "threads"
    workers: int = Field(2, gt=0)
    address: str | None = Field(None, description="address of an existing Dask scheduler (kind = dask)")


class Spec(_Section):
    name: str
    description: str = ""
    world: WorldSpec = WorldSpec()
    configurations: ConfigurationsSpec = ConfigurationsSpec()
    search: SearchSpec = SearchSpec()
    extract: ExtractSpec = ExtractSpec()
    plan: PlanSpec = PlanSpec()
    validation: ValidationSpec = ValidationSpec()
    runner: RunnerSpec = RunnerSpec()
    source: str | None = Field(None, exclude=True)

    @model_validator(mode="after")
    def _cross(self):
        world = self.world.build()
        if self.configurations.mode == "sample":
            total = configurations.population_size(world)
            if self.configurations.n > total:
                raise ValueError(f"configurations.n: sample of {self.configurations.n} is larger than the population of {total}")
        return self

    # --- derived -----------------------------------------------------
    @property
    def angle_weight(self) -> float:
        return self.search.angle_weight if self.search.angle_weight is not None else self.world.cell_px / 45.0

    def section(self, *names: str) -> dict:
        d = self.model_dump(mode="json")
        return {n: d[n] for n in names}

    def dataset_key(self) -> dict:
        """Everything the transitions dataset depends on (its id is this hash)."""
        key = self.section("world", "configurations", "search", "extract")
        key["search"].pop("chunk_goals")  # chunking does not change the result
        key["angle_weight"] = self.angle_weight
        if self.configurations.mode == "file":
            key["configurations"]["file"] = artefact.file_hash(self.configurations.file)
        key["stage_version"] = DATASET_STAGE_VERSION
        return key

    def dataset_id(self) -> str:
        return artefact.content_hash(self.dataset_key())

    def spec_hash(self) -> str:
        return artefact.content_hash(self.model_dump(mode="json"))


DATASET_STAGE_VERSION = "1"


def preset_names() -> list[str]:
    return sorted(p.stem for p in SPEC_DIR.glob("*.toml"))


def resolve(spec: str) -> Path:
    p = Path(spec)
    if p.suffix == ".toml" or p.exists():
        return p
    cand = SPEC_DIR / f"{spec}.toml"
    if cand.is_file():
        return cand
    raise SpecError(f"unknown spec {spec!r}: not a file, and no preset of that name (presets: {', '.join(preset_names())})")


def parse_override(text: str) -> tuple[list[str], Any]:
    if "=" not in text:
        raise SpecError(f"override {text!r}: expected section.key=value")
    key, raw = text.split("=", 1)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw  # bare strings need no quotes
    return key.strip().split("."), value


def _apply(d: dict, path: list[str], value: Any) -> None:
    for k in path[:-1]:
        d = d.setdefault(k, {})
        if not isinstance(d, dict):
            raise SpecError(f"override {'.'.join(path)}: {k} is not a section")
    d[path[-1]] = value


def _format(e: ValidationError, source: str) -> str:
    err = e.errors()[0]
    loc = ".".join(str(x) for x in err["loc"])
    msg = err["msg"].removeprefix("Value error, ")
    extra = ""
    if "input" in err and err["type"] not in ("missing",) and not isinstance(err["input"], dict):
        extra = f" (got {err['input']!r})"
    more = f" [+{len(e.errors()) - 1} more]" if len(e.errors()) > 1 else ""
    return f"spec {source}: {loc + ': ' if loc else ''}{msg}{extra}{more}"


def load_spec(spec: str = DEFAULT_PRESET, overrides: list[str] | dict | None = None) -> Spec:
    path = resolve(spec)
    if not path.is_file():
        raise SpecError(f"spec {path}: file not found")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise SpecError(f"spec {path}: not valid TOML ({e})") from None
    if isinstance(overrides, dict):
        items = [(k.split("."), v) for k, v in overrides.items()]
    else:
        items = [parse_override(o) for o in (overrides or [])]
    for keys, value in items:
        _apply(data, keys, value)
    data.setdefault("name", path.stem)
    # Relative configuration files are relative to the spec file.
    cf = data.get("configurations", {})
    if isinstance(cf, dict) and isinstance(cf.get("file"), str) and not Path(cf["file"]).is_absolute():
        if not Path(cf["file"]).exists():
            cf["file"] = str((path.parent / cf["file"]).resolve())
    try:
        s = Spec.model_validate(data)
    except ValidationError as e:
        raise SpecError(_format(e, path.name)) from None
    if s.configurations.mode == "file":
        try:
            configurations.read_file(s.world.build(), s.configurations.file)
        except ValueError as e:
            raise SpecError(f"spec {path.name}: configurations.file: {e}") from None
    return s.model_copy(update={"source": str(path)})
