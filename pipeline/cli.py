"""The ``rplan`` command line.

Every command fails with ONE line ``rplan: error: ...`` naming what is wrong
and a non-zero exit; specs are validated before anything is written.
"""

from __future__ import annotations

import argparse
import errno
import json
import sys
from pathlib import Path

from rplan import artefact

from .paths import data_root, ensure_writable
from .spec import DEFAULT_PRESET, SpecError, load_spec


class CLIError(Exception):
    """A user-facing failure; its message is one line."""


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data-dir", default=None, help="artefact root (default: $RPLAN_DATA_DIR or ./data of the repo)")


def _add_spec(p: argparse.ArgumentParser) -> None:
    p.add_argument("--spec", default=DEFAULT_PRESET, help="preset name or TOML path (default: paper)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a spec value, e.g. --set search.solver=astar (repeatable)")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="rplan", description="Reactive plans for a box-pushing robot.")
    sub = ap.add_subparsers(dest="cmd", required=True)

    b = sub.add_parser("build", help="run the build-plan flow (no Prefect server needed)")
    _add_spec(b)
    _add_common(b)
    b.add_argument("--runner", choices=["threads", "processes", "dask"], default=None, help="task runner (default: spec)")
    b.add_argument("--dask-address", default=None, help="address of an existing Dask scheduler")

    t = sub.add_parser("transitions", help="inspect transitions datasets")
    tsub = t.add_subparsers(dest="tcmd", required=True)
    ts = tsub.add_parser("summary", help="rows, behaviour mix, segments per path, cost statistics")
    ts.add_argument("dataset", nargs="?", default=None, help="dataset id, unique prefix or path (default: the paper spec's)")
    _add_common(ts)
    tl = tsub.add_parser("list", help="list datasets")
    _add_common(tl)

    s = sub.add_parser("spec", help="check a spec and print it resolved")
    _add_spec(s)

    pl = sub.add_parser("plan", help="inspect and apply plans")
    psub = pl.add_subparsers(dest="pcmd", required=True)
    x = psub.add_parser("list", help="plans on disk, newest first")
    _add_common(x)
    for name, hlp in (("show", "the BM tree and its Table 1"), ("explain", "the DBM chosen for one state"),
                      ("predict", "apply a plan to a file of states")):
        x = psub.add_parser(name, help=hlp)
        x.add_argument("plan", help="plan id, unique prefix, path, or 'latest'")
        x.add_argument("--preset", default=DEFAULT_PRESET, help="preset of 'latest' (default: paper)")
        x.add_argument("--variant", default="radius", help="variant of 'latest' (radius, kmeans, agglomerative, dbscan)")
        _add_common(x)
        if name == "show":
            x.add_argument("--all", action="store_true", help="every DBM, not the first 12 per SBM")
        if name == "explain":
            x.add_argument("--state", required=True, help="d_rb,a_rb,d_rg,a_rg,d_bg,a_bg")
        if name == "predict":
            x.add_argument("--states", required=True, help="CSV or Parquet with d_rb, a_rb, d_rg, a_rg, d_bg, a_bg")
            x.add_argument("--out", required=True, help="output Parquet")

    v = sub.add_parser("validate", help="validate a plan in pymunk physics (a new run each time)")
    v.add_argument("--plan", default="latest", help="plan id, unique prefix, path, or 'latest' (default)")
    v.add_argument("--preset", default=DEFAULT_PRESET, help="preset of 'latest' and of the validation spec")
    v.add_argument("--spec", default=None, help="spec for the validation section (default: the preset)")
    v.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    g = v.add_mutually_exclusive_group()
    g.add_argument("--suite", choices=["lattice", "unseen", "outside_map", "robustness"], default=None)
    g.add_argument("--configs", default=None, help="CSV/Parquet: robot_x, robot_y, heading_deg, box_x, box_y, goal_x, goal_y (px)")
    v.add_argument("--out", default=None, help="directory of the run (default: data/validation/<plan_id>/<run_id>)")
    v.add_argument("--runner", choices=["threads", "processes", "dask"], default=None)
    _add_common(v)

    db = sub.add_parser("dashboard", help="write the static dashboard and print its path")
    db.add_argument("--preset", default=None, help="only this preset's page (default: all)")
    _add_common(db)

    sv = sub.add_parser("serve", help="serve the deployments against the Prefect server in PREFECT_API_URL")
    sv.add_argument("--no-schedules", action="store_true", help="serve without cron schedules")
    _add_common(sv)
    return ap


# --- commands -------------------------------------------------------------
def cmd_build(a) -> int:
    spec = load_spec(a.spec, a.overrides)  # validate before Prefect starts or anything is written
    root = data_root(a.data_dir)
    _check_writable(root)
    from .flows import build_plan

    overrides = dict(_pairs(a.overrides))
    try:
        result = build_plan(spec=spec.source, overrides=overrides, data_dir=str(root), runner=a.runner,
                            dask_address=a.dask_address)
    except OSError as e:
        raise _os_error(e, root) from None
    print(json.dumps(result, indent=2))
    return 0


