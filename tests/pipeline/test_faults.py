"""Faults: a build killed mid-stage, two builds at once, damaged datasets, unwritable / full data dirs.

Builds run as ``python -m pipeline.cli build`` subprocesses on the local engine (the default
with no server; the stages and their staging are the Prefect engine's too, whose kills and
stops test_runtime covers). Every failure must be ONE ``rplan: error: ...`` line naming the
path, with a non-zero exit. The read-only and full-disk cases mount a small
tmpfs when this machine allows it (root with CAP_SYS_ADMIN) and are skipped
otherwise; a data dir below a regular file is the fallback that always works
(root ignores permission bits, so ``chmod`` alone proves nothing).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import REPO

from rplan.store import artefact
from rplan.store.staging import TMP_PREFIX, staging_dir

SPEC = """
name = "small-faults"
# ~3.5 s of stages: long enough for two builds started together to overlap
[world]
width_px = 100
height_px = 60
cell_px = 20
margin = 1
[search]
astar_audit = 20
chunk_goals = 2
[plan]
enabled = false   # these tests are about the dataset stage's atomicity
"""


@pytest.fixture(scope="module")
def plain_env(tmp_path_factory):
    """For commands that must fail before Prefect starts (and readers, which never start it)."""
    e = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_")}
    e.update(PREFECT_HOME=str(tmp_path_factory.mktemp("prefect-unused")), PREFECT_SERVER_ANALYTICS_ENABLED="false")
    return e


@pytest.fixture(scope="module")
def env(plain_env):
    """The builds' environment: the local engine (what ``rplan build`` runs with no server). The
    Prefect engine's kills and stops are test_runtime's, on a temporary server."""
    return {**plain_env, "RPLAN_ENGINE": "local"}


@pytest.fixture(scope="module")
def spec(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("spec") / "small-faults.toml"
    p.write_text(SPEC)
    return p


def start_build(spec: Path, data: Path, env: dict, log: Path) -> subprocess.Popen:
    """stderr (the build's log lines) to ``log``, stdout (the result JSON) to ``log`` + ``.out``."""
    with open(log, "w") as err, open(f"{log}.out", "w") as out:
        # a session of its own: SIGKILL to the group kills the build and any worker it started
        return subprocess.Popen([sys.executable, "-m", "pipeline.cli", "build", "--spec", str(spec), "--data-dir",
                                 str(data)], cwd=REPO, env=env, stdout=out, stderr=err, start_new_session=True)


def finish(p: subprocess.Popen, timeout: float = 300) -> int:
    try:
        return p.wait(timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(10)
        raise


def rplan(*args, env, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *map(str, args)], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout)


def error_lines(text: str) -> list[str]:
    return [ln for ln in text.splitlines() if ln.startswith("rplan: error:")]


def datasets(data: Path) -> list[Path]:
    base = data / "transitions"
    return sorted(p for p in base.iterdir() if not p.name.startswith(".")) if base.is_dir() else []


def parquet_bytes(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*.parquet"))}


@pytest.fixture(scope="module")
def reference(spec, env, tmp_path_factory) -> Path:
    """One clean build."""
    d = tmp_path_factory.mktemp("reference")
    p = start_build(spec, d / "data", env, d / "build.log")
    assert finish(p) == 0, (d / "build.log").read_text()[-3000:]
    (ds,) = datasets(d / "data")
    return ds


@contextlib.contextmanager
def tmpfs(where: Path, size: str, readonly: bool = False):
    where.mkdir(parents=True, exist_ok=True)
    opts = f"size={size}" + (",ro" if readonly else "")
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(where)], capture_output=True, text=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.strip() or r.returncode}); needs root with CAP_SYS_ADMIN")
    try:
        yield where
    finally:
        if subprocess.run(["umount", str(where)], capture_output=True).returncode != 0:
            subprocess.run(["umount", "-l", str(where)], capture_output=True)


