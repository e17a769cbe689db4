"""Every bad value is refused at the boundary: one ``rplan: error:`` line naming
the field or file, exit 2, no traceback, nothing written, before any work.

Spec values go through ``rplan build`` (which would write under the data dir
at once if it got past the spec); ``--configs`` files and plans through
``rplan validate``; outputs through ``rplan plan predict``. All in-process.
"""

import math

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from pipeline import plan_steps
from pipeline.cli import main
from pipeline.spec import MAX_CONFIGURATIONS, SpecError, load_spec
from rplan import plan as PL
from rplan.lattice import configurations, search, transitions
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import World
from rplan.plan.io import resolve_plan_dir

PROV = {"spec": "small", "spec_hash": "abc", "transitions_dataset_id": "ds-1", "method": "leader",
        "code_version": "0.1.0", "created_at": "2026-01-01T00:00:00Z"}


def refused(capsys, argv, *needles) -> str:
    """Run the CLI; assert exit 2 and exactly one error line holding every needle."""
    code = main([str(x) for x in argv])
    cap = capsys.readouterr()
    lines = cap.err.strip().splitlines()
    assert code == 2, (code, cap.err)
    assert len(lines) == 1 and lines[0].startswith("rplan: error:"), cap.err
    assert "Traceback" not in cap.err + cap.out
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def nothing_under(d) -> bool:
    return not d.exists() or not any(d.rglob("*"))


# --- spec values -------------------------------------------------------------
BAD_SPEC = [
    (["plan.closed_loop.sample=-3"], ["plan.closed_loop.sample", "greater than 0"]),
    (["plan.closed_loop.sample=0"], ["plan.closed_loop.sample"]),
    (["plan.closed_loop.sample=true"], ["plan.closed_loop.sample", "integer"]),
    (["plan.closed_loop.step_factor=inf"], ["plan.closed_loop.step_factor", "finite"]),
    (["plan.closed_loop.typo=1"], ["plan.closed_loop.typo"]),
    (["search.angle_weight=inf"], ["search.angle_weight", "finite"]),
    (["search.tie_tolerance=inf"], ["search.tie_tolerance", "finite"]),
    (["search.tie_tolerance=nan"], ["search.tie_tolerance", "finite"]),
    (["search.max_expansions=true"], ["search.max_expansions", "integer"]),
    (["search.astar_audit_seed=1.5"], ["search.astar_audit_seed", "integer"]),
    (["world.width_px=1e12"], ["world.width_px", "integer"]),
    (["world.width_px=1000000000000"], ["world:", "configurations", "GiB", f"limit is {MAX_CONFIGURATIONS:,}"]),
    (["world.width_px=400", "world.height_px=300"], ["world:", "configurations", "GiB", "limit is"]),
    (["world.margin=5000"], ["world:", "lattice states", "limit is"]),
    (["world.cell_px=true"], ["world.cell_px", "integer"]),
    (["world.height_px=0"], ["world.height_px"]),
    (['plan.consolidation.rho="abc"'], ["plan.consolidation.rho", "valid number", "'abc'"]),
    (["plan.consolidation.rho=abc"], ["plan.consolidation.rho", "valid number"]),
    (["plan.consolidation.rho=inf"], ["plan.consolidation.rho", "finite"]),
    (["plan.consolidation.cap=0"], ["plan.consolidation.cap"]),
    (["plan.consolidation.method=ward"], ["plan.consolidation", "ward"]),
    (["plan.consolidation.nope=1"], ["plan.consolidation.nope"]),
    (["plan.backtrack.tolerance=inf"], ["plan.backtrack.tolerance"]),
    (["plan.backtrack.max_levels=0"], ["plan.backtrack.max_levels"]),
    (["plan.policy.online=1"], ["plan.policy.online", "boolean"]),
    (["plan.policy.rebuild_every=0"], ["plan.policy.rebuild_every"]),
    (["plan.context.margin=nan"], ["plan.context.margin"]),
    (['plan.variants=["ward"]'], ["plan.variants.0"]),
    (["plan.enabled=1"], ["plan.enabled", "boolean"]),
    (["extract.path_steps=1"], ["extract.path_steps", "boolean"]),
    (["validation.workers=100000"], ["validation.workers", "64"]),
    (["validation.workers=0"], ["validation.workers"]),
    (["runner.workers=100000"], ["runner.workers", "64"]),
    (["validation.lattice=100000"], ["validation:", "episodes", "min", "max_episodes = 20,000"]),
    (["validation.max_episodes=10"], ["validation:", "22 episodes", "max_episodes = 10 "]),
    (["validation.variant_fraction=2"], ["validation.variant_fraction"]),
    (["validation.chunk_episodes=0"], ["validation.chunk_episodes"]),
    (["validation.physics.tau=-1"], ["validation.physics", "tau"]),
    (['validation.physics.dt="fast"'], ["validation.physics.dt", "valid number"]),
    (["validation.physics.no_progress_s=nan"], ["validation.physics.no_progress_s", "NaN"]),
    (["validation.physics.iterations=true"], ["validation.physics.iterations", "integer"]),
    (["validation.physics.warp=9"], ["validation.physics.warp"]),
    (["configurations.seed=-1"], ["configurations.seed"]),
    (["configurations.mode=sample", "configurations.n=0"], ["configurations.n"]),
    (["runner.kind=mpi"], ["runner.kind"]),
    (["name=../../../escaped"], ["name", "'../../../escaped' is not a preset name"]),  # it names files
    (["name=<img src=x onerror=alert(1)>"], ["name", "is not a preset name"]),
    (["name=tiny/x"], ["name", "is not a preset name"]),
]


