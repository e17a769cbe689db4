"""Issue 13: the plan as a BehaviorTree.CPP v4 document and a py_trees tree, run by the real engines.

Issue 21 (6): the documents carry the plan's selection and execution parameters, the engines return
the winning filter state with each decision, and the ``reactive`` rung run through them is the same run.
"""

import importlib.util
import time
import xml.etree.ElementTree as ET

import numpy as np
import pandas as pd
import py_trees
import pytest

from rplan import plan as PL
from rplan.export import btcpp, nodes
from rplan.export.engine import BTCppAgent
from rplan.export.pytrees import PyTreesAgent, build_tree, tree_text, write_pytrees
from rplan.lattice import search, transitions
from rplan.lattice.cspace import STATE_COLUMNS, features
from rplan.lattice.world import World
from rplan.physics import ablation
from rplan.physics.agents import run_episode
from rplan.physics.bodies import EpisodeConfig
from rplan.physics.params import PhysicsParams
from rplan.physics.runs import episode_seed, run_chunk
from rplan.physics.suites import lattice_suite, unseen_suite
from rplan.plan.filter_policy import FilterPolicy
from rplan.plan.io import INLINE_LIMIT
from rplan.plan.paper_sample import paper_sample_configs

BUILTIN = {"Sequence", "ReactiveFallback", "SubTree"}
HELD_OUT_SEED = 913  # the pipeline's validation suites use seed 0


@pytest.fixture(scope="module")
def plan():
    w = World()
    df = pd.concat([transitions.transitions_table(p).to_pandas() for p in search.solve(w, paper_sample_configs(w))])
    return PL.make_plan(df, w, provenance={"spec": "paper-sample", "preset": "paper-sample", "variant": "radius"})


@pytest.fixture(scope="module")
def exported(plan, tmp_path_factory):
    return btcpp.write_btcpp(plan, tmp_path_factory.mktemp("bt"))


@pytest.fixture(scope="module")
def bt_agent(exported):
    return BTCppAgent(exported)


@pytest.mark.parametrize("inline_limit", [INLINE_LIMIT, 0])
def test_export_import_same_plan_id(plan, tmp_path, inline_limit):
    x = btcpp.write_btcpp(plan, tmp_path, inline_limit=inline_limit)
    sidecar = tmp_path / btcpp.SIDECAR_FILE
    assert sidecar.exists() == (inline_limit == 0)
    back = btcpp.read_btcpp(x)
    assert back.plan_id == plan.plan_id
    pd.testing.assert_frame_equal(back.prototypes, plan.prototypes)
    pd.testing.assert_frame_equal(back.dbms, plan.dbms)
    root = ET.parse(x).getroot()
    assert root.find("PlanMetadata").get("plan_id") == plan.plan_id
    assert plan.plan_id in x.read_text().split("\n")[1]  # the header comment states it too
    perceive = root.find(".//SubTree[@ID='Perceive']")
    assert perceive.get("filters") == ("inline" if inline_limit else btcpp.SIDECAR_FILE)


def test_import_rejects_edits(plan, tmp_path):
    x = btcpp.write_btcpp(plan, tmp_path, inline_limit=0)
    text = x.read_text()
    x.write_text(text.replace('ID="DBM_Forward"', 'ID="DBM_TurnLeft"', 1))  # one DBM's behaviour changed
    with pytest.raises(ValueError, match="plan_id"):
        btcpp.read_btcpp(x)
    x.write_text(text)
    protos = plan.prototypes.copy()
    protos.loc[0, "d_rb"] += 1.0
    protos.to_parquet(tmp_path / btcpp.SIDECAR_FILE)
    with pytest.raises(ValueError, match="filters_sha256"):
        btcpp.read_btcpp(x)
    x = btcpp.write_btcpp(plan, tmp_path)
    text = x.read_text()
    x.write_text(text.replace('box_weight="0.5"', 'box_weight="0.25"', 1))  # a parameter port edited
    with pytest.raises(ValueError, match="box_weight=0.25 differ from the plan's box_weight=0.5"):
        btcpp.read_btcpp(x)
    x.write_text(text.replace(' min_turn_deg="10.0"', "", 1))  # one dropped, the others kept
    with pytest.raises(ValueError, match="min_turn_deg=None"):
        btcpp.read_btcpp(x)


