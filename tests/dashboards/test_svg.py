"""The plain-SVG charts: their helpers against what matplotlib drew before (ticks, symlog, the RdYlGn colours),
and the markup a browser reads (one svg per chart, well-formed, unique ids)."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import matplotlib
import numpy as np
import pandas as pd
import pytest
from matplotlib.scale import SymmetricalLogTransform

from dashboards.charts_episodes import episodes_chart
from dashboards.charts_validation import RDYLGN, rdylgn
from dashboards.episodes import TracedEpisode
from dashboards.svg import Frame, Plot, stacked_h, symlog, ticks


@pytest.mark.parametrize("lo,hi", [(0, 100), (-185, 185), (-3.2, 17.9), (0, 0.35), (140, 1260)])
def test_ticks_are_round_and_inside(lo, hi):
    t = ticks(lo, hi, 5)
    assert 2 <= len(t) <= 6 and all(lo - 1e-9 <= v <= hi + 1e-9 for v in t)
    steps = np.diff(t)
    assert np.allclose(steps, steps[0])
    mant = steps[0] / 10 ** math.floor(math.log10(steps[0]))
    assert any(math.isclose(mant, m) for m in (1, 2, 2.5, 5))


def test_symlog_is_matplotlibs():
    tr = SymmetricalLogTransform(10, 1, 1)
    for v in (0, 0.5, 1, 3, 10, 250, -40):
        assert symlog(v, 1) == pytest.approx(float(tr.transform(np.array([v]))[0]), rel=1e-9)


def test_rdylgn_is_matplotlibs_colormap():
    cmap = matplotlib.colormaps["RdYlGn"]
    assert len(RDYLGN) == 11
    for i in range(0, cmap.N, 5):  # the colormap's own levels: entry i is the colour at i / (N - 1)
        ours = np.array([int(rdylgn(i / (cmap.N - 1))[k:k + 2], 16) for k in (1, 3, 5)]) / 255
        assert np.abs(ours - np.array(cmap(i)[:3])).max() <= 1 / 255, i


def test_an_equal_frame_keeps_the_aspect_and_fits():
    f = Frame.equal(0, 200, 0, 100, 10, 20, 300, 300)
    assert f.width == pytest.approx(300) and f.height == pytest.approx(150)
    assert f.y(100) == pytest.approx(f.top) and f.y(0) == pytest.approx(f.top + f.height)
    assert f.x(0) == pytest.approx(10) and f.top == pytest.approx(20 + 75)


def _parse(svg: str) -> ET.Element:
    return ET.fromstring(svg)


def test_stacked_bars_have_one_rect_per_nonzero_part_and_a_legend():
    p = stacked_h(["a · x", "b · y"], [("one", "#111111", [1, 0]), ("two", "#222222", [2, 3])], "T", "count", "rows")
    root = _parse(p.markup())
    fills = [r.get("fill") for r in root.iter("{http://www.w3.org/2000/svg}rect")]
    assert fills.count("#111111") == 1 + 1 and fills.count("#222222") == 2 + 1  # bars + the legend's swatch
    texts = "".join(root.itertext())
    assert "a · x" in texts and "two" in texts and "count" in texts


def _episode(i: int, success: bool) -> TracedEpisode:
    n = 50
    t = pd.DataFrame({"robot_x": np.linspace(0, 100, n), "robot_y": np.linspace(0, 50, n), "heading_deg": 0.0,
                      "box_x": np.linspace(20, 110, n), "box_y": np.linspace(0, 40, n)})
    return TracedEpisode(f"k{i}", "reactive", i, "unseen", "", success, "" if success else "no_progress",
                         12.5 if success else None, (110.0, 40.0), (-40.0, -40.0, 160.0, 120.0), t, n)


def test_the_episode_grid_draws_every_episode_once_with_its_title():
    eps = [_episode(i, i % 2 == 0) for i in range(6)]
    c = episodes_chart("episodes-x", eps, "Six episodes", "caption")
    root = _parse(c.svg)
    ns = "{http://www.w3.org/2000/svg}"
    assert len(list(root.iter(ns + "clipPath"))) == 6 and len(list(root.iter(ns + "polyline"))) == 12
    ids = re.findall(r'\sid="([^"]+)"', c.svg)
    assert len(ids) == len(set(ids)) == 6 and all(i.startswith("episodes-x-") for i in ids)
    text = "".join(root.itertext())
    assert "unseen #3 · reactive" in text and "✗ no_progress" in text and "✓ 12.5 s" in text
    assert root.get("viewBox") and root.get("width") == "100%"


def test_a_plot_escapes_its_text():
    p = Plot(400, 300, "title <&>", "x", "y", (0, 10), (0, 5), [(0, "0"), (10, "10")], [(0, "0"), (5, "5")],
             [("#0072B2", "series")])
    p.bar_v(5, 0, 3, 1, "#0072B2")
    root = _parse(p.markup())
    assert "title <&>" in "".join(root.itertext())
