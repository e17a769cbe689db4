"""The paper-scale sample of initial configurations (the ``paper-sample`` preset).

:data:`PAPER_SAMPLE_SCENES` on the paper's map (:data:`PAPER_MAP`), scaled to
a world's lattice and run with every heading by :func:`paper_sample_configs`.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from rplan.lattice.configurations import COLUMNS, config_ids
from rplan.lattice.world import N_HEADINGS, World

# The paper-sample scenes on the paper's 7 x 5 map lattice:
# (robot_i, robot_j, box_i, box_j, goal_i, goal_j); each is run with all 8 headings.
PAPER_SAMPLE_SCENES: tuple[tuple[int, int, int, int, int, int], ...] = (
    (3, 2, 2, 2, 1, 4),
    (5, 0, 4, 4, 0, 0),
    (5, 4, 3, 4, 1, 0),
)
PAPER_MAP = (7, 5)


def paper_sample_configs(world: World | None = None) -> pd.DataFrame:
    """A paper-scale sample of initial configurations (the ``paper-sample`` preset).

    The paper collected its data "moving the robot, box and goal positions over
    the map and rotating the robot's initial heading in 45 degree steps" and
    got 8 SBMs with 50 DBMs (Table 1). This sample does the same with three
    scenes (:data:`PAPER_SAMPLE_SCENES`: robot, box and goal in different
    parts of the map) times all 8 headings = 24 configurations. The scenes
    were picked among the scenes whose optimal paths have at most 8 behaviour
    runs for every heading (so the plan has the paper's 8 SBMs), by a seeded
    search for DBM counts close to the paper's: back-tracking gives
    4, 6, 6, 8, 5, 10, 3, 8 DBMs (50 in all) against the paper's
    3, 7, 5, 8, 10, 10, 5, 2.

    On another map size the scene coordinates are scaled to its lattice
    (rounded; a scene whose robot or goal lands on its box is skipped).
    Returns the configurations with their ``config_id`` in
    :func:`rplan.lattice.configurations.enumerate_all` order.
    """

    world = world or World()
    nx, ny = world.nx_map, world.ny_map
    sx = (nx - 1) / (PAPER_MAP[0] - 1)
    sy = (ny - 1) / (PAPER_MAP[1] - 1)
    rows = []
    for ri, rj, bi, bj, gi, gj in PAPER_SAMPLE_SCENES:
        r = (int(round(ri * sx)), int(round(rj * sy)))
        b = (int(round(bi * sx)), int(round(bj * sy)))
        g = (int(round(gi * sx)), int(round(gj * sy)))
        if r == b or g == b:
            continue
        for k in range(N_HEADINGS):
            rows.append((*r, k, *b, *g))
    df = pd.DataFrame(rows, columns=list(COLUMNS)).drop_duplicates().astype(np.int16)
    df.insert(0, "config_id", config_ids(world, df))
    return df.sort_values("config_id").reset_index(drop=True)
