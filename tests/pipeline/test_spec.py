import os
import subprocess
import sys

import pytest
from conftest import REPO

from pipeline.spec import SpecError, load_spec, preset_names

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
