"""The ``rplan`` commands that run a flow or a spec: ``build``, ``spec``, ``dashboard``, ``serve`` (and the flow
runner ``rplan validate`` shares, :mod:`pipeline.cli_validate`).

Each checks its inputs (the spec, the data dir) before Prefect starts or anything is written;
:mod:`pipeline.cli` imports this module only for these commands. It imports no stage module: the
build's temporary Prefect server (Prefect engine) starts as soon as the spec is valid, and the stages load
beside it.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path

from . import runtime
from .cli_common import CLIError, os_error
from .data_dir import data_root, ensure_writable
from .presets import toml_floats
from .spec import Spec, SpecError, load_spec, parse_override

ENGINES = ("auto", "local", "prefect")
ENGINE_ENV = "RPLAN_ENGINE"


def cmd_build(a) -> int:
    spec = load_spec(a.spec, a.overrides)  # validate before Prefect starts or anything is written
    root = data_root(a.data_dir)
    check_writable(root)
    overrides = dict(override_pairs(a.overrides))
    result = run_flow(a, root, "build", "build_plan", engine_of(a, spec), spec=spec.source, overrides=overrides, data_dir=str(root),
                      runner=a.runner, dask_address=a.dask_address)
    print(json.dumps(result, indent=2))
    return 0


def engine_of(a, spec: Spec) -> str:
    """The engine that runs the command's stages: ``--engine``, else ``$RPLAN_ENGINE``, else ``auto``:
    Prefect when ``PREFECT_API_URL`` names a server or the runner is Dask (its runner is Prefect's),
    else the local engine (no server to start)."""
    want = getattr(a, "engine", None) or os.environ.get(ENGINE_ENV, "").strip() or "auto"
    if want not in ENGINES:
        raise CLIError(f"{ENGINE_ENV}={want!r}: not an engine (choose from {', '.join(ENGINES)})")
    dask = (getattr(a, "runner", None) or spec.runner.kind) == "dask" or bool(getattr(a, "dask_address", None))
    if want == "local" and dask:
        raise CLIError("the dask runner needs the Prefect engine: use --engine prefect (or auto)")
    if want == "auto":
        return "prefect" if dask or os.environ.get(runtime.API_URL_ENV, "").strip() else "local"
    return want


def run_flow(a, root: Path, what: str, flow_name: str, engine: str, **params):
    """Run a build or validation on its engine (:func:`engine_of`) in a :func:`runtime.session`:
    the local engine in this process, or the flow of :mod:`pipeline.flows` on a Prefect server
    (this command's temporary one unless ``PREFECT_API_URL`` names one); every failure is one line."""
    with runtime.session(root, verbose=getattr(a, "verbose", False)) as log, _one_line(root, log, what):
        if engine == "local":
            from . import local  # deferred: the stages (numpy, pandas, numba, matplotlib), after the checks

            with runtime.local_logging(local.LOGGER):
                return getattr(local, flow_name)(**params)
        with runtime.api_server():
            # deferred: flows imports Prefect, which must see the session's environment, while its server starts
            from . import flows

            runtime.prepare()
            return getattr(flows, flow_name)(**params)


@contextlib.contextmanager
def _one_line(root: Path, log: Path | None, what: str) -> Iterator[None]:
    try:
        yield
    except OSError as e:
        raise CLIError(str(os_error(e, root)) + runtime.log_hint(log)) from e
    except (CLIError, SpecError):
        raise
    except ValueError as e:
        raise CLIError((str(e).strip().splitlines() or [type(e).__name__])[0] + runtime.log_hint(log)) from e
    except Exception as e:  # SIGTERM / Ctrl-C are BaseExceptions: the session stops the children
        raise CLIError(runtime.describe(e, what, log)) from e


def override_pairs(overrides):
    for o in overrides:
        keys, value = parse_override(o)
        yield ".".join(keys), value


def check_writable(root: Path) -> None:
    ensure_writable(root, CLIError)


def cmd_spec(a) -> int:
    s = load_spec(a.spec, a.overrides)
    print(json.dumps({"source": s.source, "spec_hash": s.spec_hash(), "dataset_id": s.dataset_id(),
                      "spec": toml_floats(s.model_dump(mode="json"), s.model_dump())}, indent=2))
    return 0


def cmd_dashboard(a) -> int:
    import dashboards  # deferred: matplotlib and jinja2 (0.4 s) only for the command that draws pages

    root = data_root(a.data_dir)
    check_writable(root)
    index = dashboards.build(root, presets=[a.preset] if a.preset else None, force=a.force,
                             warn=lambda line: print(f"rplan: warning: left out of the dashboard: {line}", file=sys.stderr))
    print(dashboards.preset_page(root, a.preset) if a.preset else index)
    return 0


def cmd_serve(a) -> int:
    from . import deployments  # deferred: Prefect (~1 s to import) only for `rplan serve`

    return deployments.serve(data_dir=a.data_dir, schedules=not a.no_schedules)
