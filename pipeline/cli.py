"""The ``rplan`` command line.

Every command fails with ONE line ``rplan: error: ...`` naming what is wrong
and a non-zero exit; specs are validated before anything is written.
"""

from __future__ import annotations

import argparse
import json
import sys
import traceback
from pathlib import Path

from rplan.store.catalog import EXPORT_FORMATS

from . import plan_stages, runtime, validation_stages
from .cli_artefacts import cmd_plan, cmd_transitions, cmd_verify
from .cli_common import CLIError, os_error
from .data_dir import data_root, ensure_writable
from .spec import DEFAULT_PRESET, SpecError, load_spec, parse_override


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data-dir", default=None, help="artefact root (default: $RPLAN_DATA_DIR or ./data of the repo)")


def _add_spec(p: argparse.ArgumentParser) -> None:
    p.add_argument("--spec", default=DEFAULT_PRESET, help="preset name or TOML path (default: paper)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a spec value, e.g. --set search.solver=astar (repeatable)")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="rplan", description="Reactive plans for a box-pushing robot.")
    ap.add_argument("-v", "--verbose", action="store_true",
                    help="show Prefect's logs and tracebacks on the terminal (default: in <data>/logs/ only)")
    sub = ap.add_subparsers(dest="cmd", required=True)

    b = sub.add_parser("build", help="run the build-plan flow (no Prefect server needed)")
    _add_spec(b)
    _add_common(b)
    b.add_argument("--runner", choices=["threads", "processes", "dask"], default=None, help="task runner (default: spec)")
    b.add_argument("--dask-address", default=None, help="address of an existing Dask scheduler")

    _add_transitions(sub)
    _add_spec_cmd(sub)
    _add_plan(sub)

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
    v.add_argument("--ablation", action="store_true", default=None,
                   help="run the ablation ladder (paper execution ... optimal lattice) on the same episodes")
    _add_common(v)

    db = sub.add_parser("dashboard", help="write the static dashboard and print its path")
    db.add_argument("--preset", default=None, help="only this preset's page (default: all)")
    db.add_argument("--force", action="store_true", help="rebuild even when no artefact changed since the last build")
    _add_common(db)

    vf = sub.add_parser("verify", help="check artefacts' files against their manifests' sizes and SHA-256s")
    vf.add_argument("ids", nargs="*", metavar="ID",
                    help="artefact id, unique prefix or path (default: every artefact under the data dir)")
    _add_common(vf)

    sv = sub.add_parser("serve", help="serve the deployments against the Prefect server in PREFECT_API_URL")
    sv.add_argument("--no-schedules", action="store_true", help="serve without cron schedules")
    _add_common(sv)
    _accept_verbose_after(sub)
    return ap


def _add_transitions(sub) -> None:
    t = sub.add_parser("transitions", help="inspect transitions datasets")
    tsub = t.add_subparsers(dest="tcmd", required=True)
    ts = tsub.add_parser("summary", help="rows, behaviour mix, segments per path, cost statistics")
    ts.add_argument("dataset", nargs="?", default=None, help="dataset id, unique prefix or path (default: the paper spec's)")
    _add_common(ts)
    tl = tsub.add_parser("list", help="list datasets")
    _add_common(tl)


def _add_spec_cmd(sub) -> None:
    s = sub.add_parser("spec", help="check a spec and print it resolved")
    _add_spec(s)


def _add_plan(sub) -> None:
    pl = sub.add_parser("plan", help="inspect and apply plans")
    psub = pl.add_subparsers(dest="pcmd", required=True)
    x = psub.add_parser("list", help="plans on disk, newest first")
    _add_common(x)
    for name, hlp in (("show", "the BM tree and its Table 1"), ("explain", "the DBM chosen for one state"),
                      ("predict", "apply a plan to a file of states"),
                      ("export", "write the plan as a BehaviorTree.CPP v4 document or a py_trees module")):
        x = psub.add_parser(name, help=hlp)
        x.add_argument("plan", help="plan id, unique prefix, path, or 'latest'")
        x.add_argument("--preset", default=DEFAULT_PRESET, help="preset of 'latest' (default: paper)")
        x.add_argument("--variant", default="radius", help="variant of 'latest' (radius, kmeans, agglomerative, dbscan)")
        _add_common(x)
        if name == "show":
            x.add_argument("--all", action="store_true", help="every DBM, not the first 12 per SBM")
            x.add_argument("--tree", action="store_true", help="the py_trees tree (py_trees.display ascii)")
        if name == "export":
            x.add_argument("--format", required=True, choices=list(EXPORT_FORMATS), help="target engine")
            x.add_argument("--out", default=None, help="directory (default: <data>/exports/<plan_id>/<format>)")
        if name == "explain":
            x.add_argument("--state", required=True, help="d_rb,a_rb,d_rg,a_rg,d_bg,a_bg")
        if name == "predict":
            x.add_argument("--states", required=True, help="CSV or Parquet with d_rb, a_rb, d_rg, a_rg, d_bg, a_bg")
            x.add_argument("--out", required=True, help="output Parquet (never overwritten without --force)")
            x.add_argument("--force", action="store_true", help="overwrite an existing --out file (never the --states file)")


