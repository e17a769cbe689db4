"""rplan.store.catalog on hand-made data dirs: layout, typed manifests, listing, resolution, latest set."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from rplan.store.artefact import SELF_DIGEST, write_sealed
from rplan.store.catalog import Catalog, latest_set, plan_sets
from rplan.store.jsonio import content_hash
from rplan.store.set_files import variant_of
from rplan.store.formats import EXPORT_FORMATS
from rplan.store.manifests import DatasetManifest, PlanSet, ValidationManifest, ValidationSummary, read_model

PID = "ab" * 32
#: content-addressed names: a dataset's id and a plan set's id are the hashes of their keys
D1_KEY = {"world": "d1"}
D1 = content_hash(D1_KEY)


def _write(path: Path, obj) -> Path:
    """A manifest or set file as rplan writes it (sealed); a string as it is."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_sealed(path, obj) if isinstance(obj, dict) else path.write_text(obj)
    return path


def _set(c: Catalog, name: str, **fields) -> str:
    """A plan set named by the hash of its key (``name``); returns its id."""
    key = {"name": name}
    set_id = content_hash(key)
    _write(c.set_file(set_id), {"set_id": set_id, "key": key, **fields})
    return set_id


@pytest.fixture
def root(tmp_path) -> Path:
    r = tmp_path / "data"
    _write(r / "transitions" / D1 / "manifest.json",
           {"kind": "transitions-dataset", "dataset_id": D1, "dataset_key": D1_KEY, "spec": {"name": "tiny"},
            "rows": {"transitions": 5},
            "summary": {"solved": 3, "behaviour_mix": {"forward": 0.5}, "cost": {"median": 40.0}},
            "files": {"x": {"bytes": 1, "sha256": "0"}}, "new_field": [1, 2]})
    _write(r / "transitions" / ".tmp-d2.abc.1.d" / "manifest.json", {"dataset_id": "d2"})  # staging: skipped
    (r / "transitions" / "d3").mkdir()  # no manifest: not complete
    for pid, variant in ((PID, "radius"), ("abcd" + "0" * 60, "kmeans"), ("ff" * 32, "dbscan")):
        _write(r / "plans" / pid / "manifest.json", {"kind": "plan", "plan_id": pid, "variant": variant,
                                                     "preset": "tiny", "rows": {"dbms": 7}})
    _set(Catalog(r), "s1", preset="tiny", default=PID, created="2026-01-01T00:00:00Z", variants={"radius": PID})
    _write(r / "validation" / PID / "20260101T000000Z-aa" / "manifest.json",
           {"kind": "validation-run", "run_id": "20260101T000000Z-aa", "plan_id": PID, "preset": "tiny",
            "traces": ["traces/radius/1.parquet"]})
    return r


def test_layout_paths(tmp_path):
    c = Catalog(tmp_path)
    assert c.dataset_dir("d") == tmp_path / "transitions" / "d"
    assert c.plan_dir("p") == tmp_path / "plans" / "p"
    assert c.set_file("s") == tmp_path / "plans" / "sets" / "s.json"
    assert c.run_dir("p", "r") == tmp_path / "validation" / "p" / "r"
    assert c.dashboard_dir == tmp_path / "dashboard"
    assert c.export_dir("p", "btcpp") == tmp_path / "exports" / "p" / "btcpp"


def test_exports_lists_each_formats_files_and_skips_staging(root):
    c = Catalog(root)
    assert c.exports(PID) == {}  # nothing exported
    for fmt in EXPORT_FORMATS:
        c.export_dir(PID, fmt).mkdir(parents=True)  # an empty directory is no export
    assert c.exports(PID) == {}
    d = c.export_dir(PID, "pytrees")
    for name in ("bt_plan.xml", "bm_tree.py", ".tmp-bm_tree.txt.1", ".hidden"):
        (d / name).write_text("x")
    (d / "__pycache__").mkdir()
    assert c.exports(PID) == {"pytrees": [d / "bm_tree.py", d / "bt_plan.xml"]}
    (c.exports_root / PID / "svg").mkdir()  # not a format of rplan plan export
    (c.exports_root / PID / "svg" / "x.svg").write_text("x")
    assert set(c.exports(PID)) == {"pytrees"}


