"""The static dashboard, rendered from small real artefacts and opened in a real headless Chromium.

Artefacts: the ``paper-sample`` transitions dataset built with the pipeline's
stage functions, its back-tracked plan and two validation runs simulated in
pymunk (:mod:`dashboards.demo`). The browser is Debian's ``chromium``
(``apt-get install -y chromium``) driven by the playwright package; without
it the browser tests skip locally and FAIL under CI (``CI`` set).
Screenshots land in ``test-artifacts/``.
"""

from __future__ import annotations

import os
import re
import shutil
from pathlib import Path

import pytest

from dashboards import build, demo
from dashboards.screenshot import CHROMIUM_ARGS, find_chromium

REPO = Path(__file__).resolve().parent.parent
ARTIFACTS = REPO / "test-artifacts"
PRESET = "paper-sample"

EXPECTED_SECTIONS = ("plan", "transitions", "validation", "episodes")
EXPECTED_CHARTS = ("bm-tree", "table1", "behaviour-mix", "segments", "cost", "cspace", "astar-audit", "success",
                   "failures", "heatmap", "history", "episodes-failures")


@pytest.fixture(scope="module")
def artefacts(tmp_path_factory):
    """A data dir with a dataset, a plan and two validation runs (and one without runs)."""
    root = tmp_path_factory.mktemp("dash") / "data"
    made = demo.make_demo(root, preset=PRESET, runs=2, n_lattice=4, n_unseen=3)
    bare = tmp_path_factory.mktemp("dash-bare") / "data"
    (bare / "transitions").mkdir(parents=True)
    shutil.copytree(made["dataset"], bare / "transitions" / made["dataset"].name)
    shutil.copytree(made["plan"], bare / "plans" / made["plan"].name)
    return {"root": root, "bare": bare, **made}


@pytest.fixture(scope="module")
def built(artefacts):
    index = build(artefacts["root"])
    bare_index = build(artefacts["bare"], presets=[PRESET])
    return {"index": index, "page": index.parent / f"{PRESET}.html", "bare_page": bare_index.parent / f"{PRESET}.html",
            "bare_index": bare_index}


@pytest.fixture(scope="module")
def browser():
    exe = find_chromium()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:  # pragma: no cover
        sync_playwright = None
    if exe is None or sync_playwright is None:
        msg = ("headless Chromium not available: install Debian's chromium (apt-get install -y chromium) and the "
               "playwright package (pip install playwright; no 'playwright install' needed)")
        if os.environ.get("CI"):
            pytest.fail(msg)
        pytest.skip(msg)
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=exe, args=CHROMIUM_ARGS)
        yield b
        b.close()


class Page:
    """A page opened from disk, recording console errors and any non-file request."""

    def __init__(self, browser, path: Path, width: int = 1400):
        self.errors: list[str] = []
        self.requests: list[str] = []
        self.page = browser.new_page(viewport={"width": width, "height": 900})
        self.page.on("console", lambda m: self.errors.append(f"console.{m.type}: {m.text}") if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(f"pageerror: {e}"))
        self.page.on("request", lambda r: None if r.url.startswith(("file:", "data:", "about:")) else
                     self.requests.append(r.url))
        self.page.goto(path.resolve().as_uri())
        self.page.wait_for_load_state("load")

    def close(self):
        self.page.close()


# --------------------------------------------------------------------------
# without a browser
# --------------------------------------------------------------------------


def test_pages_are_written_under_the_data_dir_and_self_contained(artefacts, built):
    root = artefacts["root"]
    assert built["index"] == root / "dashboard" / "index.html"
    html = built["page"].read_text()
    assert "<script src" not in html and "<link" not in html and "@import" not in html
    # the only URLs are XML namespace names, which are never fetched
    urls = set(re.findall(r"""(?:src|href)=["'](https?:[^"']+)""", html))
    assert not {u for u in urls if "www.w3.org" not in u}, urls
    assert len(html.encode()) < 3_000_000
    for sec in EXPECTED_SECTIONS:
        assert f'data-section="{sec}"' in html
    # the index links the preset and says what has not run yet
    index = built["index"].read_text()
    assert f'href="{PRESET}.html"' in index and "not run yet" in index  # the paper preset has nothing yet


