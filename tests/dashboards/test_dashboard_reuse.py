"""The dashboard is rebuilt only when an artefact changed (a warm ``rplan build`` keeps the pages)."""

from __future__ import annotations

import os

import dashboards
from dashboards.pages import BUILD_KEY, _unchanged
from rplan.store.catalog import Catalog

from conftest import copy_data


def _stamp(p):
    return p.stat().st_mtime_ns, p.read_bytes()


def test_unchanged_artefacts_keep_the_pages_and_any_change_rebuilds(tiny_data, tmp_path):
    data = copy_data(tiny_data, tmp_path / "data")
    out = tmp_path / "dash"
    index = dashboards.build(data, out, presets=["tiny"])
    page = out / "tiny.html"
    assert (out / BUILD_KEY).is_file()
    before = _stamp(page), _stamp(index)
    assert dashboards.build(data, out, presets=["tiny"]) == index
    assert (_stamp(page), _stamp(index)) == before, "nothing changed, yet the pages were rewritten"

    # a damaged artefact file (same size, new bytes and time) changes the fingerprint: rebuilt
    cat = Catalog(data)
    fp = cat.fingerprint()
    summary = next((data / "validation").rglob("summary.json"))
    raw = summary.read_bytes()
    summary.write_bytes(raw[:-1] + (b" " if raw[-1:] != b" " else b"\n"))
    os.utime(summary, ns=(summary.stat().st_atime_ns, summary.stat().st_mtime_ns + 10**9))
    assert cat.fingerprint() != fp
    dashboards.build(data, out, presets=["tiny"])
    assert page.stat().st_mtime_ns != before[0][0]

    # so does a new file in any artefact tree; temporary names do not count
    fp = cat.fingerprint()
    (data / "plans" / ".tmp-x").write_text("x")
    assert cat.fingerprint() == fp
    (data / "plans" / "sets" / "extra.txt").write_text("x")
    assert cat.fingerprint() != fp

    # an unreadable key does not count as unchanged, and force always rebuilds
    key = (out / BUILD_KEY).read_text()
    pages = [page, index]
    assert _unchanged(out, key, pages)
    (out / BUILD_KEY).write_text("garbage")
    assert not _unchanged(out, key, pages)
    (out / BUILD_KEY).write_text(key)
    assert not _unchanged(out, key, [*pages, out / "missing.html"])
    last = page.stat().st_mtime_ns
    dashboards.build(data, out, presets=["tiny"], force=True)
    assert page.stat().st_mtime_ns != last
