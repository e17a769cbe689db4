"""The static dashboard, rendered from small real artefacts and opened in a real headless Chromium.

Artefacts: the ``paper-sample`` transitions dataset built with the pipeline's
stage functions, its back-tracked plan and two validation runs simulated in
pymunk (:mod:`tests.fixtures.demo`). The browser is Debian's ``chromium``
(``apt-get install -y chromium``) driven by the playwright package; without
it the browser tests skip locally and FAIL under CI (``CI`` set).
Screenshots land in ``test-artifacts/``.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from datetime import datetime, timezone
from html import unescape
from pathlib import Path
from urllib.parse import urljoin, urlparse
from urllib.request import url2pathname

import pandas as pd
import pytest
from conftest import REPO, copy_data

from dashboards import build, data
from dashboards.common import short_id
from dashboards.datasets import dataset_info, load_transitions
from dashboards.screenshot import CHROMIUM_ARGS, find_chromium
from rplan import plan as planmod
from rplan.physics.rungs import RUNG_NAMES
from rplan.physics.decisions import PROVENANCES
from rplan.store import artefact, catalog, jsonio, set_files
from rplan.store.catalog import Catalog
from rplan.store.cspace_stats import CSPACE_SUMMARY
from rplan.store.formats import EXPORT_FORMATS
from tests.fixtures import demo

ARTIFACTS = REPO / "test-artifacts"
PRESET = "paper-sample"

EXPECTED_SECTIONS = ("plan", "transitions", "validation", "episodes")
EXPECTED_CHARTS = ("bm-tree", "table1", "behaviour-mix", "segments", "cost", "cspace", "astar-audit", "success",
                   "failures", "heatmap", "provenance", "history", "episodes-failures")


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
def ablation(artefacts, tmp_path_factory):
    """A copy of the data dir whose newest run is an ablation run (every rung on every episode)."""
    root = shutil.copytree(artefacts["root"], tmp_path_factory.mktemp("dash-ablation") / "data",
                           ignore=shutil.ignore_patterns("dashboard"))
    plan_dir = root / "plans" / artefacts["plan"].name
    run = demo.make_validation(root, plan_dir, planmod.load_plan(plan_dir), n_lattice=3, n_unseen=2, seed=7,
                               started=datetime(2026, 2, 1, tzinfo=timezone.utc), ablation_run=True)
    page = build(root, presets=[PRESET]).parent / f"{PRESET}.html"
    return {"root": root, "run": run, "page": page}


def rplan_cli(*args, data_dir: Path, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *args, "--data-dir", str(data_dir)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": "false"})


def latest_plan_id(data_dir: Path) -> str:
    """The plan id ``rplan plan show latest --preset tiny`` prints on its first line (``plan <id>  (<dir>)``)."""
    r = rplan_cli("plan", "show", "latest", "--preset", "tiny", data_dir=data_dir, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    first = r.stdout.splitlines()[0].split()
    assert first[0] == "plan", r.stdout[:300]
    return first[1]


def page_plan_id(page: Path) -> str:
    ids = re.findall(r'<section[^>]*id="plan"[^>]*data-plan-id="([0-9a-f]+)"', page.read_text())
    assert len(ids) == 1, ids
    return ids[0]


@pytest.fixture(scope="module")
def tiny(tiny_data, tmp_path_factory):
    """A copy of the session's ``rplan build --spec tiny`` (dataset, a plan set with its variants,
    validation, dashboard): these tests change manifests."""
    root = copy_data(tiny_data, tmp_path_factory.mktemp("tiny") / "data")
    (s,) = [json.loads(f.read_text()) for f in (root / "plans" / "sets").glob("*.json")]
    assert len(s["variants"]) > 1, s["variants"]  # the tiny preset has variants, or these tests prove nothing
    return {"root": root, "set": s, "page": root / "dashboard" / "tiny.html"}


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
    assert f'href="{PRESET}.html"' in index and "not run yet" not in index  # every stage has run
    assert '<span class="muted" data-missing="validation">not run yet</span>' in built["bare_index"].read_text()
    # presets are the ones the artefacts name (no preset list of the pipeline's)
    assert re.findall(r'<tr><td class="l"><a href="([^"]+)\.html">', index) == [PRESET]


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
    p = Page(browser, built["bare_index"])
    try:
        pg = p.page
        rows = pg.locator("table.index tbody tr")
        assert rows.count() == 1  # the one preset the artefacts name
        text = pg.inner_text("table.index")
        assert PRESET in text and "not run yet" in text  # no validation in the bare data dir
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


def test_a_run_without_start_positions_is_refused_not_guessed(artefacts, tmp_path):
    root = _copy_root(artefacts["root"], tmp_path / "data")
    run = data.data_dir_view(root).runs[-1].dir
    m = pd.read_parquet(run / "metrics.parquet").drop(columns=["robot_x"])
    m.to_parquet(run / "metrics.parquet")  # a metrics table in another format: named, not adapted to
    demo.republish(run)  # as published (not damage: a damaged run is left out, see below)
    page = (build(root, presets=[PRESET]).parent / f"{PRESET}.html").read_text()
    assert "metrics.parquet: unreadable" in page and "robot_x" in page
    assert 'data-chart="history"' in page  # history comes from the runs' summary.json, still there


def test_broken_artefacts_render_as_errors_not_crashes(artefacts, tmp_path):
    root = _copy_root(artefacts["root"], tmp_path / "data")
    run = data.data_dir_view(root).runs[-1].dir  # the latest run, the one the page shows
    (run / "metrics.parquet").write_bytes(b"PAR1 not really")
    (root / "plans" / "deadbeef").mkdir()
    (root / "plans" / "deadbeef" / "plan.json").write_text("{ truncated")
    index = build(root)
    page = (index.parent / f"{PRESET}.html").read_text()
    left_out = page[page.index('id="damaged"'):page.index('id="plan"')]
    assert str(run / "metrics.parquet") in left_out and "bytes" in left_out  # the latest run: off its manifest
    assert 'data-chart="history"' in page  # the older run still counts
    assert "deadbeef" in index.read_text()


def test_scatter_is_sampled_when_large(artefacts):
    cat = Catalog(artefacts["root"])
    (info,) = [dataset_info(e) for e in cat.datasets()]
    assert (info.dir / CSPACE_SUMMARY).is_file()  # the fixture's dataset carries its summary
    tv = load_transitions(cat, info, max_points=10)
    for c in tv.cspace.values():
        assert c["sampled"] and len(c["x"]) == 10 < c["n_distinct"]
    again = load_transitions(cat, info, max_points=10)
    assert all((again.cspace[k]["x"] == tv.cspace[k]["x"]).all() for k in tv.cspace)  # seeded


# --------------------------------------------------------------------------
# the page's plan is the plan `rplan plan show latest` shows
# --------------------------------------------------------------------------


def _write_set(root: Path, name: str, obj) -> str:
    """A plan-set file as a build writes it (sealed, named by the hash of its key); returns its id."""
    d = root / "plans" / "sets"
    d.mkdir(parents=True, exist_ok=True)
    if isinstance(obj, str):
        (d / f"{name}.json").write_text(obj)
        return name
    set_id = jsonio.content_hash({"name": name})
    artefact.write_sealed(d / f"{set_id}.json", {**obj, "set_id": set_id, "key": {"name": name}})
    return set_id


def test_latest_set_is_one_function_for_cli_and_dashboard(tmp_path):
    assert catalog.latest_set(tmp_path, "tiny") is None  # no plans/sets at all
    a = _write_set(tmp_path, "a", {"preset": "tiny", "created": "2026-01-01T00:00:02Z", "default": "pa"})
    _write_set(tmp_path, "b", {"preset": "tiny", "created": "2026-01-01T00:00:01Z", "default": "pb"})
    c = _write_set(tmp_path, "c", {"preset": "paper", "created": "2027-01-01T00:00:00Z", "default": "pc"})
    _write_set(tmp_path, "d", "{ truncated")
    e = _write_set(tmp_path, "e", {"preset": "tiny", "created": "2026-01-01T00:00:02Z", "default": "pe"})
    got = catalog.latest_set(tmp_path, "tiny")
    assert got["set_id"] == min(a, e)  # newest of the preset; a tie keeps the first file in name order
    assert catalog.latest_set(tmp_path, "paper")["set_id"] == c
    got = next(s for s in catalog.plan_sets(tmp_path) if s["set_id"] == a)
    assert set_files.default_plan_id(got) == "pa"
    assert set_files.variant_of({"variants": {"radius": "pa", "kmeans": "pk"}}, "pk") == "kmeans"


def test_page_shows_the_default_variant_even_when_variants_are_newer(tiny, tmp_path):
    root = _copy_root(tiny["root"], tmp_path / "data")
    default = latest_plan_id(root)
    variants = {n: pid for n, pid in tiny["set"]["variants"].items() if pid != default}
    assert default == tiny["set"]["variants"]["radius"] and variants
    for pid in variants.values():  # the variants written well after the default plan
        d = root / "plans" / pid
        artefact.write_sealed(d / artefact.MANIFEST, {**artefact.read_manifest(d), "created": "2099-01-01T00:00:00Z"})
    page = build(root, presets=["tiny"]).parent / "tiny.html"
    assert page_plan_id(page) == default
    html = page.read_text()
    block = html[html.index("Other variants of plan set"):]
    for name, pid in variants.items():  # each variant under its own name, in the variants table
        assert re.search(rf"<td[^>]*>{name}</td><td[^>]*>{short_id(pid)}</td>", block), name
    pv = data.preset_view(data.data_dir_view(root), "tiny", heavy=False)
    assert pv.plan.variant == "radius" and set(pv.variants) == set(variants)
    assert pv.run is not None and pv.plan.matches(pv.run.plan_id)  # the validation run beside it is its own


def test_a_build_without_variants_writes_the_page(tiny, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(tiny["root"] / "transitions", root / "transitions")  # reuse the dataset: only plans are new
    r = rplan_cli("build", "--spec", "tiny", "--set", "plan.variants=[]", data_dir=root)
    assert r.returncode == 0, r.stderr[-3000:]
    page = root / "dashboard" / "tiny.html"
    assert page.is_file()
    assert page_plan_id(page) == latest_plan_id(root)
    html = page.read_text()
    assert "Other variants of plan set" not in html and 'data-chart="variants"' in html


@pytest.mark.slow  # a browser (see the marker's description in pyproject.toml)
def test_page_plan_id_in_chromium_is_rplan_plan_show_latest(browser, tiny):
    expected = latest_plan_id(tiny["root"])
    p = Page(browser, tiny["page"])
    try:
        pg = p.page
        sec = pg.locator("section#plan")
        assert sec.count() == 1
        assert sec.get_attribute("data-plan-id") == expected
        assert pg.inner_text("#plan-id") == expected
        assert "radius (default variant)" in sec.locator(".cards").first.inner_text()
        shown = pg.eval_on_selector_all('[data-table="variants"] tbody tr',
                                        "rows => rows.map(r => r.cells[0].textContent.trim())")
        assert sorted(shown) == sorted(n for n in tiny["set"]["variants"] if n != "radius")
        assert not p.errors, p.errors
        assert not p.requests, p.requests
    finally:
        p.close()


# --------------------------------------------------------------------------
# the plan section links the exported documents (issue 13)
# --------------------------------------------------------------------------


def _export_cell(html: str, fmt: str) -> str:
    m = re.search(rf'<tr data-export="{fmt}">(.*?)</tr>', html, re.S)
    assert m, f"no export row for {fmt}"
    return m.group(1)


def _export_links(html: str, page: Path, fmt: str) -> list[Path]:
    """The files the page's links of ``fmt`` point at, resolved against the page as a browser does."""
    hrefs = re.findall(r'<a href="([^"]+)"', _export_cell(html, fmt))
    return [Path(url2pathname(urlparse(urljoin(page.as_uri(), unescape(h))).path)) for h in hrefs]