def test_pages_are_deterministic(artefacts, built, tmp_path):
    again = build(artefacts["root"], out=tmp_path / "again", presets=[PRESET])
    assert (again.parent / f"{PRESET}.html").read_bytes() == built["page"].read_bytes()


def test_an_empty_data_dir_renders_not_run_yet(tmp_path):
    index = build(tmp_path / "nothing")
    page = (index.parent / "paper.html").read_text()
    for key in ("plan", "transitions", "validation", "episodes"):
        assert f'data-missing="{key}"' in page
    assert page.count("not run yet") >= 4


# --------------------------------------------------------------------------
# in Chromium
# --------------------------------------------------------------------------


@pytest.mark.slow  # a browser (see the marker's description in pyproject.toml)
def test_preset_page_in_chromium(browser, built):
    p = Page(browser, built["page"])
    try:
        pg = p.page
        for sec in EXPECTED_SECTIONS:
            assert pg.locator(f"section#{sec}").count() == 1, sec
        names = pg.eval_on_selector_all("figure.chart", "els => els.map(e => e.dataset.chart)")
        for c in EXPECTED_CHARTS:
            assert c in names, f"chart {c} missing (have {names})"
        sizes = pg.eval_on_selector_all(
            "figure.chart", "els => els.map(e => { const s = e.querySelector('svg'); const r = s ? "
            "s.getBoundingClientRect() : {width: 0, height: 0}; return [e.dataset.chart, r.width, r.height, "
            "e.querySelector('figcaption') ? e.querySelector('figcaption').textContent.length : 0]; })")
        for name, w, h, cap in sizes:
            assert w > 50 and h > 50, f"chart {name} rendered {w} x {h}"
            assert cap > 20, f"chart {name} has no caption"
        assert pg.locator(".panel.missing").count() == 0
        # every chart has a title and labelled axes (matplotlib text in the SVG)
        assert pg.locator("figure[data-chart=success] svg text").count() > 5

        # the replay advances when played, and the scrubber moves it
        rp = pg.locator("#replay")
        assert rp.get_attribute("data-ready") == "1"
        before = pg.inner_text("#replay-tick")
        t_before = pg.inner_text("#replay-time")
        assert before.startswith("tick 1 /")
        pg.click("#replay-play")
        assert rp.get_attribute("data-state") == "playing"
        for _ in range(50):  # (the page's CSP forbids eval, so no wait_for_function: poll)
            if rp.get_attribute("data-tick") not in ("0", None):
                break
            pg.wait_for_timeout(100)
        pg.wait_for_timeout(300)
        assert pg.inner_text("#replay-tick") != before
        assert pg.inner_text("#replay-time") != t_before
        assert re.search(r"SBM \d+ · DBM \d+", pg.inner_text("#replay-dbm"))
        pg.click("#replay-play")  # pause
        assert rp.get_attribute("data-state") == "paused"
        paused = pg.inner_text("#replay-tick")
        pg.wait_for_timeout(300)
        assert pg.inner_text("#replay-tick") == paused
        pg.eval_on_selector("#replay-scrub", "s => { s.value = s.max; s.dispatchEvent(new Event('input')); }")
        n = pg.get_attribute("#replay-scrub", "max")
        assert pg.inner_text("#replay-tick").startswith(f"tick {int(n) + 1} /")
        # another episode can be chosen
        opts = pg.locator("#replay-select option").count()
        assert opts >= 2
        pg.select_option("#replay-select", "1")
        assert pg.inner_text("#replay-tick").startswith("tick 1 /")

        ARTIFACTS.mkdir(exist_ok=True)
        pg.screenshot(path=str(ARTIFACTS / f"dashboard-{PRESET}.png"), full_page=True)
        assert not p.errors, p.errors
        assert not p.requests, f"page tried the network: {p.requests}"
    finally:
        p.close()