@pytest.mark.parametrize("overrides,needles", BAD_SPEC, ids=[" ".join(o) for o, _ in BAD_SPEC])
def test_bad_spec_value_refused_before_anything_is_written(capsys, tmp_path, overrides, needles):
    data = tmp_path / "data"
    argv = ["build", "--spec", "tiny", "--data-dir", data, *[x for o in overrides for x in ("--set", o)]]
    refused(capsys, argv, *needles)
    assert not data.exists()


def test_limits_allow_what_they_should():
    """The size limit admits 240 x 160 px at 20 px cells; inf disables physics checks where documented."""
    big = load_spec("paper", ["world.width_px=240", "world.height_px=160"])
    assert configurations.population_size(big.world.build()) == 117 * 8 * 116 * 116
    assert math.isinf(load_spec("tiny", ["validation.physics.no_progress_s=inf"]).validation.physics["no_progress_s"])
    assert load_spec("tiny", ["validation.lattice=30000", "validation.max_episodes=40000"]).validation.lattice == 30000
    assert load_spec("tiny", ["validation.workers=64"]).validation.workers == 64
    assert load_spec("tiny", ["plan.consolidation.rho=20"]).plan.consolidation == {"rho": 20}


def test_spec_errors_are_one_line_even_when_many_fields_are_bad():
    with pytest.raises(SpecError) as e:
        load_spec("tiny", ["world.cell_px=true", "search.tie_tolerance=inf", "plan.consolidation.rho=abc"])
    msg = str(e.value)
    assert "\n" not in msg and "world.cell_px" in msg and "[+2 more]" in msg


# --- --configs files -----------------------------------------------------------
GOOD_ROW = {"robot_x": 0.0, "robot_y": 0.0, "heading_deg": 0.0, "box_x": 20.0, "box_y": 0.0, "goal_x": 40.0, "goal_y": 20.0}


def _rows(n=1, **cols):
    df = pd.DataFrame([GOOD_ROW] * n)
    for k, v in cols.items():
        df[k] = v
    return df


BAD_CONFIGS = [
    ("goal_is_box", _rows(goal_x=20.0, goal_y=0.0), ["row 0", "already on the goal", "tau"]),
    ("goal_within_tau", _rows(2, goal_x=[40.0, 23.0], goal_y=[20.0, 1.0]), ["row 1", "already on the goal"]),
    ("duplicate_config_index", _rows(3, config_index=[4, 7, 4]), ["config_index row 2", "duplicate 4", "row 0"]),
    ("negative_config_index", _rows(2, config_index=[0, -1]), ["config_index row 1"]),
    ("fractional_config_index", _rows(2, config_index=[0, 1.5]), ["config_index row 1"]),
    ("inf_robot_x", _rows(2, robot_x=[0.0, math.inf]), ["column robot_x row 1", "infinite"]),
    ("nan_goal_y", _rows(2, goal_y=[20.0, math.nan]), ["column goal_y row 1", "NaN"]),
    ("inf_kick_time", _rows(kick_t_s=math.inf), ["column kick_t_s row 0", "infinite"]),
    ("nan_mass_scale", _rows(box_mass_scale=math.nan), ["column box_mass_scale row 0"]),
    ("too_many_rows", _rows(20_001), ["20,001 rows", "min", "limit is 20,000", "validation.max_episodes"]),
]


