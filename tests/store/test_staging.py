"""Staging files never outlive their command (issue 19 part 3): a failed write removes its temporary file and
names the path; the next writer into the same place removes the leftovers of dead processes.

A full disk is an ``OSError(ENOSPC)`` that names no file, raised in-process by a write that has put half
its bytes down (what a full file system does); the commands run in-process through ``pipeline.cli.main``.
"""

from __future__ import annotations

import errno
import json
import os
import pathlib
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO, copy_data, rplan_cli

from pipeline import cli
from rplan.export import btcpp
from rplan.store import artefact, staging
from rplan.store.catalog import Catalog


def dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def leftovers(d: Path) -> list[str]:
    return sorted(p.name for p in d.glob(".tmp-*")) if d.is_dir() else []


@pytest.fixture
def full_disk(monkeypatch):
    """Every text write fails half-way with ENOSPC, naming no file (as ``write(2)`` on a full disk)."""
    real = pathlib.Path.write_text

    def write_text(self, data, *a, **kw):
        real(self, data[: len(data) // 2], *a, **kw)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pathlib.Path, "write_text", write_text)


def test_staging_names_carry_their_owner_and_only_dead_owners_are_cleaned(tmp_path):
    final = tmp_path / "run1"
    d = staging.staging_dir(final)
    assert staging.staging_owner(d.name) == os.getpid()
    with artefact.atomic_file(tmp_path / "page.html") as f:
        assert staging.staging_owner(f.name) == os.getpid()
        f.write_text("x")
    gone = dead_pid()
    stale = [tmp_path / f".tmp-run0.abcdef12.{gone}.d", tmp_path / f".tmp-tiny.html.{gone}.0123abcd"]
    stale[0].mkdir()
    (stale[0] / "part.parquet").write_bytes(b"x" * 100)
    stale[1].write_bytes(b"x" * 229_000)
    kept = [tmp_path / ".tmp-notes.txt", tmp_path / ".tmp-run9.abcdef12.1.d",  # not rplan's; pid 1 is alive
            tmp_path / f".tmp-x.{gone}.NOTHEX12"]
    kept[0].write_text("mine")
    kept[1].mkdir()
    kept[2].write_text("mine")
    assert sorted(staging.clean_stale(tmp_path)) == sorted(stale)
    assert all(p.exists() for p in kept) and d.is_dir()  # this process's own staging dir stays


def test_dashboard_on_a_full_disk_names_the_page_and_leaves_nothing(tiny_data, tmp_path, full_disk, monkeypatch,
                                                                    capsys):
    data = copy_data(tiny_data, tmp_path / "data")
    dash = Catalog(data).dashboard_dir
    shutil.rmtree(dash)
    dash.mkdir()
    old = dash / f".tmp-tiny.html.{dead_pid()}.0123abcd"  # what a dashboard killed on a full disk left
    old.write_bytes(b"<html>" * 40_000)
    assert cli.main(["dashboard", "--preset", "tiny", "--data-dir", str(data)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"rplan: error: {dash / 'tiny.html'}: No space left on device"], err
    assert leftovers(dash) == [] and not (dash / "tiny.html").exists()  # the dead one's leftover went too
    monkeypatch.undo()  # space again
    old.write_bytes(b"<html>")
    assert cli.main(["dashboard", "--preset", "tiny", "--data-dir", str(data)]) == 0
    assert leftovers(dash) == [] and (dash / "tiny.html").is_file()


def test_export_on_a_full_disk_leaves_no_empty_document(tiny_data, tmp_path, full_disk, capsys):
    out = tmp_path / "out"
    (set_file,) = (tiny_data / "plans" / "sets").glob("*.json")
    plan_id = json.loads(set_file.read_text())["default"]
    code = cli.main(["plan", "export", plan_id, "--format", "btcpp", "--out", str(out), "--data-dir", str(tiny_data)])
    assert code == 2
    err = capsys.readouterr().err.splitlines()
    assert err == [f"rplan: error: {out / btcpp.XML_FILE}: no space left on device"], err
    assert sorted(p.name for p in out.iterdir()) == []  # no 0-byte bt_plan.xml, no temporary file


def test_a_failed_build_step_names_its_artefact_and_leaves_no_staging(tmp_path):
    final = tmp_path / "transitions" / "0123456789abcdef"
    with pytest.raises(OSError) as e, staging.building(final) as st:
        (st / "part-0.parquet").write_bytes(b"half")
        raise OSError(errno.ENOSPC, "No space left on device")  # e.g. from a Parquet writer: no file name
    assert e.value.filename == str(final) and e.value.errno == errno.ENOSPC
    assert leftovers(final.parent) == [] and not final.exists()


def test_validate_out_clears_a_killed_run_beside_it(tiny_data, tmp_path):
    """``validate --out DIR/run1`` killed with SIGKILL leaves ``DIR/.tmp-run1.*``; the next ``--out DIR/run2``
    removes it. The leftover is made the way the killed run made it: a process that opened the staging
    directory and died without cleaning up."""
    data = copy_data(tiny_data, tmp_path / "data")
    out = tmp_path / "runs"
    code = ("import sys; from rplan.store import staging; "
            "(staging.staging_dir(sys.argv[1]) / 'metrics-0.parquet').write_bytes(b'x')")
    subprocess.run([sys.executable, "-c", code, str(out / "run1")], cwd=REPO, check=True)
    (left,) = leftovers(out)
    assert left.startswith(".tmp-run1.")
    r = rplan_cli("validate", "--preset", "tiny", "--suite", "lattice", "--set", "validation.lattice=2",
                  "--out", str(out / "run2"), data=data)
    assert r.returncode == 0, r.stderr[-3000:]
    assert leftovers(out) == [] and artefact.verify(out / "run2") == []


@pytest.mark.parametrize("run_flow", [False, True], ids=["up-to-date", "run-flow"])
def test_a_fully_reused_build_clears_dead_runs_leftovers(tiny_build, tmp_path, run_flow):
    data = copy_data(tiny_build.data, tmp_path / "data")
    cat = Catalog(data)
    gone = dead_pid()
    (run,) = cat.runs()
    planted = [cat.transitions_root / f".tmp-{'a' * 16}.abcdef12.{gone}.d", cat.plans_root / f".tmp-p.abcdef12.{gone}.d",
               cat.sets_root / f".tmp-s.json.{gone}.abcdef12", run.path.parent / f".tmp-r.abcdef12.{gone}.d"]
    for p in planted:
        p.mkdir() if p.name.endswith(".d") else p.write_text("{")
    r = rplan_cli("build", "--spec", str(tiny_build.spec), *(["--run-flow"] if run_flow else []), data=data)
    assert r.returncode == 0, r.stderr[-3000:]
    if run_flow:
        assert (r.stdout + r.stderr).count("reused") >= 3  # dataset, plans, validation: nothing rebuilt
    else:
        assert "up to date" in r.stderr, r.stderr[-2000:]  # no flow at all
    assert not [p for p in planted if p.exists()]