@pytest.mark.slow  # a browser (see the marker's description in pyproject.toml)
def test_missing_validation_shows_not_run_yet_in_chromium(browser, built):
    p = Page(browser, built["bare_page"])
    try:
        pg = p.page
        panel = pg.locator('.panel.missing[data-missing="validation"]')
        assert panel.count() == 1 and panel.is_visible()
        assert "not run yet" in panel.inner_text().lower()
        assert pg.locator('.panel.missing[data-missing="episodes"]').count() == 1
        for name in ("bm-tree", "table1", "cspace"):  # what exists still renders
            box = pg.locator(f"figure[data-chart={name}] svg").bounding_box()
            assert box and box["width"] > 50 and box["height"] > 50
        ARTIFACTS.mkdir(exist_ok=True)
        pg.screenshot(path=str(ARTIFACTS / f"dashboard-{PRESET}-no-validation.png"), full_page=True)
        assert not p.errors, p.errors
        assert not p.requests, p.requests
    finally:
        p.close()


@pytest.mark.slow  # a browser (see the marker's description in pyproject.toml)
def test_index_in_chromium_links_every_preset(browser, built):
    p = Page(browser, built["index"])
    try:
        pg = p.page
        rows = pg.locator("table.index tbody tr")
        assert rows.count() >= 2  # paper-sample and the (unbuilt) paper preset
        text = pg.inner_text("table.index")
        assert PRESET in text and "paper" in text and "not run yet" in text
        pg.click(f'a[href="{PRESET}.html"]')
        pg.wait_for_load_state("load")
        assert pg.url.endswith(f"{PRESET}.html")
        assert pg.locator("section#plan").count() == 1
        assert not p.errors, p.errors
        assert not p.requests, p.requests
    finally:
        p.close()


# --------------------------------------------------------------------------
# the reader copes with format variants and broken artefacts
# --------------------------------------------------------------------------


def _copy_root(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("dashboard"))
    return dst


def test_reader_accepts_other_run_layouts(artefacts, tmp_path):
    import pandas as pd

    root = _copy_root(artefacts["root"], tmp_path / "data")
    for run in (root / "validation").glob("*/*"):
        m = pd.read_parquet(run / "metrics.parquet")
        m = m[m.variant == "radius"].drop(columns=["variant"])
        m.to_parquet(run / "metrics.parquet")
        (run / "suites.parquet").unlink()  # no start positions anywhere: no heat map
        parts = []
        for f in sorted((run / "traces").rglob("*.parquet")):
            if f.parent.name == "radius":
                parts.append(pd.read_parquet(f).assign(config_index=int(f.stem)))
        shutil.rmtree(run / "traces")
        pd.concat(parts).to_parquet(run / "traces.parquet")  # one table for all episodes
    page = (build(root, presets=[PRESET]).parent / f"{PRESET}.html").read_text()
    assert 'data-chart="success"' in page and 'data-chart="history"' in page
    assert 'data-chart="heatmap"' not in page and "no heat map" in page
    assert 'data-chart="episodes-failures"' in page and 'id="episode-data"' in page


def test_broken_artefacts_render_as_errors_not_crashes(artefacts, tmp_path):
    from dashboards import data

    root = _copy_root(artefacts["root"], tmp_path / "data")
    run = data.catalogue(root).runs[-1].dir  # the latest run, the one the page shows
    (run / "metrics.parquet").write_bytes(b"PAR1 not really")
    (root / "plans" / "deadbeef").mkdir()
    (root / "plans" / "deadbeef" / "plan.json").write_text("{ truncated")
    index = build(root)
    page = (index.parent / f"{PRESET}.html").read_text()
    assert "unreadable" in page  # the latest run's metrics
    assert 'data-chart="history"' in page  # the older run still counts
    assert "deadbeef" in index.read_text()


def test_scatter_is_sampled_when_large(artefacts):
    from dashboards import data

    (info,) = data.find_datasets(artefacts["root"])
    tv = data.load_transitions(info, max_points=10)
    for c in tv.cspace.values():
        assert c["sampled"] and len(c["x"]) == 10 < c["n_distinct"]
    again = data.load_transitions(info, max_points=10)
    assert all((again.cspace[k]["x"] == tv.cspace[k]["x"]).all() for k in tv.cspace)  # seeded
