"""The build end to end on a small spec: the local engine (no server), and the Prefect flows beside it."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import duckdb
import pandas as pd
import pyarrow.dataset as pads
import pytest
from conftest import REPO

from rplan.plan.io import load_plan
from rplan.store import artefact
from rplan.store.catalog import Catalog

TINY = (REPO / "pipeline" / "specs" / "tiny.toml").read_text()


def rplan(*args, data, timeout=300):
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *args, "--data-dir", str(data)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": "false"})


@pytest.fixture(scope="module")
def built(tiny_build):
    """The session's tiny build (tests/conftest.py): spec file, data dir, process result."""
    return tiny_build.spec, tiny_build.data, tiny_build.result


def _dataset(data: Path) -> Path:
    (ds,) = [p for p in (data / "transitions").iterdir() if not p.name.startswith(".")]
    return ds


def test_build_writes_a_complete_dataset(built):
    spec, data, r = built
    ds = _dataset(data)
    m = artefact.read_manifest(ds)
    assert m["rows"]["configurations"] == 12 * 8 * 11 * 11
    assert m["spec"]["name"] == "tiny" and m["code_version"]
    assert m["astar_audit"]["n"] == 20
    assert not list((data / "transitions").glob(".tmp-*"))
    # the output is clean: no tracebacks, no telemetry noise
    assert "Traceback" not in r.stderr and "telemetry" not in r.stderr.lower()


def test_readable_by_pandas_pyarrow_duckdb(built):
    _, data, _ = built
    ds = _dataset(data)
    m = artefact.read_manifest(ds)
    df = pd.read_parquet(ds / "transitions")
    assert len(df) == m["rows"]["transitions"]
    one = pads.dataset(ds / "transitions" / "goal_i=1" / "goal_j=1", format="parquet").to_table()
    assert 0 < one.num_rows < len(df)
    n = duckdb.sql(f"select count(*) from read_parquet('{ds}/transitions/**/*.parquet', hive_partitioning=true) "
                   "where goal_i = 1 and goal_j = 1").fetchall()[0][0]
    assert n == one.num_rows


def test_rerun_reuses_and_summary_prints(built):
    spec, data, _ = built
    ds = _dataset(data)
    before = {p: p.stat().st_mtime_ns for p in ds.rglob("*")}
    r = rplan("build", "--spec", str(spec), "--run-flow", data=data)  # the flow itself, not the up-to-date exit
    assert r.returncode == 0 and "reused" in (r.stdout + r.stderr) and "up to date" not in r.stderr
    assert before == {p: p.stat().st_mtime_ns for p in ds.rglob("*")}
    s = rplan("transitions", "summary", ds.name[:6], data=data)
    assert s.returncode == 0, s.stderr
    assert "behaviour mix" in s.stdout and "A* audit" in s.stdout


def test_same_spec_gives_identical_bytes_on_either_engine(built, tmp_path):
    """The session's build ran on the local engine (no server); this one runs the Prefect flows on a
    temporary server with the ``processes`` runner: the same dataset, plans and episodes, byte for byte."""
    spec, data, _ = built
    r = rplan("build", "--spec", str(spec), "--runner", "processes", "--engine", "prefect", data=tmp_path / "d2")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "Flow run '" in _log_text(tmp_path / "d2") and "Flow run '" not in _log_text(data)
    assert sorted(p.name for p in (data / "plans").iterdir()) == sorted(p.name for p in (tmp_path / "d2" / "plans").iterdir())
    a, b = _dataset(data), _dataset(tmp_path / "d2")
    assert a.name == b.name
    files = sorted(p.relative_to(a) for p in a.rglob("*.parquet"))
    assert files and files == sorted(p.relative_to(b) for p in b.rglob("*.parquet"))
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f
    # the session's build validated its few episodes in its own process (validation.inline_episodes),
    # this one on worker processes (--runner processes): the same episodes either way
    (ra,) = (data / "validation").glob("*/*/metrics.parquet")
    (rb,) = (tmp_path / "d2" / "validation").glob("*/*/metrics.parquet")
    assert ra.parent.parent.name == rb.parent.parent.name  # the same default plan
    for f in sorted(p.relative_to(ra.parent) for p in ra.parent.rglob("*.parquet")):
        assert (ra.parent / f).read_bytes() == (rb.parent / f).read_bytes(), f
    assert "(in this process)" in _log_text(data) and "(in this process)" not in _log_text(tmp_path / "d2")


def _log_text(data: Path) -> str:
    return "\n".join(p.read_text(errors="replace") for p in sorted((data / "logs").glob("*.log")))


def test_truncated_parquet_is_a_one_line_error(built, tmp_path):
    import shutil

    _, data, _ = built
    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    ds = _dataset(copy)
    victim = next((ds / "transitions").rglob("*.parquet"))
    victim.write_bytes(victim.read_bytes()[:100])
    r = rplan("transitions", "summary", ds.name, data=copy)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and str(victim) in r.stderr


