"""The ``rplan`` command line.

Every command fails with ONE line ``rplan: error: ...`` naming what is wrong
and a non-zero exit; specs are validated before anything is written.

The parser needs only the standard library (and stdlib-only name modules); a command's module
(:mod:`pipeline.cli_build`, :mod:`pipeline.cli_artefacts`) is imported once it is chosen.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import importlib
import json
import os
import signal
import sys
import threading
import traceback

from rplan.store.formats import EXPORT_FORMATS

from .cli_common import CLIError, Terminated, never_ignored
from .data_dir import data_root
from .presets import DEFAULT_PRESET, override_dict


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--data-dir", default=None, help="artefact root (default: $RPLAN_DATA_DIR, else ./data in the working directory)")


def _add_spec(p: argparse.ArgumentParser) -> None:
    p.add_argument("--spec", default=DEFAULT_PRESET, help="preset name or TOML path (default: paper)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a spec value, e.g. --set search.solver=astar (repeatable)")


def _add_engine(p: argparse.ArgumentParser) -> None:
    p.add_argument("--engine", choices=["auto", "local", "prefect"], default=None,
                   help="who runs the stages: 'local' (this process, no server), 'prefect' (flow and task runs on "
                        "the server in PREFECT_API_URL, else a temporary one); default $RPLAN_ENGINE or 'auto': "
                        "prefect when PREFECT_API_URL is set or the runner is dask, else local")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="rplan", description="Reactive plans for a box-pushing robot.")
    ap.add_argument("-v", "--verbose", action="store_true",
                    help="show Prefect's logs and tracebacks on the terminal (default: in <data>/logs/ only)")
    sub = ap.add_subparsers(dest="cmd", required=True)

    b = sub.add_parser("build", help="build the dataset, the plans, their validation and the dashboard (no server needed)")
    _add_spec(b)
    _add_common(b)
    b.add_argument("--runner", choices=["threads", "processes", "dask"], default=None, help="task runner (default: spec)")
    b.add_argument("--dask-address", default=None, help="address of an existing Dask scheduler")
    _add_engine(b)
    b.add_argument("--run-flow", action="store_true",
                   help="run the flow even when every artefact of this build exists and verifies (default: exit at once)")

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
    _add_engine(v)
    v.add_argument("--ablation", action="store_true", default=None,
                   help="run the ablation ladder (paper execution ... optimal lattice) on the same episodes")
    _add_common(v)

    _add_grow(sub)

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


def _add_grow(sub) -> None:
    gr = sub.add_parser("grow", help="grow a plan over training episodes in physics into a new plan")
    _add_spec(gr)
    gr.add_argument("--parent", default=None, help="the plan that grows: a variant (radius, ...) of the preset's "
                                                   "plan set, or PRESET:VARIANT (default: growth.parent)")
    gr.add_argument("--rule", default=None, help="growth rule (default: growth.rule; see rplan.plan.growth)")
    gr.add_argument("--episodes", type=int, default=None, help="training episodes (default: growth.episodes)")
    _add_engine(gr)
    _add_common(gr)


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
            x.add_argument("--force", action="store_true", help="replace the files of an earlier export in --out")
        if name == "explain":
            x.add_argument("--state", required=True, help="d_rb,a_rb,d_rg,a_rg,d_bg,a_bg")
        if name == "predict":
            x.add_argument("--states", required=True, help="CSV or Parquet with d_rb, a_rb, d_rg, a_rg, d_bg, a_bg")
            x.add_argument("--out", required=True, help="output Parquet (never overwritten without --force)")
            x.add_argument("--force", action="store_true",
                           help="replace an --out file an earlier predict wrote (never the --states file)")


def _accept_verbose_after(sub) -> None:
    """``--verbose`` after any (sub)command too; SUPPRESS keeps a top-level ``--verbose``."""
    for p in sub.choices.values():
        p.add_argument("-v", "--verbose", action="store_true", default=argparse.SUPPRESS, help=argparse.SUPPRESS)
        for action in p._actions:
            if isinstance(action, argparse._SubParsersAction):
                _accept_verbose_after(action)


# --- commands: "module:function", imported only for the command that runs ---------------
COMMANDS = {"build": "cli_build:cmd_build", "spec": "cli_build:cmd_spec", "validate": "cli_validate:cmd_validate",
            "dashboard": "cli_build:cmd_dashboard", "grow": "cli_grow:cmd_grow", "serve": "cli_build:cmd_serve",
            "transitions": "cli_artefacts:cmd_transitions", "verify": "cli_artefacts:cmd_verify",
            "plan list": "cli_plans:cmd_list", "plan show": "cli_plans:cmd_show",
            "plan explain": "cli_apply:cmd_explain", "plan predict": "cli_apply:cmd_predict",
            "plan export": "cli_apply:cmd_export"}


def _command(a: argparse.Namespace):
    module, func = COMMANDS[a.cmd if a.cmd != "plan" else f"plan {a.pcmd}"].split(":")
    # deferred: `rplan --help` and a typo cost no numpy, pandas, Prefect or pymunk (0.1 s, not 2.7 s)
    return getattr(importlib.import_module(f"{__package__}.{module}"), func)


def _up_to_date(a) -> int | None:
    """``rplan build``, everything built and sound: the recorded result, no flow run (:mod:`pipeline.uptodate`)."""
    # deferred: the check needs the store (numpy, pyarrow), not the build's Prefect and search modules
    from . import uptodate

    result = uptodate.check(data_root(a.data_dir), uptodate.build_key(a.spec, override_dict(a.overrides)))
    if result is None:
        return None
    print("rplan: build: up to date (every artefact exists and verifies; no flow run, --run-flow runs it)",
          file=sys.stderr)
    print(json.dumps(result, indent=2))
    return 0


def _raise_terminated(signum, _frame) -> None:
    raise Terminated(signum)


@contextlib.contextmanager
def _stop_on_sigterm():
    """SIGTERM is the one-line stop from the first instant: the handler is installed before the
    command's modules load (seconds) or a spec or ``--configs`` file is read (a flow's session then
    installs its own, :func:`pipeline.runtime.session`); the previous one comes back on the way out."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        with never_ignored():
            yield
    finally:
        signal.signal(signal.SIGTERM, old)


