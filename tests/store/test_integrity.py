"""Artefact integrity: checksums in every manifest, checked on every reuse, ``rplan verify``.

The ``tiny`` preset is built once for the session; each damage case works on a
copy of its data dir. Readers (``transitions summary``, ``plan show``,
``verify``) never start Prefect; the two ``build`` cases do (a temporary
server, as in test_build).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from conftest import REPO

from pipeline import plan_steps
from pipeline.cli import main
from rplan import plan as planmod
from rplan.store import artefact, staging

TINY = REPO / "pipeline" / "specs" / "tiny.toml"
ENV = {**os.environ, "PREFECT_SERVER_ANALYTICS_ENABLED": "false"}


def rplan(*args, data: Path, timeout: int = 600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *map(str, args), "--data-dir", str(data)], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout, env=ENV)


def one_error_line(r: subprocess.CompletedProcess) -> str:
    """The single ``rplan: error:`` line of a failed reader command (and nothing else on stderr)."""
    assert r.returncode == 2, (r.returncode, r.stdout[-1000:], r.stderr[-2000:])
    lines = r.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("rplan: error: "), r.stderr[-2000:]
    return lines[0]


@pytest.fixture(scope="session")
def built(tiny_data) -> Path:
    return tiny_data  # the session's tiny build; tests damage only their own copy


@pytest.fixture
def copy(built, tmp_path) -> Path:
    d = tmp_path / "data"
    shutil.copytree(built, d)
    return d


def dataset_dir(data: Path) -> Path:
    (ds,) = [p for p in (data / "transitions").iterdir() if not p.name.startswith(".")]
    return ds


def default_plan_dir(data: Path) -> Path:
    (f,) = (data / "plans" / "sets").glob("*.json")
    return data / "plans" / json.loads(f.read_text())["default"]


def flip_byte(p: Path, at: int) -> None:
    b = bytearray(p.read_bytes())
    b[at] ^= 0x5A
    p.write_bytes(bytes(b))


# --- the manifests ---------------------------------------------------------
def test_every_manifest_lists_every_file_with_size_and_sha256(built):
    arts = [dataset_dir(built), *[d for d in (built / "plans").iterdir() if d.name != "sets"],
            *(built / "validation").glob("*/*")]
    assert len(arts) >= 6  # a dataset, 4 plan variants, a validation run
    for d in arts:
        files = artefact.read_manifest(d)["files"]
        on_disk = sorted(p.relative_to(d).as_posix() for p in d.rglob("*") if p.is_file() and p.name != "manifest.json")
        assert list(files) == on_disk, d
        for rel, rec in files.items():
            raw = (d / rel).read_bytes()
            assert rec["bytes"] == len(raw) and rec["sha256"] == hashlib.sha256(raw).hexdigest(), d / rel
    m = artefact.read_manifest(dataset_dir(built))
    by_table: dict[str, int] = {}
    for rel, rec in m["files"].items():
        if "rows" in rec:
            assert pq.ParquetFile(dataset_dir(built) / rel).metadata.num_rows == rec["rows"]
            by_table[rel.split("/")[0]] = by_table.get(rel.split("/")[0], 0) + rec["rows"]
    assert by_table == m["rows"]


def test_clean_data_dir_verifies_ok(built):
    r = rplan("verify", data=built)
    assert r.returncode == 0, r.stdout + r.stderr
    lines = r.stdout.splitlines()
    assert all(ln.endswith(": ok") for ln in lines), r.stdout
    kinds = {ln.split("/")[0] for ln in lines}
    assert kinds == {"transitions", "plans", "validation"} and any(ln.startswith("plans/sets/") for ln in lines)
    ds = dataset_dir(built)
    r = rplan("verify", ds.name[:6], ds, data=built)
    assert r.returncode == 0 and r.stdout.splitlines() == [f"transitions/{ds.name}: ok"] * 2, r.stdout + r.stderr


# --- damaged datasets ------------------------------------------------------
def test_same_size_byte_flip_in_a_partition(copy):
    ds = dataset_dir(copy)
    victim = sorted((ds / "transitions").rglob("*.parquet"))[1]
    rows = pq.ParquetFile(victim).metadata.num_rows
    flip_byte(victim, 200)  # inside the first data page: same size, footer intact
    assert pq.ParquetFile(victim).metadata.num_rows == rows  # a row-count check alone would pass
    line = one_error_line(rplan("transitions", "summary", ds.name, data=copy))
    assert str(victim) in line and "SHA-256" in line
    r = rplan("verify", data=copy)
    assert r.returncode == 1, r.stdout + r.stderr
    bad = [ln for ln in r.stdout.splitlines() if ": BAD: " in ln]
    assert bad == [ln for ln in r.stdout.splitlines() if ln.startswith(f"transitions/{ds.name}:")]
    assert len(bad) == 1 and str(victim) in bad[0]


def test_build_over_a_damaged_dataset_fails_naming_the_file(copy):
    ds = dataset_dir(copy)
    victim = min((ds / "configurations").rglob("*.parquet"))
    flip_byte(victim, victim.stat().st_size // 2)
    damaged, mtime = victim.read_bytes(), victim.stat().st_mtime_ns
    r = rplan("build", "--spec", TINY, data=copy)
    assert r.returncode == 2, r.stderr[-3000:]
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("rplan: error:")]
    assert len(errors) == 1 and str(victim) in errors[0] and "rplan verify" in errors[0], r.stderr[-3000:]
    assert "reused" not in r.stdout + r.stderr
    # never rebuilt over, nothing left half-written
    assert victim.read_bytes() == damaged and victim.stat().st_mtime_ns == mtime
    assert not list((copy / "transitions").glob(".tmp-*"))


def test_extra_partition_copied_in(copy):
    ds = dataset_dir(copy)
    src = min((ds / "transitions").glob("goal_i=*/goal_j=*"))
    extra = src.parent / "goal_j=99"
    shutil.copytree(src, extra)
    line = one_error_line(rplan("transitions", "summary", ds.name, data=copy))
    assert str(extra / "part-0.parquet") in line and "not listed" in line
    r = rplan("verify", ds.name, data=copy)
    assert r.returncode == 1 and str(extra / "part-0.parquet") in r.stdout, r.stdout + r.stderr


def test_deleted_partition_and_damaged_manifest(copy):
    ds = dataset_dir(copy)
    gone = max((ds / "configurations").rglob("*.parquet"))
    gone.unlink()
    assert str(gone) in one_error_line(rplan("transitions", "summary", ds.name, data=copy))
    (ds / "manifest.json").write_text("{\"kind\": ")
    line = one_error_line(rplan("transitions", "summary", ds.name, data=copy))
    assert str(ds / "manifest.json") in line


# --- damaged plans ----------------------------------------------------------
def test_truncated_plan_json_is_one_line(copy, tmp_path):
    p = default_plan_dir(copy)
    victim = p / planmod.PLAN_FILE
    victim.write_bytes(victim.read_bytes()[:300])
    line = one_error_line(rplan("plan", "show", p.name[:10], data=copy))
    assert str(victim) in line and "bytes" in line
    bare = tmp_path / "bare"  # a save_plan directory without a manifest: the JSON error itself
    bare.mkdir()
    shutil.copy(victim, bare / planmod.PLAN_FILE)
    line = one_error_line(rplan("plan", "show", bare, data=copy))
    assert str(bare / planmod.PLAN_FILE) in line and "not valid JSON" in line


def test_build_over_a_damaged_plan_fails_naming_the_file(copy):
    victim = default_plan_dir(copy) / planmod.PLAN_FILE
    text = victim.read_text()
    victim.write_text(text.replace('"sbm": 1', '"sbm": 7', 1))  # same size, different content
    assert len(victim.read_text()) == len(text) and victim.read_text() != text
    r = rplan("build", "--spec", TINY, data=copy)
    assert r.returncode == 2, r.stderr[-3000:]
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("rplan: error:")]
    assert len(errors) == 1 and str(victim) in errors[0], r.stderr[-3000:]
    assert "reused (set" not in r.stdout + r.stderr and victim.read_text() != text


def _deep_plan_json(depth: int) -> str:
    return "[" * depth + "]" * depth


def test_deeply_nested_plan_json_is_one_line(copy, tmp_path):
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / planmod.PLAN_FILE).write_text(_deep_plan_json(200_000))
    with pytest.raises(ValueError, match="nested too deeply") as e:
        planmod.load_plan(bare)
    assert str(bare / planmod.PLAN_FILE) in str(e.value) and "\n" not in str(e.value)
    # inside a published plan whose manifest was made to agree: past the checksums, still one line
    p = default_plan_dir(copy)
    victim = p / planmod.PLAN_FILE
    victim.write_text(_deep_plan_json(200_000))
    m = artefact.read_manifest(p)
    m["files"][planmod.PLAN_FILE].update(bytes=victim.stat().st_size, sha256=artefact.file_sha256(victim))
    artefact.write_sealed(p / "manifest.json", m)
    r = rplan("plan", "show", p, data=copy)
    line = one_error_line(r)
    assert str(victim) in line and "nested too deeply" in line and "RecursionError" not in r.stderr


def test_nesting_below_the_json_limit_is_one_line(built, tmp_path):
    """Deep enough to pass json.loads but not the schema / hashing code."""
    doc = json.loads((default_plan_dir(built) / planmod.PLAN_FILE).read_text())
    deep: dict = {}
    for _ in range(600):
        deep = {"a": deep}
    doc["params"]["deep"] = deep
    (tmp_path / planmod.PLAN_FILE).write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="nested too deeply"):
        planmod.load_plan(tmp_path)


# --- rplan verify over several damages, and its ids ------------------------
def test_verify_reports_each_damaged_artefact(copy):
    p = default_plan_dir(copy)
    (run,) = (copy / "validation").glob("*/*")
    flip_byte(p / planmod.PLAN_FILE, 100)
    (run / "summary.json").unlink()
    (setf,) = (copy / "plans" / "sets").glob("*.json")
    setf.write_text("{")
    r = rplan("verify", data=copy)
    assert r.returncode == 1
    bad = sorted(ln.split(": BAD: ")[0] for ln in r.stdout.splitlines() if ": BAD: " in ln)
    assert bad == sorted([f"plans/{p.name}", str(run.relative_to(copy)), str(setf.relative_to(copy))]), r.stdout
    assert str(run / "summary.json") in r.stdout and str(p / planmod.PLAN_FILE) in r.stdout
    r = rplan("verify", dataset_dir(copy).name, data=copy)  # the sound ones still verify alone
    assert r.returncode == 0, r.stdout


def test_verify_unknown_or_ambiguous_id_exits_2(copy):
    assert "0000dead" in one_error_line(rplan("verify", "0000dead", data=copy))
    p = default_plan_dir(copy)
    shutil.copytree(p, p.parent / (p.name[:12] + "f" * 20))
    line = one_error_line(rplan("verify", p.name[:12], data=copy))
    assert "ambiguous" in line


# --- the library, on small synthetic artefacts -----------------------------
@pytest.fixture
def small(tmp_path) -> Path:
    final = tmp_path / "arts" / "0123456789abcdef"
    tmp = staging.staging_dir(final)
    (tmp / "a.bin").write_bytes(b"alpha" * 100)
    (tmp / "sub").mkdir()
    (tmp / "sub" / "b.parquet").write_bytes(b"beta" * 100)
    return artefact.publish(tmp, final, {"kind": "test", "files": {"sub/b.parquet": {"rows": 3}}})


def test_publish_records_and_verify_detects(small):
    m = artefact.read_manifest(small)
    assert list(m["files"]) == ["a.bin", "sub/b.parquet"] and m["files"]["sub/b.parquet"]["rows"] == 3
    assert artefact.verify(small) == [] and artefact.check(small)["kind"] == "test"
    flip_byte(small / "a.bin", 7)
    (small / "sub" / "b.parquet").write_bytes(b"beta" * 99)
    (small / "sub" / "c.parquet").write_bytes(b"")
    problems = artefact.verify(small)
    assert [p.split(": ")[0] for p in problems] == [str(small / "a.bin"), str(small / "sub" / "b.parquet"),
                                                    str(small / "sub" / "c.parquet")]
    assert "SHA-256" in problems[0] and "bytes" in problems[1] and "not listed" in problems[2]
    with pytest.raises(ValueError, match=r"a\.bin: SHA-256.*\(\+2 more\).*delete it") as e:
        artefact.check(small)
    assert "\n" not in str(e.value)
    (small / "a.bin").unlink()
    assert artefact.verify(small)[0].startswith(f"{small / 'a.bin'}: missing")


def test_legacy_and_hostile_manifests(small):
    m = artefact.read_manifest(small)
    artefact.write_sealed(small / "manifest.json", {**m, "files": {"a.bin": 500}})  # hostile, yet sealed
    assert "records no checksums" in artefact.verify(small)[0]
    artefact.write_sealed(small / "manifest.json", {**m, "files": {**m["files"], "../x": m["files"]["a.bin"]}})
    assert "outside the artefact" in artefact.verify(small)[0]
    (small / "manifest.json").write_text("[1, 2]")
    assert "not a JSON object" in artefact.verify(small)[0]
    legacy = {k: v for k, v in m.items() if k != artefact.SELF_DIGEST}  # written before manifests were sealed
    (small / "manifest.json").write_text(json.dumps(legacy))
    assert "records no self_sha256 (written by an older rplan" in artefact.verify(small)[0]
    with pytest.raises(ValueError, match="records no self_sha256.*delete it to rebuild it"):
        artefact.check(small)


def test_publish_never_replaces_a_damaged_artefact(small):
    (small / "manifest.json").unlink()
    tmp = staging.staging_dir(small)
    (tmp / "a.bin").write_bytes(b"new")
    with pytest.raises(ValueError, match="not a complete artefact"):
        artefact.publish(tmp, small, {"kind": "test"})
    assert (small / "a.bin").read_bytes() == b"alpha" * 100 and not tmp.exists()
    with pytest.raises(ValueError, match="listed for the manifest but not in the artefact"):
        artefact.files_map(small, {"nope.bin": {"rows": 1}})


# --- manifests that check themselves (issue 19 part 2) ---------------------
def plan_dirs(data: Path) -> dict[str, Path]:
    """``{variant: plan dir}`` of the build's plan set."""
    (f,) = (data / "plans" / "sets").glob("*.json")
    return {name: data / "plans" / pid for name, pid in json.loads(f.read_text())["variants"].items()}


