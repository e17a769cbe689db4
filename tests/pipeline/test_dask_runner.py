"""build-plan on a 2-worker Dask LocalCluster gives the same artefact as the threads runner.

Both builds go through the CLI code (``pipeline.cli.main``) in ONE subprocess,
so they share one ephemeral Prefect server (its start is most of the cost).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from conftest import REPO

from rplan.store.artefact import SELF_DIGEST

SPEC = """
name = "tiny-dask"
[world]
width_px = 60
height_px = 40
cell_px = 20
margin = 1
[search]
astar_audit = 5
chunk_goals = 3
[extract]
path_steps = true
[plan]
variants = []  # the scikit-learn variants run on the plan stage's own pool, whatever the runner
closed_loop = { sample = 500, seed = 0 }
[validation]
lattice = 4
unseen = 4
outside_map = 2
robustness = 0
trace_sample = 2
chunk_episodes = 4
[runner]
kind = "threads"
workers = 2
"""
VOLATILE = {"created", "timings_s", SELF_DIGEST}  # wall-clock fields of the manifest (and its digest of them)


def _stable(m: dict) -> dict:
    m = {k: v for k, v in m.items() if k not in VOLATILE}
    m["astar_audit"] = {k: v for k, v in m["astar_audit"].items() if k != "seconds"}
    return m


def _dataset(root: Path) -> Path:
    (d,) = [p for p in (root / "transitions").iterdir() if not p.name.startswith(".")]
    return d


@pytest.mark.slow
def test_dask_equals_threads_byte_for_byte(tmp_path):
    spec = tmp_path / "tiny-dask.toml"
    spec.write_text(SPEC)
    a, b = tmp_path / "threads", tmp_path / "dask"
    script = textwrap.dedent(f"""
        import sys
        from pipeline.cli import main
        rc = main(["build", "--spec", {str(spec)!r}, "--data-dir", {str(a)!r}, "--runner", "threads"])
        rc = rc or main(["build", "--spec", {str(spec)!r}, "--data-dir", {str(b)!r}, "--runner", "dask"])
        sys.exit(rc)
    """)
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_")}
    env.update(PREFECT_HOME=str(tmp_path / "prefect-home"), PREFECT_SERVER_ANALYTICS_ENABLED="false")
    r = subprocess.run([sys.executable, "-c", script], cwd=REPO, env=env, capture_output=True, text=True, timeout=400)
    assert r.returncode == 0, (r.stdout + r.stderr)[-4000:]
    # the second build really ran its tasks on Dask workers
    assert "LocalCluster" in r.stderr, r.stderr[-3000:]

    da, db = _dataset(a), _dataset(b)
    assert da.name == db.name
    ma, mb = (_stable(json.loads((d / "manifest.json").read_text())) for d in (da, db))
    assert ma == mb
    files = sorted(p.relative_to(da) for p in da.rglob("*") if p.is_file() and p.name != "manifest.json")
    assert files == sorted(p.relative_to(db) for p in db.rglob("*") if p.is_file() and p.name != "manifest.json")
    parquet = [f for f in files if f.suffix == ".parquet"]
    assert len(parquet) == 3 * 12 + 2  # configurations, transitions, paths per goal + the A* audit + the cspace summary
    for f in parquet:
        assert (da / f).read_bytes() == (db / f).read_bytes(), f
    assert not list((b / "transitions").glob(".tmp-*"))
    # the plans and the physics validation are the same too
    plans_a = sorted(p.relative_to(a) for p in (a / "plans").glob("*/*.parquet"))
    assert plans_a and plans_a == sorted(p.relative_to(b) for p in (b / "plans").glob("*/*.parquet"))
    for f in plans_a:
        if f.name != "comparison.parquet":  # holds build times
            assert (a / f).read_bytes() == (b / f).read_bytes(), f
    (ra,) = (a / "validation").glob("*/*/metrics.parquet")
    (rb,) = (b / "validation").glob("*/*/metrics.parquet")
    assert ra.parent.parent.name == rb.parent.parent.name
    assert ra.read_bytes() == rb.read_bytes()
