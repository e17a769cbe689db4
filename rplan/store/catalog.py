"""The data dir's layout, its manifests as typed models, and id resolution.

Every path of an artefact, and the name of every file in one, comes from here (:class:`Catalog`
and the constants below), for the stages that write artefacts and the readers alike; the
names of the files that other modules of :mod:`rplan.store` own are theirs
(:data:`rplan.store.artefact.MANIFEST`, :data:`rplan.store.cspace_stats.CSPACE_SUMMARY`, the
dataset's tables) and :mod:`rplan.plan.io`'s (``plan.json``, ``filters.parquet``).

Pure (stdlib, :mod:`rplan.store.artefact` and :mod:`rplan.store.manifests` only). ``root`` is the data dir::

    transitions/<dataset_id>/           a dataset (``manifest.json``: :class:`DatasetManifest`;
                                        ``astar_audit.parquet``; optional ``cspace_summary.parquet``)
    plans/<plan_id>/                    a plan (``manifest.json``: :class:`PlanManifest`; ``plan.json``,
                                        ``filters.parquet``; optional ``comparison.parquet``)
    plans/sets/<set_id>.json            which plans one build made (:class:`PlanSet`)
    validation/<plan_id>/<run_id>/      a validation run (``manifest.json``: :class:`ValidationManifest`,
                                        ``summary.json``: :class:`ValidationSummary`; ``suites.parquet``,
                                        ``metrics.parquet``, ``traces/<variant>/<config_index>.parquet``)
    exports/<plan_id>/<format>/         ``rplan plan export PLAN --format F``'s default output (:data:`rplan.store.formats.EXPORT_FORMATS`)
    dashboard/                          the static pages
    builds/<key>.json                   ``rplan build``'s up-to-date records (:meth:`Catalog.build_record`)

Every manifest and plan-set file is read sealed and at its address
(:func:`rplan.store.artefact.read_manifest`, :func:`rplan.store.set_files.read_set_file`): an edited one is an entry
with a one-line error, never a model. The listings given a ``verify`` function (the one
check, :func:`rplan.physics.integrity.check`, which the store cannot import: it loads plans) pass
each artefact through it, so an entry is a model only when every file and every figure its manifest
derives from them checks out: what a reader that shows the data (the dashboard, ``rplan plan list``) lists.

"The latest plan of a preset" (``rplan plan show latest``) is the default
variant of the preset's newest set: newer by ``created`` (ISO 8601 UTC, so
string order is time order); on a tie the first file in name order wins.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Generic, Iterable, Literal

from rplan.store.artefact import (
    MANIFEST,
    SELF_DIGEST,
    code_version,
    file_sha256,
    read_manifest,
)
from rplan.store.formats import EXPORT_FORMATS
from rplan.store.manifests import (DatasetManifest, M, PlanManifest, PlanSet, ValidationManifest, ValidationSummary,
                                   parse_model, read_model)
from rplan.store.set_files import read_set_file
from rplan.store.staging import TMP_PREFIX, clean_stale

__all__ = ["ASTAR_AUDIT", "COMPARISON", "KINDS", "METRICS", "SETS_DIR", "SUITES", "SUMMARY",
           "TRACES", "LEARNING_CURVE", "TRAINING_EPISODES", "Catalog", "Entry", "Kind",
           "latest_set", "match_id", "plan_sets", "trace_file"]

#: Where the plan sets live, relative to the data dir.
SETS_DIR = Path("plans") / "sets"
#: A dataset's audit of A* against the exact search (one row per audited configuration).
ASTAR_AUDIT = "astar_audit.parquet"
#: A plan's closed-loop comparison of its variants (written with the default variant's plan).
COMPARISON = "comparison.parquet"
#: A grown plan's training run (beside its plan files): the learning curve, one row per block of
#: training episodes, and each training episode's outcome (pipeline.grow_steps).
LEARNING_CURVE = "learning_curve.parquet"
TRAINING_EPISODES = "training_episodes.parquet"
#: A validation run's files: its summary, its episode configurations, its per-episode metrics and the
#: directory of its traces (:func:`trace_file`).
SUMMARY = "summary.json"
SUITES = "suites.parquet"
METRICS = "metrics.parquet"
TRACES = "traces"
#: The ``--format`` choices of ``rplan plan export``; each writes into ``exports/<plan_id>/<format>/``.
Kind = Literal["dataset", "plan", "set", "run"]
KINDS: tuple[str, ...] = ("dataset", "plan", "set", "run")


@dataclass(frozen=True)
class Entry(Generic[M]):
    """One artefact on disk: its id, where it is, and its manifest or why it cannot be read."""

    kind: str
    id: str
    path: Path
    manifest: M | None = None
    error: str | None = None

    @property
    def digest(self) -> str | None:
        """The manifest's own digest (:data:`rplan.store.artefact.SELF_DIGEST`), ``None`` if unreadable."""
        return None if self.manifest is None else getattr(self.manifest, SELF_DIGEST, None)


