"""Declarative pipeline specs (TOML), validated at the boundary.

A spec is one TOML file per preset (``pipeline/specs/<name>.toml``; ``paper``
is the default) or any path. :func:`load_spec` returns a validated
:class:`Spec` or raises :class:`SpecError` with ONE line naming the field and
the reason. Overrides (``--set search.solver=astar``) are applied before
validation, so they are checked the same way.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import (
    BaseModel,
    Field,
    NonNegativeInt,
    PositiveFloat,
    PositiveInt,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_validator,
)

from rplan.lattice import configurations
from rplan.lattice.world import N_HEADINGS, World
from rplan.physics.bounds import Bound
from rplan.physics.configs import EPISODES_PER_MINUTE
from rplan.physics.params import PhysicsParams
from rplan.physics.suites import NOISE_LEVELS
from rplan.plan.model import PlanExecution
from rplan.plan.plan_params import DEFAULT_VARIANTS, VARIANT_METHODS
from rplan.store import artefact, jsonio

from .presets import DEFAULT_PRESET, preset_names, spec_file, split_override
from .spec_growth import GrowthSpec
from .spec_ranges import (
    COUNT,
    COUNTS,
    SEED,
    check_cross,
    check_table_ranges,
    physics_hint,
    ranged,
    table_ranges,
    world_extent,
)
from .spec_tables import (
    PLAN_TABLES,
    STRICT_CONFIG,
    NestedError,
    build_table,
    check_table,
    check_types,
    error_message,
)


# --- limits (each refusal states the limit and the estimated cost) ---------
#: Most initial configurations of a world (robot point x 8 headings x box x
#: goal). The plan stage enumerates them all (closed-loop check), and a build
#: holds every transition of them in memory while back-tracking. 240 x 160 px
#: at 20 px cells (12.6 million) stays within it.
MAX_CONFIGURATIONS = 16_000_000
#: Measured peak memory per configuration of a build, map-160x120 (1,937,376 configurations,
#: 17.5 M transitions): the dataset stage streams per goal (1.07 GiB peak, 2 workers; map-240x160:
#: 2.1 GiB); the plan stage's whole-table read (8.66 GiB) and back-tracking (12.6 GiB peak) set it:
#: 12.6 GiB / 1.94 M = 6.8 KiB (bench/bench_growth.py; until the plan stage streams too).
BYTES_PER_CONFIGURATION = 7 * 1024
#: Most lattice states (world point x heading x box world point): the exact
#: solver's graph per goal. 240 x 160 px, margin 2: 390,728.
MAX_STATES = 4_000_000
#: Most worker processes or threads of one runner.
MAX_WORKERS = 64
#: A preset's name: it names files (``dashboard/<name>.html``), so no path separators or markup.
PRESET_NAME = r"[A-Za-z0-9][A-Za-z0-9._-]*"
#: Default most physics episodes of one validation run (spec suites or a
#: ``--configs`` file); ``validation.max_episodes`` raises it.
MAX_EPISODES = 20_000
#: Measured throughput of the physics episodes (~2,000 per minute on 2 processes).
EPISODES_PER_MIN_PER_WORKER = EPISODES_PER_MINUTE / 2
#: Robustness subsets per ``validation.robustness`` (the noise levels, mass, friction, kick).
ROBUSTNESS_SUBSETS = len(NOISE_LEVELS) + 3
#: Ranges of the plan's pass-through tables' keys (pipeline.spec_ranges; docs/operations.md).
TABLE_RANGES = table_ranges(MAX_STATES, MAX_CONFIGURATIONS, MAX_CONFIGURATIONS * BYTES_PER_CONFIGURATION)


class SpecError(ValueError):
    """A spec that cannot be used; the message is one line."""


class _Section(BaseModel):
    # strict (STRICT_CONFIG): ``true`` is not an int and ``"1"`` not a number; no inf or NaN anywhere.
    model_config = STRICT_CONFIG


def _gib(n_bytes: float) -> str:
    return f"{n_bytes / 2**30:,.1f} GiB" if n_bytes < 2**40 * 1000 else f"{n_bytes / 2**30:.2g} GiB"


def world_cost(width_px: int, height_px: int, cell_px: int, margin: int) -> tuple[int, int]:
    """(configurations, lattice states) of a world, as :mod:`rplan.lattice.configurations` counts them."""
    m = (width_px // cell_px + 1) * (height_px // cell_px + 1)
    cells = (width_px // cell_px + 1 + 2 * margin) * (height_px // cell_px + 1 + 2 * margin)
    return m * N_HEADINGS * (m - 1) * (m - 1), cells * N_HEADINGS * cells


def episode_minutes(episodes: int, workers: int = 2) -> float:
    """Estimated wall time (min) of ``episodes`` physics episodes of one plan variant."""
    return episodes / (EPISODES_PER_MIN_PER_WORKER * max(1, workers))


class WorldSpec(_Section):
    width_px: PositiveInt = Field(120, description="map width (px); the paper's 120")
    height_px: PositiveInt = Field(80, description="map height (px); the paper's 80")
    cell_px: PositiveInt = Field(20, description="lattice step (px)")
    margin: NonNegativeInt = Field(2, description="extra lattice rows/columns of open floor around the map")

    @model_validator(mode="after")
    def _divides(self):
        if self.width_px % self.cell_px or self.height_px % self.cell_px:
            raise ValueError(f"cell_px {self.cell_px} must divide width_px {self.width_px} and height_px {self.height_px}")
        n, states = world_cost(self.width_px, self.height_px, self.cell_px, self.margin)
        if n > MAX_CONFIGURATIONS:
            raise ValueError(
                f"{self.width_px} x {self.height_px} px at cell_px {self.cell_px} gives ~{n:,.3g} configurations "
                f"(~{_gib(n * BYTES_PER_CONFIGURATION)} to build); limit is {MAX_CONFIGURATIONS:,} configurations "
                f"(~{_gib(MAX_CONFIGURATIONS * BYTES_PER_CONFIGURATION)})")
        if states > MAX_STATES:
            raise ValueError(f"margin {self.margin} gives ~{states:,.3g} lattice states; limit is {MAX_STATES:,}")
        if (why := world_extent(self.width_px, self.height_px, self.cell_px, self.margin)) is not None:
            raise ValueError(why)
        return self

    def build(self) -> World:
        return World(self.width_px, self.height_px, self.cell_px, self.margin)


class ConfigurationsSpec(_Section):
    mode: Literal["all", "sample", "file", "paper-sample"] = "all"
    n: PositiveInt | None = Field(None, description="sample size (mode = sample)")
    seed: ranged(int, SEED) = Field(0, description="sampling seed (mode = sample)")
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
    angle_weight: PositiveFloat | None = Field(None, description="lambda, px per degree; default cell_px / 45")
    heuristic: Literal["paper", "zero"] = "paper"
    tie_tolerance: float = Field(1e-7, ge=0)
    max_expansions: ranged(int, Bound(1, MAX_STATES, "at most the lattice states of the largest admitted world")) = \
        Field(500_000, description="A* expansion cap per configuration")
    astar_audit: ranged(int, Bound(0, MAX_CONFIGURATIONS, "at most the configuration cap")) = \
        Field(150, description="configurations re-solved with the paper's A* to measure its suboptimality")
    astar_audit_seed: ranged(int, SEED) = 0
    chunk_goals: ranged(int, COUNT) = Field(5, description="goals per search/extract task")


class ExtractSpec(_Section):
    path_steps: bool = Field(False, description="also write the per-step path table")


class PlanSpec(_Section):
    """Back-tracking, consolidation, policy and the lattice closed-loop check.

    Each table passes through to the rplan dataclass of the same role (``BacktrackParams``,
    ``ConsolidationParams``, ``PolicyParams`` / ``ContextParams``, ``ClosedLoopParams``, all in
    ``rplan.plan.plan_params``; ``execution``: ``rplan.plan.model.PlanExecution`` but its cell,
    which is ``world.cell_px``), type-checked strictly against its fields first.
    """

    enabled: bool = True
    interior_states: bool = Field(True, description="offer the states inside each behaviour run to its DBM's filter")
    backtrack: dict = Field(default_factory=dict)
    consolidation: dict = Field(default_factory=dict)
    variants: list[Literal[VARIANT_METHODS]] = Field(
        default_factory=lambda: list(DEFAULT_VARIANTS),
        description="scikit-learn (and single-linkage) plan variants built beside the radius rule")
    policy: dict = Field(default_factory=dict)
    context: dict = Field(default_factory=dict)
    closed_loop: dict = Field(default_factory=lambda: {"sample": 10000, "seed": 0})
    execution: dict = Field(default_factory=dict, description="how the plan's behaviours reach their targets "
                                                              "(rplan.plan.model.PlanExecution; part of the plan)")

    @field_validator(*PLAN_TABLES)
    @classmethod
    def _table(cls, v: dict, info):
        if info.field_name == "execution" and isinstance(v, dict) and "cell_px" in v:
            raise NestedError(("cell_px",), "the plan's cell is the world's: set world.cell_px")
        bounds = TABLE_RANGES.get(info.field_name, {})
        try:
            v = check_table(PLAN_TABLES[info.field_name], v)
        except NestedError as e:  # a wrong type: say the range as well
            raise NestedError(e.loc, e.msg + (f"; allowed {bounds[e.loc[0]]}" if e.loc and e.loc[0] in bounds else "")) from None
        return check_table_ranges(bounds, v)


class ValidationSpec(_Section):
    """Physics validation: suite sizes, seed, physics parameters, variants."""

    enabled: bool = True
    seed: ranged(int, SEED) = Field(0, description="suite generation and per-episode seeds")
    lattice: NonNegativeInt = Field(250, description="episodes of the lattice suite")
    unseen: NonNegativeInt = Field(250, description="episodes of the unseen (continuous, in-map) suite")
    outside_map: NonNegativeInt = Field(250, description="episodes starting outside the map (half robot, half robot and box)")
    robustness: NonNegativeInt = Field(25, description="episodes per robustness subset (3 noise levels, mass, friction, kick)")
    variant_fraction: float = Field(0.2, ge=0, le=1, description="share of the episodes run for the plan variants and open loop")
    open_loop: bool = Field(True, description="run the fair open-loop baseline (the optimal lattice sequence of the "
                                              "executor's first perceived configuration, never re-planned)")
    ablation: bool = Field(False, description="run the ablation ladder (rplan.physics.rungs.RUNGS, every rung on "
                                              "every episode) instead of the plan variants")
    context_policy: bool = Field(True, description="also validate the BM-tree context policy")
    online: bool = Field(False, description="online filter learning during episodes")
    trace_sample: ranged(int, COUNTS) = Field(20, description="episodes per variant traced besides every failure")
    chunk_episodes: ranged(int, COUNT) = Field(40, description="episodes per validation task")
    workers: int = Field(2, ge=1, le=MAX_WORKERS, description="processes for the episodes")
    inline_episodes: ranged(int, COUNTS) = Field(200, description="with the threads runner, a run of at most this many "
                                                            "episodes (all variants) stays in this process: starting "
                                                            "worker processes would cost more than it saves")
    max_episodes: ranged(int, COUNT) = Field(MAX_EPISODES, description="most episodes of one run (spec suites or a --configs file)")
    physics: dict = Field(default_factory=dict, description="overrides of rplan.physics.params.PhysicsParams")
    _physics_params: PhysicsParams = PrivateAttr()

    @field_validator("physics")
    @classmethod
    def _physics(cls, v: dict):
        try:
            return check_types(PhysicsParams, v)
        except NestedError as e:  # a wrong type: say the range as well
            raise NestedError(e.loc, e.msg + physics_hint(e.loc)) from None

    @model_validator(mode="after")
    def _build_physics(self):
        """Build ``physics`` into PhysicsParams once, here at the boundary (:attr:`physics_params`)."""
        try:
            params = build_table(PhysicsParams, self.physics)
        except ValueError as e:
            raise NestedError(("physics",), str(e)) from None
        self._physics_params = params  # its ranges depend on the world's cell: checked by check_cross
        return self

    @property
    def physics_params(self) -> PhysicsParams:
        """``physics`` as :class:`PhysicsParams`, built once, when the spec was validated."""
        return self._physics_params

    @model_validator(mode="after")
    def _size(self):
        n = self.lattice + self.unseen + self.outside_map + ROBUSTNESS_SUBSETS * self.robustness
        if n > self.max_episodes:
            raise ValueError(
                f"suites hold {n:,} episodes (~{max(1, round(episode_minutes(n, self.workers))):,} min per plan variant on "
                f"{self.workers} processes); limit is max_episodes = {self.max_episodes:,} (raise it to run more)")
        return self


class RunnerSpec(_Section):
    #: Prefect's task runner for the flow's tasks (threads: ThreadPoolTaskRunner, processes: ProcessPoolTaskRunner,
    #: dask: DaskTaskRunner). Under every kind the heavy work spawns worker processes of its own (the dataset's
    #: goals beyond two threads, validation runs over ``inline_episodes``), so ``threads`` names the tasks' runner only.
    kind: Literal["threads", "processes", "dask"] = "threads"
    workers: int = Field(2, ge=1, le=MAX_WORKERS)
    address: str | None = Field(None, description="address of an existing Dask scheduler (kind = dask)")


class Spec(_Section):
    name: str
    description: str = ""

    @field_validator("name")
    @classmethod
    def _plain_name(cls, v: str) -> str:
        if not re.fullmatch(PRESET_NAME, v):
            raise ValueError(f"{v!r} is not a preset name: letters, digits, '.', '_' and '-', first a letter or "
                             f"digit (it names files, e.g. dashboard/<name>.html)")
        return v
    world: WorldSpec = WorldSpec()
    configurations: ConfigurationsSpec = ConfigurationsSpec()
    search: SearchSpec = SearchSpec()
    extract: ExtractSpec = ExtractSpec()
    plan: PlanSpec = PlanSpec()
    validation: ValidationSpec = ValidationSpec()
    runner: RunnerSpec = RunnerSpec()
    growth: GrowthSpec = GrowthSpec()
    source: str | None = Field(None, exclude=True)

    @model_validator(mode="after")
    def _cross(self):
        check_cross(self)
        world = self.world.build()
        if self.configurations.mode == "sample":
            total = configurations.population_size(world)
            if self.configurations.n > total:
                raise ValueError(f"configurations.n: sample of {self.configurations.n} is larger than the population of {total}")
        return self

    # --- derived -----------------------------------------------------
    @property
    def plan_execution(self) -> PlanExecution:
        """``plan.execution`` in the world's cell: the plan's :class:`PlanExecution` (checked by
        :func:`check_cross`)."""
        return PlanExecution(cell_px=float(self.world.cell_px), **{k: float(v) for k, v in self.plan.execution.items()})

    @property
    def angle_weight(self) -> float:
        return self.search.angle_weight if self.search.angle_weight is not None else self.world.build().default_angle_weight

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
        return jsonio.content_hash(self.dataset_key())

    def spec_hash(self) -> str:
        return jsonio.content_hash(self.model_dump(mode="json"))


DATASET_STAGE_VERSION = "1"


def resolve(spec: str) -> Path:
    p = spec_file(spec)
    if p is not None:
        return p
    raise SpecError(f"unknown spec {spec!r}: not a file, and no preset of that name (presets: {', '.join(preset_names())})")


def parse_override(text: str) -> tuple[list[str], Any]:
    try:
        pair = split_override(text)
    except RecursionError:
        raise SpecError(f"override {text[:40]!r}...: value nested too deeply") from None
    if pair is None or not all(pair[0]):
        raise SpecError(f"override {text!r}: expected section.key=value")
    return pair


def _apply(d: dict, path: list[str], value: Any) -> None:
    for k in path[:-1]:
        d = d.setdefault(k, {})
        if not isinstance(d, dict):
            raise SpecError(f"override {'.'.join(path)}: {k} is not a section")
    d[path[-1]] = value


def _format(e: ValidationError, source: str) -> str:
    errs = e.errors()
    err = errs[0]
    loc = tuple(err["loc"])
    inner = (err.get("ctx") or {}).get("error")
    if isinstance(inner, NestedError):
        loc, msg = loc + inner.loc, inner.msg
    else:
        msg = error_message(err)
    where = ".".join(str(x) for x in loc)
    more = f" [+{len(errs) - 1} more]" if len(errs) > 1 else ""
    return f"spec {source}: {where + ': ' if where else ''}{msg}{more}"


def load_spec(spec: str = DEFAULT_PRESET, overrides: list[str] | dict | None = None) -> Spec:
    path = resolve(spec)
    if not path.is_file():
        raise SpecError(f"spec {path}: file not found")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise SpecError(f"spec {path}: not valid TOML ({e})") from None
    except RecursionError:
        raise SpecError(f"spec {path}: nested too deeply to be a spec (arrays or tables within arrays)") from None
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
