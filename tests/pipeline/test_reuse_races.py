"""Builds at once into one data dir: the second of two validating the same plans waits for the
first's run and reuses it, so one run holds the key, not two with identical metrics
(:meth:`rplan.store.catalog.Catalog.runs_lock`)."""

import json
import os
import shutil
import subprocess
import sys

import pytest
from conftest import REPO

from rplan.physics import integrity

pytestmark = pytest.mark.slow
TINY = REPO / "pipeline" / "specs" / "tiny.toml"


def test_concurrent_builds_publish_one_validation_run(tiny_data, tmp_path):
    data = shutil.copytree(tiny_data, tmp_path / "data", symlinks=True)
    shutil.rmtree(data / "validation")
    cmd = [sys.executable, "-m", "pipeline.cli", "build", "--spec", str(TINY), "--run-flow", "--data-dir", str(data)]
    env = {**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": "false"}
    procs = [subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
             for _ in range(3)]
    outs = [p.communicate(timeout=1800) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-2000:] for o in outs]
    runs = [d for d in (data / "validation").glob("*/*") if d.is_dir()]
    assert len(runs) == 1, runs
    assert integrity.problems(runs[0]) == []
    results = [json.loads(o[0][o[0].index("{"):]) for o in outs]
    assert {r["validation"] for r in results} == {str(runs[0])}
    reused = [o for o in outs if any("validation" in ln and "reused" in ln for ln in (o[0] + o[1]).splitlines())]
    assert len(reused) == 2, [o[1][-1500:] for o in outs]
