import json
import os
import shutil
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from filelock import FileLock

os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")

from rplan import plan as PL  # noqa: E402
from rplan.lattice import configurations, search, transitions  # noqa: E402
from rplan.lattice.world import World  # noqa: E402


@pytest.fixture(scope="session")
def small_world() -> World:
    """A 3 x 2 map with one lattice step of margin (5 x 4 world points)."""
    return World(width_px=40, height_px=20, cell=20, margin=1)


@pytest.fixture(scope="session")
def small_configs(small_world) -> pd.DataFrame:
    return configurations.enumerate_all(small_world)


@pytest.fixture(scope="session")
def paper_world() -> World:
    return World()


@pytest.fixture(scope="module")
def small_plan():
    """The plan of a 40 x 40 px world (one cell of margin), every configuration searched (the physics tests')."""
    world = World(40, 40, 20, 1)
    paths = search.solve(world, configurations.enumerate_all(world))
    return PL.make_plan(pd.concat([transitions.transitions_table(p).to_pandas() for p in paths], ignore_index=True),
                        world)


def make_rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


REPO = Path(__file__).resolve().parent.parent


def rplan_cli(*args, data: Path | None = None, timeout: float = 600, env: dict | None = None,
              cwd: Path = REPO) -> subprocess.CompletedProcess:
    """``rplan ARGS [--data-dir DATA]`` as a user runs it: a new process, output captured."""
    extra = ["--data-dir", str(data)] if data is not None else []
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *args, *extra], cwd=cwd, capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, **(env or {})})


class TinyBuild:
    """What the session's one ``rplan build --spec tiny`` left: its data dir, spec file and process result."""

    def __init__(self, data: Path, spec: Path, result: subprocess.CompletedProcess) -> None:
        self.data, self.spec, self.result = data, spec, result


TINY_SPEC = REPO / "pipeline" / "specs" / "tiny.toml"


def session_root(tmp_path_factory) -> Path:
    """The directory every pytest-xdist worker of this session shares (the base temp dir without xdist)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def build_tiny(root: Path) -> subprocess.CompletedProcess:
    """The session's tiny build in ``root``: made by the first caller, under a file lock (any process,
    any thread), and read from ``root/result.json`` by the others."""
    root.mkdir(parents=True, exist_ok=True)
    done = root / "result.json"
    with FileLock(root.parent / f"{root.name}.lock"):
        if not done.exists():
            try:
                r = rplan_cli("build", "--spec", str(TINY_SPEC), data=root / "data")
            except subprocess.TimeoutExpired as e:  # recorded like a failure: no other worker tries again
                r = subprocess.CompletedProcess(e.cmd, -1, "", f"rplan build timed out after {e.timeout:g} s")
            done.write_text(json.dumps([r.args, r.returncode, r.stdout, r.stderr]))
    return subprocess.CompletedProcess(*json.loads(done.read_text()))


@pytest.fixture(scope="session")
def tiny_build(tmp_path_factory) -> TinyBuild:
    """One ``rplan build --spec tiny`` per test session (dataset, plans and variants, validation,
    dashboard), shared by the xdist workers (:func:`build_tiny`; on xdist it starts as soon as a worker
    has collected a test that needs it, :func:`pytest_collection_finish`). Read it only; a test that
    changes artefacts works on :func:`copy_data`."""
    root = session_root(tmp_path_factory) / "tiny-session"
    r = build_tiny(root)
    assert r.returncode == 0, r.stderr[-3000:]
    return TinyBuild(root / "data", TINY_SPEC, r)


@pytest.fixture(scope="session")
def tiny_data(request) -> Path:
    """The session's tiny build, or the one ``$RPLAN_TEST_TINY_DATA`` names (built by this commit: on a
    machine so loaded that the session's build misses its deadline). Tests change only copies of it."""
    given = os.environ.get("RPLAN_TEST_TINY_DATA")
    return Path(given) if given else request.getfixturevalue("tiny_build").data


def copy_data(src: Path, dst: Path) -> Path:
    """A private copy of a data dir (modification times kept, so reuse checks see the same files)."""
    shutil.copytree(src, dst, symlinks=True)
    return dst


#: The files that take longest on a worker, longest first (wall seconds of `bench/bench_tests.py`'s
#: fresh-clone run, 2026-12-21: 102, 102, 90, 58, 54, 44, 40, 32, 26, 26, 25, 23). pytest-xdist hands
#: files out in collection order, the first ones round robin, so the longest start first and share
#: the workers evenly; a file missing here only loses its place in the queue.
LONGEST_FILES = ("tests/pipeline/test_prefect_server.py", "tests/pipeline/test_runtime.py",
                 "tests/pipeline/test_build.py", "tests/pipeline/test_dask_runner.py", "tests/store/test_forged.py",
                 "tests/dashboards/test_dashboard.py", "tests/project/test_wheel.py", "tests/store/test_integrity.py",
                 "tests/pipeline/test_grow.py", "tests/pipeline/test_temp_server.py", "tests/export/test_export.py",
                 "tests/pipeline/test_faults.py")


def pytest_collection_modifyitems(config, items):
    """On a pytest-xdist worker (``make test``: ``--dist loadfile``, a file's tests on one worker, so
    each module fixture is built once) the :data:`LONGEST_FILES` come first, longest first, then the
    other files that hold tests marked slow, in their order, and the quick files fill the end, so
    that no worker is left waiting for one long file."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    slow = {item.path for item in items if item.get_closest_marker("slow")}
    rank = {REPO / f: i for i, f in enumerate(LONGEST_FILES)}
    items.sort(key=lambda item: rank.get(item.path, len(rank) + (item.path not in slow)))


def pytest_collection_finish(session):
    """On a pytest-xdist worker whose tests need the session's tiny build, start it now in a thread
    (the lock of :func:`build_tiny` lets one build run), so that it is done or under way when its
    first test asks, instead of a worker waiting idle for it then."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        return
    if any("tiny_build" in getattr(item, "fixturenames", ()) for item in session.items):
        root = session_root(session.config._tmp_path_factory) / "tiny-session"  # what the tmp_path_factory fixture returns
        threading.Thread(target=build_tiny, args=(root,), daemon=True).start()
