"""The Fig. 7 chart: the same start run by two plans, every decision labelled with its DBM."""

import numpy as np
import pandas as pd

from dashboards.charts_fig7 import fig7_chart, fig7_figure
from dashboards.episodes import TracedEpisode
from rplan.physics.bodies import TRACE_COLUMNS


def _episode(variant: str, success: bool, decisions: list[tuple[float, float, int, int, int]]) -> TracedEpisode:
    n = 12
    t = pd.DataFrame(0.0, index=range(n), columns=list(TRACE_COLUMNS))
    t["robot_x"], t["robot_y"] = np.linspace(-60, 100, n), np.linspace(-40, 60, n)
    t["box_x"], t["box_y"] = np.linspace(50, 100, n), 60.0
    t["decision"] = False
    for k, (x, y, b, s, g) in enumerate(decisions):
        t.loc[k, ["robot_x", "robot_y", "behaviour", "sbm", "dbm", "decision"]] = [x, y, b, s, g, True]
    t["decision"] = t["decision"].astype(bool)
    return TracedEpisode(f"{variant}:outside_map:7", variant, 7, "outside_map", "robot_outside", success,
                         "" if success else "no_progress", 9.5 if success else None, (100.0, 60.0),
                         (-200.0, -200.0, 300.0, 300.0), t, n)


def test_each_decision_is_labelled_with_its_dbm_and_repeats_are_counted():
    frozen = _episode("frozen", False, [(-60, -40, 1, 3, 4), (-60, -40, 1, 3, 4), (-60, -40, 2, 2, 1)])
    grown = _episode("grown", True, [(-60, -40, 0, 5, 2), (20, 10, 0, 1, 1)])
    c = fig7_chart("fig7", [("robot beyond the map", frozen, grown)], "what to look for")
    assert "3.4×2 2.1" in c.svg and "5.2" in c.svg and "1.1" in c.svg
    assert "failed: no_progress" in c.svg and "reached the goal, 9.5 s" in c.svg
    assert "robot beyond the map" in c.svg and c.caption == "what to look for"


def test_one_row_per_environment_two_plans_each():
    ep = _episode("x", True, [(0, 0, 0, 1, 1)])
    fig = fig7_figure([("a", ep, ep), ("b", ep, ep), ("c", ep, ep)])
    drawn = [ax for ax in fig.axes if ax.get_title()]
    assert len(drawn) == 6
    assert drawn[0].get_xlim() == drawn[1].get_xlim()  # the two plans of a start share their axes


def test_a_robot_deciding_in_place_gets_one_short_label():
    stuck = [(-60, -40, 1 + k % 2, 8 - 6 * (k % 2), 3 + 2 * (k % 2)) for k in range(10)]
    c = fig7_chart("fig7", [("stuck", _episode("frozen", False, stuck), _episode("grown", True, []))], "")
    assert "8.3 2.5 8.3 2.5 … (10 here)" in c.svg
