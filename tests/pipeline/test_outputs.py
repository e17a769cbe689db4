"""Where ``rplan plan predict`` and ``rplan plan export`` may write (issue 19 part 1): never inside the
data dir's layout, symlinks resolved, with or without ``--force``; ``--force`` replaces only the
command's own earlier output. Through the real CLI entry point, in-process, on a copy of the session's
tiny build."""

import hashlib

import pandas as pd
import pytest
from conftest import copy_data

from pipeline.cli import main
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.store.catalog import Catalog


@pytest.fixture(scope="module")
def built(tiny_data, tmp_path_factory):
    root = copy_data(tiny_data, tmp_path_factory.mktemp("outputs") / "data")
    cat = Catalog(root)
    pid = cat.latest_set("tiny").default
    ds = cat.datasets()[0].id
    states = root.parent / "states.csv"
    pd.DataFrame([[20.0, 0.0, 40.0, 0.0, 20.0, 0.0]], columns=list(STATE_COLUMNS)).to_csv(states, index=False)
    return {"root": root, "cat": cat, "pid": pid, "plan": cat.plan_dir(pid), "dataset": cat.dataset_dir(ds),
            "states": states}


def _tree_digest(root) -> str:
    """Every file under the data dir's layout, names and bytes (what no refused command may change)."""
    h = hashlib.sha256()
    for d in Catalog(root).layout_dirs():
        for f in sorted(p for p in d.rglob("*") if p.is_file()) if d.is_dir() else []:
            h.update(str(f.relative_to(root)).encode() + f.read_bytes())
    return h.hexdigest()


def _run(capsys, *argv) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err


def _refused(capsys, built, argv, *needles) -> None:
    before = _tree_digest(built["root"])
    code, err = _run(capsys, *argv, "--data-dir", built["root"])
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("rplan: error:"), err
    for n in needles:
        assert n in lines[0], lines[0]
    assert _tree_digest(built["root"]) == before, "a refused command changed the data dir"


def _predict(built, out, *extra):
    return ["plan", "predict", built["pid"], "--states", built["states"], "--out", out, *extra]


@pytest.mark.parametrize("force", [[], ["--force"]])
@pytest.mark.parametrize("where", ["plan_new_file", "plan_json", "dataset_partition", "plan_set", "dashboard"])
def test_predict_never_writes_into_the_layout(capsys, built, where, force):
    dest = {"plan_new_file": built["plan"] / "decisions.parquet", "plan_json": built["plan"] / "plan.json",
            "dataset_partition": next(built["dataset"].rglob("part-0.parquet")),
            "plan_set": next(built["cat"].sets_root.glob("*.json")),
            "dashboard": built["cat"].dashboard_dir / "decisions.parquet"}[where]
    _refused(capsys, built, _predict(built, dest, *force), str(dest), "inside the data dir", "never written over")


def test_predict_through_a_symlink_into_the_dataset_is_refused(capsys, built, tmp_path):
    link = tmp_path / "innocent"
    link.symlink_to(built["dataset"], target_is_directory=True)
    _refused(capsys, built, _predict(built, link / "d.parquet", "--force"), "inside the data dir", "transitions/")


def test_export_never_writes_into_a_plan_or_over_foreign_files(capsys, built, tmp_path):
    _refused(capsys, built, ["plan", "export", built["pid"], "--format", "btcpp", "--out", built["plan"], "--force"],
             "inside the data dir", "plans/")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "bt_plan.xml").write_text("<root>my own tree</root>")
    for force in ([], ["--force"]):
        _refused(capsys, built, ["plan", "export", built["pid"], "--format", "btcpp", "--out", mine, *force],
                 "bt_plan.xml")
        assert (mine / "bt_plan.xml").read_text() == "<root>my own tree</root>"


def test_export_replaces_its_own_output_only_with_force(capsys, built, tmp_path):
    out = tmp_path / "bt"
    argv = ["plan", "export", built["pid"], "--format", "btcpp", "--out", out, "--data-dir", built["root"]]
    assert _run(capsys, *argv)[0] == 0
    first = (out / "bt_plan.xml").read_bytes()
    code, err = _run(capsys, *argv)
    assert code == 2 and "already exists" in err and "--force" in err, err
    assert _run(capsys, *argv, "--force")[0] == 0
    assert (out / "bt_plan.xml").read_bytes()[:200] == first[:200]


def test_export_to_its_default_place_twice(capsys, built):
    argv = ["plan", "export", built["pid"], "--format", "pytrees", "--data-dir", built["root"]]
    assert _run(capsys, *argv)[0] == 0
    assert _run(capsys, *argv)[0] == 0  # its own place in the data dir: nothing else writes there
    assert set(built["cat"].exports(built["pid"])) >= {"pytrees"}
