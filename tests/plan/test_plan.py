"""The plan artefact: build, save, load, identity and validation."""

import json

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from rplan import plan as PL
from rplan.lattice import configurations, search, transitions
from rplan.lattice.world import World
from rplan.plan.paper_sample import paper_sample_configs
from rplan.plan.plan_params import ConsolidationParams

PROV = {"spec": "small", "spec_hash": "abc", "transitions_dataset_id": "ds-1", "method": "leader",
        "code_version": "0.1.0", "created_at": "2026-01-01T00:00:00Z"}


@pytest.fixture(scope="module")
def world():
    return World(40, 40, 20, 1)


@pytest.fixture(scope="module")
def df(world):
    cfg = configurations.enumerate_all(world)
    return pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(world, cfg)], ignore_index=True)


@pytest.fixture(scope="module")
def plan(df, world):
    return PL.make_plan(df, world, provenance=PROV)


def test_round_trip_same_id(plan, df, world, tmp_path):
    PL.save_plan(plan, tmp_path / "p")
    assert (tmp_path / "p" / "plan.json").is_file()
    q = PL.load_plan(tmp_path / "p")
    assert q.plan_id == plan.plan_id
    pd.testing.assert_frame_equal(q.dbms, plan.dbms)
    pd.testing.assert_frame_equal(q.prototypes, plan.prototypes)
    assert q.table1.equals(plan.table1)
    # rebuilding from the same data and parameters gives the same id, whatever the volatile provenance
    again = PL.make_plan(df, world, provenance={**PROV, "created_at": "2030-05-05", "code_version": "9.9"})
    assert again.plan_id == plan.plan_id
    other = PL.make_plan(df, world, consolidation_params=ConsolidationParams(rho=20.0), provenance=PROV)
    assert other.plan_id != plan.plan_id
    assert PL.make_plan(df, world, provenance={**PROV, "transitions_dataset_id": "ds-2"}).plan_id != plan.plan_id


def test_inline_and_parquet_storage(plan, tmp_path):
    PL.save_plan(plan, tmp_path / "inline", inline_limit=10**9)
    PL.save_plan(plan, tmp_path / "pq", inline_limit=0)
    assert not (tmp_path / "inline" / "filters.parquet").exists()
    assert (tmp_path / "pq" / "filters.parquet").exists()
    a, b = PL.load_plan(tmp_path / "inline"), PL.load_plan(tmp_path / "pq")
    assert a.plan_id == b.plan_id == plan.plan_id
    doc = json.loads((tmp_path / "pq" / "plan.json").read_text())
    assert doc["filters"]["storage"] == "parquet" and doc["filters"]["rows"] == len(plan.prototypes)
    assert doc["schema_version"] == 1 and doc["plan_id"] == plan.plan_id


def one_line_error(directory, match):
    with pytest.raises(ValueError, match=match) as e:
        PL.load_plan(directory)
    assert "\n" not in str(e.value)
    return str(e.value)


def edit(path, fn):
    doc = json.loads(path.read_text())
    fn(doc)
    path.write_text(json.dumps(doc))


