"""``rplan plan explain``, ``predict`` and ``export``: applying a plan, and where their output may go.

Output rules (checked before the plan is loaded or anything is written):

* no output lands inside the data dir's layout (:meth:`rplan.store.catalog.Catalog.owning_dir`:
  the artefacts, pages, records and logs), symlinks resolved first, with or without ``--force``;
  ``export`` without ``--out`` writes to its own place there, ``exports/<plan_id>/<format>/``;
* an existing output is replaced only with ``--force``, and only if this command wrote it before:
  a ``predict`` Parquet file carries ``rplan.command = plan predict`` in its schema metadata, an
  export's ``bt_plan.xml`` opens with the ``rplan BM tree`` comment (the default export place
  is replaced without ``--force``: nothing else writes there);
* ``predict --out`` is never its own ``--states`` file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from rplan import export
from rplan.export import btcpp, pytrees
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import BEHAVIOURS
from rplan.physics import integrity
from rplan.plan.filter_policy import FilterPolicy
from rplan.store import artefact
from rplan.store.catalog import Catalog

from .cli_common import CLIError, os_error
from .cli_plans import plan_dir
from .data_dir import data_root
from .outputs import refuse_inside_layout

#: Schema metadata of ``plan predict``'s Parquet output (what ``--force`` may replace).
PREDICT_MARK = {b"rplan.command": b"plan predict"}
#: How an exported ``bt_plan.xml`` opens (:func:`rplan.export.btcpp.btcpp_document`).
EXPORT_MARK = '<?xml version="1.0" encoding="UTF-8"?>\n<!-- rplan BM tree, plan_id '
EXPORT_FILES = (btcpp.XML_FILE, btcpp.SIDECAR_FILE, pytrees.MODULE_FILE, pytrees.TEXT_FILE)


def _ours_predict(f: Path) -> bool:
    try:
        meta = pq.read_schema(f).metadata or {}
    except Exception:  # noqa: BLE001 - not Parquet, so not ours
        return False
    return all(meta.get(k) == v for k, v in PREDICT_MARK.items())


def _predict_out(a) -> Path:
    """``plan predict --out``: a new file, or with --force one an earlier predict wrote; never the input."""
    o, f = Path(a.out), Path(a.states)
    if o.is_dir():
        raise CLIError(f"{o}: --out is a directory; give a file path, e.g. {o / 'decisions.parquet'}")
    if o.resolve() == f.resolve() or (o.exists() and f.exists() and os.path.samefile(o, f)):
        raise CLIError(f"{o}: --out is the --states file; refusing to overwrite the input (even with --force)")
    refuse_inside_layout(data_root(a.data_dir), o, "--out")
    if o.exists() and not o.is_file():
        raise CLIError(f"{o}: --out exists and is not a regular file")
    if o.exists() and not a.force:
        raise CLIError(f"{o}: already exists (pass --force to replace an earlier 'rplan plan predict' output)")
    if o.exists() and not _ours_predict(o):
        raise CLIError(f"{o}: not written by 'rplan plan predict'; --force replaces only its own output")
    return o


def _export_out(a, default: Path) -> Path:
    """``plan export --out``: a new or empty directory, or with --force one an earlier export wrote."""
    out = Path(a.out) if a.out else default
    if a.out and out.resolve() != default.resolve():
        refuse_inside_layout(data_root(a.data_dir), out, "--out")
    if out.exists() and not out.is_dir():
        raise CLIError(f"{out}: --out exists and is not a directory")
    present = [n for n in EXPORT_FILES if (out / n).exists()]
    if not present:
        return out
    xml = out / btcpp.XML_FILE
    try:
        ours = xml.is_file() and xml.read_text(errors="replace")[:len(EXPORT_MARK)] == EXPORT_MARK
    except OSError:
        ours = False
    if a.out and not a.force:
        raise CLIError(f"{out / present[0]}: already exists (pass --force to replace an earlier export)")
    if not ours:
        raise CLIError(f"{out / present[0]}: not written by 'rplan plan export'; refusing to replace it")
    return out


def cmd_explain(a) -> int:
    try:
        state = [float(x) for x in a.state.split(",")]
    except ValueError:
        raise CLIError(f"--state {a.state!r}: expected six numbers d_rb,a_rb,d_rg,a_rg,d_bg,a_bg") from None
    if len(state) != len(STATE_COLUMNS):
        raise CLIError(f"--state: expected {len(STATE_COLUMNS)} values, got {len(state)}")
    sel = FilterPolicy().fit(integrity.checked_plan(plan_dir(a))).select(state)
    print(json.dumps({k: (v.item() if hasattr(v, "item") else v) for k, v in sel.__dict__.items()}, indent=2,
                     default=str))
    return 0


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


def cmd_predict(a) -> int:
    dest = _predict_out(a)  # refuse a bad --out before any work
    p = integrity.checked_plan(plan_dir(a))
    df = _read_states(Path(a.states))
    sel = FilterPolicy().fit(p).select_many(df[list(STATE_COLUMNS)].to_numpy(float))
    out = df.copy()
    out["behaviour"] = [BEHAVIOURS[int(b)] for b in sel["behaviour"]]
    out["sbm"], out["dbm"], out["distance"] = sel["sbm"], sel["dbm"], sel["distance"]
    table = pa.Table.from_pandas(out, preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), **PREDICT_MARK})
    dest.parent.mkdir(parents=True, exist_ok=True)
    with artefact.atomic_file(dest) as tmp:
        pq.write_table(table, tmp)
    print(f"{len(out):,} states -> {dest}")
    return 0


def cmd_export(a) -> int:
    """``plan export``: the BT.CPP document (+ sidecar) or the py_trees module, into --out."""
    p = integrity.checked_plan(plan_dir(a))
    out = _export_out(a, Catalog(data_root(a.data_dir)).export_dir(p.plan_id, a.format))
    try:
        path = export.write(a.format, p, out)
    except OSError as e:
        raise os_error(e, out) from None
    for f in sorted(out.iterdir()):
        if f.name in EXPORT_FILES:
            print(f)
    print(f"plan {p.plan_id[:12]} -> {path}")
    return 0
