"""Hypothesis sweeps of the boundary (issue 19): any value of any numeric spec key and any ``--configs``
row either loads or is refused with one line naming the key (or file and row), never another
exception; and every output flag pointed into every artefact kind, through a symlink too, is refused
before anything is written."""

import dataclasses
import math

import numpy as np
import pandas as pd
import pytest
from conftest import copy_data
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.cli import main
from pipeline.spec import SpecError, load_spec
from pipeline.spec_tables import PLAN_TABLES
from pipeline.validation_steps import user_suite
from rplan.physics.configs import CONFIG_COLUMNS, PERTURBATION_COLUMNS
from rplan.physics.params import PhysicsParams
from rplan.store.catalog import Catalog


def _numeric_keys(d: dict, prefix: str = "") -> list[str]:
    out = []
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out += _numeric_keys(v, key + ".")
        elif v is None or (isinstance(v, int | float) and not isinstance(v, bool)):  # None: optional numbers too
            out.append(key)
    return out


def _fields(cls) -> list[str]:
    return [f.name for f in dataclasses.fields(cls) if f.type in ("float", "int", "float | None", "int | None")]


TINY = load_spec("tiny")
SPEC_KEYS = sorted(set(_numeric_keys(TINY.model_dump(mode="json")))
                   | {f"validation.physics.{k}" for k, v in PhysicsParams().to_dict().items()
                      if isinstance(v, int | float) and not isinstance(v, bool)}
                   | {f"plan.{t}.{f}" for t, cls in PLAN_TABLES.items() for f in _fields(cls)})
#: Values a careless or hostile user types: range edges, huge finite, tiny, negative, zero, NaN, inf.
VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-2**70, 2**70),
                   st.sampled_from([0, -1, 1, 1e-300, -1e-300, 1e300, 2**31, 2**32, 2**63, math.nan, math.inf]))


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(SPEC_KEYS), value=VALUES)
def test_any_value_of_any_spec_key_loads_or_is_one_line(key, value):
    try:
        load_spec("tiny", {key: value})
    except SpecError as e:
        msg = str(e)
        assert "\n" not in msg and msg.strip(), msg
        assert key.split(".")[-1] in msg or key.split(".")[0] in msg, (key, value, msg)


EXTREMES = (0, -1, 1e-300, -1e-300, 5e-324, 1e300, 1.3407807929942597e+154, 1e308, -1e308, 2**63, -2**70,
            math.nan, math.inf, -math.inf)


def test_every_key_at_every_extreme_is_one_line():
    """The grid the random sweep found holes in (a 5e-324 control rate, a 1e154 time step, a 1e300 box):
    every key times every extreme, so none depends on the sweep's luck."""
    for key in SPEC_KEYS:
        for value in EXTREMES:
            test_any_value_of_any_spec_key_loads_or_is_one_line.hypothesis.inner_test(key, value)


def test_the_sweep_covers_the_spec():
    assert len(SPEC_KEYS) > 60, SPEC_KEYS
    assert {"search.angle_weight", "validation.physics.tau", "plan.closed_loop.step_factor"} <= set(SPEC_KEYS)


ROW = {"robot_x": 40.0, "robot_y": 20.0, "heading_deg": 0.0, "box_x": 60.0, "box_y": 40.0, "goal_x": 80.0,
       "goal_y": 40.0}


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(column=st.sampled_from(CONFIG_COLUMNS + PERTURBATION_COLUMNS), value=VALUES)
def test_any_configs_value_loads_or_is_one_line(tmp_path, column, value):
    f = tmp_path / "c.csv"
    pd.DataFrame([{**ROW, column: value}]).to_csv(f, index=False)
    try:
        df = user_suite(f, TINY.world.build(), TINY.validation.physics_params)
    except ValueError as e:
        msg = str(e)
        assert "\n" not in msg and str(f) in msg, msg
        return
    assert len(df) == 1 and np.isfinite(df[list(CONFIG_COLUMNS)].to_numpy(float)).all()


# --- every output flag into every artefact kind ------------------------------------------------
@pytest.fixture(scope="module")
def built(tiny_data, tmp_path_factory):
    base = tmp_path_factory.mktemp("sweep")
    root = copy_data(tiny_data, base / "data")
    (base / "states.csv").write_text("d_rb,a_rb,d_rg,a_rg,d_bg,a_bg\n20,0,40,0,20,0\n")
    return root


def _targets(root):
    cat = Catalog(root)
    pid = cat.latest_set("tiny").default
    (run,) = cat.runs()
    return {"dataset": cat.dataset_dir(cat.datasets()[0].id), "plan": cat.plan_dir(pid), "set": cat.sets_root,
            "run": run.path, "dashboard": cat.dashboard_dir, "logs": root / "logs"}


def _argv(flag: str, root, out) -> list[str]:
    states = root.parent / "states.csv"
    return {"predict": ["plan", "predict", "latest", "--preset", "tiny", "--states", states, "--out", out / "x.parquet"],
            "export": ["plan", "export", "latest", "--preset", "tiny", "--format", "btcpp", "--out", out / "bt"],
            "validate": ["validate", "--preset", "tiny", "--suite", "lattice", "--out", out / "run"]}[flag]


@pytest.mark.parametrize("via_symlink", [False, True], ids=["direct", "symlink"])
@pytest.mark.parametrize("flag", ["predict", "export", "validate"])
@pytest.mark.parametrize("kind", ["dataset", "plan", "set", "run", "dashboard", "logs"])
def test_every_output_flag_into_every_artefact_kind_is_refused(capsys, built, tmp_path, flag, kind, via_symlink):
    target = _targets(built)[kind]
    if via_symlink:
        link = tmp_path / "elsewhere"
        link.symlink_to(target, target_is_directory=True)
        target = link
    before = sorted(p.relative_to(built) for p in built.rglob("*"))
    code = main([str(x) for x in [*_argv(flag, built, target), "--data-dir", built]])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "inside the data dir" in err[0], err
    assert sorted(p.relative_to(built) for p in built.rglob("*")) == before


def _at(doc: dict, key: str):
    for part in key.split("."):
        doc = doc[part]
    return doc


@pytest.mark.parametrize("value, spelled", [(math.inf, "inf"), (-math.inf, "-inf")])
def test_every_key_that_takes_an_infinity_prints_it_and_reads_it_back(capsys, value, spelled):
    """``rplan spec`` prints an infinite value as TOML and ``--set`` spell it (JSON has none: not ``null``),
    and that printed value, given back, is the same spec."""
    import json
    taken = []
    for key in SPEC_KEYS:
        try:
            load_spec("tiny", [f"{key}={spelled}"])
        except SpecError:
            continue
        taken.append(key)
        assert main(["spec", "--spec", "tiny", "--set", f"{key}={spelled}"]) == 0
        first = json.loads(capsys.readouterr().out)
        printed = _at(first["spec"], key)
        assert printed == spelled, (key, printed)
        assert main(["spec", "--spec", "tiny", "--set", f"{key}={printed}"]) == 0
        assert json.loads(capsys.readouterr().out) == first, key
    if value > 0:
        assert "validation.physics.no_progress_s" in taken, taken