def same_size_edit(p: Path, old: str, new: str) -> None:
    text = p.read_text()
    assert len(old) == len(new) and text.count(old) == 1, (old, p)
    p.write_text(text.replace(old, new))


def test_every_byte_of_every_manifest_and_set_file_is_checked(built, tmp_path):
    """Any one byte changed (same size) makes the document refuse itself: the rows, the file list, the
    checksums, the digest itself, a space."""
    docs = [d / "manifest.json" for d in [dataset_dir(built), *plan_dirs(built).values(),
                                          *(built / "validation").glob("*/*")]]
    docs += list((built / "plans" / "sets").glob("*.json"))
    assert len(docs) == 7
    for doc in docs:
        raw = doc.read_bytes()
        victim = tmp_path / doc.parent.name / doc.name  # read_sealed needs only the file (no address here)
        victim.parent.mkdir(exist_ok=True)
        artefact.read_sealed(doc)  # sound as built
        every = doc.parent == plan_dirs(built)["radius"]  # every byte of one manifest, a sample of the others
        positions = range(len(raw)) if every else range(0, len(raw), max(1, len(raw) // 200))
        for at in positions:
            b = bytearray(raw)
            b[at] ^= 0x01
            victim.write_bytes(bytes(b))
            with pytest.raises(ValueError) as e:
                artefact.read_sealed(victim)
            assert str(victim) in str(e.value) and "\n" not in str(e.value), (doc, at)


def test_same_size_manifest_edits_are_one_line_from_every_reader(copy):
    radius = plan_dirs(copy)["radius"]
    m = radius / "manifest.json"
    dbms = artefact.read_manifest(radius)["rows"]["dbms"]
    same_size_edit(m, f'"dbms": {dbms}', f'"dbms": {str(dbms + 1)[-len(str(dbms)):]}')  # 759 -> 760, say
    line = one_error_line(rplan("plan", "show", "latest", "--preset", "tiny", data=copy))
    assert str(m) in line and "self_sha256" in line
    ds = dataset_dir(copy)
    audit = artefact.read_manifest(ds)["astar_audit"]["suboptimal"]
    same_size_edit(ds / "manifest.json", f'"suboptimal": {audit},', f'"suboptimal": {(audit + 9) % 10},')
    line = one_error_line(rplan("transitions", "summary", ds.name, data=copy))
    assert str(ds / "manifest.json") in line and "self_sha256" in line
    (run,) = (copy / "validation").glob("*/*")
    same_size_edit(run / "manifest.json", '"kind": "validation-run"', '"kind": "validation-ruN"')
    (setf,) = (copy / "plans" / "sets").glob("*.json")
    same_size_edit(setf, f'"default": "{radius.name[:8]}', f'"default": "{radius.name[:7]}x')
    r = rplan("verify", data=copy)
    assert r.returncode == 1
    bad = {ln.split(": BAD: ")[0]: ln for ln in r.stdout.splitlines() if ": BAD: " in ln}
    assert set(bad) == {f"plans/{radius.name}", f"transitions/{ds.name}", str(run.relative_to(copy)),
                        str(setf.relative_to(copy))}, r.stdout
    assert all("self_sha256" in ln for ln in bad.values()), r.stdout


def test_reuse_refuses_an_edited_plan_manifest_or_set(copy):
    """The build's reuse check of a plan set (what a warm build runs first for the plans), in-process."""
    (setf,) = (copy / "plans" / "sets").glob("*.json")
    assert plan_steps.load_set(copy, setf.stem) is not None  # sound: reused
    kmeans = plan_dirs(copy)["kmeans"]
    rows = artefact.read_manifest(kmeans)["rows"]["filter_states"]
    same_size_edit(kmeans / "manifest.json", f'"filter_states": {rows}', f'"filter_states": {"9" * len(str(rows))}')
    with pytest.raises(ValueError, match="self_sha256") as e:
        plan_steps.load_set(copy, setf.stem)
    assert str(kmeans / "manifest.json") in str(e.value)
    shutil.rmtree(kmeans)  # a missing plan is rebuilt; an edited set is not reused
    text = setf.read_text()
    setf.write_text(text.replace('"preset": "tiny"', '"preset": "tinY"'))
    with pytest.raises(ValueError, match=f"{setf}: content differs"):
        plan_steps.load_set(copy, setf.stem)


# --- content-addressed artefacts prove their address -----------------------
def test_a_plan_directory_holding_another_plan_fails_verify_and_show(copy):
    dirs = plan_dirs(copy)
    radius, kmeans = dirs["radius"], dirs["kmeans"]
    shutil.rmtree(radius)
    shutil.copytree(kmeans, radius)  # the kmeans plan's files (manifest too) under the radius plan's name
    r = rplan("verify", radius.name[:12], data=copy)
    assert r.returncode == 1 and "plan_id" in r.stdout and "is not its name" in r.stdout, r.stdout
    line = one_error_line(rplan("plan", "show", "latest", "--preset", "tiny", data=copy))
    assert str(radius / "manifest.json") in line and "is not its name" in line
    # a manifest made to agree (the radius id, sealed again): the plan's content still names the kmeans plan
    artefact.write_sealed(radius / "manifest.json", {**artefact.read_manifest(kmeans), "plan_id": radius.name})
    assert artefact.verify(radius) == []  # the files are those the manifest lists ...
    r = rplan("verify", radius.name[:12], data=copy)  # ... but verify recomputes the plan's id
    assert r.returncode == 1 and str(radius / planmod.PLAN_FILE) in r.stdout and kmeans.name[:12] in r.stdout
    line = one_error_line(rplan("plan", "show", radius.name[:12], data=copy))
    assert str(radius / planmod.PLAN_FILE) in line and "not the plan its directory names" in line


def test_a_dataset_or_set_under_another_name_fails(copy):
    ds = dataset_dir(copy)
    other = ds.parent / ("0" * len(ds.name))
    shutil.copytree(ds, other)
    assert "is not its name" in artefact.verify(other)[0]
    line = one_error_line(rplan("transitions", "summary", other.name, data=copy))
    assert str(other / "manifest.json") in line and "is not its name" in line
    # the id is the hash of the manifest's dataset_key: an edited key, sealed again, is still refused
    m = artefact.read_manifest(ds)
    m["dataset_key"]["search"] = {**m["dataset_key"]["search"], "edited": True}
    artefact.write_sealed(ds / "manifest.json", m)
    assert "not the hash of its dataset_key" in artefact.verify(ds)[0]
    (setf,) = (copy / "plans" / "sets").glob("*.json")
    moved = setf.with_name("0" * len(setf.stem) + ".json")
    setf.rename(moved)
    r = rplan("verify", data=copy)
    assert f"{moved.relative_to(copy)}: BAD: {moved}: set_id" in r.stdout, r.stdout


def test_build_never_reuses_a_plan_directory_that_holds_another_plan(copy):
    dirs = plan_dirs(copy)
    shutil.rmtree(dirs["radius"])
    shutil.copytree(dirs["kmeans"], dirs["radius"])
    r = rplan("build", "--spec", TINY, data=copy)
    assert r.returncode == 2, r.stderr[-3000:]
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("rplan: error:")]
    assert len(errors) == 1 and str(dirs["radius"] / "manifest.json") in errors[0], r.stderr[-3000:]
    assert "reused (set" not in r.stdout + r.stderr


def test_dashboard_force_shows_no_byte_of_a_damaged_artefact(copy):
    ds = dataset_dir(copy)
    victim = ds / "cspace_summary.parquet"
    flip_byte(victim, victim.stat().st_size // 2)
    (run,) = (copy / "validation").glob("*/*")
    flip_byte(run / "metrics.parquet", 100)
    r = rplan("dashboard", "--force", data=copy)
    assert r.returncode == 0, r.stderr
    warnings = r.stderr.splitlines()
    assert len(warnings) == 2 and all(w.startswith("rplan: warning: left out of the dashboard: ") for w in warnings)
    assert str(victim) in r.stderr and str(run / "metrics.parquet") in r.stderr
    page = (copy / "dashboard" / "tiny.html").read_text()
    assert 'id="damaged"' in page and str(victim) in page
    assert 'data-missing="transitions"' in page and 'data-missing="validation"' in page  # neither rendered


def test_a_directory_that_is_no_artefact_is_not_called_damaged(tmp_path, capsys):
    """``rplan transitions summary ../../etc`` names what the path is, and does not advise deleting it."""
    (tmp_path / "etc").mkdir()
    with pytest.raises(ValueError) as e:
        artefact.check(tmp_path / "etc")
    assert "not an artefact" in str(e.value) and "delete" not in str(e.value)
    assert main(["transitions", "summary", str(tmp_path / "etc"), "--data-dir", str(tmp_path / "data")]) == 2
    err = capsys.readouterr().err
    assert "not an artefact" in err and "delete" not in err, err
