"""Forged artefacts, re-sealed: an edit that also rewrites the manifest's sizes, digests and
``self_sha256`` (as :func:`rplan.store.artefact.publish` writes them) passes the seal, and every
command that reads the artefact still refuses it or leaves it out, with one line
(:mod:`rplan.physics.integrity`, the one check every reader uses).

Each case forges the session's tiny build (a private copy) and runs every command that reads the
forged artefact's kind: ``build``, ``dashboard``, ``plan list``, ``plan show``, ``plan explain``,
``plan predict``, ``plan export``, ``verify``,
``transitions list``, ``transitions summary`` (a plan set: ``plan show latest``).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from conftest import REPO

from pipeline.cli import main
from rplan.physics import integrity
from rplan.plan.io import PLAN_FILE
from rplan.store import artefact, cspace_stats, dataset
from rplan.store.artefact import MANIFEST
from rplan.store.catalog import COMPARISON, TRACES
from rplan.store.set_files import read_plan_set

TINY = REPO / "pipeline" / "specs" / "tiny.toml"


def reseal(d: Path) -> None:
    """Rewrite ``d``'s manifest as :func:`rplan.store.artefact.publish` would for the files now there
    (every file's bytes and SHA-256; per-file extra fields such as ``rows`` kept) and seal it again."""
    m = json.loads((d / MANIFEST).read_text())
    extra = {rel: {k: v for k, v in rec.items() if k not in ("bytes", "sha256")} for rel, rec in m["files"].items()
             if (d / rel).is_file()}
    artefact.write_sealed(d / MANIFEST, {**m, "files": artefact.files_map(d, extra)})
    assert artefact.verify(d) == [], "the forgery must pass the seal, or it tests nothing"


def _default_plan(data: Path) -> Path:
    (f,) = (data / "plans" / "sets").glob("*.json")
    return data / "plans" / json.loads(f.read_text())["default"]


def _dataset(data: Path) -> Path:
    (d,) = [p for p in (data / "transitions").iterdir() if not p.name.startswith(".")]
    return d


def _run(data: Path) -> Path:
    (d,) = (data / "validation").glob("*/*")
    return d


# --- the forgeries: each edits one artefact of ``data``, re-seals it, returns it ---------------
def support_digit(data: Path) -> Path:
    d = _default_plan(data)
    doc = json.loads((d / PLAN_FILE).read_text())
    doc["sbms"][0]["support"] = int("9" + str(doc["sbms"][0]["support"]))  # one more digit, as an edit adds
    (d / PLAN_FILE).write_text(json.dumps(doc, indent=1) + "\n")
    reseal(d)
    return d


def deep_plan_json(data: Path) -> Path:
    d = _default_plan(data)
    (d / PLAN_FILE).write_text("[" * 200_000 + "]" * 200_000)
    reseal(d)
    return d


def swapped_partition(data: Path) -> Path:
    d = _dataset(data)
    parts = dataset.partition_files(d, "transitions")
    rows = {p: artefact.read_manifest(d)["files"][str(p.relative_to(d))]["rows"] for p in parts}
    a, b = next((a, b) for a in parts for b in parts if rows[a] != rows[b])
    shutil.copyfile(b, a)
    reseal(d)
    return d


def cspace_row(data: Path) -> Path:
    d = _dataset(data)
    f = d / cspace_stats.CSPACE_SUMMARY
    t = pq.read_table(f)
    pq.write_table(t.slice(0, t.num_rows - 1), f)  # one start state fewer: what no row count records
    reseal(d)
    return d


def dataset_figure(data: Path) -> Path:
    d = _dataset(data)
    m = json.loads((d / MANIFEST).read_text())
    m["astar_audit"]["mean_expansions"] = 999.9
    artefact.write_sealed(d / MANIFEST, m)
    return d


def dataset_summary(data: Path) -> Path:
    d = _dataset(data)
    m = json.loads((d / MANIFEST).read_text())
    m["summary"]["cost"]["median"] += 1.0
    artefact.write_sealed(d / MANIFEST, m)
    return d


def plan_dbms(data: Path) -> Path:
    d = _default_plan(data)
    m = json.loads((d / MANIFEST).read_text())
    m["rows"]["dbms"] = int(str(m["rows"]["dbms"])[::-1]) + 1  # 759 -> 958: any other count
    artefact.write_sealed(d / MANIFEST, m)
    return d


def run_successes(data: Path) -> Path:
    d = _run(data)
    s = json.loads((d / "summary.json").read_text())
    variant = next(iter(s["variants"].values()))
    suite = next(iter(variant["suites"].values()))
    suite["successes"] = suite["n"] - suite["successes"] + 1
    artefact.write_json(d / "summary.json", s)
    reseal(d)
    return d


def comparison_row(data: Path) -> Path:
    d = _default_plan(data)
    f = d / COMPARISON
    t = pq.read_table(f)
    pq.write_table(t.slice(0, t.num_rows - 1), f)  # one variant fewer in the table `plan show` prints
    reseal(d)
    return d


def run_episodes(data: Path) -> Path:
    d = _run(data)
    m = json.loads((d / MANIFEST).read_text())
    m["episodes_run"] += 1
    artefact.write_sealed(d / MANIFEST, m)
    return d


def trace_row(data: Path) -> Path:
    d = _run(data)
    f = sorted((d / TRACES).rglob("*.parquet"))[0]
    t = pq.read_table(f)
    pq.write_table(t.slice(0, t.num_rows - 1), f)  # one tick fewer in the trace the dashboard draws
    reseal(d)
    return d


def set_default(data: Path) -> Path:
    (f,) = (data / "plans" / "sets").glob("*.json")
    doc = json.loads(f.read_text())
    doc["default"] = next(pid for pid in doc["variants"].values() if pid != doc["default"])
    artefact.write_sealed(f, doc)  # a set is its one sealed file
    return f


def deleted_dataset_manifest(data: Path) -> Path:
    d = _dataset(data)
    (d / MANIFEST).unlink()
    return d


def deleted_plan_manifest(data: Path) -> Path:
    d = _default_plan(data)
    (d / MANIFEST).unlink()
    return d


FORGERIES = {f.__name__: f for f in (support_digit, deep_plan_json, swapped_partition, cspace_row, dataset_figure,
                                     dataset_summary, plan_dbms, run_successes, comparison_row, run_episodes,
                                     trace_row, set_default, deleted_dataset_manifest, deleted_plan_manifest)}
KIND = {"support_digit": "plan", "deep_plan_json": "plan", "plan_dbms": "plan", "run_successes": "run",
        "swapped_partition": "dataset", "cspace_row": "dataset", "dataset_figure": "dataset",
        "dataset_summary": "dataset", "deleted_dataset_manifest": "dataset", "comparison_row": "plan",
        "run_episodes": "run", "trace_row": "run", "set_default": "set", "deleted_plan_manifest": "plan"}
#: The commands that read each kind of artefact (a plan's show names it; the others list or read every one).
READERS = {"plan": ("build", "dashboard", "plan list", "plan show", "plan explain", "plan predict", "plan export",
                    "verify"),
           "dataset": ("build", "dashboard", "verify", "transitions list", "transitions summary"),
           "run": ("build", "dashboard", "verify"),
           "set": ("build", "dashboard", "verify", "plan show latest")}
#: A plan without its manifest is no plan to a command given its id ("unknown plan"): the listings and verify.
READERS_OF = {"deleted_plan_manifest": ("dashboard", "plan list", "verify")}
CASES = [(f, c) for f in FORGERIES for c in READERS_OF.get(f, READERS[KIND[f]])]


@pytest.fixture(scope="module")
def forged(tiny_data, tmp_path_factory):
    """Per forgery, a copy of the tiny build with it applied, and the forged artefact."""
    out = {}
    for name, forge in FORGERIES.items():
        data = tmp_path_factory.mktemp(name) / "data"
        shutil.copytree(tiny_data, data, symlinks=True)
        out[name] = (data, forge(data))
    return out


def _command(cmd: str, data: Path, victim: Path) -> list[str]:
    states = data.parent / "states.csv"
    states.write_text("d_rb,a_rb,d_rg,a_rg,d_bg,a_bg\n20,0,40,0,20,0\n")
    pid = victim.name[:12]
    args = {"plan show": ["plan", "show", pid], "transitions summary": ["transitions", "summary", str(victim)],
            "plan explain": ["plan", "explain", pid, "--state", "20,0,40,0,20,0"],
            "plan predict": ["plan", "predict", pid, "--states", str(states), "--out", str(data.parent / "p.parquet")],
            "plan export": ["plan", "export", pid, "--format", "btcpp", "--out", str(data.parent / "bt")],
            "build": ["build", "--spec", str(TINY)],
            "plan show latest": ["plan", "show", "latest", "--preset", "tiny"]}.get(cmd, cmd.split())
    return [*args, "--data-dir", str(data)]


def _outcome(cmd: str, data: Path, victim: Path, capsys) -> tuple[int, str, str]:
    if cmd == "build":  # as a user runs it: its own process (the flow, its workers)
        r = subprocess.run([sys.executable, "-m", "pipeline.cli", *_command(cmd, data, victim)], cwd=REPO,
                           capture_output=True, text=True, timeout=900)
        return r.returncode, r.stdout, r.stderr
    code = main(_command(cmd, data, victim))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("forgery, cmd", CASES, ids=[f"{f}-{c.replace(' ', '_')}" for f, c in CASES])
def test_every_reader_refuses_a_resealed_forgery_or_leaves_it_out_in_one_line(forged, forgery, cmd, capsys):
    data, victim = forged[forgery]
    code, out, err = _outcome(cmd, data, victim, capsys)
    lines = [ln for ln in err.splitlines() if ln.startswith("rplan: ")]
    assert "Traceback" not in err, err[-2000:]
    name = str(victim)
    if cmd == "verify":  # one BAD line naming it, exit 1
        bad = [ln for ln in out.splitlines() if ": BAD: " in ln]
        assert code == 1 and len(bad) == 1 and bad[0].startswith(str(victim.relative_to(data))), out
    elif code == 0:  # a listing or the pages: left out, one warning line naming it, its figures nowhere
        assert cmd in ("dashboard", "plan list", "transitions list"), (cmd, out, err)
        warns = [ln for ln in lines if ln.startswith("rplan: warning: ") and name in ln]
        assert len(warns) == 1 and len(lines) == 1, err
        assert victim.name[:16] not in out, out
    else:  # refused: the one error line, naming the forged artefact
        assert code == 2, (code, out[-1000:], err[-3000:])
        errors = [ln for ln in lines if ln.startswith("rplan: error: ")]
        assert len(errors) == 1 and name in errors[0], err[-3000:]


def _problems(victim: Path) -> list[str]:
    if victim.is_dir():
        return integrity.problems(victim)
    try:  # a set: its one file, read as every reader reads it
        read_plan_set(victim)
    except ValueError as e:
        return [str(e)]
    return []


@pytest.mark.parametrize("forgery", [f for f in FORGERIES if not f.startswith("deleted_")])
def test_the_one_check_names_what_the_forgery_changed(forged, forgery):
    data, victim = forged[forgery]
    problems = _problems(victim)
    assert len(problems) == 1 and "\n" not in problems[0], problems
    expect = {"support_digit": r"support \d+ is not the sum of its DBMs'", "deep_plan_json": r"nested too deeply \(200000 levels",
              "swapped_partition": r"\d+ rows, manifest says \d+",
              "cspace_row": r"counts [\d,]+ transitions in sub-space \w+, the dataset has [\d,]+",
              "dataset_figure": "astar_audit.mean_expansions is 999.9",
              "dataset_summary": "summary.cost.median is", "plan_dbms": "rows.dbms is",
              "run_successes": r"variants\.[^ ]+\.suites\.[^ ]+\.successes is",
              "comparison_row": r"comparison\.parquet: \d+ rows, its plan set \w+\.json records \d+",
              "run_episodes": "episodes_run is", "trace_row": r"\d+ rows, its episode's metrics say \d+ ticks",
              "set_default": r"default is \w+, its radius variant \w+"}[forgery]
    assert re.search(expect, problems[0]), problems[0]


def test_the_forger_reseals_as_rplan_publishes(tiny_data, tmp_path):
    """The test's re-seal writes the very bytes rplan wrote (a sound artefact re-sealed is unchanged)."""
    data = shutil.copytree(tiny_data, tmp_path / "data", symlinks=True)
    for d in (_dataset(data), _default_plan(data), _run(data)):
        before = (d / MANIFEST).read_bytes()
        reseal(d)
        assert (d / MANIFEST).read_bytes() == before
        assert integrity.problems(d) == []
