"""The page's first screen (:mod:`dashboards.first_screen`): the plan in charge's success per suite, the
grown plan beside its parent and Fig. 7, on a copy of the session's tiny build grown by the grow stage
and validated frozen (parent and grown plan on the same held-out seed)."""

from __future__ import annotations

import re
from html import unescape

import pytest
from conftest import copy_data

from dashboards import build
from dashboards.charts_growth import SHOWN_SUITES, SHOWN_VARIANT
from pipeline import local
from rplan.store.catalog import Catalog

GROW = {"growth.episodes": 12, "growth.block": 4, "growth.batch": 4, "growth.workers": 1}
SEED = 1000


def _cells(page: str, attr: str) -> dict[str, str]:
    return {m.group(1): unescape(m.group(2)) for m in re.finditer(rf'<td data-{attr}="([a-z_]+)">([^<]*)</td>', page)}


def _latest_summary(cat: Catalog, plan_id: str):
    e = max(cat.runs(plan_id), key=lambda e: e.manifest.started or "")
    return e, cat.run_summary(e.path).variants[SHOWN_VARIANT]


@pytest.fixture(scope="module")
def grown_page(tiny_data, tmp_path_factory):
    data = copy_data(tiny_data, tmp_path_factory.mktemp("first") / "data")
    g = local.grow_plan("tiny", GROW, str(data))
    for pid in (g["parent_plan_id"], g["plan_id"]):
        local.validate_plan(plan=pid, preset="tiny", data_dir=str(data), overrides={"validation.seed": SEED})
    page = build(data, presets=["tiny"]).parent / "tiny.html"
    return {"root": data, "grown": g, "html": page.read_text()}


def test_the_first_screen_comes_before_the_bm_tree(grown_page):
    html = grown_page["html"]
    assert 0 < html.index('id="summary"') < html.index('id="plan"') < html.index('data-chart="bm-tree"')
    assert html.index('id="growth"') < html.index('id="plan"')


def test_in_charge_cards_are_the_latest_run_of_the_default_plan(grown_page):
    cat, html = Catalog(grown_page["root"]), grown_page["html"]
    default = cat.latest_set("tiny").default
    _, v = _latest_summary(cat, default)
    cards = dict(re.findall(r'data-suite="([a-z_]+)" data-rate="([^"]+)"', html))
    assert cards and set(cards) == set(v.suites)
    for suite, s in v.suites.items():
        assert cards[suite] == f"{100 * s.successes / s.n:.1f}%", suite
        assert f"{suite} · " in html and f"{s.successes} of {s.n}" in html


def test_the_grown_plan_sits_beside_its_parent_with_its_validation_numbers(grown_page):
    cat, g, html = Catalog(grown_page["root"]), grown_page["grown"], grown_page["html"]
    for attr, pid in (("grown", g["plan_id"]), ("parent", g["parent_plan_id"])):
        e, v = _latest_summary(cat, pid)
        assert e.manifest.seed == SEED
        cells = _cells(html, attr)
        for suite in SHOWN_SUITES:
            s = v.suites.get(suite)
            if s is None:
                assert cells[suite] == "–"
                continue
            lo, hi = s.success_ci95
            assert cells[suite] == (f"{100 * s.success_rate:.1f}% ({100 * lo:.1f}-{100 * hi:.1f}), "
                                    f"{s.successes} of {s.n}, seed {SEED}"), (attr, suite)
    assert 'data-chart="grown-vs-parent"' in html and 'data-chart="learning-curve"' in html


def test_fig7_is_drawn_from_both_runs_traces_or_says_why_not(grown_page):
    html = grown_page["html"]
    drawn, missing = 'data-chart="fig7"' in html, 'data-missing="fig7"' in html
    assert drawn != missing
    if drawn:  # the right-hand panels are the grown plan's
        assert f"grown {grown_page['grown']['plan_id'][:8]}" in html


def test_a_page_without_growth_still_shows_the_plan_in_charge(tiny_data, tmp_path):
    data = copy_data(tiny_data, tmp_path / "data")
    html = (build(data, presets=["tiny"]).parent / "tiny.html").read_text()
    assert 'data-missing="growth"' in html and 'data-table="growth"' not in html
    assert 'data-first="in-charge"' in html and html.index('id="summary"') < html.index('id="plan"')
