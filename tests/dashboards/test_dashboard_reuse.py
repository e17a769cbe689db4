"""The dashboard is rebuilt only when an artefact changed (a warm ``rplan build`` keeps the pages), and it
tells by content: it reads verified artefacts only, so a same-size edit that keeps the mtime is seen too."""

from __future__ import annotations

import os

import dashboards
from dashboards import data
from dashboards.pages import BUILD_KEY, _unchanged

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