def test_document_states_the_plans_parameters(plan, exported, tmp_path):
    """angle_weight and plan.params["execution"] are ports of the Perceive SubTree (and on the py_trees
    blackboard); an export from before them still reads, with no execution parameters."""
    execution = plan.params["execution"]
    assert set(execution) == set(nodes.EXECUTION_KEYS)
    want = {"angle_weight": plan.angle_weight, **execution}
    perceive = ET.parse(exported).getroot().find(f".//SubTree[@ID='{btcpp.PERCEIVE_TREE}']")
    assert {k: float(perceive.get(k)) for k in nodes.PARAM_KEYS} == want
    assert btcpp.document_parameters(exported) == want
    bt_agent, pt = BTCppAgent(exported), PyTreesAgent(exported)
    assert bt_agent.parameters == pt.parameters == want and bt_agent.execution == pt.execution == execution
    robot = py_trees.blackboard.Client(name="robot stack", namespace=pt.namespace)  # what a robot reads
    for k in nodes.PARAM_KEYS:
        robot.register_key(k, access=py_trees.common.Access.READ)
        assert robot.get(k) == want[k]
    assert ablation.plan_execution(bt_agent) == ablation.plan_execution(FilterPolicy().fit(plan))
    old = tmp_path / btcpp.XML_FILE  # the document as exported before the parameter and target ports
    root = ET.parse(exported).getroot()
    gone = (*nodes.PARAM_KEYS, *nodes.TARGET_KEYS)
    for k in gone:
        del root.find(f".//SubTree[@ID='{btcpp.PERCEIVE_TREE}']").attrib[k]
    model = root.find(f"TreeNodesModel/SubTree[@ID='{btcpp.PERCEIVE_TREE}']")
    for port in [q for q in model if q.get("name") in gone]:
        model.remove(port)
    ET.ElementTree(root).write(old)
    assert btcpp.read_btcpp(old).plan_id == plan.plan_id
    a, b = BTCppAgent(old), PyTreesAgent(old)
    assert a.parameters == b.parameters == {} and a.execution is b.execution is None
    state = plan.prototypes[list(STATE_COLUMNS)].to_numpy()[0]
    got = a.select(state)
    assert got["target"] is None and got["dbm"] == b.select(state)["dbm"]  # BT.CPP: no target without the ports


def test_xml_well_formed_and_every_node_declared(plan, exported):
    root = ET.parse(exported).getroot()
    assert root.get("BTCPP_format") == "4" and root.get("main_tree_to_execute") == btcpp.MAIN_TREE
    trees = {t.get("ID"): t for t in root.findall("BehaviorTree")}
    model = root.find("TreeNodesModel")
    declared = {m.get("ID"): m for m in model}
    kinds = {m.get("ID"): m.tag for m in model}
    used = {el.tag for t in trees.values() for el in t.iter()} - {"BehaviorTree"}
    custom = used - BUILTIN
    assert custom == set(nodes.CUSTOM_NODES)
    assert all(kinds[n] == ("Condition" if n == nodes.IS_NEAREST else "Action") for n in custom)
    subtrees = [el for t in trees.values() for el in t.iter("SubTree")]
    assert len([s for s in subtrees if s.get("ID").startswith("DBM_")]) == len(plan.dbms)
    for s in subtrees:
        sid = s.get("ID")
        assert sid in trees and kinds.get(sid) == "SubTree", sid
        ports = {p.get("name") for p in declared[sid]}
        assert set(s.attrib) - {"ID", "name", "_autoremap"} <= ports, sid
    assert set(trees) - {btcpp.MAIN_TREE} <= set(declared)


def _states(plan, n, rng):
    """n/3 lattice states, n/3 noisy lattice states, the rest off the state manifold."""
    k = n // 3
    cfg = lattice_suite(rng, k)
    lat = features(cfg[["robot_x", "robot_y"]].to_numpy(), cfg.heading_deg.to_numpy(),
                   cfg[["box_x", "box_y"]].to_numpy(), cfg[["goal_x", "goal_y"]].to_numpy())
    noisy = lat + rng.normal(0, [3, 8, 3, 8, 3, 8], lat.shape)
    noisy[:, 0::2] = np.abs(noisy[:, 0::2])
    m = n - 2 * k
    off = np.column_stack([rng.uniform(0, 300, m), rng.uniform(-180, 180, m), rng.uniform(0, 300, m),
                           rng.uniform(-180, 180, m), rng.uniform(0, 300, m), rng.uniform(-180, 180, m)])
    return np.concatenate([lat, noisy, off])


