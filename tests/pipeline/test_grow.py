"""The grow stage end to end on the tiny preset (local engine): a new plan artefact with its parent, rule
and per-state origins, reused when unchanged, the same bytes for the same spec and seed, validated
frozen like any plan, and the command's one-line refusals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import dashboards
from pipeline import local
from pipeline.spec import load_spec
from rplan import plan as PL
from rplan.export import btcpp
from rplan.export.engine import BTCppAgent
from rplan.export.pytrees import PyTreesAgent
from rplan.physics import training
from rplan.physics.ablation import Variant
from rplan.physics.params import PhysicsParams
from rplan.physics.runs import run_chunk
from rplan.physics.suites import unseen_suite
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.growth import TARGET_COLUMNS
from rplan.store import artefact
from rplan.store.catalog import LEARNING_CURVE, TRAINING_EPISODES, Catalog

from conftest import copy_data, rplan_cli

GROW = {"growth.episodes": 12, "growth.block": 4, "growth.batch": 4, "growth.workers": 1}
#: Rule (c) uncapped: its added states are their own targets (success-gated ones target a plan state).
LABELLED = {**GROW, "growth.rule": "search_labelled", "growth.cap": 0}
EXPORT_EPISODES = 50


@pytest.fixture(scope="module")
def grown(tiny_data, tmp_path_factory):
    data = copy_data(tiny_data, tmp_path_factory.mktemp("grow") / "data")
    return data, local.grow_plan("tiny", GROW, str(data))


@pytest.fixture(scope="module")
def grown_labelled(grown):
    data, _ = grown
    return data, local.grow_plan("tiny", LABELLED, str(data))


def test_grow_publishes_a_new_plan_with_its_provenance(grown, tiny_data):
    data, r = grown
    cat = Catalog(data)
    parent_id = cat.latest_set("tiny").variants["radius"]
    assert r["parent_plan_id"] == parent_id and r["plan_id"] != parent_id and not r["reused"]
    m = artefact.read_manifest(cat.plan_dir(r["plan_id"]))
    assert m["kind"] == "plan" and m["parent_plan_id"] == parent_id and m["growth_rule"] == "success_gated"
    assert m["variant"] == "grown-success_gated" and m["training"]["episodes"] == 12
    artefact.check(cat.plan_dir(r["plan_id"]))  # sealed like every artefact
    artefact.check(cat.plan_dir(parent_id))  # the parent is never written over
    g = PL.load_plan(cat.plan_dir(r["plan_id"]))
    parent = PL.load_plan(cat.plan_dir(parent_id))
    assert g.provenance["parent_plan_id"] == parent_id and g.provenance["growth"]["rule"] == "success_gated"
    added = g.prototypes.dropna(subset=["episode"])
    assert len(added) == len(g.prototypes) - len(parent.prototypes) == r["added_states"]
    eps = pd.read_parquet(cat.plan_dir(r["plan_id"]) / TRAINING_EPISODES)
    assert set(added.episode.astype(int)) <= set(eps.episode[eps.success])  # success-gated
    assert set(added.rule) <= {"success_gated"} and (added.tick >= 0).all()
    curve = pd.read_parquet(cat.plan_dir(r["plan_id"]) / LEARNING_CURVE)
    assert curve.episodes.tolist() == [4, 4, 4] and curve.successes.sum() == eps.success.sum()


def test_an_unchanged_run_reuses_and_the_same_spec_gives_the_same_bytes(grown, tiny_data, tmp_path):
    data, r = grown
    again = local.grow_plan("tiny", GROW, str(data))
    assert again["reused"] and again["plan_id"] == r["plan_id"]
    other = copy_data(tiny_data, tmp_path / "data")
    r2 = local.grow_plan("tiny", GROW, str(other))
    assert r2["plan_id"] == r["plan_id"] and not r2["reused"]
    a, b = Catalog(data).plan_dir(r["plan_id"]), Catalog(other).plan_dir(r2["plan_id"])
    for name in ("filters.parquet", LEARNING_CURVE, TRAINING_EPISODES):
        if (a / name).exists():
            assert (a / name).read_bytes() == (b / name).read_bytes(), name
    r3 = local.grow_plan("tiny", {**GROW, "growth.seed": 1}, str(other))
    assert r3["plan_id"] != r["plan_id"]


def test_the_grown_plan_validates_frozen_like_any_plan(grown):
    data, r = grown
    out = local.validate_plan(plan=r["plan_id"], preset="tiny", data_dir=str(data),
                              overrides={"validation.seed": 1000})
    m = artefact.read_manifest(Path(out["run_dir"]))
    assert out["plan_id"] == r["plan_id"] == m["plan_id"] and m["seed"] == 1000
    assert Path(out["run_dir"]).parent == Catalog(data).runs_dir(r["plan_id"])


def test_growth_spec_refusals_are_one_line(tmp_path):
    for args, words in ((["--rule", "nope"], "growth.rule"), (["--set", "growth.seed=1000"], "tuning seed"),
                        (["--parent", "nowhere:radius"], "no preset 'nowhere'")):
        r = rplan_cli("grow", "--spec", "tiny", *args, data=tmp_path / "d")
        assert r.returncode == 2 and words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "d" / "plans").exists()


def test_a_build_grows_only_when_asked():
    assert not load_spec("paper").growth.enabled and not load_spec("tiny").growth.enabled


def test_the_dashboard_shows_the_grown_plan_beside_its_parent(grown):
    data, r = grown
    page = dashboards.preset_page(data, "tiny")
    dashboards.build(data, presets=["tiny"], force=True)
    html = page.read_text()
    section = html[html.index('id="growth"'):html.index('id="transitions"')]
    assert r["plan_id"][:12] in section and r["parent_plan_id"][:12] in section
    assert "learning-curve" in section and "success_gated" in section


def test_scheduled_regeneration_includes_growth(tmp_path, monkeypatch):
    from pipeline import deployments as D  # deferred: Prefect, for this test only

    monkeypatch.delenv(D.GROW_CRON_ENV, raising=False)
    deps, _ = D.build_deployments(tmp_path / "data")
    grow = {f"{d.flow_name}/{d.name}": d for d in deps}["grow-plan/paper-sample"]
    assert grow.entrypoint == "pipeline.flows.grow_plan"
    assert grow.parameters["overrides"] == {"growth.parent": "paper-sample:radius"}
    assert grow.schedules[0].schedule.cron == D.DEFAULT_GROW_CRON
    monkeypatch.setenv(D.GROW_CRON_ENV, "off")
    deps, _ = D.build_deployments(tmp_path / "data")
    assert {f"{d.flow_name}/{d.name}": d for d in deps}["grow-plan/paper-sample"].schedules == []


def test_the_cap_key_reaches_the_filters(grown, grown_labelled):
    """``growth.cap``: unset, the rule's cap (and the grown plan id it had before the key); 0 no cap;
    1, no filter of the tiny plan takes a state (each holds one already)."""
    data, r = grown
    assert "cap" not in load_spec("tiny").growth.model_dump()  # unset: the key is not in the growth key
    capped = local.grow_plan("tiny", {**GROW, "growth.cap": 1}, str(data))
    assert capped["plan_id"] != r["plan_id"] and capped["added_states"] == 0 < r["added_states"]
    _, lab = grown_labelled
    m = artefact.read_manifest(Catalog(data).plan_dir(lab["plan_id"]))
    assert m["growth_rule"] == "search_labelled" and lab["added_states"] > 0


def _engines_run_as_the_plan(plan_dir: Path, tmp_path: Path) -> int:
    """The grown plan at ``plan_dir``, exported to BehaviorTree.CPP and py_trees: 50 unseen episodes of
    the reactive rung through each engine equal the direct run tick for tick; its added states."""
    plan = PL.load_plan(plan_dir)
    added = plan.prototypes.episode.notna().to_numpy()
    doc = btcpp.write_btcpp(plan, tmp_path / plan.plan_id[:8])
    assert btcpp.read_btcpp(doc).plan_id == plan.plan_id
    back = btcpp.read_btcpp(doc)
    pd.testing.assert_frame_equal(back.prototypes[list(TARGET_COLUMNS)], plan.prototypes[list(TARGET_COLUMNS)])
    world = load_spec("tiny").world
    evals = unseen_suite(np.random.default_rng(1000), EXPORT_EPISODES,
                         map_bounds=(0.0, 0.0, float(world.width_px), float(world.height_px)))
    v = Variant("grown", "rung", "", training.TRAINING_RUNG)
    direct, params = v.make(PhysicsParams(), plan=plan)
    want = run_chunk(evals, range(len(evals)), direct, params, 1000, record_trace_for=True)
    assert want[0].decisions.sum() > len(evals)
    for name, agent in (("btcpp", BTCppAgent(doc)), ("pytrees", PyTreesAgent(doc))):
        engine, eparams = v.make(PhysicsParams(), plan=agent)
        assert eparams == params, name  # the document's execution parameters are the plan's
        got = run_chunk(evals, range(len(evals)), engine, params, 1000, record_trace_for=True)
        pd.testing.assert_frame_equal(got[0], want[0], check_exact=True, obj=f"{name} metrics")
        assert sorted(got[1]) == sorted(want[1])
        for ci in want[1]:
            pd.testing.assert_frame_equal(got[1][ci], want[1][ci], check_exact=True, obj=f"{name} episode {ci}")
    return int(added.sum())


def test_a_grown_plan_exports_and_runs_the_same_through_both_engines(grown, grown_labelled, tmp_path):
    """Both kinds of added state: success-gated ones (each runs to the plan state it was matched to) and
    rule (c)'s (each its own target, a lattice state of the search)."""
    data, r = grown
    _, lab = grown_labelled
    cat = Catalog(data)
    for plan_id, own_target in ((r["plan_id"], False), (lab["plan_id"], True)):
        plan = PL.load_plan(cat.plan_dir(plan_id))
        policy = FilterPolicy().fit(plan)
        added = np.flatnonzero(plan.prototypes.episode.notna().to_numpy())
        own = policy.target_index_[added] == added
        assert len(added) and (own.all() if own_target else not own.any()), plan_id
        assert _engines_run_as_the_plan(cat.plan_dir(plan_id), tmp_path) == len(added)