def main(argv: list[str] | None = None) -> int:
    with _stop_on_sigterm():
        try:
            return _main(argv)
        except Terminated as e:  # before the command's own handling begins (while parsing)
            print(f"rplan: error: stopped by {e}", file=sys.stderr)
            return 128 + e.signum


def _main(argv: list[str] | None) -> int:
    ap = build_parser()
    a = ap.parse_args(argv)
    try:
        if a.cmd == "build" and not a.run_flow:
            done = _up_to_date(a)
            if done is not None:
                return done
        return _command(a)(a)
    except (CLIError, ValueError) as e:  # a SpecError is a ValueError
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        return _fail(a, msg)
    except BrokenPipeError:  # output piped into head & co: not an error
        sys.stderr.close()
        return 0
    except OSError as e:
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        return _fail(a, f"{where}{e.strerror or e}")
    except RuntimeError as e:
        if "symlink loop" not in str(e).lower():  # pathlib's resolve() of a looping path (Python < 3.13)
            raise
        return _fail(a, str(e).strip().splitlines()[0])
    except Terminated as e:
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


def run() -> None:
    """The ``rplan`` console script and ``python -m pipeline.cli``: :func:`main`, then the exit.

    A process that never loaded Prefect and runs no other thread skips the interpreter's teardown
    of its modules (numpy, pandas, pyarrow, numba, matplotlib; the "process exits" row of
    ``bench/bench_cli.py``'s profile is what is left): the
    output is flushed and every ``atexit`` handler runs, then ``os._exit``. With Prefect loaded
    the ordinary exit stays, so its handlers drain the logs and stop the temporary server.
    """
    code = main()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # closed (a broken pipe) or gone: nothing left to say
            pass
    if "prefect" in sys.modules or threading.active_count() > 1:
        sys.exit(code)
    atexit._run_exitfuncs()
    os._exit(code)


if __name__ == "__main__":  # pragma: no cover
    run()
