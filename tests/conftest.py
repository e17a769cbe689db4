import os

import numpy as np
import pandas as pd
import pytest

os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")

from rplan import configurations, search  # noqa: E402
from rplan.world import World  # noqa: E402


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


def make_rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)