#: Values of the right type outside their range (issue 19 part 4).
BAD_RANGES = [
    ("negative_kick_time", _rows(kick_t_s=-5.0), ["column kick_t_s row 0", "-5 ", "[0, 60] s"]),
    ("kick_after_the_episode", _rows(kick_t_s=61.0), ["column kick_t_s row 0", "61", "[0, 60] s"]),
    ("huge_kick", _rows(kick_t_s=1.0, kick_ix=1e12, kick_iy=1e12), ["kick_ix, kick_iy row 0", "1.41421e+12",
                                                                      "[0, 960] mu px/s"]),
    ("huge_heading", _rows(heading_deg=1e300), ["column heading_deg row 0", "1e+300", "[-360, 360] deg"]),
    ("huge_noise", _rows(noise_dist_px=1e300), ["column noise_dist_px row 0", "1e+300", "[0, 20] px"]),
    ("far_robot", _rows(robot_x=1e9), ["column robot_x row 0", "1e+09", "[-60, 120] px"]),
    ("far_goal", _rows(2, goal_y=[20.0, -1e9]), ["column goal_y row 1", "-1e+09", "[-60, 100] px"]),
    ("huge_mass_scale", _rows(box_mass_scale=1e9), ["column box_mass_scale row 0", "1e+09", "[0.05, 500]"]),
    ("huge_friction_scale", _rows(friction_scale=1e9), ["column friction_scale row 0", "1e+09", "[0, "]),
]


@pytest.mark.parametrize("name,df,needles", BAD_CONFIGS + BAD_RANGES, ids=[c[0] for c in BAD_CONFIGS + BAD_RANGES])
def test_bad_configs_file_refused_before_any_work(capsys, tmp_path, name, df, needles):
    f = tmp_path / f"{name}.csv"
    df.to_csv(f, index=False)
    data = tmp_path / "data"
    refused(capsys, ["validate", "--preset", "tiny", "--configs", f, "--data-dir", data], f.name, *needles)
    assert not data.exists()


def test_configs_row_limit_follows_the_spec(capsys, tmp_path):
    f = tmp_path / "c.parquet"
    _rows(26).to_parquet(f)
    data = tmp_path / "data"
    refused(capsys, ["validate", "--preset", "tiny", "--set", "validation.max_episodes=25", "--configs", f,
                     "--data-dir", data], "c.parquet", "26 rows", "limit is 25 ")
    assert not data.exists()


# --- plans ----------------------------------------------------------------------
@pytest.fixture(scope="module")
def plan_dir(tmp_path_factory):
    """A small plan saved outside any data dir (a 3 x 3 map; no build needed)."""
    world = World(40, 40, 20, 1)
    df = pd.concat([transitions.transitions_table(p).to_pandas()
                    for p in search.solve(world, configurations.enumerate_all(world))], ignore_index=True)
    d = tmp_path_factory.mktemp("plans") / "my-plan"
    PL.save_plan(PL.make_plan(df, world, provenance=PROV), d)
    return d


def test_plan_path_is_used_as_a_path(plan_dir, tmp_path):
    root = tmp_path / "data"
    (root / "plans" / plan_dir.name).mkdir(parents=True)  # a same-named decoy in the data dir
    s = plan_steps.resolve_plan_set(root, str(plan_dir), "tiny")
    assert s["dir"] == str(plan_dir.resolve())
    assert s["default"] == PL.load_plan(plan_dir).plan_id
    assert resolve_plan_dir(root, str(plan_dir)) == plan_dir


BAD_PLANS = [
    ("no_such_path", lambda tmp: tmp / "nowhere" / "plan", ["no such plan directory"]),
    ("not_a_plan_dir", lambda tmp: tmp, ["not a plan directory", "plan.json"]),
    ("unknown_id", lambda tmp: "deadbeef", ["unknown plan 'deadbeef'"]),
]