def test_plan_section_links_the_exported_documents(tiny, tmp_path):
    root = _copy_root(tiny["root"], tmp_path / "data")
    pid = latest_plan_id(root)
    r = rplan_cli("plan", "export", "--help", data_dir=root, timeout=300)
    assert "{" + ",".join(EXPORT_FORMATS) + "}" in r.stdout, r.stdout  # the formats the page knows are the CLI's
    r = rplan_cli("plan", "export", pid, "--format", "btcpp", data_dir=root, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    cat = Catalog(root)
    assert set(cat.exports(pid)) == {"btcpp"}  # the CLI's default location is the catalog's
    page = build(root, presets=["tiny"]).parent / "tiny.html"
    html = page.read_text()
    links = _export_links(html, page, "btcpp")
    assert links and links == cat.exports(pid)["btcpp"] and all(f.is_file() for f in links)
    assert any(f.name == "bt_plan.xml" for f in links)
    # not exported yet: the page gives the exact command, and running it as written writes what is then linked
    cell = _export_cell(html, "pytrees")
    assert 'data-missing="export"' in cell and "<a href" not in cell
    argv = shlex.split(unescape(re.search(r"<code data-export-command>([^<]+)</code>", cell).group(1)))
    assert argv[:4] == ["rplan", "plan", "export", pid] and argv[argv.index("--format") + 1] == "pytrees"
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", *argv[1:]], cwd=tmp_path, capture_output=True,
                       text=True, timeout=300, env={**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": "false"})
    assert r.returncode == 0, r.stderr[-2000:]
    elsewhere = tmp_path / "pages" / "nested"  # links are relative to wherever the page is written
    for page in (build(root, presets=["tiny"]).parent / "tiny.html",
                 build(root, out=elsewhere, presets=["tiny"]).parent / "tiny.html"):
        html = page.read_text()
        assert 'data-missing="export"' not in html
        for fmt in EXPORT_FORMATS:
            links = _export_links(html, page, fmt)
            assert links == cat.exports(pid)[fmt] and all(f.is_file() for f in links), (page, fmt, links)
        assert "bm_tree.py" in {f.name for f in _export_links(html, page, "pytrees")}


# --------------------------------------------------------------------------
# validation honesty: who made the decisions, the ablation ladder (issue 10)
# --------------------------------------------------------------------------


def _text(cell: str) -> str:
    return unescape(re.sub(r"<[^>]+>", "", cell)).strip()


def _table(html: str, name: str) -> tuple[list[str], list[list[str]]]:
    """Header and body cells (as text) of the page's ``data-table=name`` table."""
    m = re.search(rf'<div data-table="{name}">(.*?)</table>', html, re.S)
    assert m, f"no table {name}"
    head, body = m.group(1).split("<tbody>", 1)
    cols = [_text(c) for c in re.findall(r"<th[^>]*>(.*?)</th>", head, re.S)]
    rows = [[_text(c) for c in re.findall(r"<td[^>]*>(.*?)</td>", r, re.S)]
            for r in re.findall(r"<tr[^>]*>(.*?)</tr>", body, re.S)]
    return cols, rows


def test_validation_shows_who_made_the_decisions_and_the_ablation_ladder(ablation):
    html = ablation["page"].read_text()
    m = pd.read_parquet(ablation["run"] / "metrics.parquet")
    summary = json.loads((ablation["run"] / "summary.json").read_text())
    assert summary["ablation"] is True and set(m.variant) == set(RUNG_NAMES)
    assert 'data-chart="provenance"' in html and "not in this run" not in html
    # the provenance table is the run's per-episode counts, summed per (variant, suite)
    cols, rows = _table(html, "provenance")
    got = {(r[0], r[1]): dict(zip(cols, r)) for r in rows}
    groups = m.groupby(["variant", "suite"])
    assert set(got) == set(groups.groups)
    for key, g in groups:
        row = got[key]
        assert row["decisions"] == f"{int(g.decisions.sum()):,}", key
        for p in PROVENANCES:
            assert row["plan-made" if p == "plan" else p].endswith(f"({int(g[f'prov_{p}'].sum()):,})"), (key, p)
    # the ladder: every rung in ladder order, success / interval / plan-decision share from the same episodes
    cols, rows = _table(html, "ladder")
    assert list(dict.fromkeys(r[0] for r in rows)) == list(RUNG_NAMES)
    for r in rows:
        row = dict(zip(cols, r))
        g = m[(m.variant == row["rung"]) & (m.suite == row["suite"])]
        k, n = int(g.success.sum()), len(g)
        assert row["success"] == f"{100 * k / n:.1f}% ({k}/{n})", row
        lo, hi = summary["variants"][row["rung"]]["suites"][row["suite"]]["success_ci95"]
        assert row["95% interval"] == f"{100 * lo:.1f}% – {100 * hi:.1f}%", row
        assert row["plan-decision share"] == f"{100 * g.prov_plan.sum() / g.decisions.sum():.1f}%", row
    for name in RUNG_NAMES:  # what each rung changes is on the page
        assert f"<li><code>{name}</code>: " in html


def test_a_run_without_decision_provenance_says_not_in_this_run(artefacts, built, tmp_path):
    page = built["page"].read_text()  # a plain run: provenance shown, no ladder
    assert 'data-chart="provenance"' in page and 'data-missing="provenance"' not in page
    assert 'data-missing="ladder"' in page and 'data-table="ladder"' not in page
    root = _copy_root(artefacts["root"], tmp_path / "data")
    run = data.data_dir_view(root).runs[-1].dir
    s = json.loads((run / "summary.json").read_text())
    for v in s["variants"].values():  # as a run written before the provenance counts
        for d in [*v["suites"].values(), *v["subsets"].values()]:
            assert "provenance_counts" in d  # the fixture's run has them, or this proves nothing
            for k in ("decisions", "decisions_per_episode_median", "provenance_counts", "provenance_shares",
                      "plan_decision_share"):
                d.pop(k)
    s.pop("ablation"), s.pop("rungs")
    (run / "summary.json").write_text(json.dumps(s))
    demo.republish(run)
    html = (build(root, presets=[PRESET]).parent / f"{PRESET}.html").read_text()
    sec = html[html.index('id="validation"'):html.index('id="episodes"')]
    assert 'data-missing="provenance"' in sec and "Decision provenance: not in this run" in sec
    assert 'data-chart="provenance"' not in sec and 'data-table="provenance"' not in sec
    assert 'data-chart="success"' in sec  # the rest of the section is unchanged


@pytest.mark.slow  # a browser (see the marker's description in pyproject.toml)
def test_ablation_ladder_in_chromium(browser, ablation):
    p = Page(browser, ablation["page"])
    try:
        pg = p.page
        rungs = pg.eval_on_selector_all('[data-table="ladder"] tbody tr',
                                        "rows => rows.map(r => r.cells[0].textContent.trim())")
        assert list(dict.fromkeys(rungs)) == list(RUNG_NAMES)
        assert pg.locator('[data-table="ladder"]').is_visible()
        box = pg.locator("figure[data-chart=provenance] svg").bounding_box()
        assert box and box["width"] > 50 and box["height"] > 50
        ARTIFACTS.mkdir(exist_ok=True)
        pg.locator("section#validation").screenshot(path=str(ARTIFACTS / f"dashboard-{PRESET}-ablation.png"))
        assert not p.errors, p.errors
        assert not p.requests, p.requests
    finally:
        p.close()
