"""``rplan transitions``, ``rplan plan`` and ``rplan verify``: inspecting and applying artefacts.

Every reference (dataset, plan, artefact) is resolved through :class:`rplan.store.catalog.Catalog`
(a path, an id or a unique id prefix); every failure is a one-line :class:`CLIError`.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from rich.console import Console
from rich.table import Table

from rplan import plan as planmod
from rplan.export import btcpp, pytrees
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import BEHAVIOURS
from rplan.plan.filter_policy import FilterPolicy
from rplan.store import artefact, dataset
from rplan.store.catalog import COMPARISON, Catalog, latest_set

from . import plan_stages, stages
from .cli_common import CLIError, os_error
from .data_dir import data_root
from .spec import DEFAULT_PRESET, load_spec


# --- transitions ----------------------------------------------------------------
def cmd_transitions(a) -> int:
    cat = Catalog(data_root(a.data_dir))
    if a.tcmd == "list":
        for e in cat.datasets():
            m = e.manifest
            if m is not None:
                print(f"{e.id}  {m.spec.get('name', '?'):<14} {m.rows.get('transitions', 0):>10,} transitions  {m.created}")
        return 0
    ref = a.dataset if a.dataset is not None else load_spec(DEFAULT_PRESET).dataset_id()
    d = cat.resolve("dataset", ref)
    _print_summary(d, stages.open_dataset(d), stages.summarise_dataset(d))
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
        t.add_row(label, *(f"{row.get(k, float('nan')):.2f}" for k in cols))
    c.print(t)
    au = m.get("astar_audit", {})
    if au.get("n"):
        c.print(f"paper A* audit: {au['suboptimal']} of {au['n']} suboptimal ({au['suboptimal_rate']:.1%}), "
                f"max excess {au['max_excess']:.3%}, mean expansions {au['mean_expansions']:.0f}")


# --- plans -----------------------------------------------------------------------
def _plan_dir(a) -> Path:
    root = data_root(a.data_dir)
    if a.plan != "latest":
        return plan_stages.resolve_plan_dir(root, a.plan)
    s = latest_set(root, a.preset)
    if s is None:
        raise CLIError(f"no plan of preset {a.preset!r} under {root / 'plans'} (run 'rplan build --spec {a.preset}')")
    if a.variant not in s["variants"]:
        raise CLIError(f"preset {a.preset!r} has no variant {a.variant!r} (has {', '.join(s['variants'])})")
    return Catalog(root).plan_dir(s["variants"][a.variant])


def _plan_list(a) -> int:
    rows = [(e.manifest.created or "", e.id, e.manifest.preset or "?", e.manifest.variant or "?",
             e.manifest.rows.get("dbms", 0)) for e in Catalog(data_root(a.data_dir)).plans() if e.manifest]
    for created, pid, preset, variant, n in sorted(rows, reverse=True):
        print(f"{pid[:16]}  {preset:<13} {variant:<14} {n:>7,} DBMs  {created}")
    return 0


def _plan_show(a, p: planmod.Plan, d: Path) -> int:
    print(f"plan {p.plan_id}  ({d})")
    if a.tree:
        with tempfile.TemporaryDirectory() as tmp:
            root, _, _ = pytrees.build_tree(btcpp.write_btcpp(p, tmp))
        print(pytrees.tree_text(root))
        return 0
    prov = p.provenance
    print(f"preset {prov.get('preset')}  variant {prov.get('variant')}  dataset {prov.get('dataset_id')}  "
          f"code {prov.get('code_version')}")
    print(p.tree_text(max_dbms=None if a.all else 12))
    print()
    print(p.table1_markdown())
    cmp_file = d / COMPARISON
    if cmp_file.is_file():
        print()
        print(planmod.frame_markdown(pd.read_parquet(cmp_file), index=False))
    return 0


def _plan_explain(a, p: planmod.Plan) -> int:
    try:
        state = [float(x) for x in a.state.split(",")]
    except ValueError:
        raise CLIError(f"--state {a.state!r}: expected six numbers d_rb,a_rb,d_rg,a_rg,d_bg,a_bg") from None
    if len(state) != len(STATE_COLUMNS):
        raise CLIError(f"--state: expected {len(STATE_COLUMNS)} values, got {len(state)}")
    sel = FilterPolicy().fit(p).select(state)
    print(json.dumps({k: (v.item() if hasattr(v, "item") else v) for k, v in sel.__dict__.items()}, indent=2,
                     default=str))
    return 0


def _predict_out(a) -> Path:
    """``plan predict --out``: a new file path, an existing file only with --force, never the input."""
    o, f = Path(a.out), Path(a.states)
    if o.is_dir():
        raise CLIError(f"{o}: --out is a directory; give a file path, e.g. {o / 'decisions.parquet'}")
    if o.resolve() == f.resolve() or (o.exists() and f.exists() and os.path.samefile(o, f)):
        raise CLIError(f"{o}: --out is the --states file; refusing to overwrite the input (even with --force)")
    if o.exists() and not o.is_file():
        raise CLIError(f"{o}: --out exists and is not a regular file")
    if o.exists() and not a.force:
        raise CLIError(f"{o}: already exists (pass --force to overwrite)")
    return o


def _read_states(f: Path) -> pd.DataFrame:
    if not f.is_file():
        raise CLIError(f"{f}: states file not found")
    try:
        df = pd.read_parquet(f) if f.suffix.lower() == ".parquet" else pd.read_csv(f)
    except Exception as e:  # noqa: BLE001 - any parse failure is a bad file
        raise CLIError(f"{f}: cannot read states ({type(e).__name__})") from None
    missing = [c for c in STATE_COLUMNS if c not in df.columns]
    if missing:
        raise CLIError(f"{f}: missing column(s) {', '.join(missing)}")
    x = df[list(STATE_COLUMNS)].apply(pd.to_numeric, errors="coerce")
    if x.isna().any().any():
        raise CLIError(f"{f}: row {int(x.isna().any(axis=1).to_numpy().argmax())}: non-numeric or missing state value")
    return df


def _plan_predict(a, p: planmod.Plan, dest: Path) -> int:
    df = _read_states(Path(a.states))
    sel = FilterPolicy().fit(p).select_many(df[list(STATE_COLUMNS)].to_numpy(float))
    out = df.copy()
    out["behaviour"] = [BEHAVIOURS[int(b)] for b in sel["behaviour"]]
    out["sbm"], out["dbm"], out["distance"] = sel["sbm"], sel["dbm"], sel["distance"]
    dest.parent.mkdir(parents=True, exist_ok=True)
    with artefact.atomic_file(dest) as tmp:
        pq.write_table(pa.Table.from_pandas(out, preserve_index=False), tmp)
    print(f"{len(out):,} states -> {dest}")
    return 0


def _plan_export(a, p: planmod.Plan) -> int:
    """``plan export``: the BT.CPP document (+ sidecar) or the py_trees module, into --out."""
    out = Path(a.out) if a.out else Catalog(data_root(a.data_dir)).export_dir(p.plan_id, a.format)
    if out.exists() and not out.is_dir():
        raise CLIError(f"{out}: --out exists and is not a directory")
    try:
        path = btcpp.write_btcpp(p, out) if a.format == "btcpp" else pytrees.write_pytrees(p, out)
    except OSError as e:
        raise os_error(e, out) from None
    for f in sorted(out.iterdir()):
        if f.name in (btcpp.XML_FILE, btcpp.SIDECAR_FILE, pytrees.MODULE_FILE, pytrees.TEXT_FILE):
            print(f)
    print(f"plan {p.plan_id[:12]} -> {path}")
    return 0


def cmd_plan(a) -> int:
    if a.pcmd == "list":
        return _plan_list(a)
    dest = _predict_out(a) if a.pcmd == "predict" else None  # refuse a bad --out before any work
    d = _plan_dir(a)
    p = planmod.load_plan(d)
    if a.pcmd == "show":
        return _plan_show(a, p, d)
    if a.pcmd == "explain":
        return _plan_explain(a, p)
    if a.pcmd == "predict":
        return _plan_predict(a, p, dest)
    if a.pcmd == "export":
        return _plan_export(a, p)
    raise CLIError(f"unknown plan command {a.pcmd!r}")


# --- verify ------------------------------------------------------------------------
def _artefact_problems(d: Path) -> list[str]:
    problems = artefact.verify(d)
    deep = {"transitions": dataset.verify, "plans": planmod.load_plan}.get(d.parent.name)
    if not problems and deep is not None:
        try:
            deep(d)  # a dataset's partitions' row counts; a plan's id recomputed from its content
        except ValueError as e:
            problems = [str(e)]
    return problems


def _set_problems(f: Path, cat: Catalog) -> list[str]:
    try:
        s = plan_stages.read_set(f)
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
    checks = [(d, _artefact_problems) for d in targets] + [(f, lambda f: _set_problems(f, cat)) for f in sets]
    for path, problems_of in checks:
        problems = problems_of(path)
        label = path.relative_to(cat.root) if path.is_relative_to(cat.root) else path
        more = f" (+{len(problems) - 1} more)" if len(problems) > 1 else ""
        print(f"{label}: BAD: {problems[0]}{more}" if problems else f"{label}: ok", flush=True)
        bad += bool(problems)
    return 1 if bad else 0
