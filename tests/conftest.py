import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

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


@pytest.fixture(scope="session")
def tiny_build(tmp_path_factory) -> TinyBuild:
    """One ``rplan build --spec tiny`` per test session (dataset, plans and variants, validation,
    dashboard). Read it only; a test that changes artefacts works on :func:`copy_data`."""
    data = tmp_path_factory.mktemp("tiny-session") / "data"
    spec = REPO / "pipeline" / "specs" / "tiny.toml"
    r = rplan_cli("build", "--spec", str(spec), data=data)
    assert r.returncode == 0, r.stderr[-3000:]
    return TinyBuild(data, spec, r)


@pytest.fixture(scope="session")
def tiny_data(tiny_build) -> Path:
    return tiny_build.data


def copy_data(src: Path, dst: Path) -> Path:
    """A private copy of a data dir (modification times kept, so reuse checks see the same files)."""
    shutil.copytree(src, dst, symlinks=True)
    return dst
