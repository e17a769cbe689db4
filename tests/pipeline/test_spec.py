import os
import pickle
import subprocess
import sys

import pytest
from conftest import REPO

from pipeline.presets import preset_names
from pipeline.spec import SpecError, load_spec
from rplan.physics.params import PhysicsParams

RPLAN = [sys.executable, "-m", "pipeline.cli"]


def test_presets_load():
    assert "paper" in preset_names()
    s = load_spec("paper")
    assert s.world.margin == 2 and s.search.solver == "exact"
    assert s.angle_weight == pytest.approx(20 / 45)
    assert load_spec("paper").dataset_id() == s.dataset_id()


def test_override_changes_dataset_id_but_chunking_does_not():
    a = load_spec("paper")
    assert load_spec("paper", ["search.solver=astar"]).dataset_id() != a.dataset_id()
    assert load_spec("paper", ["search.chunk_goals=7"]).dataset_id() == a.dataset_id()


BAD = [
    (["world.cell_px=7"], "cell_px"),
    (["world.width_px=-10"], "world.width_px"),
    (["world.margin=-1"], "world.margin"),
    (["configurations.mode=sample", "configurations.n=400000"], "configurations.n"),
    (["search.solver=dijkstra"], "search.solver"),
    (["search.angle_weight=0"], "search.angle_weight"),
    (["configurations.mode=file", "configurations.file=/nonexistent.csv"], "configurations.file"),
    (["nonsense.key=1"], "nonsense"),
    (["configurations.mode=sample"], "needs n"),
]


@pytest.mark.parametrize("overrides,field", BAD)
def test_bad_values_name_the_field(overrides, field):
    with pytest.raises(SpecError) as e:
        load_spec("paper", overrides)
    msg = str(e.value)
    assert field in msg and "\n" not in msg


@pytest.mark.parametrize("content,why", [
    ("robot_i,robot_j,heading,box_i,box_j,goal_i\n0,0,0,1,0,2\n", "missing column"),
    ("robot_i,robot_j,heading,box_i,box_j,goal_i,goal_j\n0,0,9,1,0,2,0\n", "heading"),
    ("robot_i,robot_j,heading,box_i,box_j,goal_i,goal_j\n0,0,0,0,0,2,0\n", "robot on the box"),
    ("robot_i,robot_j,heading,box_i,box_j,goal_i,goal_j\n0,x,0,1,0,2,0\n", "not an integer"),
    ("robot_i,robot_j,heading,box_i,box_j,goal_i,goal_j\n0,0,0,1,0,99,0\n", "goal outside"),
])
def test_malformed_configurations_file(tmp_path, content, why):
    f = tmp_path / "c.csv"
    f.write_text(content)
    with pytest.raises(SpecError) as e:
        load_spec("paper", ["configurations.mode=file", f"configurations.file={f}"])
    assert why in str(e.value) and "\n" not in str(e.value)


def test_unknown_preset_and_bad_toml(tmp_path):
    with pytest.raises(SpecError, match="unknown spec"):
        load_spec("no-such-preset")
    f = tmp_path / "bad.toml"
    f.write_text("[world\nx=")
    with pytest.raises(SpecError, match="not valid TOML"):
        load_spec(str(f))


@pytest.mark.parametrize("overrides,field", BAD[:6])
def test_cli_spec_errors_exit_nonzero_and_write_nothing(tmp_path, overrides, field):
    data = tmp_path / "data"
    args = sum((["--set", o] for o in overrides), [])
    r = subprocess.run([*RPLAN, "build", "--data-dir", str(data), *args], cwd=REPO, capture_output=True, text=True,
                       env={**os.environ, "RPLAN_DATA_DIR": str(data)}, timeout=120)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("rplan: error:") and field in lines[0]
    assert not data.exists() or not any(data.rglob("*"))


@pytest.mark.parametrize("override,line", [
    ("plan.consolidation.rho=abc", "spec paper.toml: plan.consolidation.rho: input should be a valid number (got 'abc')"),
    ("plan.closed_loop.sample=0", "spec paper.toml: plan.closed_loop.sample: input should be greater than 0 (got 0); allowed [1, 16000000]"),
    ("world.cell_px=true", "spec paper.toml: world.cell_px: input should be a valid integer (got True)"),
    ("validation.workers=100000",
     "spec paper.toml: validation.workers: input should be less than or equal to 64 (got 100000)"),
])
def test_pass_through_and_strict_errors_read_as_one_dotted_line(override, line):
    with pytest.raises(SpecError) as e:
        load_spec("paper", [override])
    assert str(e.value) == line


