"""What a command loads before it answers (issue 20): ``--help`` only the standard library, the read-only
commands only the store, and a rebuild whose artefacts all verify no Prefect at all (the up-to-date
check of :mod:`pipeline.uptodate`). The times themselves are ``bench/bench_cli.py``'s; these tests check
the cause, which does not depend on how loaded the machine is."""

import json
import subprocess
import sys

import pytest
from conftest import REPO, copy_data

from pipeline import uptodate
from pipeline.presets import override_dict
from rplan.store.catalog import Catalog

HEAVY = ("numpy", "pandas", "pyarrow", "pydantic", "prefect", "sklearn", "scipy", "numba", "pymunk", "gymnasium",
         "matplotlib", "jinja2", "dask", "rich")
#: What no read-only command needs: the search, the plan's builders, physics, Prefect, the dashboard.
NOT_FOR_READING = ("prefect", "sklearn", "scipy", "numba", "pymunk", "gymnasium", "matplotlib", "dask", "py_trees")


def loaded_by(argv: list[str], watch: tuple[str, ...]) -> tuple[list[str], subprocess.CompletedProcess]:
    """Run ``rplan ARGV`` in a fresh interpreter; which of ``watch`` it imported, and the process."""
    code = ("import sys\nfrom pipeline.cli import main\n"
            f"try:\n    rc = main({argv!r})\nexcept SystemExit as e:\n    rc = e.code\n"
            f"print('LOADED', sorted(m for m in {watch!r} if m in sys.modules), file=sys.stderr)\n"
            "sys.exit(rc)")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    line = [x for x in r.stderr.splitlines() if x.startswith("LOADED ")][-1]
    return eval(line[len("LOADED "):]), r  # noqa: S307 - a list literal this test printed itself


@pytest.mark.parametrize("argv", [["--help"], ["build", "--help"], ["plan", "--help"], ["plan", "export", "--help"],
                                  ["validate", "--help"], ["verify", "--help"], ["no-such-command"]])
def test_help_and_usage_errors_load_only_the_standard_library(argv):
    heavy, r = loaded_by(argv, HEAVY)
    assert heavy == [], (argv, heavy)
    assert r.returncode in (0, 2), r.stderr[-2000:]


def test_read_only_commands_load_only_the_store(tiny_data):
    cat = Catalog(tiny_data)
    ds = cat.datasets()[0].id
    for argv in (["plan", "show", "latest", "--preset", "tiny"], ["plan", "list"], ["transitions", "list"],
                 ["transitions", "summary", ds], ["verify", ds], ["verify", cat.latest_set("tiny").default]):
        heavy, r = loaded_by([*argv, "--data-dir", str(tiny_data)], NOT_FOR_READING)
        assert r.returncode == 0, (argv, r.stderr[-2000:])
        assert heavy == [], (argv, heavy)


@pytest.mark.parametrize("code", [
    "import rplan, gymnasium as gym; gym.make(rplan.ENV_ID)",  # rplan first: registered when Gymnasium loads
    "import gymnasium as gym, rplan; gym.make(rplan.ENV_ID)",  # Gymnasium first: registered at once
    "import gymnasium as gym; gym.make('rplan:rplan/BoxPush-v0')",  # Gymnasium imports rplan itself
    "import rplan, gymnasium as gym; gym.make('rplan:rplan/BoxPush-v0')",
])
def test_the_env_is_registered_in_any_import_order(code):
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]


def test_importing_rplan_loads_no_gymnasium():
    heavy, r = loaded_by(["--help"], HEAVY)  # the parser imports rplan.store.formats, so rplan itself
    r2 = subprocess.run([sys.executable, "-c", "import sys, rplan; print('gymnasium' in sys.modules)"], cwd=REPO,
                        capture_output=True, text=True, timeout=120)
    assert heavy == [] and r2.stdout.strip() == "False", (heavy, r2.stderr)


# --- the up-to-date check -------------------------------------------------------------------
@pytest.fixture()
def built_copy(tiny_build, tmp_path):
    return copy_data(tiny_build.data, tmp_path / "data")


def test_a_rebuild_of_sound_artefacts_runs_no_flow(tiny_build, built_copy):
    logs = sorted((built_copy / "logs").glob("*.log"))
    heavy, r = loaded_by(["build", "--spec", str(tiny_build.spec), "--data-dir", str(built_copy)], ("prefect",))
    assert r.returncode == 0, r.stderr[-2000:]
    assert heavy == [] and "up to date" in r.stderr and "--run-flow" in r.stderr, r.stderr
    out = json.loads(r.stdout)
    first = json.loads(tiny_build.result.stdout)
    old, new = str(tiny_build.data), str(built_copy.resolve())
    assert out == json.loads(json.dumps(first).replace(old, new)), (out, first)  # the flow's result, in the copy
    assert sorted((built_copy / "logs").glob("*.log")) == logs  # no session, no flow run


def _key(tiny_build, *overrides):
    return uptodate.build_key(str(tiny_build.spec), override_dict(list(overrides)))


def test_any_change_sends_the_build_to_the_flow(tiny_build, built_copy):
    key = _key(tiny_build)
    assert uptodate.check(built_copy, key) is not None
    assert _key(tiny_build, "validation.seed=5") != key  # another spec: another record (none yet)
    assert uptodate.check(built_copy, _key(tiny_build, "validation.seed=5")) is None
    cat = Catalog(built_copy)
    f = cat.plan_dir(cat.latest_set("tiny").default) / "filters.parquet"
    if not f.is_file():
        f = cat.plan_dir(cat.latest_set("tiny").default) / "plan.json"
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 1  # same size, same mtime class: only the SHA-256 tells
    f.write_bytes(bytes(data))
    assert uptodate.check(built_copy, key) is None


def test_a_rebuilt_page_or_lost_record_sends_the_build_to_the_flow(tiny_build, built_copy):
    key = _key(tiny_build)
    page = built_copy / "dashboard" / "tiny.html"
    page.write_text(page.read_text() + "<!-- edited -->")
    assert uptodate.check(built_copy, key) is None
    Catalog(built_copy).build_record(key).unlink()
    assert uptodate.check(built_copy, key) is None


def test_the_fast_exit_delivers_all_output_and_runs_exit_handlers(tmp_path, capsys):
    """``python -m pipeline.cli`` (as the console script) skips module teardown with ``os._exit``: its
    whole output still arrives, through a pipe, exactly as :func:`pipeline.cli.main` prints it, and an
    ``atexit`` handler of the command's still runs."""
    from pipeline.cli import main

    assert main(["spec", "--spec", "paper"]) == 0
    want = capsys.readouterr().out
    mark = tmp_path / "atexit-ran"
    code = ("import atexit, pathlib, sys; from pipeline.cli import run; "
            f"atexit.register(pathlib.Path({str(mark)!r}).touch); sys.argv = ['rplan', 'spec', '--spec', 'paper']; run()")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout == want and len(want) > 1000, r.stderr[-2000:]
    assert mark.is_file()
    bad = subprocess.run([sys.executable, "-m", "pipeline.cli", "spec", "--spec", "nope"], cwd=REPO,
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and bad.stderr.startswith("rplan: error:"), bad.stderr