# --- killed and concurrent builds -----------------------------------------
@pytest.mark.slow
def test_killed_build_leaves_nothing_finished_and_a_rerun_completes(spec, env, reference, tmp_path):
    data = tmp_path / "data"
    p = start_build(spec, data, env, tmp_path / "killed.log")
    chunk = None
    try:
        t0 = time.monotonic()
        while chunk is None and time.monotonic() - t0 < 120 and p.poll() is None:
            # mid-stage: the dataset's staging directory holds a first written file
            chunk = next((f for f in (data / "transitions").glob(".tmp-*/**/*") if f.is_file()), None) \
                if (data / "transitions").is_dir() else None
            time.sleep(0.01)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)  # the build and any worker process
        p.wait(30)
    assert chunk is not None, "the build finished before it could be killed mid-stage:\n" + \
        (tmp_path / "killed.log").read_text()[-2000:]
    assert p.returncode == -signal.SIGKILL
    staging = [d for d in (data / "transitions").iterdir() if d.name.startswith(TMP_PREFIX)]
    assert staging and not datasets(data), "a killed build must not leave anything under a final name"
    # readers do not take the leftover for a dataset
    r = rplan("transitions", "summary", reference.name, "--data-dir", data, env=env)
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1 and str(data / "transitions") in r.stderr, r.stderr
    r = rplan("transitions", "list", "--data-dir", data, env=env)
    assert r.returncode == 0 and r.stdout.strip() == ""

    p = start_build(spec, data, env, tmp_path / "rerun.log")
    assert finish(p) == 0, (tmp_path / "rerun.log").read_text()[-3000:]
    (ds,) = datasets(data)
    assert ds.name == reference.name
    assert not [d for d in (data / "transitions").iterdir() if d.name.startswith(TMP_PREFIX)]
    assert "reused" not in (tmp_path / "rerun.log").read_text()
    artefact.read_manifest(ds)
    from pipeline.build_steps import open_dataset

    open_dataset(ds)  # every file of the manifest present with its row count
    assert parquet_bytes(ds) == parquet_bytes(reference)


@pytest.mark.slow
def test_two_builds_at_once_both_succeed_with_one_whole_artefact(spec, env, reference, tmp_path):
    """Started together; the first to open its staging dir is frozen (SIGSTOP) until the other has
    published, so both really build and the late one loses the final rename: no timing luck."""
    data = tmp_path / "data"
    procs = [start_build(spec, data, env, tmp_path / f"b{i}.log") for i in (1, 2)]
    by_pid = {p.pid: p for p in procs}
    frozen = None
    try:
        t0 = time.monotonic()
        while frozen is None and time.monotonic() - t0 < 120 and all(p.poll() is None for p in procs):
            for d in (data / "transitions").glob(".tmp-*") if (data / "transitions").is_dir() else []:
                pid = int(d.name.split(".")[-2])  # staging dirs are named .tmp-<id>.<nonce>.<pid>.d
                if pid in by_pid:
                    frozen = by_pid[pid]
                    os.killpg(frozen.pid, signal.SIGSTOP)
                    break
            time.sleep(0.005)
        assert frozen is not None, "no build opened a staging dir"
        (other,) = [p for p in procs if p is not frozen]
        assert finish(other) == 0, (tmp_path / f"b{procs.index(other) + 1}.log").read_text()[-3000:]
        (ds,) = datasets(data)
        # the frozen build's staging dir survived the other's clean-up: its process is alive
        assert [d for d in (data / "transitions").iterdir() if d.name.startswith(TMP_PREFIX)]
    finally:
        if frozen is not None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(frozen.pid, signal.SIGCONT)
    codes = [finish(p) for p in procs]
    logs = [(tmp_path / f"b{i}.log").read_text() for i in (1, 2)]
    assert codes == [0, 0], "\n".join(x[-2000:] for x in logs)
    assert all(f"transitions {ds.name}: written" in x for x in logs), "both builds should have built"
    outs = [json.loads(Path(f"{tmp_path / f'b{i}.log'}.out").read_text()) for i in (1, 2)]
    assert outs[0]["transitions"] == outs[1]["transitions"] == str(ds)
    assert datasets(data) == [ds]
    assert not [d for d in (data / "transitions").iterdir() if d.name.startswith(TMP_PREFIX)]
    from pipeline.build_steps import open_dataset

    open_dataset(ds)
    assert parquet_bytes(ds) == parquet_bytes(reference)


