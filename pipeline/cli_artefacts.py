"""``rplan transitions`` and ``rplan verify``: inspecting artefacts (the store and its one check, :mod:`rplan.physics.integrity`: no search or Prefect code).

Every reference (dataset, artefact) is resolved through :class:`rplan.store.catalog.Catalog`
(a path, an id or a unique id prefix); every failure is a one-line :class:`CLIError`. Plans:
:mod:`pipeline.cli_plans` and :mod:`pipeline.cli_apply`.
"""

from __future__ import annotations

import sys
from pathlib import Path

from rich.console import Console
from rich.table import Table

from rplan.physics import integrity
from rplan.store.catalog import Catalog
from rplan.store.set_files import read_plan_set

from .cli_common import CLIError
from .data_dir import data_root
from .presets import DEFAULT_PRESET


# --- transitions ----------------------------------------------------------------
def cmd_transitions(a) -> int:
    cat = Catalog(data_root(a.data_dir))
    if a.tcmd == "list":  # as plan list: each dataset through the one check, a refused one a warning line
        entries = cat.datasets(integrity.check)
        for e in entries:
            m = e.manifest
            if m is not None:
                print(f"{e.id}  {m.spec.get('name', '?'):<14} {m.rows.get('transitions', 0):>10,} transitions  {m.created}")
        for error in [e.error for e in entries if e.error] + cat.incomplete_errors(cat.transitions_root):
            print(f"rplan: warning: left out: {error}", file=sys.stderr)
        return 0
    if a.dataset is None:
        # deferred: the spec's modules (0.5-1 s), only to name the default preset's dataset
        from .spec import load_spec

        ref = load_spec(DEFAULT_PRESET).dataset_id()
    else:
        ref = a.dataset
    d = cat.resolve("dataset", ref)
    m = integrity.check(d)  # every file, row count and derived figure (as every reader)
    if not isinstance(m.get("summary"), dict):
        raise CLIError(f"{d}: its manifest has no summary (written by an older rplan; delete it to rebuild it)")
    _print_summary(d, m, m["summary"])
    return 0


def _print_summary(d: Path, m: dict, s: dict) -> None:
    c = Console()
    c.print(f"[bold]dataset[/] {d.name}  spec [bold]{m['spec']['name']}[/] ({m['spec_hash']})  code {m['code_version']}")
    c.print(f"path {d}")
    c.print(f"configurations {s['configurations']:,} (status: {', '.join(f'{k} {v:,}' for k, v in s['status'].items())})"
            f"   transitions {s['transitions']:,}")
    c.print("behaviour mix: " + ", ".join(f"{k} {v:.1%}" for k, v in s["behaviour_mix"].items()))
    t = Table(title="per optimal path", show_edge=False)
    t.add_column("")
    cols = ("mean", "min", "median", "p95", "max")
    for col in cols:
        t.add_column(col, justify="right")
    for name in ("segments_per_path", "steps_per_path", "cost"):
        row = s[name]
        label = name.replace("_", " ") + (" (px)" if name == "cost" else "")
        t.add_row(label, *(_fmt((row or {}).get(k), ".2f") for k in cols))
    c.print(t)
    au = m.get("astar_audit") or {}
    if au.get("n"):
        c.print(f"paper A* audit: {_fmt(au.get('suboptimal'), 'd')} of {_fmt(au.get('n'), 'd')} suboptimal "
                f"({_fmt(au.get('suboptimal_rate'), '.1%')}), max excess {_fmt(au.get('max_excess'), '.3%')}, "
                f"mean expansions {_fmt(au.get('mean_expansions'), '.0f')}")


def _fmt(v, spec: str) -> str:
    """A manifest number as ``spec`` formats it; ``-`` where the manifest holds none (null, absent)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return "-"
    return format(int(v) if spec == "d" else v, spec)


# --- verify ------------------------------------------------------------------------
def _set_problems(f: Path, cat: Catalog) -> list[str]:
    try:
        s = read_plan_set(f)
    except ValueError as e:
        return [str(e)]
    return [f"{f}: plan {pid} ({name}) is missing" for name, pid in s["variants"].items()
            if not cat.plan_dir(pid).is_dir()]


def cmd_verify(a) -> int:
    """One line per artefact, ``ok`` or ``BAD: <first problem>``; exit 1 if any is bad."""
    cat = Catalog(data_root(a.data_dir))
    targets = [cat.resolve_any(r) for r in a.ids] if a.ids else cat.artefact_dirs()
    sets = sorted(cat.sets_root.glob("*.json")) if not a.ids and cat.sets_root.is_dir() else []
    if not targets and not sets:
        print(f"no artefacts under {cat.root}")
        return 0
    bad = 0
    checks = [(d, integrity.problems) for d in targets] + [(f, lambda f: _set_problems(f, cat)) for f in sets]
    for path, problems_of in checks:
        problems = problems_of(path)
        label = path.relative_to(cat.root) if path.is_relative_to(cat.root) else path
        more = f" (+{len(problems) - 1} more)" if len(problems) > 1 else ""
        print(f"{label}: BAD: {problems[0]}{more}" if problems else f"{label}: ok", flush=True)
        bad += bool(problems)
    return 1 if bad else 0