# --- ranges (issue 19 part 4): finite, typed and meaningless values -------------------
#: (override, key, value as printed, allowed range as printed)
OUT_OF_RANGE = [
    ("validation.physics.tau=1e9", "validation.physics.tau", "1e+09", "[0, 8) px"),
    ("validation.physics.tau=8.0", "validation.physics.tau", "8 ", "[0, 8) px"),
    ("search.angle_weight=1e308", "search.angle_weight", "1e+308", "[0.000444444, 444.444] px/deg"),
    ("search.angle_weight=1e-4", "search.angle_weight", "0.0001", "[0.000444444, 444.444] px/deg"),
    ("plan.closed_loop.step_factor=1e300", "plan.closed_loop.step_factor", "1e+300", "[1, 100]"),
    ("plan.closed_loop.step_factor=0.5", "plan.closed_loop.step_factor", "0.5", "[1, 100]"),
    ("plan.closed_loop.step_slack=100000", "plan.closed_loop.step_slack", "100000", "[0, 10000]"),
    ("plan.closed_loop.angle_weight=1e3", "plan.closed_loop.angle_weight", "1000", "[0.000444444, 444.444]"),
    ("plan.consolidation.cap=1000000000000000000000000000000", "plan.consolidation.cap",
     "1000000000000000000000000000000", "[1, 4000000]"),
    ("plan.consolidation.cap=1e30", "plan.consolidation.cap", "1e+30", "[1, 4000000]"),
    ("plan.consolidation.seed=4294967296", "plan.consolidation.seed", "4294967296", "[0, 4294967295]"),
    ("plan.consolidation.rho=1e9", "plan.consolidation.rho", "1e+09", "[0, "),
    ("plan.consolidation.max_dense=1000000000", "plan.consolidation.max_dense", "1000000000", "[1, "),
    ("plan.backtrack.tolerance=1", "plan.backtrack.tolerance", "1 ", "[1e-09, 0.0001]"),
    ("plan.backtrack.goal_tolerance=10.0", "plan.backtrack.goal_tolerance", "10 ", "[0, 10) px"),
    ("plan.backtrack.max_levels=40000", "plan.backtrack.max_levels", "40000", "[1, 32767]"),
    ("plan.policy.tie_tolerance=1.0", "plan.policy.tie_tolerance", "1 ", "[0, 0.0001] px"),
    ("plan.context.margin=1e12", "plan.context.margin", "1e+12", "[0, "),
    ("search.tie_tolerance=1e300", "search.tie_tolerance", "1e+300", "[0, 1.98847) px"),
    ("search.max_expansions=5000000", "search.max_expansions", "5000000", "[1, 4000000]"),
    ("search.astar_audit=100000000", "search.astar_audit", "100000000", "[0, 16000000]"),
    ("search.chunk_goals=3000000000", "search.chunk_goals", "3000000000", "[1, 2147483647]"),
    ("configurations.seed=4294967296", "configurations.seed", "4294967296", "[0, 4294967295]"),
    ("validation.seed=4294967296", "validation.seed", "4294967296", "[0, 4294967295]"),
    ("validation.max_episodes=3000000000", "validation.max_episodes", "3000000000", "[1, 2147483647]"),
    ("validation.physics.iterations=1e12", "validation.physics.iterations", "1000000000000.0", "[1, 1000]"),
    ("validation.physics.iterations=1000000000000", "validation.physics.iterations", "1000000000000", "[1, 1000]"),
    ("validation.physics.iterations=2000000000", "validation.physics.iterations", "2000000000", "[1, 1000]"),
    ("validation.physics.noise_dist_px=1e300", "validation.physics.noise_dist_px", "1e+300", "[0, 20] px"),
    ("validation.physics.noise_angle_deg=90.0", "validation.physics.noise_angle_deg", "90 ", "[0, 45] deg"),
    ("validation.physics.robot_radius=1e9", "validation.physics.robot_radius", "1e+09", "(0, 8.68629) px"),
    ("validation.physics.v=1e6", "validation.physics.v", "1e+06", "(0, 420] px/s"),
    ("validation.physics.robot_max_force=1e12", "validation.physics.robot_max_force", "1e+12", "(0, 252000]"),
    ("validation.physics.box_mass=1e6", "validation.physics.box_mass", "1e+06", "[0.1, 1000] mu"),
    ("validation.physics.dt=1e-6", "validation.physics.dt", "1e-06", "[0.000166667, 0.05] s"),
    ("validation.physics.time_limit_s=1e9", "validation.physics.time_limit_s", "1e+09", "(0, 6000] s"),
    ("validation.physics.no_progress_s=100.0", "validation.physics.no_progress_s", "100 ", "(0, 60] s"),
    ("validation.physics.frame_tolerance_px=15.0", "validation.physics.frame_tolerance_px", "15 ", "[0, 10) px"),
    ("world.cell_px=10", "world.cell_px", "10", "(18.3137, 4096] px"),
    ("plan.execution.box_weight=1.5", "plan.execution", "1.5", "[0, 1]"),
    ("plan.execution.min_forward_px=20.5", "plan.execution", "20.5", "[0, cell_px = 20]"),
    ("plan.execution.min_turn_deg=45", "plan.execution", "45", "[0, 45)"),
]


