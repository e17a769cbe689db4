"""The streamed dataset stage (pipeline.chunks): the same bytes however its goals are split; its parts."""

import hashlib
import logging
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from pipeline import build_steps, chunks, pool, progress, runtime
from pipeline.spec import load_spec
from rplan.lattice import configurations
from rplan.lattice.world import World
from rplan.store import artefact, cspace_stats, dataset, staging


def _digests(d: Path) -> dict[str, str]:
    return {p.relative_to(d).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.rglob("*.parquet"))}


def _streamed(spec, final: Path, workers: int, goals_per_job: int) -> Path:
    st = staging.staging_dir(final)
    res = chunks.run_jobs(build_steps.dataset_jobs(spec, st, goals_per_job), workers)
    return build_steps.stage_publish_results(spec, st, final, res, 0.0)


def test_enumerate_goal_is_the_goal_slice_of_enumerate_all():
    w = World(width_px=60, height_px=40, cell=20, margin=1)
    full = configurations.enumerate_all(w)
    for gi, gj in [(0, 0), (2, 1), (3, 2)]:
        want = full[(full.goal_i == gi) & (full.goal_j == gj)].reset_index(drop=True)
        pd.testing.assert_frame_equal(configurations.enumerate_goal(w, gi, gj), want)


def test_streamed_dataset_is_the_same_bytes_however_the_goals_are_split(tmp_path):
    """One goal per job on two threads (the threads and processes runners), or with a spawned process
    too, or three goals per job in one (a Dask chunk): the same dataset, and the same cspace summary as
    the whole table's."""
    for preset in ("tiny", "paper-sample"):
        spec = load_spec(preset)
        old = _streamed(spec, tmp_path / preset / "chunked" / spec.dataset_id(), 1, 3)
        new = _streamed(spec, tmp_path / preset / "per-goal" / spec.dataset_id(), 2, 1)
        assert _digests(new) == _digests(old) and len(_digests(new)) > 3
        if preset == "tiny":  # three workers: two threads here and a spawned process
            spawned = _streamed(spec, tmp_path / preset / "spawned" / spec.dataset_id(), 3, 1)
            assert _digests(spawned) == _digests(old)
        whole = dataset.write_cspace_summary(new, tmp_path / preset / cspace_stats.CSPACE_SUMMARY)
        assert whole.read_bytes() == (new / cspace_stats.CSPACE_SUMMARY).read_bytes()
        mo, mn = artefact.read_manifest(old), artefact.read_manifest(new)
        assert mo["summary"] == mn["summary"] and mo["rows"] == mn["rows"]
        assert 0 < mn["timings_s"]["extract"] and 0 < mn["timings_s"]["search"]  # each job times both parts
        assert {k: v for k, v in mo["astar_audit"].items() if k != "seconds"} == \
            {k: v for k, v in mn["astar_audit"].items() if k != "seconds"}


def test_merged_cspace_counts_equal_the_whole_table_summary():
    rng = np.random.default_rng(1)
    n = 3000
    tr = pd.DataFrame({c: rng.choice([0.0, -0.0, 20.0, 28.2843, 45.0, -135.0], n) for p in cspace_stats.PAIRS.values() for c in p})
    tr["behaviour"] = rng.choice(["forward", "turn_left", "turn_right"], n)
    codes = pd.Categorical(tr.behaviour, categories=["forward", "turn_left", "turn_right"]).codes
    parts = [cspace_stats.cspace_counts(codes[i : i + 700], tr.iloc[i : i + 700]) for i in range(0, n, 700)]
    got = cspace_stats.summary_from_counts(cspace_stats.merge_cspace_counts(parts))
    pd.testing.assert_frame_equal(got, cspace_stats.cspace_summary(tr))


def test_a_failed_background_write_raises_and_leaves_nothing_writing(tmp_path, monkeypatch):
    """The partitions are written on a thread while the next goal is solved: a write that fails makes
    run() raise, and no write is still running (or queued) once it has."""
    spec = load_spec("tiny")
    (job,) = build_steps.dataset_jobs(spec, tmp_path, goals_per_job=6)[:1]
    write, calls = dataset.write_partition, []

    def flaky(tab, root, name, gi, gj):
        calls.append((name, gi, gj))
        if len(calls) == 3:
            raise OSError("disk full")
        return write(tab, root, name, gi, gj)

    monkeypatch.setattr(dataset, "write_partition", flaky)
    with pytest.raises(OSError, match="disk full"):
        chunks.run(job)
    assert not [t for t in threading.enumerate() if t.name.startswith("rplan-parquet")]
    assert 3 <= len(calls) <= 6  # the failure surfaced at the next goal at the latest
    assert len(list(tmp_path.rglob("*.parquet"))) == len(calls) - 1


def test_run_jobs_threads_stop_at_a_failed_job_and_leave_nothing_running(monkeypatch):
    """Two jobs at a time on this process's threads: results in job order, ``on_done`` once per job;
    a job that fails makes run_jobs raise, no job starts after it, and none is running once it has."""
    ran, done = [], []

    def fake(job):
        ran.append((job, threading.current_thread().name))
        time.sleep(0.01)
        if job == 6:
            raise RuntimeError("job 6 failed")
        return {"job": job}

    monkeypatch.setattr(chunks, "run", fake)
    assert chunks.run_jobs(list(range(6)), 2, done.append) == [{"job": j} for j in range(6)]
    assert sorted(d["job"] for d in done) == list(range(6))
    assert len({name for _, name in ran}) == 2  # both threads took jobs
    ran.clear()
    with pytest.raises(RuntimeError, match="job 6 failed"):
        chunks.run_jobs(list(range(10)), 2)
    assert not [t for t in threading.enumerate() if t.name.startswith(pool.THREAD_PREFIX)]
    started = [j for j, _ in ran]
    assert 6 in started and len(started) < 10  # taken from the back: 9, 8, 7, 6 and at most one more


def test_progress_counts_and_reports_once():
    lines = []
    with progress.progress(5, "episodes", unit="episodes", log=lines.append, terminal=False) as advance:
        for _ in range(3):
            advance()
        advance(2)
    assert len(lines) == 1 and lines[0].startswith("episodes: 5/5 episodes in ")
    assert progress.active_console() is None


def test_task_run_chatter_stays_in_the_log_file_but_task_messages_show():
    def rec(name, msg):
        return logging.LogRecord(name, logging.INFO, __file__, 1, msg, None, None)

    assert not runtime.for_terminal(rec("prefect.task_runs", "Finished in state Completed()"))
    assert runtime.for_terminal(rec("prefect.task_runs", "search + extract: 35/35 goals in 2.0 s"))
    assert runtime.for_terminal(rec("prefect.flow_runs", "Finished in state Completed()"))