def _visible(p: Path) -> bool:
    return not p.name.startswith((TMP_PREFIX, "."))


#: A reader's check of an artefact directory: its manifest if sound, else a one-line ``ValueError``.
Verify = Callable[[Path], dict]


def _manifest(d: Path, model: type[M], verify: Verify | None) -> M:
    """The manifest of ``d`` as ``model``: sealed, at its address, and passed through ``verify`` if given."""
    return parse_model(verify(d) if verify else read_manifest(d), model, d / MANIFEST)


def match_id(kind: str, ref: str, ids: list[str], root: Path, alt=None) -> str:
    """The one id among ``ids`` that ``ref`` is, or is the unique prefix of (``alt(id)``, when given,
    is tried as a second name). Unknown or ambiguous: one-line ``ValueError``."""
    if not ref:
        raise ValueError(f"empty {kind} reference")
    hits = [k for k in ids if k == ref] or [k for k in ids if k.startswith(ref)]
    if alt is not None and not hits:
        hits = [k for k in ids if alt(k).startswith(ref)]
    if not hits:
        raise ValueError(f"unknown {kind} {ref!r} (no such path, and no {kind} id under {root} starts with it)")
    if len(hits) > 1:
        shown = ", ".join(sorted(hits)[:3]) + (", ..." if len(hits) > 3 else "")
        raise ValueError(f"{kind} prefix {ref!r} is ambiguous ({len(hits)} match: {shown})")
    return hits[0]