def test_plan_commands(built, tmp_path):
    _, data, r = built
    out = json.loads(r.stdout[r.stdout.index("{"):])
    assert set(out["plans"]) == {"radius", "kmeans", "agglomerative", "dbscan"}
    s = rplan("plan", "show", "latest", "--preset", "tiny", data=data)
    assert s.returncode == 0, s.stderr
    assert "DBMs after consolidation" in s.stdout and "paper (Table 1)" in s.stdout and "kmeans" in s.stdout
    e = rplan("plan", "explain", "latest", "--preset", "tiny", "--state", "20,0,40,0,20,0", data=data)
    assert e.returncode == 0, e.stderr
    assert json.loads(e.stdout)["behaviour"] == "forward"
    states = tmp_path / "states.csv"
    states.write_text("d_rb,a_rb,d_rg,a_rg,d_bg,a_bg\n20,0,40,0,20,0\n20,90,40,90,20,0\n")
    p = rplan("plan", "predict", "latest", "--preset", "tiny", "--states", str(states), "--out",
              str(tmp_path / "o.parquet"), data=data)
    assert p.returncode == 0, p.stderr
    df = pd.read_parquet(tmp_path / "o.parquet")
    assert list(df.behaviour) [0] == "forward" and {"sbm", "dbm", "distance"} <= set(df.columns)
    bad = rplan("plan", "show", "ffffffffffff", data=data)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "unknown plan" in bad.stderr


def test_validation_run_and_user_configs(built, tmp_path):
    _, data, r = built
    out = json.loads(r.stdout[r.stdout.index("{"):])
    run = Path(out["validation"])
    m = pd.read_parquet(run / "metrics.parquet")
    assert {"variant", "config_index", "success", "time_s", "final_distance", "failure"} <= set(m.columns)
    summ = json.loads((run / "summary.json").read_text())
    assert {"radius", "context", "open_loop"} <= set(summ["variants"])
    lo, hi = summ["variants"]["radius"]["suites"]["lattice"]["success_ci95"]
    assert 0 <= lo <= hi <= 1
    cfg = tmp_path / "starts.csv"
    cfg.write_text("robot_x,robot_y,heading_deg,box_x,box_y,goal_x,goal_y\n0,0,0,20,0,40,0\n-30,50,90,20,20,40,20\n")
    v = rplan("validate", "--preset", "tiny", "--spec", "tiny", "--configs", str(cfg), "--out", str(tmp_path / "run"),
              data=data)
    assert v.returncode == 0, v.stderr[-2000:]
    mm = pd.read_parquet(tmp_path / "run" / "metrics.parquet")
    mine = mm[mm.variant == "radius"].sort_values("config_index")
    assert mine.config_index.tolist() == [0, 1] and mine.success.iloc[0]
    again = rplan("validate", "--preset", "tiny", "--configs", str(cfg), "--out", str(tmp_path / "run"), data=data)
    assert again.returncode == 2 and "never overwritten" in again.stderr
    cfg.write_text("robot_x,robot_y\n1,2\n")
    badcfg = rplan("validate", "--preset", "tiny", "--configs", str(cfg), data=data)
    assert badcfg.returncode == 2 and badcfg.stderr.count("\n") == 1 and str(cfg) in badcfg.stderr


def test_online_validation_grows_the_context_policy_without_crashing(built, tmp_path):
    """validation.online = true: every plan variant's agent adds its decisions' states to its own copy
    of the filters (the context policy, the default policy, used to raise TypeError)."""
    _, data, _ = built
    v = rplan("validate", "--preset", "tiny", "--set", "validation.online=true", "--suite", "unseen",
              "--out", str(tmp_path / "online"), data=data)
    assert v.returncode == 0, v.stderr[-2000:]
    m = pd.read_parquet(tmp_path / "online" / "metrics.parquet")
    assert {"radius", "context"} <= set(m.variant) and (m[m.variant == "context"].decisions > 0).all()
    assert json.loads((tmp_path / "online" / "summary.json").read_text())["spec"]["online"] is True


def test_a_world_of_another_cell_builds_and_validates_on_its_own_lattice(tmp_path):
    """world.cell_px = 24 (the tiny map scaled): the plan stores its cell (params.execution.cell_px) and the
    executor lays the plan's behaviours on that lattice, not on a physics parameter of its own."""
    data = tmp_path / "data"
    r = rplan("build", "--spec", "tiny", "--set", "world.cell_px=24", "--set", "world.width_px=72",
              "--set", "world.height_px=48", data=data, timeout=900)
    assert r.returncode == 0, r.stderr[-3000:]
    run = Path(json.loads(r.stdout[r.stdout.index("{"):])["validation"])
    summ = json.loads((run / "summary.json").read_text())
    plan = load_plan(Catalog(data).plan_dir(summ["plan_ids"]["radius"]))
    assert plan.params["execution"]["cell_px"] == 24.0
    assert summ["variants"]["radius"]["suites"]["lattice"]["success_rate"] >= 0.5
    frames = pd.concat([pd.read_parquet(f) for f in (run / "traces" / "radius").glob("*.parquet")])
    decided = frames[frames.decision.astype(bool)]
    c = decided.lattice_cell_px  # the perceived lattice: the plan's 24 px cell, within the frame's spacing bounds
    assert ((c - 24.0).abs() < 1e-6).any() and 0.8 * 24.0 <= c.median() <= 1.3 * 24.0


def test_long_stages_report_their_progress_in_the_log(built):
    """Search goals, plan variants and validation episodes each end with a done/total line in the run's log
    (a rich bar on a terminal, a Prefect progress artifact under a deployment)."""
    spec, data, _ = built
    text = _log_text(data)
    assert re.search(r"search \+ extract: (\d+)/\1 goals in", text), text[-2000:]
    m = re.search(r"plan variants \(consolidation \+ closed loop\): (\d+)/(\d+) variants in", text)
    assert m and m.group(1) == m.group(2) and int(m.group(1)) >= 2
    m = re.search(r"validation: (\d+)/(\d+) episodes in", text)
    assert m and m.group(1) == m.group(2) and int(m.group(1)) > 0