@pytest.mark.parametrize("name,ref,needles", BAD_PLANS, ids=[c[0] for c in BAD_PLANS])
def test_bad_plan_refused_before_any_work(capsys, tmp_path, name, ref, needles):
    f = tmp_path / "ok.csv"
    _rows().to_csv(f, index=False)
    data = tmp_path / "data"
    refused(capsys, ["validate", "--preset", "tiny", "--plan", ref(tmp_path), "--configs", f, "--data-dir", data],
            *needles)
    assert nothing_under(data)


# --- plan predict outputs ---------------------------------------------------------
@pytest.fixture
def states(tmp_path):
    f = tmp_path / "s.csv"
    pd.DataFrame([[20.0, 0.0, 40.0, 0.0, 20.0, 0.0], [20.0, 45.0, 20.0, 0.0, 20.0, -45.0]],
                 columns=list(STATE_COLUMNS)).to_csv(f, index=False)
    return f


def _predict(plan_dir, states, out, *extra):
    return ["plan", "predict", plan_dir, "--states", states, "--out", out, "--data-dir", states.parent / "data",
            *extra]


def _listing(d):
    return sorted(p.name for p in d.iterdir())


BAD_OUTS = [
    ("existing_file", lambda s: s.parent / "old.parquet", [], ["old.parquet", "already exists", "--force"]),
    ("states_file", lambda s: s, [], ["s.csv", "--states file"]),
    ("states_file_forced", lambda s: s, ["--force"], ["--states file"]),
    ("states_file_other_spelling", lambda s: s.parent / "sub" / ".." / "s.csv", ["--force"], ["--states file"]),
    ("directory", lambda s: s.parent / "outdir", [], ["outdir", "is a directory"]),
    ("directory_forced", lambda s: s.parent / "outdir", ["--force"], ["is a directory"]),
]


@pytest.mark.parametrize("name,out,extra,needles", BAD_OUTS, ids=[c[0] for c in BAD_OUTS])
def test_predict_never_overwrites(capsys, plan_dir, states, name, out, extra, needles):
    (states.parent / "old.parquet").write_bytes(b"keep me")
    (states.parent / "outdir").mkdir()
    (states.parent / "sub").mkdir()
    before = {p: p.read_bytes() for p in states.parent.iterdir() if p.is_file()}
    listing = _listing(states.parent)
    refused(capsys, _predict(plan_dir, states, out(states), *extra), *needles)
    assert _listing(states.parent) == listing and not any((states.parent / "outdir").iterdir())
    assert {p: p.read_bytes() for p in before} == before


def test_predict_writes_new_file_and_overwrites_only_its_own_with_force(capsys, plan_dir, states):
    out = states.parent / "d.parquet"
    assert main([str(x) for x in _predict(plan_dir, states, out)]) == 0
    first = pq.read_table(out).to_pandas()
    assert list(first.behaviour) and set(first.behaviour) <= {"forward", "turn_left", "turn_right"}
    refused(capsys, _predict(plan_dir, states, out), "already exists")
    assert main([str(x) for x in _predict(plan_dir, states, out, "--force")]) == 0  # its own earlier output
    pd.testing.assert_frame_equal(pq.read_table(out).to_pandas(), first)
    for foreign in (b"stale", pq_bytes(first)):  # not Parquet; Parquet that predict did not write
        out.write_bytes(foreign)
        refused(capsys, _predict(plan_dir, states, out, "--force"), "not written by 'rplan plan predict'")
        assert out.read_bytes() == foreign
    assert not [p for p in states.parent.iterdir() if p.name.startswith(".tmp-")]


def pq_bytes(df: pd.DataFrame) -> bytes:
    buf = pa.BufferOutputStream()
    pq.write_table(pa.Table.from_pandas(df, preserve_index=False), buf)
    return buf.getvalue().to_pybytes()


def test_predict_failed_write_leaves_no_temporary(capsys, plan_dir, states, monkeypatch):
    def broken(table, where):
        with open(where, "wb") as fh:
            fh.write(b"partial")
        raise OSError(28, "No space left on device", str(where))

    monkeypatch.setattr(pq, "write_table", broken)
    out = states.parent / "d.parquet"
    refused(capsys, _predict(plan_dir, states, out), "No space left")
    assert _listing(states.parent) == ["s.csv"]
    assert np.array_equal(pd.read_csv(states).to_numpy().shape, (2, 6))


