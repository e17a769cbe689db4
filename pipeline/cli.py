"""The ``rplan`` command line.

Every command fails with ONE line ``rplan: error: ...`` naming what is wrong
and a non-zero exit; specs are validated before anything is written.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import sys
from pathlib import Path

from rplan import artefact

from .paths import data_root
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
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise CLIError(f"{root}: cannot create data directory ({e.strerror})") from None
    if not os.access(root, os.W_OK):
        raise CLIError(f"{root}: data directory is not writable")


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


def cmd_serve(a) -> int:
    from . import deployments

    return deployments.serve(data_dir=a.data_dir, schedules=not a.no_schedules)


COMMANDS = {"build": cmd_build, "transitions": cmd_transitions, "spec": cmd_spec, "serve": cmd_serve}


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
