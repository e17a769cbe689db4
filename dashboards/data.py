"""What one page shows: every artefact of a data dir, and per preset the plan, its data and its runs.

Every read goes through :class:`rplan.store.catalog.Catalog` and its typed manifests
(:mod:`dashboards.datasets`, :mod:`dashboards.plans`, :mod:`dashboards.validation_runs`,
:mod:`dashboards.episodes` hold the per-section readers), and only verified artefacts are
read: the catalog's listings pass each artefact through the one check every reader uses
(:func:`rplan.physics.integrity.check`: every file against its sealed manifest, every figure the
manifest derives from them recomputed), so a damaged artefact is one error line on the page, never its numbers. Rendering
(:mod:`dashboards.html`, the ``dashboards.charts_*`` modules) only sees the objects built
here. A missing artefact is ``None`` (a "not run yet" panel); an unreadable one
carries a one-line error the page shows; nothing raises out of :func:`preset_view`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from rplan.physics import integrity
from rplan.store.catalog import Catalog, Entry
from rplan.store.manifests import PlanSet

from .common import EPOCH, slug
from .datasets import DatasetInfo, TransitionsView, dataset_info, load_transitions
from .episodes import ValidationView, load_validation
from .plans import PlanInfo, plan_info, with_plan
from .validation_runs import HistoryPoint, RunInfo, load_history, run_info

__all__ = ["DataDirView", "PresetView", "data_dir_view", "preset_view", "choose_plan"]

#: Presets listed first on the index (then the rest by name).
FIRST_PRESETS = ("paper", "paper-sample")


@dataclass
class DataDirView:
    """What the index page shows of a data dir: its readable artefacts (read through ``catalog``)."""

    catalog: Catalog
    datasets: list[DatasetInfo]
    plans: list[PlanInfo]
    runs: list[RunInfo]  # by start time
    errors: list[str]  # artefacts that could not be read or are damaged, one line each
    entries: list[Entry] = field(default_factory=list)  # every artefact as listed (verified), sound or not

    @property
    def root(self) -> Path:
        return self.catalog.root

    def presets(self) -> list[str]:
        """Every preset an artefact names (datasets, plans, plan sets, runs)."""
        names = set(self.catalog.presets())
        return sorted(names, key=lambda n: (n not in FIRST_PRESETS, FIRST_PRESETS.index(n) if n in FIRST_PRESETS
                                            else 0, n))


def data_dir_view(root: Path) -> DataDirView:
    """Every artefact of ``root``, each checked against its manifest (a damaged one is only an error)."""
    cat = Catalog(root)
    check = integrity.check
    dsets, plan_entries, run_entries = cat.datasets(check), cat.plans(check), cat.runs(verify=check)
    entries = [*dsets, *plan_entries, *run_entries, *cat.sets()]
    errors = [e.error for e in entries if e.error]
    errors += cat.incomplete_errors()
    ds = [dataset_info(e) for e in dsets if e.manifest]
    plans = [plan_info(e) for e in plan_entries if e.manifest]
    runs = sorted((run_info(cat, e) for e in run_entries if e.manifest), key=lambda r: (r.started or EPOCH, r.run_id))
    return DataDirView(cat, ds, plans, runs, errors, entries)


@dataclass
class PresetView:
    name: str
    dataset: DatasetInfo | None
    transitions: TransitionsView | None
    plan: PlanInfo | None
    validation: ValidationView | None
    validation_error: str | None
    run: RunInfo | None
    history: list[HistoryPoint]
    runs: list[RunInfo]
    plan_set: PlanSet | None = None
    #: the set's other variants, by variant name (``None``: listed in the set, not on disk)
    variants: dict[str, PlanInfo | None] = field(default_factory=dict)
    #: why ``plan`` is what it is when it is not a plan set's default (or why there is none)
    plan_note: str | None = None
    #: the plan's exported files by format (:meth:`rplan.store.catalog.Catalog.exports`)
    exports: dict[str, list[Path]] = field(default_factory=dict)
    #: the data dir's artefacts left out because they are damaged or unreadable, one line each
    damaged: list[str] = field(default_factory=list)

    @property
    def slug(self) -> str:
        return slug(self.name)


def _newest(items):
    items = list(items)
    return max(items, key=lambda x: x.created or EPOCH) if items else None


def _plan_by_id(cat: DataDirView, plan_id: str) -> PlanInfo | None:
    return next((p for p in cat.plans if p.plan_id == plan_id), None)


def choose_plan(cat: DataDirView, preset: str) -> tuple[PlanInfo | None, PlanSet | None, dict, str | None]:
    """``(plan, plan_set, variants, note)``: the plan ``rplan plan show latest --preset P`` shows.

    That is the default variant of the preset's newest plan set
    (:meth:`rplan.store.catalog.Catalog.latest_set`); the set's other variants come
    back by name. A preset with plans but no set shows its newest plan, and
    ``note`` says so.
    """
    s = cat.catalog.latest_set(preset)
    if s is None:
        plan = _newest(p for p in cat.plans if p.preset == preset)
        note = (f"No plan set of preset {preset} under plans/sets/: showing the newest plan of the preset."
                if plan is not None else None)
        return plan, None, {}, note
    plan = _plan_by_id(cat, s.default)
    variants = {name: _plan_by_id(cat, pid) for name, pid in sorted(s.variants.items()) if pid != s.default}
    note = None if plan is not None else (f"Plan set {s.set_id} names default plan {s.default}, "
                                          "which is not readable under plans/.")
    return plan, s, variants, note


def preset_view(cat: DataDirView, preset: str, heavy: bool = True) -> PresetView:
    """The plan ``rplan plan show latest`` shows for ``preset``, its dataset and validation runs.

    ``heavy=False`` (the index) reads manifests and summaries only; ``True``
    also loads the plan, the dataset's small tables and the latest run's metrics.
    """
    runs = [r for r in cat.runs if r.preset == preset]
    plan, plan_set, variants, note = choose_plan(cat, preset)
    own = [r for r in runs if plan is not None and r.plan_id == plan.plan_id]
    run = own[-1] if own else None
    ds_id = plan.dataset_id if plan is not None else (plan_set.dataset_id if plan_set else None)
    dataset = next((d for d in cat.datasets if d.dataset_id == ds_id), None) if ds_id else None
    dataset = dataset or _newest(d for d in cat.datasets if d.preset == preset)
    tv = vv = verr = None
    if heavy:
        if plan is not None:
            with_plan(plan, plan_set)
        if dataset is not None:
            tv = load_transitions(cat.catalog, dataset)
        if run is not None:
            vv, verr = load_validation(run)
    exports = cat.catalog.exports(plan.plan_id) if plan is not None else {}
    return PresetView(preset, dataset, tv, plan, vv, verr, run, load_history(runs), runs, plan_set, variants, note,
                      exports, list(cat.errors))