def test_hand_edits_are_caught(plan, tmp_path):
    base = tmp_path / "p"
    PL.save_plan(plan, base, inline_limit=0)
    pj = base / "plan.json"
    good = pj.read_text()

    edit(pj, lambda d: d["sbms"][0]["dbms"][0].__setitem__("behaviour", "jump"))
    msg = one_line_error(base, "schema violation")
    assert "plan.json" in msg and "sbms/0/dbms/0/behaviour" in msg

    pj.write_text(good)
    edit(pj, lambda d: d["sbms"][0]["dbms"][0].__setitem__("support", -3))
    one_line_error(base, "plan.json: schema violation at sbms/0/dbms/0/support")

    pj.write_text(good)

    def bump(d):  # consistent-looking edit: plan_id no longer matches
        d["sbms"][0]["dbms"][0]["support"] += 1
        d["sbms"][0]["support"] += 1
    edit(pj, bump)
    one_line_error(base, "plan_id .* does not match its content")

    pj.write_text(good)
    edit(pj, lambda d: d["sbms"][0].__setitem__("support", 1))
    one_line_error(base, "not the sum")

    pj.write_text(good)
    edit(pj, lambda d: d["params"].__setitem__("angle_weight", 1.0))
    one_line_error(base, "plan_id")

    pj.write_text(good)
    edit(pj, lambda d: d.__setitem__("extra", 1))
    one_line_error(base, "schema violation")

    pj.write_text(good[: len(good) // 2])
    msg = one_line_error(base, "not valid JSON")
    assert "plan.json" in msg

    pj.write_text(good)
    edit(pj, lambda d: d.__setitem__("schema_version", 7))
    one_line_error(base, "unsupported schema_version 7")

    pj.write_text(good)
    PL.load_plan(base)  # restored


def test_filters_parquet_defects(plan, tmp_path):
    base = tmp_path / "p"
    PL.save_plan(plan, base, inline_limit=0)
    fp = base / "filters.parquet"
    raw = fp.read_bytes()

    fp.unlink()
    msg = one_line_error(base, "filters.parquet: missing")
    assert "expects" in msg

    fp.write_bytes(raw[: len(raw) // 2])
    one_line_error(base, "filters.parquet: cannot read")

    t = pq.read_table(pa.BufferReader(raw)).to_pandas()
    pq.write_table(pa.Table.from_pandas(t.iloc[:-1], preserve_index=False), fp)
    one_line_error(base, "filters.parquet: has .* rows, plan.json says")

    t2 = t.copy()
    t2.loc[0, "d_rb"] += 1.0
    pq.write_table(pa.Table.from_pandas(t2, preserve_index=False), fp)
    one_line_error(base, "filters.parquet: filter content hash")

    pq.write_table(pa.Table.from_pandas(t.drop(columns=["a_bg"]), preserve_index=False), fp)
    one_line_error(base, "missing column")

    fp.write_bytes(raw)
    assert PL.load_plan(base).plan_id == plan.plan_id


def test_missing_plan_json(tmp_path):
    one_line_error(tmp_path, "plan file not found")


def test_views(plan):
    t = plan.table1_frame()
    assert list(t.index) == ["DBMs before consolidation", "DBMs after consolidation", "paper (Table 1)"]
    # the rows are this plan's own counts, beside the paper's
    assert t.loc["DBMs after consolidation", "total"] == len(plan.dbms)
    assert t.loc["DBMs before consolidation", "total"] == plan.summary["dbms_before"]
    assert t.loc["paper (Table 1)"].drop("total").tolist()[:8] == list(PL.PAPER_TABLE1)
    md = plan.table1_markdown()
    assert md.startswith("|") and "SBM 1" in md and md.count("\n") == 4
    txt = plan.tree_text(max_dbms=2, prototypes=1)
    assert txt.splitlines()[0].startswith(f"plan {plan.plan_id[:12]}")
    assert "SBM 1" in txt and "DBM 1" in txt and "more DBMs" in txt
    s = plan.sbm_table()
    assert s.dbms.sum() == len(plan.dbms) and s.prototypes.sum() == len(plan.prototypes)
    assert plan.summary["leftovers"] == 0 and plan.summary["interior_states"] > 0
    assert plan.params["angle_weight"] == pytest.approx(20 / 45)


def test_paper_sample_plan_table1(tmp_path):
    w = World()
    cfg = paper_sample_configs(w)
    df = pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(w, cfg)])
    plan = PL.make_plan(df, w, provenance={"spec": "paper-sample"})
    t = plan.table1
    assert t.dbms_before.tolist() == [4, 6, 6, 8, 5, 10, 3, 8]
    assert (t.dbms_after <= t.dbms_before).all()
    PL.save_plan(plan, tmp_path)
    assert PL.load_plan(tmp_path).plan_id == plan.plan_id
    assert not (tmp_path / "filters.parquet").exists()  # small plan: inline filters