def test_engines_choose_the_policys_dbm_on_10000_states(plan, exported, bt_agent):
    s = _states(plan, 10_000, np.random.default_rng(HELD_OUT_SEED))
    policy = FilterPolicy().fit(plan)
    want = policy.select_many(s)
    assert (want["prototype"] >= 0).all()
    assert len(np.unique(want["dbm_index"])) > len(plan.dbms) // 2  # the sample exercises most DBMs
    pt = PyTreesAgent(exported)
    for name, agent in (("btcpp", bt_agent), ("pytrees", pt)):
        got = pd.DataFrame([agent.select(x) for x in s])
        for col in ("sbm", "dbm", "behaviour"):
            bad = np.flatnonzero(got[col].to_numpy() != want[col])
            assert not len(bad), f"{name}: {col} differs on {len(bad)} states, first {s[bad[0]]}"
        np.testing.assert_array_equal(got.distance.to_numpy(), want["distance"])
        np.testing.assert_array_equal(np.array(got.target.tolist()), policy.prototypes_[want["prototype"]])
    assert bt_agent.ticks >= 10_000 and pt.ticks == 10_000


def _held_out_configs(n):
    rng = np.random.default_rng(HELD_OUT_SEED)
    a = lattice_suite(rng, n // 2)
    b = unseen_suite(rng, n - n // 2)
    b.loc[b.index[:5], ["noise_dist_px", "noise_angle_deg"]] = [2.0, 3.0]  # a few noisy episodes
    return pd.concat([a, b], ignore_index=True)


def test_physics_episodes_tick_for_tick(plan, bt_agent):
    direct = FilterPolicy().fit(plan)
    outcomes = []
    for i, row in _held_out_configs(50).iterrows():
        cfg = EpisodeConfig.from_mapping(row)
        seed = episode_seed(HELD_OUT_SEED, i)
        a = run_episode(cfg, direct, rng=np.random.default_rng(seed), record_trace=True)
        b = run_episode(cfg, bt_agent, rng=np.random.default_rng(seed), record_trace=True)
        assert a.to_record() == b.to_record(), f"episode {i}"
        pd.testing.assert_frame_equal(a.trace, b.trace)
        outcomes.append((a.success, a.decisions))
    assert sum(ok for ok, _ in outcomes) >= 10 and sum(d for _, d in outcomes) > 500


REACTIVE_EPISODES = 50


class _WithoutTarget:
    """An engine agent whose decisions lose their target (the agents before issue 21): the control."""

    def __init__(self, agent) -> None:
        self.agent, self.base_ = agent, agent.base_

    def select(self, state) -> dict:
        return {k: v for k, v in self.agent.select(state).items() if k != "target"}


def _assert_same_run(name, want, got):
    (wm, wt), (gm, gt) = want, got
    pd.testing.assert_frame_equal(gm, wm, check_exact=True, obj=f"{name} metrics")
    assert sorted(gt) == sorted(wt) == list(range(len(wm)))
    for ci in wt:
        pd.testing.assert_frame_equal(gt[ci], wt[ci], check_exact=True, obj=f"{name} trace of episode {ci}")


def test_reactive_rung_through_the_engines_is_the_same_run(plan, exported):
    """50 unseen episodes (5 noisy) of the headline rung: the plan's FilterPolicy through Variant.make, and
    the exported document ticked by BehaviorTree.CPP and by py_trees, with the execution parameters the
    document states: equal metrics and traces, tick for tick. Without the target the run differs."""
    variant = ablation.Variant("reactive", "rung", "", "reactive")
    params = variant.make(PhysicsParams(), plan=plan)[1]
    assert params.executor.target_frame == "prototype" and params.executor.perception == "raw"
    rng = np.random.default_rng(HELD_OUT_SEED)
    configs = unseen_suite(rng, REACTIVE_EPISODES)
    configs.loc[configs.index[:5], ["noise_dist_px", "noise_angle_deg"]] = [2.0, 3.0]
    idx = range(len(configs))

    def run(policy):
        t = time.perf_counter()
        agent, prm = variant.make(PhysicsParams(), plan=policy)
        out = run_chunk(configs, idx, agent, prm, HELD_OUT_SEED, record_trace_for=True)
        return out, time.perf_counter() - t

    (direct, t_direct) = run(plan)
    m = direct[0]
    ticks = sum(len(t) for t in direct[1].values())
    assert 10 <= m.success.sum() < len(m) and m.decisions.sum() > 500 and (m.prov_plan == m.decisions).all()
    engines = {"btcpp": BTCppAgent(exported), "pytrees": PyTreesAgent(exported)}
    seconds = {}
    for name, agent in engines.items():
        assert variant.make(PhysicsParams(), plan=agent)[1] == params  # the document's parameters, the plan's
        got, seconds[name] = run(agent)
        _assert_same_run(name, direct, got)
        assert agent.ticks == m.decisions.sum()
    (control, _), _ = run(_WithoutTarget(BTCppAgent(exported)))
    assert not control.equals(m)
    print(f"\nreactive rung, {len(m)} unseen episodes (seed {HELD_OUT_SEED}, 5 noisy), paper-sample plan "
          f"({len(plan.dbms)} DBMs; Perceive ports {btcpp.document_parameters(exported)}): "
          f"{int(m.success.sum())} successes, {int(m.decisions.sum())} decisions, {ticks} trace rows; "
          f"BehaviorTree.CPP and py_trees equal the direct run tick for tick (direct {t_direct:.1f} s, "
          f"btcpp {seconds['btcpp']:.1f} s, pytrees {seconds['pytrees']:.1f} s); without the target: "
          f"{int(control.success.sum())} successes, {int(control.decisions.sum())} decisions")


def test_no_dbm_fires_is_an_error(exported):
    agent = BTCppAgent(exported)
    agent.perception.nearest = lambda state: (999, 1, 0.0, None)  # no DBM of the tree matches
    with pytest.raises(nodes.TickFailure, match="no DBM fired"):
        agent.select(np.zeros(6))


def test_pytrees_display_and_module(plan, exported, tmp_path):
    root, _, _ = build_tree(exported)
    text = tree_text(root)
    for r in plan.dbms.itertuples():
        assert f"{nodes.IS_NEAREST} {r.sbm}.{r.dbm}" in text
        assert f"{nodes.action_for(r.behaviour)} {r.sbm}.{r.dbm}" in text
    assert text.count(nodes.IS_NEAREST) == len(plan.dbms)
    mod_path = write_pytrees(plan, tmp_path)
    spec = importlib.util.spec_from_file_location("bm_tree_generated", mod_path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    agent = mod.build()
    assert agent.plan.plan_id == plan.plan_id
    state = plan.prototypes[list(STATE_COLUMNS)].to_numpy()[-1]
    sel = FilterPolicy().fit(plan).select(state)
    got = agent.select(state)
    assert (got["sbm"], got["dbm"], got["behaviour"]) == (sel.sbm, sel.dbm, sel.behaviour_code)


def test_cli_export_and_show_tree(plan, tmp_path, capsys):
    from pipeline.cli import main

    PL.save_plan(plan, tmp_path / "plan")
    for fmt in ("btcpp", "pytrees"):
        out = tmp_path / fmt
        assert main(["plan", "export", str(tmp_path / "plan"), "--format", fmt, "--out", str(out),
                     "--data-dir", str(tmp_path / "data")]) == 0
        assert btcpp.read_btcpp(out / btcpp.XML_FILE).plan_id == plan.plan_id
    assert (tmp_path / "pytrees" / "bm_tree.py").is_file()
    capsys.readouterr()
    assert main(["plan", "show", str(tmp_path / "plan"), "--tree", "--data-dir", str(tmp_path / "data")]) == 0
    shown = capsys.readouterr().out
    assert plan.plan_id in shown and shown.count(nodes.IS_NEAREST) == len(plan.dbms)
