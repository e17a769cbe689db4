"""The ``rplan`` commands that run a flow or a spec: ``build``, ``spec``, ``dashboard``, ``serve`` (and the flow
runner ``rplan validate`` shares, :mod:`pipeline.cli_validate`).

Each checks its inputs (the spec, the data dir) before Prefect starts or anything is written;
:mod:`pipeline.cli` imports this module only for these commands. It imports no stage module: the
build's temporary Prefect server starts as soon as the spec is valid, and the stages load beside it.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from . import runtime
from .cli_common import CLIError, os_error
from .data_dir import data_root, ensure_writable
from .spec import SpecError, load_spec, parse_override


def cmd_build(a) -> int:
    spec = load_spec(a.spec, a.overrides)  # validate before Prefect starts or anything is written
    root = data_root(a.data_dir)
    check_writable(root)
    overrides = dict(override_pairs(a.overrides))
    result = run_flow(a, root, "build", "build_plan", spec=spec.source, overrides=overrides, data_dir=str(root),
                       runner=a.runner, dask_address=a.dask_address)
    print(json.dumps(result, indent=2))
    return 0


def run_flow(a, root: Path, what: str, flow_name: str, **params):
    """Run a flow of :mod:`pipeline.flows` in a :func:`runtime.session`; every failure is one line."""
    with runtime.session(root, verbose=getattr(a, "verbose", False)) as log, runtime.api_server():
        try:  # Prefect is imported (and its logging configured) inside the session, while its server starts
            from . import flows  # deferred: flows imports Prefect, which must see the session's environment

            runtime.prepare()
            return getattr(flows, flow_name)(**params)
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
                      "spec": s.model_dump(mode="json")}, indent=2))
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