@pytest.mark.parametrize("override,key,value,allowed", OUT_OF_RANGE, ids=[c[0] for c in OUT_OF_RANGE])
def test_out_of_range_is_one_line_with_key_value_and_range(override, key, value, allowed):
    with pytest.raises(SpecError) as e:
        load_spec("tiny", [override])
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"spec tiny.toml: {key}: "), msg
    assert value in msg and allowed in msg, msg


def test_a_huge_world_of_huge_cells_is_refused_with_its_extent():
    big = ["world.width_px=1000000000000", "world.height_px=1000000000000", "world.cell_px=1000000000000",
           "world.margin=0"]
    for extra in ([], ["validation.enabled=false"]):
        with pytest.raises(SpecError) as e:
            load_spec("tiny", big + extra)
        assert "world:" in str(e.value) and "diagonal 1.41421e+12" in str(e.value) and "[0, 4096] px" in str(e.value)


@pytest.mark.parametrize("overrides", [
    ["validation.physics.tau=7.99"], ["search.angle_weight=444.444"], ["search.angle_weight=0.000445"],
    ["plan.closed_loop.step_factor=100.0", "plan.closed_loop.step_slack=10000"], ["plan.closed_loop.step_factor=1.0"],
    ["validation.physics.iterations=1000"], ["validation.physics.noise_dist_px=20.0"], ["search.tie_tolerance=0.99"],
    ["world.cell_px=20", "world.margin=0"], ["validation.enabled=false", "world.cell_px=10"],
    ["validation.physics.no_progress_s=inf"], ["plan.consolidation.cap=4000000"], ["plan.backtrack.max_levels=32767"],
], ids=lambda o: " ".join(o))
def test_range_edges_are_allowed(overrides):
    load_spec("tiny", overrides)


def test_every_preset_is_within_its_ranges_and_keeps_its_ids():
    """Ranges refuse nothing a preset holds, and change no hash (the golden ids of tests/golden)."""
    for name in preset_names():
        load_spec(name)
    assert load_spec("paper").dataset_id() == "87beec5c553e61e4"
    assert load_spec("paper").spec_hash() == "d5887cc3f0cb11e6"  # plan.execution (issue 26), then [growth] (issue 27) joined the spec, then the paper preset chose its [growth] table


def test_the_spec_builds_physics_params_once_and_hands_them_on():
    """``[validation.physics]`` is built into PhysicsParams when the spec is validated; the spec keeps
    the built object (through pickling, as to worker processes) and its table as given."""
    v = load_spec("tiny", ["validation.physics.v=30.0", 'validation.physics.execution="tick"']).validation
    assert isinstance(v.physics_params, PhysicsParams)
    assert v.physics_params == PhysicsParams(v=30.0, execution="tick")
    assert v.physics == {"v": 30.0, "execution": "tick"}
    assert pickle.loads(pickle.dumps(v)).physics_params == v.physics_params
    assert load_spec("tiny").validation.physics_params == PhysicsParams()


#: What validating a spec must not load: the plan's clustering (scikit-learn), KD-trees (scipy.spatial) and the
#: compiled nearest-neighbour kernel (numba); the spec reads only rplan.plan.plan_params.
NOT_FOR_A_SPEC = ("sklearn", "scipy.spatial", "numba")


def test_validating_a_spec_loads_no_clustering_kdtree_or_numba():
    code = ("import sys; from pipeline.spec import load_spec; load_spec('paper');"
            f"print(sorted(m for m in {NOT_FOR_A_SPEC!r} if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
