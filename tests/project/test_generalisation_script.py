"""bench/generalisation.py: its --quick run prints the tables it should, and its test configurations
are outside every training sample (the lattice closed loop's and the physics lattice suite's)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO as ROOT

from rplan.lattice import configurations
from rplan.lattice.world import World
from rplan.plan.paper_sample import paper_sample_configs

sys.path.insert(0, str(ROOT))
import bench.generalisation as G  # noqa: E402

WORLD = World(120, 80, 20, 2)  # the paper preset's world


def _table(text: str, heading: str) -> list[list[str]]:
    """The rows (header first, separator dropped) of the Markdown table after ``heading``."""
    lines = text.split(heading, 1)[1].splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("|"))
    rows = []
    for ln in lines[start:]:
        if not ln.startswith("|"):
            break
        rows.append([c.strip() for c in ln.strip().strip("|").split("|")])
    return [rows[0]] + rows[2:]


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    d = tmp_path_factory.mktemp("generalisation")
    out, raw = d / "g.md", d / "g.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, str(ROOT / "bench" / "generalisation.py"), "--quick", "--workers", "2",
                        "--out", str(out), "--json", str(raw)], capture_output=True, text=True, env=env,
                       timeout=300, cwd=d)
    assert p.returncode == 0, p.stderr[-3000:]
    return p.stdout, out.read_text(), json.loads(raw.read_text())


def test_quick_tables_have_their_shape(quick):
    stdout, md, raw = quick
    assert stdout.strip() == md.strip()
    sizes, variants = list(G.QUICK_SIZES), list(G.VARIANTS)
    assert raw["sizes"] == sizes and raw["variants"] == variants
    curve = _table(md, "### Generalisation curve")
    assert len(curve[0]) == 1 + 3 * len(variants) and len(curve) == 1 + len(sizes)
    assert [r[0] for r in curve[1:]] == [G.size_label(s) for s in sizes]
    for r in curve[1:]:
        assert all(c != "—" for c in r)  # no size here is "all": every cell has a figure
    size_curve = _table(md, "### Plan-size curve")
    assert len(size_curve) == 1 + len(sizes) * len(variants)
    dbms = [int(r[0].replace(",", "")) for r in size_curve[1:]]
    assert dbms == sorted(dbms)
    t1 = _table(md, "### Table 1 beside the paper's")
    assert t1[3][0] == "paper (Table 1)" and [int(x) for x in t1[3][1:9]] == [3, 7, 5, 8, 10, 10, 5, 2]
    assert "### Targets" in md
    rows = raw["rows"]
    assert [(r["size"], r["variant"]) for r in rows] == [(s, v) for s in sizes for v in variants]
    for r in rows:
        assert r["physics"]["unseen"]["n"] == 12 and r["physics"]["lattice"]["n"] == 6
        assert r["physics"]["outside_map"]["n"] == 6
        assert r["lattice_held_out"]["n"] == raw["meta"]["lattice_test"] == 300
        assert r["lattice_in_sample"]["n"] == r["training"]
        assert 0 < r["dbms_after"] <= r["dbms_before"]
    paper = next(r for r in rows if r["size"] == "paper")
    assert paper["sbms"] == 8 and paper["dbms_before"] == 50  # the paper-sample plan's Table 1 totals


def test_quick_test_configurations_exclude_the_samples(quick):
    _, _, raw = quick
    # the training samples recomputed here, not taken from the script
    train = {"paper": paper_sample_configs(WORLD).config_id.to_numpy(),
             "100": configurations.sample(WORLD, 100, np.random.default_rng(G.SAMPLE_SEED)).config_id.to_numpy()}
    for s in G.QUICK_SIZES:
        assert sorted(raw["builds"][s]["training_ids"]) == sorted(train[s].tolist())
    held, lat = np.asarray(raw["held_out_lattice_ids"]), np.asarray(raw["physics_lattice_ids"])
    assert len(held) == 300 and len(np.unique(held)) == 300 and len(lat) == 6
    for ids in train.values():
        assert not np.isin(held, ids).any() and not np.isin(lat, ids).any()


def test_exclusion_holds_when_the_sample_is_almost_everything():
    """With all but 600 configurations excluded, a draw that ignored the exclusion would overlap it
    almost everywhere; these must come from the 600 only."""
    pop = configurations.enumerate_all(WORLD)
    rng = np.random.default_rng(7)
    keep = rng.choice(len(pop), size=600, replace=False)
    excluded = np.setdiff1d(pop.config_id.to_numpy(), pop.config_id.to_numpy()[keep])
    allowed = set(pop.config_id.to_numpy()[keep].tolist())
    test = G.held_out(pop, excluded, 400, 1000)
    assert len(test) == 400 and set(test.config_id.tolist()) <= allowed
    suite, ids = G.lattice_held_out(WORLD, 300, excluded, 1000)
    assert len(suite) == 300 and set(ids.tolist()) <= allowed
    # the ids are the rows' own configurations
    rows = pop.set_index("config_id").loc[ids]
    assert np.allclose(suite.robot_x, rows.robot_i * 20) and np.allclose(suite.box_y, rows.box_j * 20)
    assert np.allclose(suite.goal_x, rows.goal_i * 20)
    assert np.allclose(np.mod(suite.heading_deg, 360), rows.heading * 45.0)
