"""An installed rplan (the wheel, not ``-e``) writes its artefacts under ``./data`` of the working
directory, as a checkout does: the data dir is never the package's parent (site-packages)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO

pytestmark = pytest.mark.slow


#: Unset for the installed command: nothing points it at a data dir or a server.
UNSET = ("RPLAN_DATA_DIR", "PREFECT_API_URL", "PYTHONPATH", "VIRTUAL_ENV")


def _run(*cmd, cwd: Path, timeout: float = 900) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in UNSET}
    r = subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)
    assert r.returncode == 0, (cmd, r.stdout[-2000:], r.stderr[-3000:])
    return r


def test_a_wheel_installed_in_a_scratch_venv_builds_tiny_under_the_working_directory(tmp_path):
    uv = shutil.which("uv") or next((str(p) for p in [REPO / ".tools" / "bin" / "uv"] if p.is_file()), None)
    if uv is None:  # make installs one into .tools/ where none is on PATH, so `make test` always runs this
        pytest.skip("uv is not installed (neither on PATH nor in .tools/bin)")
    src = tmp_path / "src"  # a clean copy of the sources: the wheel is built from tracked files only
    files = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, check=True).stdout
    for rel in filter(None, files.decode().split("\0")):
        if (REPO / rel).is_file():
            (src / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / rel, src / rel)
    _run(uv, "build", "--wheel", "--out-dir", tmp_path / "dist", src, cwd=tmp_path)
    (wheel,) = (tmp_path / "dist").glob("rplan-*.whl")
    venv = tmp_path / "venv"
    _run(uv, "venv", "-q", "--python", sys.executable, venv, cwd=tmp_path)
    _run(uv, "pip", "install", "-q", "--python", venv / "bin" / "python", wheel, cwd=tmp_path)
    work = tmp_path / "elsewhere"
    work.mkdir()
    _run(venv / "bin" / "rplan", "build", "--spec", "tiny", cwd=work)
    site = _run(venv / "bin" / "python", "-c", "import pipeline, pathlib; print(pathlib.Path(pipeline.__file__).parent.parent)",
                cwd=work).stdout.strip()
    assert list((work / "data" / "transitions").iterdir()), "the dataset is under ./data of the working directory"
    assert (work / "data" / "dashboard" / "tiny.html").is_file()
    assert not (Path(site) / "data").exists(), "nothing is written beside the installed package"