def test_publish_race_adopts_the_first_artefact(tmp_path):
    """The rename step of two builds finishing together, without the timing luck."""
    final = tmp_path / "transitions" / "0123456789abcdef"
    a, b = staging_dir(final), staging_dir(final)
    for d, who in ((a, "a"), (b, "b")):
        (d / "part.bin").write_bytes(b"same content")
    assert artefact.publish(a, final, {"who": "a"}) == final
    assert artefact.publish(b, final, {"who": "b"}) == final  # loses the rename, adopts the winner
    assert artefact.read_manifest(final)["who"] == "a" and not b.exists()
    assert sorted(p.name for p in final.parent.iterdir()) == [final.name]


# --- damaged datasets -----------------------------------------------------
def test_unknown_dataset_id_is_one_line(plain_env, tmp_path):
    (tmp_path / "transitions").mkdir()
    r = rplan("transitions", "summary", "0123abcd", "--data-dir", tmp_path, env=plain_env)
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1, r.stderr
    assert "0123abcd" in r.stderr and str(tmp_path / "transitions") in r.stderr


@pytest.mark.slow
@pytest.mark.parametrize("damage", ["deleted", "truncated", "manifest"])
def test_damaged_dataset_is_one_line_naming_the_file(damage, reference, plain_env, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(reference.parent.parent, data)
    ds = data / "transitions" / reference.name
    victim = sorted((ds / "transitions").rglob("*.parquet"))[3]
    if damage == "deleted":
        victim.unlink()
    elif damage == "truncated":
        victim.write_bytes(victim.read_bytes()[: victim.stat().st_size // 2])
    else:
        victim = ds / "manifest.json"
        victim.write_text(victim.read_text()[:50])
    r = rplan("transitions", "summary", ds.name, "--data-dir", data, env=plain_env)
    assert r.returncode == 2 and len(r.stderr.splitlines()) == 1 and r.stderr.startswith("rplan: error:"), r.stderr
    assert str(victim) in r.stderr, r.stderr


# --- unwritable and full data dirs ----------------------------------------
def test_data_dir_below_a_regular_file_is_one_line(spec, plain_env, tmp_path):
    f = tmp_path / "a-file"
    f.write_text("not a directory")
    t0 = time.monotonic()
    r = rplan("build", "--spec", spec, "--data-dir", f / "data", env=plain_env)
    assert r.returncode == 2 and r.stderr.splitlines() == error_lines(r.stderr), r.stderr
    assert len(r.stderr.splitlines()) == 1 and str(f / "data") in r.stderr
    assert time.monotonic() - t0 < 30  # refused before a Prefect server starts


def test_read_only_data_dir_is_one_line(spec, plain_env, tmp_path):
    with tmpfs(tmp_path / "ro", "1m", readonly=True) as ro:
        for target in (ro, ro / "data"):
            r = rplan("build", "--spec", spec, "--data-dir", target, env=plain_env)
            assert r.returncode == 2 and len(r.stderr.splitlines()) == 1, r.stderr
            assert str(target) in r.stderr and ("not writable" in r.stderr or "Read-only" in r.stderr), r.stderr


@pytest.mark.slow
def test_full_disk_fails_cleanly(spec, env, tmp_path):
    with tmpfs(tmp_path / "full", "400k") as full:
        data = full / "data"
        r = rplan("build", "--spec", spec, "--data-dir", data, env=env)
        assert r.returncode == 2, r.stdout[-2000:] + r.stderr[-2000:]
        errs = error_lines(r.stderr)
        assert len(errs) == 1 and "no space left on device" in errs[0].lower(), r.stderr[-3000:]
        # nothing half-written is left behind, under a final or a temporary name
        assert not datasets(data)
        assert not list((data / "transitions").glob(".tmp-*")) if (data / "transitions").is_dir() else True
        assert str(full) in errs[0], errs[0]  # the line names where the disk is full
