"""``rplan plan list`` and ``rplan plan show``: reading plans (no scikit-learn, numba or Prefect).

``plan explain``, ``predict`` and ``export`` apply a plan: :mod:`pipeline.cli_apply`.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import pandas as pd

from rplan import plan as planmod
from rplan.physics import integrity
from rplan.plan.io import resolve_plan_dir
from rplan.store.catalog import COMPARISON, Catalog, latest_set

from .cli_common import CLIError
from .data_dir import data_root


def plan_dir(a) -> Path:
    """The directory of ``a.plan`` (an id, a prefix, a path, or ``latest`` of ``a.preset`` / ``a.variant``)."""
    root = data_root(a.data_dir)
    if a.plan != "latest":
        return resolve_plan_dir(root, a.plan)
    s = latest_set(root, a.preset)
    if s is None:
        raise CLIError(Catalog(root).no_set_message(a.preset))
    if a.variant not in s["variants"]:
        raise CLIError(f"preset {a.preset!r} has no variant {a.variant!r} (has {', '.join(s['variants'])})")
    return Catalog(root).plan_dir(s["variants"][a.variant])


def cmd_list(a) -> int:
    """Every sound plan, newest first; a plan the one check refuses (:func:`rplan.physics.integrity.check`:
    its id, its tree's sums, its manifest's counts recomputed from it) is one warning line instead."""
    cat = Catalog(data_root(a.data_dir))
    entries = cat.plans(integrity.check)
    rows = [(e.manifest.created or "", e.id, e.manifest.preset or "?", e.manifest.variant or "?",
             e.manifest.rows.get("dbms", 0)) for e in entries if e.manifest]
    for created, pid, preset, variant, n in sorted(rows, reverse=True):
        print(f"{pid[:16]}  {preset:<13} {variant:<14} {n:>7,} DBMs  {created}")
    for error in [e.error for e in entries if e.error] + cat.incomplete_errors(cat.plans_root):
        print(f"rplan: warning: left out: {error}", file=sys.stderr)
    return 0


def cmd_show(a) -> int:
    d = plan_dir(a)
    p = integrity.checked_plan(d)
    print(f"plan {p.plan_id}  ({d})")
    if a.tree:
        # deferred: py_trees (and the BT.CPP document it is built from) only for --tree
        from rplan.export import btcpp, pytrees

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