# --- ranges (issue 19 part 4) through the command line ------------------------------------
OUT_OF_RANGE_CLI = [
    (["build", "--spec", "tiny", "--set", "search.angle_weight=1e308"],
     ["search.angle_weight", "1e+308", "[0.000444444, 444.444] px/deg"]),
    (["build", "--spec", "tiny", "--set", "plan.closed_loop.step_factor=1e300"],
     ["plan.closed_loop.step_factor", "1e+300", "[1, 100]"]),
    (["build", "--spec", "tiny", "--set", "search.tie_tolerance=1e300"], ["search.tie_tolerance", "1e+300", "[0, "]),
    (["build", "--spec", "tiny", "--set", "world.width_px=1000000000000", "--set", "world.height_px=1000000000000",
      "--set", "world.cell_px=1000000000000", "--set", "world.margin=0"], ["world:", "diagonal", "[0, 4096] px"]),
    (["validate", "--preset", "tiny", "--suite", "lattice", "--set", "validation.physics.tau=1e9"],
     ["validation.physics.tau", "1e+09", "[0, 8) px"]),
    (["validate", "--preset", "tiny", "--set", "validation.physics.iterations=2000000000"],
     ["validation.physics.iterations", "2000000000", "[1, 1000]"]),
    (["validate", "--preset", "tiny", "--set", "validation.physics.noise_dist_px=1e300"],
     ["validation.physics.noise_dist_px", "1e+300", "[0, 20] px"]),
]


@pytest.mark.parametrize("argv,needles", OUT_OF_RANGE_CLI, ids=[" ".join(a[3:]) for a, _ in OUT_OF_RANGE_CLI])
def test_out_of_range_spec_value_refused_before_anything_is_written(capsys, tmp_path, argv, needles):
    data = tmp_path / "data"
    refused(capsys, [*argv, "--data-dir", data], *needles)
    assert nothing_under(data)


def test_configs_within_ranges_pass_the_pre_check(tmp_path):
    from pipeline import validation_steps
    f = tmp_path / "ok.csv"
    _rows(2, kick_t_s=[60.0, math.nan], kick_ix=[600.0, 0.0], kick_iy=[-700.0, 0.0], heading_deg=[-360.0, 360.0],
          noise_dist_px=[20.0, math.nan], robot_x=[-60.0, 0.0]).to_csv(f, index=False)
    s = load_spec("tiny")
    df = validation_steps.user_suite(f, s.world.build(), s.validation.physics_params)
    assert len(df) == 2


@pytest.mark.parametrize("how", ["flag", "env"])
def test_a_data_dir_that_is_a_file_is_one_line_and_non_zero(tmp_path, how):
    """Through the real command line (a new process), as a user runs it."""
    from conftest import rplan_cli
    f = tmp_path / "not-a-dir"
    f.write_text("x")
    r = (rplan_cli("plan", "list", data=f, timeout=120) if how == "flag"
         else rplan_cli("verify", env={"RPLAN_DATA_DIR": str(f)}, timeout=120))
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert lines[0].startswith("rplan: error:") and str(f) in lines[0] and "not a directory" in lines[0]
    assert f.read_text() == "x"


def test_out_of_range_through_the_real_command_line(tmp_path):
    """One case end to end in a new process: ``validate --suite lattice --set validation.physics.tau=1e9``."""
    from conftest import rplan_cli
    data = tmp_path / "data"
    r = rplan_cli("validate", "--preset", "tiny", "--suite", "lattice", "--set", "validation.physics.tau=1e9",
                  data=data, timeout=120)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, r.stderr
    assert "validation.physics.tau: 1e+09 is not in [0, 8) px" in lines[0]
    assert nothing_under(data)


def test_no_solution_warning_is_a_parameter_free_majority_rule():
    from pipeline.build_steps import no_solution_warning
    assert no_solution_warning({"configurations": 10, "status": {"no_solution": 5, "solved": 5}}) is None
    assert no_solution_warning({"configurations": 0, "status": {}}) is None
    w = no_solution_warning({"configurations": 11_616, "status": {"no_solution": 8_272, "solved": 3_344}})
    assert "8,272 of 11,616" in w and "71.2%" in w and "\n" not in w