def _accept_verbose_after(sub) -> None:
    """``--verbose`` after any (sub)command too; SUPPRESS keeps a top-level ``--verbose``."""
    for p in sub.choices.values():
        p.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                _accept_verbose_after(action)


# --- commands -------------------------------------------------------------
def cmd_build(a) -> int:
    spec = load_spec(a.spec, a.overrides)  # validate before Prefect starts or anything is written
    root = data_root(a.data_dir)
    _check_writable(root)
    overrides = dict(_pairs(a.overrides))
    result = _run_flow(a, root, "build", "build_plan", spec=spec.source, overrides=overrides, data_dir=str(root),
                       runner=a.runner, dask_address=a.dask_address)
    print(json.dumps(result, indent=2))
    return 0


def _run_flow(a, root: Path, what: str, flow_name: str, **params):
    """Run a flow of :mod:`pipeline.flows` in a :func:`runtime.session`; every failure is one line."""
    with runtime.session(root, verbose=getattr(a, "verbose", False)) as log:
        try:  # Prefect is imported (and its logging configured) inside the session
            runtime.prepare()
            from . import flows  # deferred: flows imports Prefect, which must see the session's environment

            return getattr(flows, flow_name)(**params)
        except OSError as e:
            raise CLIError(str(os_error(e, root)) + runtime.log_hint(log)) from e
        except (CLIError, SpecError):
            raise
        except ValueError as e:
            raise CLIError((str(e).strip().splitlines() or [type(e).__name__])[0] + runtime.log_hint(log)) from e
        except Exception as e:  # SIGTERM / Ctrl-C are BaseExceptions: the session stops the children
            raise CLIError(runtime.describe(e, what, log)) from e


def _pairs(overrides):
    for o in overrides:
        keys, value = parse_override(o)
        yield ".".join(keys), value


def _check_writable(root: Path) -> None:
    ensure_writable(root, CLIError)


def cmd_spec(a) -> int:
    s = load_spec(a.spec, a.overrides)
    print(json.dumps({"source": s.source, "spec_hash": s.spec_hash(), "dataset_id": s.dataset_id(),
                      "spec": s.model_dump(mode="json")}, indent=2))
    return 0


def cmd_validate(a) -> int:
    spec = load_spec(a.spec or a.preset, a.overrides)
    root = data_root(a.data_dir)
    if a.configs:  # every row checked before anything is written or simulated
        validation_stages.user_suite(a.configs, spec.world.build(), validation_stages.physics_params(spec.validation),
                                     max_rows=spec.validation.max_episodes)
    plan_set = plan_stages.resolve_plan_set(root, a.plan, a.preset)  # fail fast on an unknown plan
    if a.out and Path(a.out).exists():
        raise CLIError(f"{a.out}: already exists (a validation run is never overwritten)")
    _check_writable(root)
    plan = plan_set.get("dir") or a.plan  # a plan directory is used where it is
    r = _run_flow(a, root, "validation", "validate_plan", plan=plan, preset=a.preset, spec=spec.source, overrides=dict(_pairs(a.overrides)),
                      suite=a.suite, configs=str(Path(a.configs).resolve()) if a.configs else None,
                      out=str(Path(a.out).resolve()) if a.out else None, data_dir=str(root), runner=a.runner,
                      ablation=a.ablation)
    print(json.dumps(r, indent=2))
    return 0


def cmd_dashboard(a) -> int:
    import dashboards  # deferred: matplotlib and jinja2 (0.4 s) only for the command that draws pages

    root = data_root(a.data_dir)
    _check_writable(root)
    index = dashboards.build(root, presets=[a.preset] if a.preset else None, force=a.force,
                             warn=lambda line: print(f"rplan: warning: left out of the dashboard: {line}", file=sys.stderr))
    print(dashboards.preset_page(root, a.preset) if a.preset else index)
    return 0


def cmd_serve(a) -> int:
    from . import deployments  # deferred: Prefect (~1 s to import) only for `rplan serve`

    return deployments.serve(data_dir=a.data_dir, schedules=not a.no_schedules)


COMMANDS = {"build": cmd_build, "transitions": cmd_transitions, "spec": cmd_spec, "serve": cmd_serve,
            "plan": cmd_plan, "validate": cmd_validate, "dashboard": cmd_dashboard,
            "verify": cmd_verify}


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    try:
        return COMMANDS[a.cmd](a)
    except (CLIError, SpecError, ValueError) as e:
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        return _fail(a, msg)
    except BrokenPipeError:  # output piped into head & co: not an error
        sys.stderr.close()
        return 0
    except OSError as e:
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        return _fail(a, f"{where}{e.strerror or e}")
    except runtime.Terminated as e:
        return _fail(a, f"stopped by {e}; unfinished output removed, child processes killed", 128 + e.signum)
    except KeyboardInterrupt:
        print("rplan: interrupted", file=sys.stderr)
        return 130


def _fail(a, msg: str, code: int = 2) -> int:
    """The one error line (after the traceback with ``--verbose``)."""
    if getattr(a, "verbose", False):
        traceback.print_exc()
    print(f"rplan: error: {msg}", file=sys.stderr)
    return code


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