def _os_error(e: OSError, root: Path) -> CLIError:
    text = (e.strerror or str(e).strip().splitlines()[0]) if (e.strerror or str(e).strip()) else type(e).__name__
    if e.errno == errno.ENOSPC or "[errno 28]" in str(e).lower():
        text = "no space left on device"
    return CLIError(f"{e.filename or root}: {text}")


def _pairs(overrides):
    from .spec import parse_override

    for o in overrides:
        keys, value = parse_override(o)
        yield ".".join(keys), value


def _check_writable(root: Path) -> None:
    ensure_writable(root, CLIError)


def resolve_dataset(ref: str | None, root: Path) -> Path:
    base = root / "transitions"
    if ref is None:
        ref = load_spec(DEFAULT_PRESET).dataset_id()
    p = Path(ref)
    if p.is_dir():
        return p
    if not base.is_dir():
        raise CLIError(f"{base}: no transitions datasets yet (run 'rplan build')")
    hits = [d for d in base.iterdir() if d.name.startswith(ref) and not d.name.startswith(artefact.TMP_PREFIX)]
    if not hits:
        raise CLIError(f"unknown dataset {ref!r} under {base}")
    if len(hits) > 1:
        raise CLIError(f"dataset prefix {ref!r} is ambiguous ({len(hits)} matches)")
    return hits[0]


def cmd_transitions(a) -> int:
    root = data_root(a.data_dir)
    if a.tcmd == "list":
        base = root / "transitions"
        for d in sorted(base.iterdir()) if base.is_dir() else []:
            if artefact.is_complete(d):
                m = artefact.read_manifest(d)
                print(f"{d.name}  {m['spec']['name']:<14} {m['rows'].get('transitions', 0):>10,} transitions  {m['created']}")
        return 0
    from . import stages

    d = resolve_dataset(a.dataset, root)
    m = stages.open_dataset(d)
    s = stages.summarise_dataset(d)
    _print_summary(d, m, s)
    return 0


