"""Benchmark: the dataset partitions' Parquet encoding, the writer's CPU and the bytes, before and now.

Run: .venv/bin/python bench/bench_parquet.py [--data-dir DIR] [--repeat 7]

Builds the paper dataset (``rplan build --spec paper`` with no plans, in a temporary data dir unless
``--data-dir`` names one that holds it), reads back every transitions and configurations partition
and writes each to memory with the encoding used before (zstd and a dictionary for every column,
statistics on every column) and with the one used now (:func:`rplan.store.dataset.write_options`),
the two in turn ``--repeat`` times: the medians of the writer's thread CPU, and the bytes. The rows
read back are the same whatever the encoding (the script checks one partition per table).
Section ``parquet`` of bench/results.json and bench/results.md.
"""

from __future__ import annotations

import argparse
import io
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pyarrow.parquet as pq

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _measure import machine  # noqa: E402
from _results import record  # noqa: E402

from rplan.store import dataset  # noqa: E402

REPO = HERE.parent
TABLES = ("transitions", "configurations")
#: The encoding of every partition before per-column options (the baseline of this comparison).
BEFORE = {"compression": "zstd", "use_dictionary": True, "write_statistics": True}


def dataset_dir(data: Path) -> Path:
    """The paper dataset under ``data``, built there first when it is not."""
    cmd = [sys.executable, "-m", "pipeline.cli", "build", "--spec", "paper", "--set", "plan.enabled=false",
           "--set", "validation.enabled=false", "--data-dir", str(data)]
    subprocess.run(cmd, cwd=REPO, check=True, capture_output=True)
    (found,) = [p.parent for p in (data / "transitions").glob("*/manifest.json")]
    return found


def encodings(name: str) -> dict[str, dict]:
    return {"before": BEFORE, "now": dataset.write_options(dataset.SCHEMAS[name])}


def write_all(tables: list, options: dict) -> tuple[float, int]:
    """Thread CPU seconds and bytes of writing every table to memory with ``options``."""
    t, size = time.thread_time(), 0
    for tab in tables:
        buf = io.BytesIO()
        pq.write_table(tab, buf, row_group_size=1 << 20, **options)
        size += buf.tell()
    return time.thread_time() - t, size


def same_rows(tab, options: dict) -> bool:
    buf = io.BytesIO()
    pq.write_table(tab, buf, row_group_size=1 << 20, **options)
    buf.seek(0)
    return pq.read_table(buf).equals(tab)


def measure(ds: Path, repeat: int) -> dict:
    out = {}
    for name in TABLES:
        tables = [dataset.conform(pq.read_table(f, partitioning=None), name) for f in dataset.partition_files(ds, name)]
        enc = encodings(name)
        assert all(same_rows(tables[0], o) for o in enc.values()), name
        runs: dict[str, list] = {k: [] for k in enc}
        for _ in range(repeat):
            for k, o in enc.items():
                runs[k].append(write_all(tables, o))
        out[name] = {"files": len(tables), "rows": sum(t.num_rows for t in tables),
                     **{k: {"cpu": [c for c, _ in r], "bytes": r[0][1]} for k, r in runs.items()}}
    return out


def rows_of(res: dict, ds: Path, repeat: int) -> list[tuple[str, str, str]]:
    rows = []
    for name, r in res.items():
        b, n = (statistics.median(r[k]["cpu"]) for k in ("before", "now"))
        ratios = sorted(x / y for x, y in zip(r["now"]["cpu"], r["before"]["cpu"]))
        rows += [(f"{name}: writer CPU, before / now", f"{b:.3f} s / {n:.3f} s = {n / b:.2f}x",
                  f"{r['files']} partitions, {r['rows']:,} rows; medians of {repeat}, in turn; "
                  f"pair by pair {ratios[0]:.2f}x-{ratios[-1]:.2f}x"),
                 (f"{name}: bytes, before / now", f"{r['before']['bytes'] / 1e6:.2f} MB / {r['now']['bytes'] / 1e6:.2f} MB "
                  f"= {r['now']['bytes'] / r['before']['bytes']:.3f}x", "the partitions written to memory")]
    on_disk = sum(f.stat().st_size for f in ds.rglob("*") if f.is_file())
    other = on_disk - sum(f.stat().st_size for t in TABLES for f in dataset.partition_files(ds, t))
    before = other + sum(r["before"]["bytes"] for r in res.values())
    rows.append(("dataset on disk, before / now", f"{before / 1e6:.2f} MB / {on_disk / 1e6:.2f} MB = {on_disk / before:.3f}x",
                 "every file of the paper dataset (the audit, cspace summary and manifest as they are); limit 1.3x"))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", default=None)
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args()
    m = machine()
    with tempfile.TemporaryDirectory() as tmp:
        ds = dataset_dir(Path(a.data_dir or tmp))
        res = measure(ds, a.repeat)
        rows = rows_of(res, ds, a.repeat)
    record("parquet", m, rows, res)
    for r in rows:
        print(" | ".join(r))


if __name__ == "__main__":
    main()
