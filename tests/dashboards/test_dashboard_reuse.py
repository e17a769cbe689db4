"""The dashboard is rebuilt only when an artefact changed (a warm ``rplan build`` keeps the pages), and it
tells by content: it reads verified artefacts only, so a same-size edit that keeps the mtime is seen too. A page
drawn again draws only the charts whose content digest changed."""

from __future__ import annotations

import json
import os

import numpy as np
import pandas as pd

import dashboards
from dashboards import chart_base, data
from dashboards.pages import BUILD_KEY, CHARTS, _unchanged

from conftest import copy_data


def _stamp(p):
    return p.stat().st_mtime_ns, p.read_bytes()


def _flip_keeping_mtime(p, at: int) -> None:
    st = p.stat()
    b = bytearray(p.read_bytes())
    b[at] ^= 0x01
    p.write_bytes(bytes(b))
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns))


def _fingerprint(root) -> str:
    view = data.data_dir_view(root)
    return view.catalog.fingerprint(view.entries)


def test_unchanged_artefacts_keep_the_pages_and_any_change_rebuilds(tiny_data, tmp_path):
    data_dir = copy_data(tiny_data, tmp_path / "data")
    out = tmp_path / "dash"
    index = dashboards.build(data_dir, out, presets=["tiny"])
    page = out / "tiny.html"
    assert (out / BUILD_KEY).is_file()
    before = _stamp(page), _stamp(index)
    assert dashboards.build(data_dir, out, presets=["tiny"]) == index
    assert (_stamp(page), _stamp(index)) == before, "nothing changed, yet the pages were rewritten"

    # a damaged artefact file (same size, same modification time, new bytes): rebuilt, the run left out
    fp = _fingerprint(data_dir)
    summary = next((data_dir / "validation").rglob("summary.json"))
    _flip_keeping_mtime(summary, 10)
    assert _fingerprint(data_dir) != fp
    warned: list[str] = []
    dashboards.build(data_dir, out, presets=["tiny"], warn=warned.append)
    assert page.stat().st_mtime_ns != before[0][0]
    assert len(warned) == 1 and str(summary) in warned[0] and "SHA-256" in warned[0], warned
    assert str(summary) in page.read_text()  # the page says what it left out

    # temporary names do not count; an export's bytes do
    fp = _fingerprint(data_dir)
    (data_dir / "plans" / ".tmp-x").write_text("x")
    assert _fingerprint(data_dir) == fp
    exported = data_dir / "exports" / "p" / "btcpp" / "bt_plan.xml"
    exported.parent.mkdir(parents=True)
    exported.write_text("<root/>")
    fp = _fingerprint(data_dir)
    _flip_keeping_mtime(exported, 1)
    assert _fingerprint(data_dir) != fp

    # an unreadable key does not count as unchanged, and force always rebuilds
    key = (out / BUILD_KEY).read_text()
    pages = [page, index]
    assert _unchanged(out, key, pages)
    (out / BUILD_KEY).write_text("garbage")
    assert not _unchanged(out, key, pages)
    (out / BUILD_KEY).write_text(key)
    assert not _unchanged(out, key, [*pages, out / "missing.html"])
    last = page.stat().st_mtime_ns
    dashboards.build(data_dir, out, presets=["tiny"], force=True)
    assert page.stat().st_mtime_ns != last


def test_a_redrawn_page_draws_only_the_charts_whose_content_changed(tiny_data, tmp_path, monkeypatch):
    data_dir = copy_data(tiny_data, tmp_path / "data")
    out = tmp_path / "dash"
    drawn: list[tuple[str, float]] = []
    monkeypatch.setattr(chart_base, "DRAWN", drawn)  # every chart drawn, not read kept
    dashboards.build(data_dir, out, presets=["tiny"])
    page = out / "tiny.html"
    first, kept = page.read_bytes(), out / CHARTS / "tiny"
    assert len(drawn) >= 5 and len(list(kept.glob("*.json"))) >= 5, drawn

    drawn.clear()
    (kept / "stray.json").write_text("{}")  # no page uses it: pruned
    one = sorted(kept.glob("*.json"))[0]
    one.unlink()
    dashboards.build(data_dir, out, presets=["tiny"], force=True)
    assert len(drawn) == 1, drawn  # only the chart that was not kept
    assert page.read_bytes() == first, "a kept chart must give the page it drew"
    assert not (kept / "stray.json").exists() and one.is_file()

    drawn.clear()
    one.write_text("not json")  # unreadable: drawn again, not trusted
    dashboards.build(data_dir, out, presets=["tiny"], force=True)
    assert len(drawn) == 1 and page.read_bytes() == first


def test_the_digest_reads_content_not_identity():
    def fn(*a, **k):
        return None

    a = pd.DataFrame({"x": [1.0, 2.0], "b": ["forward", "turn_left"]})
    b = pd.DataFrame({"x": [1.0, 2.0], "b": ["forward", "turn_left"]})
    key = chart_base.digest(fn, (a, {"n": np.arange(3)}), {})
    assert key == chart_base.digest(fn, (b, {"n": np.arange(3)}), {})
    b.loc[1, "x"] = 2.5
    assert chart_base.digest(fn, (b, {"n": np.arange(3)}), {}) != key
    assert chart_base.digest(fn, (a, {"n": np.arange(4)}), {}) != key
    assert chart_base.digest(fn, ({"p": 1, "q": 2},), {}) != chart_base.digest(fn, ({"q": 2, "p": 1},), {})
    assert chart_base.digest(fn, (a,), {"variant": "x"}) != chart_base.digest(fn, (a,), {"variant": "y"})
    assert chart_base.digest(fn, (lambda: 1,), {}) is None  # no content to read: drawn, never reused


def test_a_dataset_only_build_draws_no_page_and_stays_up_to_date(tmp_path):
    """plan.enabled = false: the dataset, no dashboard page (``rplan dashboard`` draws it); the rebuild exits early."""
    from conftest import rplan_cli

    data_dir = tmp_path / "data"
    argv = ("build", "--spec", "tiny", "--set", "plan.enabled=false", "--set", "validation.enabled=false")
    env = {"RPLAN_ENGINE": "local"}
    r = rplan_cli(*argv, data=data_dir, env=env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "dashboard" not in json.loads(r.stdout) and any((data_dir / "transitions").iterdir())
    assert not (data_dir / "dashboard" / "tiny.html").exists()
    again = rplan_cli(*argv, data=data_dir, env=env)
    assert again.returncode == 0 and "up to date" in again.stderr, again.stderr[-2000:]
    page = rplan_cli("dashboard", "--preset", "tiny", data=data_dir)
    assert page.returncode == 0 and (data_dir / "dashboard" / "tiny.html").is_file(), page.stderr[-2000:]