def _print_summary(d: Path, m: dict, s: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    c = Console()
    c.print(f"[bold]dataset[/] {d.name}  spec [bold]{m['spec']['name']}[/] ({m['spec_hash']})  code {m['code_version']}")
    c.print(f"path {d}")
    c.print(f"configurations {s['configurations']:,} (status: {', '.join(f'{k} {v:,}' for k, v in s['status'].items())})"
            f"   transitions {s['transitions']:,}")
    c.print("behaviour mix: " + ", ".join(f"{k} {v:.1%}" for k, v in s["behaviour_mix"].items()))
    t = Table(title="per optimal path", show_edge=False)
    t.add_column("")
    for col in ("mean", "min", "median", "p95", "max"):
        t.add_column(col, justify="right")
    for name in ("segments_per_path", "steps_per_path", "cost"):
        row = s[name]
        t.add_row(name.replace("_", " ") + (" (px)" if name == "cost" else ""), *(f"{row.get(k, float('nan')):.2f}" for k in ("mean", "min", "median", "p95", "max")))
    c.print(t)
    au = m.get("astar_audit", {})
    if au.get("n"):
        c.print(f"paper A* audit: {au['suboptimal']} of {au['n']} suboptimal ({au['suboptimal_rate']:.1%}), "
                f"max excess {au['max_excess']:.3%}, mean expansions {au['mean_expansions']:.0f}")


def cmd_spec(a) -> int:
    s = load_spec(a.spec, a.overrides)
    print(json.dumps({"source": s.source, "spec_hash": s.spec_hash(), "dataset_id": s.dataset_id(),
                      "spec": s.model_dump(mode="json")}, indent=2))
    return 0


def _plan_dir(a) -> Path:
    from . import plan_stages

    root = data_root(a.data_dir)
    if a.plan == "latest":
        s = plan_stages.latest_set(root, a.preset)
        if s is None:
            raise CLIError(f"no plan of preset {a.preset!r} under {root / 'plans'} (run 'rplan build --spec {a.preset}')")
        if a.variant not in s["variants"]:
            raise CLIError(f"preset {a.preset!r} has no variant {a.variant!r} (has {', '.join(s['variants'])})")
        return root / "plans" / s["variants"][a.variant]
    return plan_stages.resolve_plan_dir(root, a.plan)


def cmd_plan(a) -> int:
    from rplan import plan as planmod
    from rplan import policy as pol

    if a.pcmd == "list":
        root = data_root(a.data_dir)
        base = root / "plans"
        rows = []
        for d in base.iterdir() if base.is_dir() else []:
            if artefact.is_complete(d):
                m = artefact.read_manifest(d)
                rows.append((m.get("created", ""), d.name, m.get("preset", "?"), m.get("variant", "?"),
                             m.get("rows", {}).get("dbms", 0)))
        for created, pid, preset, variant, n in sorted(rows, reverse=True):
            print(f"{pid[:16]}  {preset:<13} {variant:<14} {n:>7,} DBMs  {created}")
        return 0
    d = _plan_dir(a)
    p = planmod.load_plan(d)
    if a.pcmd == "show":
        print(f"plan {p.plan_id}  ({d})")
        prov = p.provenance
        print(f"preset {prov.get('preset')}  variant {prov.get('variant')}  dataset {prov.get('dataset_id')}  "
              f"code {prov.get('code_version')}")
        print(p.tree_text(max_dbms=None if a.all else 12))
        print()
        print(p.table1_markdown())
        cmp_file = d / "comparison.parquet"
        if cmp_file.is_file():
            import pandas as pd

            print()
            print(planmod.frame_markdown(pd.read_parquet(cmp_file), index=False))
        return 0
    policy = pol.FilterPolicy().fit(p)
    if a.pcmd == "explain":
        try:
            state = [float(x) for x in a.state.split(",")]
        except ValueError:
            raise CLIError(f"--state {a.state!r}: expected six numbers d_rb,a_rb,d_rg,a_rg,d_bg,a_bg") from None
        if len(state) != 6:
            raise CLIError(f"--state: expected 6 values, got {len(state)}")
        sel = policy.select(state)
        d = sel.__dict__ if hasattr(sel, "__dict__") else dict(sel)
        print(json.dumps({k: (v.item() if hasattr(v, "item") else v) for k, v in d.items()}, indent=2, default=str))
        return 0
    if a.pcmd == "predict":
        import pandas as pd
        import pyarrow as pa
        import pyarrow.parquet as pq

        from rplan.cspace import STATE_COLUMNS
        from rplan.world import BEHAVIOURS

        f = Path(a.states)
        if not f.is_file():
            raise CLIError(f"{f}: states file not found")
        try:
            df = pd.read_parquet(f) if f.suffix.lower() == ".parquet" else pd.read_csv(f)
        except Exception as e:  # noqa: BLE001
            raise CLIError(f"{f}: cannot read states ({type(e).__name__})") from None
        missing = [c for c in STATE_COLUMNS if c not in df.columns]
        if missing:
            raise CLIError(f"{f}: missing column(s) {', '.join(missing)}")
        x = df[list(STATE_COLUMNS)].apply(pd.to_numeric, errors="coerce")
        if x.isna().any().any():
            r = int(x.isna().any(axis=1).to_numpy().argmax())
            raise CLIError(f"{f}: row {r}: non-numeric or missing state value")
        sel = policy.select_many(x.to_numpy(float))
        out = df.copy()
        out["behaviour"] = [BEHAVIOURS[int(b)] for b in sel["behaviour"]]
        out["sbm"] = sel["sbm"]
        out["dbm"] = sel["dbm"]
        out["distance"] = sel["distance"]
        o = Path(a.out)
        o.parent.mkdir(parents=True, exist_ok=True)
        tmp = o.with_name(f".tmp-{o.name}")
        pq.write_table(pa.Table.from_pandas(out, preserve_index=False), tmp)
        tmp.replace(o)
        print(f"{len(out):,} states -> {o}")
        return 0
    raise CLIError(f"unknown plan command {a.pcmd!r}")


def cmd_validate(a) -> int:
    spec = load_spec(a.spec or a.preset, a.overrides)
    root = data_root(a.data_dir)
    _check_writable(root)
    if a.configs:
        from rplan import validation

        validation.load_configs(a.configs, (0.0, 0.0, float(spec.world.width_px), float(spec.world.height_px)), 40.0)
    from . import plan_stages

    plan_stages.resolve_plan_set(root, a.plan, a.preset)  # fail fast on an unknown plan
    if a.out and Path(a.out).exists():
        raise CLIError(f"{a.out}: already exists (a validation run is never overwritten)")
    from .flows import validate_plan

    r = validate_plan(plan=a.plan, preset=a.preset, spec=spec.source, overrides=dict(_pairs(a.overrides)),
                      suite=a.suite, configs=str(Path(a.configs).resolve()) if a.configs else None,
                      out=str(Path(a.out).resolve()) if a.out else None, data_dir=str(root), runner=a.runner)
    print(json.dumps(r, indent=2))
    return 0


def cmd_dashboard(a) -> int:
    import dashboards

    root = data_root(a.data_dir)
    _check_writable(root)
    index = dashboards.build(root, presets=[a.preset] if a.preset else None)
    print(dashboards.preset_page(root, a.preset) if a.preset else index)
    return 0


def cmd_serve(a) -> int:
    from . import deployments

    return deployments.serve(data_dir=a.data_dir, schedules=not a.no_schedules)


COMMANDS = {"build": cmd_build, "transitions": cmd_transitions, "spec": cmd_spec, "serve": cmd_serve,
            "plan": cmd_plan, "validate": cmd_validate, "dashboard": cmd_dashboard}


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    try:
        return COMMANDS[a.cmd](a)
    except (CLIError, SpecError, ValueError) as e:
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        print(f"rplan: error: {msg}", file=sys.stderr)
        return 2
    except OSError as e:
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        print(f"rplan: error: {where}{e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rplan: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