def test_summary_models_the_provenance_and_ablation_keys():
    s = ValidationSummary.model_validate({
        "ablation": True, "rungs": [{"name": "default", "agent": "plan"}],
        "variants": {"default": {"suites": {"lattice": {
            "n": 2, "successes": 1, "decisions": 10, "provenance_counts": {"plan": 9, "reversal_guard": 1},
            "provenance_shares": {"plan": 0.9, "reversal_guard": 0.1}, "plan_decision_share": 0.9}}}}})
    su = s.variants["default"].suites["lattice"]
    assert s.ablation is True and s.rungs[0]["name"] == "default"
    assert su.provenance_counts == {"plan": 9, "reversal_guard": 1} and su.plan_decision_share == 0.9
    old = ValidationSummary.model_validate({"variants": {"radius": {"suites": {"lattice": {"n": 2}}}}})
    assert old.ablation is None and old.variants["radius"].suites["lattice"].provenance_counts is None


def test_listing_reads_typed_manifests_and_skips_staging(root):
    c = Catalog(root)
    (ds,) = c.datasets()
    assert ds.id == D1 and isinstance(ds.manifest, DatasetManifest)
    m = ds.manifest
    assert m.preset == "tiny" and m.summary.solved == 3 and m.summary.cost.median == 40.0
    assert m.new_field == [1, 2] and m.files["x"]["bytes"] == 1  # extra fields are kept, not refused
    assert sorted(e.manifest.variant for e in c.plans()) == ["dbscan", "kmeans", "radius"]
    (run,) = c.runs()
    assert isinstance(run.manifest, ValidationManifest) and run.id == f"{PID}/20260101T000000Z-aa"
    assert run.manifest.traces == ["traces/radius/1.parquet"]
    assert c.presets() == ["tiny"]
    assert c.incomplete() == [root / "transitions" / "d3"]  # a directory of the layout without a manifest


def test_an_unreadable_manifest_is_an_entry_with_a_one_line_error(root):
    _write(root / "plans" / "bad" / "manifest.json", {"kind": "plan"})  # no plan_id
    (bad,) = [e for e in Catalog(root).plans() if e.id == "bad"]
    assert bad.manifest is None and "plan_id" in bad.error and "\n" not in bad.error
    with pytest.raises(ValueError, match="not a valid DatasetManifest"):
        read_model(_write(root / "x.json", "{ truncated"), DatasetManifest)


def test_resolve_by_id_prefix_and_path(root):
    c = Catalog(root)
    assert c.resolve("plan", PID) == root / "plans" / PID
    assert c.resolve("plan", "ff") == root / "plans" / ("ff" * 32)
    assert c.resolve("plan", str(root / "plans" / PID)) == root / "plans" / PID
    assert c.resolve("dataset", D1[:3]) == root / "transitions" / D1  # d3 is incomplete, .tmp-d2 staging
    s1 = content_hash({"name": "s1"})
    assert c.resolve("set", s1[:4]) == root / "plans" / "sets" / f"{s1}.json"
    assert c.resolve("run", "20260101") == root / "validation" / PID / "20260101T000000Z-aa"
    assert c.run("2026").plan_id == PID
    with pytest.raises(ValueError, match=r"plan prefix 'ab' is ambiguous \(2 match"):
        c.resolve("plan", "ab")
    with pytest.raises(ValueError, match="unknown plan 'zz'"):
        c.resolve("plan", "zz")
    with pytest.raises(ValueError, match="unknown artefact kind"):
        c.resolve("model", "x")


def test_latest_set_newest_created_first_file_on_a_tie(root):
    c = Catalog(root)
    s1 = content_hash({"name": "s1"})  # the fixture's, created 2026-01-01T00:00:00Z
    s0 = _set(c, "s0", preset="tiny", default="p0", created="2026-01-01T00:00:00Z")  # a tie with s1
    s2 = _set(c, "s2", preset="tiny", default="p2", created="2025-12-31T00:00:00Z")
    _write(c.set_file("s3"), "{ truncated")
    s4 = _set(c, "s4", preset="paper", default="p4", created="2027-01-01T00:00:00Z")
    first = min(s0, s1)  # on a tie the first file in name order wins
    assert c.latest_set("tiny").set_id == first
    assert isinstance(c.latest_set("paper"), PlanSet) and c.latest_set("nothing") is None
    got = latest_set(root, "tiny")  # the file's dict, nothing added
    assert got == json.loads(c.set_file(first).read_text()) and SELF_DIGEST in got
    assert [s["set_id"] for s in plan_sets(root)] == sorted([s0, s1, s2, s4])
    assert "s3" in next(e.error for e in c.sets() if e.id == "s3")
    assert variant_of({"variants": {"radius": "a", "kmeans": "b"}}, "b") == "kmeans"