def test_a_mostly_unsolvable_dataset_is_published_with_one_warning_line(tmp_path):
    """tiny with margin 0: 71.2% of its configurations have no solution (through the real command line)."""
    from conftest import rplan_cli
    data = tmp_path / "data"
    r = rplan_cli("build", "--spec", "tiny", "--set", "world.margin=0", "--set", "plan.enabled=false",
                  "--set", "validation.enabled=false", data=data, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    warned = [ln for ln in r.stderr.splitlines() if "have no solution" in ln]
    assert len(warned) == 1 and "WARNING" in warned[0] and "8,272 of 11,616 configurations (71.2%)" in warned[0]
    assert any((data / "transitions").iterdir())


@pytest.mark.parametrize("argv, env, needles", [
    (["--engine", "local", "--runner", "dask"], {}, ("dask runner needs the Prefect engine",)),
    (["--engine", "local", "--dask-address", "tcp://127.0.0.1:9"], {}, ("dask runner needs the Prefect engine",)),
    ([], {"RPLAN_ENGINE": "gpu"}, ("RPLAN_ENGINE='gpu'", "auto, local, prefect")),
], ids=["local-with-dask", "local-with-dask-address", "bad-env"])
def test_an_impossible_engine_is_one_line_before_anything_is_written(capsys, tmp_path, monkeypatch, argv, env,
                                                                     needles):
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    data = tmp_path / "data"
    refused(capsys, ["build", "--spec", "tiny", "--run-flow", *argv, "--data-dir", data], *needles)
    assert not data.exists() or not any(p for p in data.rglob("*") if p.is_file() and "logs" not in p.parts)


def test_auto_engine_is_local_without_a_server_and_prefect_with_one_or_dask(monkeypatch):
    from types import SimpleNamespace

    from pipeline.cli_build import engine_of

    spec = load_spec("tiny", [])
    monkeypatch.delenv("RPLAN_ENGINE", raising=False)
    monkeypatch.delenv("PREFECT_API_URL", raising=False)
    args = SimpleNamespace(engine=None, runner=None, dask_address=None)
    assert engine_of(args, spec) == "local"
    assert engine_of(SimpleNamespace(engine=None, runner="dask", dask_address=None), spec) == "prefect"
    monkeypatch.setenv("RPLAN_ENGINE", "prefect")
    assert engine_of(args, spec) == "prefect"
    assert engine_of(SimpleNamespace(engine="local", runner=None, dask_address=None), spec) == "local"  # flag wins
    monkeypatch.delenv("RPLAN_ENGINE")
    monkeypatch.setenv("PREFECT_API_URL", "http://127.0.0.1:4200/api")
    assert engine_of(args, spec) == "prefect"


# --- issue 29: the last bad inputs ---------------------------------------------------------------
GOOD_CSV_HEADER = "robot_x,robot_y,heading_deg,box_x,box_y,goal_x,goal_y"


@pytest.mark.parametrize("name,text,needles", [
    ("ten_fields", GOOD_CSV_HEADER + "\n1,2,3,20,0,60,20,8,9,10\n", ["line 2", "10 fields", "header has 7"]),
    ("six_fields", GOOD_CSV_HEADER + "\n0,0,0,20,0,60\n", ["line 2", "6 fields", "header has 7"]),
    ("true_robot_x", GOOD_CSV_HEADER + "\nTrue,0,0,20,0,60,20\n", ["column robot_x row 0", "boolean"]),
    ("false_goal_y", GOOD_CSV_HEADER + "\n0,0,0,20,0,60,true\n0,0,0,20,0,60,false\n", ["column goal_y row 0",
                                                                                       "boolean"]),
])
def test_a_configs_row_off_its_header_or_a_boolean_is_refused(capsys, tmp_path, name, text, needles):
    f = tmp_path / f"{name}.csv"
    f.write_text(text)
    data = tmp_path / "data"
    refused(capsys, ["validate", "--preset", "tiny", "--configs", f, "--data-dir", data], f.name, *needles)
    assert not data.exists()


def test_a_boolean_column_in_a_parquet_configs_file_is_refused(capsys, tmp_path):
    f = tmp_path / "b.parquet"
    _rows(2, robot_x=[True, False]).to_parquet(f)
    refused(capsys, ["validate", "--preset", "tiny", "--configs", f, "--data-dir", tmp_path / "data"],
            "column robot_x row 0", "boolean")


def _loop(tmp_path):
    loop = tmp_path / "L"
    loop.symlink_to(loop)
    return loop


def _under_a_file(tmp_path):
    f = tmp_path / "FILE"
    f.write_text("x")
    return f / "sub"


@pytest.mark.parametrize("cmd", [["verify"], ["plan", "list"], ["build", "--spec", "tiny"], ["transitions", "list"]])
@pytest.mark.parametrize("make, needles", [(_loop, ["Symlink loop", "L"]), (lambda t: "", ["--data-dir is empty"]),
                                           (_under_a_file, ["FILE", "not a directory"])],
                         ids=["symlink_loop", "empty", "under_a_file"])
def test_a_data_dir_that_cannot_be_one_is_one_line_exit_2(capsys, tmp_path, monkeypatch, cmd, make, needles):
    monkeypatch.chdir(tmp_path)  # an empty --data-dir must not fall back to ./data (nor the repository's)
    refused(capsys, [*cmd, "--data-dir", make(tmp_path)], *needles)
    assert not (tmp_path / "data").exists()


def test_the_default_data_dir_is_data_under_the_working_directory(tmp_path, monkeypatch):
    from pipeline.data_dir import data_root
    monkeypatch.delenv("RPLAN_DATA_DIR", raising=False)
    monkeypatch.chdir(tmp_path)
    assert data_root() == tmp_path.resolve() / "data"
    monkeypatch.setenv("RPLAN_DATA_DIR", str(tmp_path / "elsewhere"))
    assert data_root() == tmp_path.resolve() / "elsewhere"
    monkeypatch.setenv("RPLAN_DATA_DIR", "")  # set but empty: unset
    assert data_root() == tmp_path.resolve() / "data"


def test_sigterm_early_in_validate_is_the_one_line_stop(tmp_path):
    """SIGTERM while ``validate`` is still loading its modules or checking ``--configs`` (the issue: 4 s
    in, exit -15 and no word): the handler is installed first, so it ends with one line and 143."""
    import signal
    import subprocess
    import sys
    import time

    from conftest import REPO
    f = tmp_path / "c.csv"
    _rows(5000).assign(config_index=range(5000)).to_csv(f, index=False)
    stopped = []
    for delay in (4.0, 2.5, 1.2):  # 1.2 s: an idle machine refuses the missing plan in about 2.4 s
        p = subprocess.Popen([sys.executable, "-m", "pipeline.cli", "validate", "--preset", "tiny", "--configs", str(f),
                              "--data-dir", str(tmp_path / "data")], cwd=REPO, stderr=subprocess.PIPE, text=True)
        time.sleep(delay)
        p.send_signal(signal.SIGTERM)
        err = p.communicate(timeout=120)[1]
        assert p.returncode != -signal.SIGTERM, (delay, err)  # killed by the signal: no handler yet
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("rplan: error: "), (delay, err)
        if p.returncode == 128 + signal.SIGTERM:
            assert "stopped by SIGTERM" in lines[0]
            stopped.append(delay)
    assert stopped, "every run ended before its signal: nothing was tested"
    assert not (tmp_path / "data").exists()


SWALLOWED_STOP = """
import signal, sys, time
from cffi import FFI
from pipeline.cli_common import Terminated, never_ignored
def on_sigterm(signum, frame):
    raise Terminated(signum)
signal.signal(signal.SIGTERM, on_sigterm)
ffi = FFI()
def free(_):  # the signal lands while pymunk's ffi.gc finaliser of a body runs: Python only prints it
    raise Terminated(signal.SIGTERM)
with never_ignored():
    try:
        p = ffi.gc(ffi.new("int *"), free)
        del p
        time.sleep(20)
        print("ran on")
    except Terminated:
        print("stopped")
"""


def test_a_sigterm_swallowed_by_a_finaliser_still_stops_without_a_traceback():
    """The sweep's SIGTERM 8 s into ``validate``: the signal arrived while pymunk freed a body (an
    ``ffi.gc`` callback, whose exceptions Python prints as "Exception ignored ..." and drops), so a
    traceback was printed and the run went on to publish. The stop is sent again instead."""
    import subprocess
    import sys

    from conftest import REPO
    r = subprocess.run([sys.executable, "-c", SWALLOWED_STOP], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.stdout.strip() == "stopped", (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr, r.stderr