class Catalog:
    """The artefacts of one data dir: where each kind lives, what is there, which one a reference names."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    # --- paths --------------------------------------------------------------
    @property
    def transitions_root(self) -> Path:
        return self.root / "transitions"

    @property
    def plans_root(self) -> Path:
        return self.root / "plans"

    @property
    def sets_root(self) -> Path:
        return self.root / SETS_DIR

    @property
    def validation_root(self) -> Path:
        return self.root / "validation"

    @property
    def dashboard_dir(self) -> Path:
        return self.root / "dashboard"

    @property
    def dashboard_cache(self) -> Path:
        """What the dashboard computes once per content-addressed artefact (e.g. a dataset's cspace summary)."""
        return self.dashboard_dir / "cache"

    def dataset_dir(self, dataset_id: str) -> Path:
        return self.transitions_root / dataset_id

    def plan_dir(self, plan_id: str) -> Path:
        return self.plans_root / plan_id

    def set_file(self, set_id: str) -> Path:
        return self.sets_root / f"{set_id}.json"

    def build_record(self, key: str) -> Path:
        """What one ``rplan build`` input published (:mod:`pipeline.uptodate`; a cache, not an artefact)."""
        return self.builds_root / f"{key}.json"

    @property
    def builds_root(self) -> Path:
        return self.root / "builds"

    def runs_lock(self, plan_id: str) -> Path:
        """The lock a build holds while it looks for a validation run of ``plan_id`` to reuse and makes one
        (:func:`rplan.store.artefact.exclusive`; beside the build records, outside every artefact's directory)."""
        return self.builds_root / f"validation-{plan_id}.lock"

    def runs_dir(self, plan_id: str) -> Path:
        return self.validation_root / plan_id

    def run_dir(self, plan_id: str, run_id: str) -> Path:
        return self.runs_dir(plan_id) / run_id

    @property
    def exports_root(self) -> Path:
        return self.root / "exports"

    def export_dir(self, plan_id: str, fmt: str) -> Path:
        """Where ``rplan plan export PLAN --format FMT`` writes by default."""
        return self.exports_root / plan_id / fmt

    def layout_dirs(self) -> list[Path]:
        """The directories this data dir's stages and commands own (the artefacts, pages, records, logs)."""
        return [self.transitions_root, self.plans_root, self.validation_root, self.exports_root, self.dashboard_dir,
                self.builds_root, self.root / "logs"]

    def owning_dir(self, path: str | Path) -> Path | None:
        """The layout directory ``path`` lands in once symlinks are resolved (None: outside the layout).

        A command's output must not land there (``rplan plan predict --out``, ``export --out``): it
        would damage a published artefact or the catalog's index of them.
        """
        p = Path(path).resolve()
        for d in self.layout_dirs():
            if p.is_relative_to(d.resolve()):
                return d
        return None

    # --- listing ------------------------------------------------------------
    def _dirs(self, parent: Path, skip: tuple[str, ...] = ()) -> list[Path]:
        if not parent.is_dir():
            return []
        return sorted(d for d in parent.iterdir() if d.is_dir() and _visible(d) and d.name not in skip)

    def _complete(self, parent: Path, skip: tuple[str, ...] = ()) -> list[Path]:
        return [d for d in self._dirs(parent, skip) if (d / MANIFEST).is_file()]

    def _entries(self, kind: str, dirs: list[Path], model: type[M], verify: Verify | None = None) -> list[Entry[M]]:
        out = []
        for d in dirs:
            try:
                out.append(Entry(kind, d.name, d, _manifest(d, model, verify)))
            except ValueError as e:
                out.append(Entry(kind, d.name, d, None, str(e)))
        return out

    def datasets(self, verify: Verify | None = None) -> list[Entry[DatasetManifest]]:
        """Every complete dataset (a ``manifest.json``; ``.tmp-*`` skipped), in id order; with ``verify``
        a dataset it refuses is an entry with its error."""
        return self._entries("dataset", self._complete(self.transitions_root), DatasetManifest, verify)

    def plans(self, verify: Verify | None = None) -> list[Entry[PlanManifest]]:
        return self._entries("plan", self._complete(self.plans_root, ("sets",)), PlanManifest, verify)

    def incomplete(self, parent: Path | None = None) -> list[Path]:
        """Artefact directories (datasets, plans, runs; not ``.tmp-*``; only those under ``parent`` if given)
        without a manifest: a publish renames a whole artefact into place, so each is damaged (its manifest
        deleted) or never was one."""
        return [d for d in self.artefact_dirs() if not (d / MANIFEST).is_file()
                and (parent is None or d.is_relative_to(parent))]

    def incomplete_errors(self, parent: Path | None = None) -> list[str]:
        """:meth:`incomplete`, one line each, as a listing warns of it."""
        return [f"{d}: not a complete artefact (no {MANIFEST}; delete it to rebuild it)" for d in self.incomplete(parent)]

    def no_set_message(self, preset: str) -> str:
        """Why ``latest`` of ``preset`` names no plan: none built, or (named) a plan-set file left out as damaged."""
        bad = [e.error for e in self.sets() if e.error]
        why = f"; left out: {bad[0]}" + (f" (+{len(bad) - 1} more)" if len(bad) > 1 else "") if bad else ""
        return f"no plan of preset {preset!r} under {self.plans_root} (run 'rplan build --spec {preset}'){why}"

    def runs(self, plan_id: str | None = None, verify: Verify | None = None) -> list[Entry[ValidationManifest]]:
        """Complete validation runs (of ``plan_id``, else of every plan), in (plan, run id) order."""
        parents = [self.runs_dir(plan_id)] if plan_id else self._dirs(self.validation_root)
        dirs = [d for p in parents for d in self._complete(p)]
        return [Entry("run", f"{e.path.parent.name}/{e.id}", e.path, e.manifest, e.error)
                for e in self._entries("run", dirs, ValidationManifest, verify)]

    def exports(self, plan_id: str) -> dict[str, list[Path]]:
        """The exported files of ``plan_id`` per format of :data:`~rplan.store.formats.EXPORT_FORMATS` that has any, in name order."""
        out = {}
        for fmt in EXPORT_FORMATS:
            d = self.export_dir(plan_id, fmt)
            files = sorted(f for f in d.iterdir() if f.is_file() and _visible(f)) if d.is_dir() else []
            if files:
                out[fmt] = files
        return out

    def run_summary(self, run_dir: Path) -> ValidationSummary:
        return read_model(Path(run_dir) / SUMMARY, ValidationSummary)

    def sets(self) -> list[Entry[PlanSet]]:
        """Every plan-set file, in name order (an unreadable one carries its error)."""
        d = self.sets_root
        files = sorted(f for f in d.glob("*.json") if _visible(f)) if d.is_dir() else []
        out = []
        for f in files:
            try:
                out.append(Entry("set", f.stem, f, parse_model(read_set_file(f), PlanSet, f)))
            except ValueError as e:
                out.append(Entry("set", f.stem, f, None, str(e)))
        return out

    def latest_set(self, preset: str) -> PlanSet | None:
        """The newest readable plan set of ``preset`` (by ``created``), ``None`` if it has none."""
        best = None
        for e in self.sets():
            s = e.manifest
            if s is not None and s.preset == preset and (best is None or s.created > best.created):
                best = s
        return best

    def presets(self) -> list[str]:
        """Every preset some artefact names (datasets' spec name, plans, sets, runs), sorted."""
        names = {e.manifest.preset for e in [*self.datasets(), *self.plans(), *self.sets(), *self.runs()]
                 if e.manifest is not None and e.manifest.preset}
        return sorted(names)

    # --- resolution ---------------------------------------------------------
    def _candidates(self, kind: str) -> dict[str, Path]:
        if kind == "dataset":
            return {d.name: d for d in self._complete(self.transitions_root)}
        if kind == "plan":
            return {d.name: d for d in self._complete(self.plans_root, ("sets",))}
        if kind == "set":
            return {e.id: e.path for e in self.sets()}
        if kind == "run":
            return {f"{d.parent.name}/{d.name}": d for p in self._dirs(self.validation_root) for d in self._complete(p)}
        raise ValueError(f"unknown artefact kind {kind!r} (one of {', '.join(KINDS)})")

    def artefact_dirs(self) -> list[Path]:
        """Every artefact directory, complete or not (datasets, plans, runs; ``.tmp-*`` skipped): what
        ``rplan verify`` checks."""
        runs = [d for p in self._dirs(self.validation_root) for d in self._dirs(p)]
        return sorted(self._dirs(self.transitions_root) + self._dirs(self.plans_root, ("sets",)) + runs)

    def fingerprint(self, entries: Iterable[Entry]) -> str:
        """What a page built from ``entries`` depends on: each one's kind, path and manifest digest (or its
        error), the bytes of every exported file, the code version. Content, not modification times:
        with the listings' ``verify`` a same-size edit that keeps the mtime changes it too."""
        h = hashlib.sha256(code_version().encode())
        for e in sorted(entries, key=lambda e: (e.kind, str(e.path))):
            h.update(f"{e.kind}\0{e.path}\0{e.digest or e.error}\n".encode())
        for d in self._dirs(self.exports_root):
            for f in (f for files in self.exports(d.name).values() for f in files):
                h.update(f"{f}\0{file_sha256(f)}\n".encode())
        return h.hexdigest()[:32]

    def clean_staging(self) -> list[Path]:
        """Remove the staging leftovers of dead processes anywhere in the layout
        (:func:`rplan.store.staging.clean_stale`), e.g. before a build that may reuse everything."""
        parents = [self.transitions_root, self.plans_root, self.sets_root, self.validation_root,
                   *self._dirs(self.validation_root), self.dashboard_dir, self.dashboard_cache,
                   *(f for d in self._dirs(self.exports_root) for f in self._dirs(d))]
        return [p for d in parents for p in clean_stale(d)]

    def resolve(self, kind: Kind, ref: str | Path) -> Path:
        """The artefact of ``kind`` that ``ref`` names: an existing path, an id or a unique id prefix.

        A run's id is ``<plan_id>/<run_id>``; a run id alone (or its prefix)
        also works when unique. Unknown or ambiguous: one-line ``ValueError``.
        """
        cands = self._candidates(kind)
        p = Path(ref)
        if str(ref) and p.exists() and (p.is_file() if kind == "set" else p.is_dir()):
            return p
        alt = (lambda k: k.split("/", 1)[1]) if kind == "run" else None
        where = {"dataset": self.transitions_root, "plan": self.plans_root, "set": self.sets_root,
                 "run": self.validation_root}.get(kind, self.root)
        return cands[match_id(kind, str(ref), list(cands), where, alt)]

    def resolve_any(self, ref: str | Path) -> Path:
        """Any artefact directory (complete or damaged) by path, id or unique id prefix."""
        p = Path(ref)
        if str(ref) and p.is_dir():
            return p
        cands = {str(d.relative_to(self.root)): d for d in self.artefact_dirs()}
        return cands[match_id("artefact", str(ref), list(cands), self.root, lambda k: k.rsplit("/", 1)[-1])]

    def dataset(self, ref: str | Path, verify: Verify | None = None) -> DatasetManifest:
        return _manifest(self.resolve("dataset", ref), DatasetManifest, verify)

    def plan(self, ref: str | Path, verify: Verify | None = None) -> PlanManifest:
        return _manifest(self.resolve("plan", ref), PlanManifest, verify)

    def plan_set(self, ref: str | Path) -> PlanSet:
        f = self.resolve("set", ref)
        return parse_model(read_set_file(f), PlanSet, f)

    def run(self, ref: str | Path, verify: Verify | None = None) -> ValidationManifest:
        return _manifest(self.resolve("run", ref), ValidationManifest, verify)


def trace_file(run_dir: Path, variant: str, config_index: int) -> Path:
    """The trace of one episode of a validation run (written for a seeded sample and every failure)."""
    return Path(run_dir) / TRACES / variant / f"{int(config_index)}.parquet"


# --- the functions the CLI and the plan stage call (plain dicts, as the set files hold) ---
def plan_sets(root: Path) -> list[dict]:
    """Every readable plan set under ``root``, in file-name order (unreadable files are skipped)."""
    return [e.manifest.model_dump(exclude_unset=True) for e in Catalog(root).sets() if e.manifest is not None]


def latest_set(root: Path, preset: str) -> dict | None:
    """The newest plan set of ``preset`` (:meth:`Catalog.latest_set`) as the file's dict, ``None`` if none."""
    s = Catalog(root).latest_set(preset)
    return None if s is None else s.model_dump(exclude_unset=True)
