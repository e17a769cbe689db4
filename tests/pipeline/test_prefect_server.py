"""``rplan serve`` against a real ``prefect server``: deployments, a served build, artifacts, bad parameters.

The slow part starts ``prefect server start --host 127.0.0.1`` on a free port
with its own PREFECT_HOME, then ``rplan serve`` against it, triggers
``prefect deployment run 'build-plan/paper' --params ...`` (the paper preset
shrunk by spec overrides, the way a user would) and checks the run, the
artefacts on disk and the artifacts on the server. The fast part checks the
deployment objects without a server.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from conftest import REPO

BIN = Path(sys.executable).parent
PREFECT = str(BIN / "prefect")


def _small() -> dict:
    """The paper preset shrunk by spec overrides (what a user passes with --params)."""
    from pipeline.spec import Spec

    o = {"configurations.mode": "sample", "configurations.n": 2000, "search.astar_audit": 3}
    fields = Spec.model_fields
    if "plan" in fields:  # later stages of build-plan, when the spec has them
        o["plan.closed_loop"] = {"sample": 500, "seed": 0}
    if "validation" in fields:
        v = fields["validation"].annotation.model_fields
        o.update({f"validation.{k}": n for k, n in (("lattice", 8), ("unseen", 8), ("outside_map", 4),
                                                     ("robustness", 0), ("trace_sample", 0)) if k in v})
    return o


SMALL = _small()


# --- helpers --------------------------------------------------------------
def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop(proc: subprocess.Popen | None, timeout: float = 20) -> None:
    """SIGTERM the process by its pid, SIGKILL after ``timeout``; then its own process group."""
    if proc is None:
        return
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
    try:  # children it left behind (it was started in a session of its own: pgid == pid)
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def base_env(home: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PREFECT_")}
    env.update(PREFECT_HOME=str(home), PREFECT_SERVER_ANALYTICS_ENABLED="false", PREFECT_RUNNER_POLL_FREQUENCY="1",
               PYTHONUNBUFFERED="1")
    return env


def wait_for(cond, timeout: float, what: str, proc: subprocess.Popen | None = None, log: Path | None = None):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        v = cond()
        if v:
            return v
        if proc is not None and proc.poll() is not None:
            break
        time.sleep(0.25)
    tail = log.read_text()[-3000:] if log and log.exists() else ""
    raise AssertionError(f"{what} not reached after {time.monotonic() - t0:.0f} s (exit {proc and proc.poll()})\n{tail}")


def healthy(url: str) -> bool:
    try:
        return httpx.get(f"{url}/health", timeout=2).status_code == 200
    except httpx.HTTPError:
        return False


def api(url: str, path: str, body: dict | None = None):
    r = httpx.post(f"{url}{path}", json=body or {}, timeout=10)
    r.raise_for_status()
    return r.json()


def deployments(url: str) -> dict[str, dict]:
    flows = {f["id"]: f["name"] for f in api(url, "/flows/filter")}
    return {f"{flows.get(d['flow_id'], '?')}/{d['name']}": d for d in api(url, "/deployments/filter")}


def artifacts(url: str, key: str) -> list[dict]:
    return api(url, "/artifacts/filter", {"artifacts": {"key": {"any_": [key]}}, "sort": "CREATED_DESC"})


def run_deployment(env, name: str, params: dict | None = None, *extra: str, timeout: float = 660):
    cmd = [PREFECT, "deployment", "run", name, *extra]
    if params is not None:
        cmd += ["--params", json.dumps(params)]
    return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, cwd=REPO)


def flow_run_id(out: str) -> str:
    m = re.search(r"UUID: ([0-9a-f-]{36})", out)
    assert m, out[-2000:]
    return m.group(1)


# --- without a server -----------------------------------------------------
def test_deployment_objects(tmp_path, monkeypatch):
    from pipeline import deployments as D
    from pipeline import flows

    monkeypatch.delenv(D.BUILD_CRON_ENV, raising=False)
    monkeypatch.setenv(D.VALIDATE_CRON_ENV, "off")
    deps, skipped = D.build_deployments(tmp_path / "data")
    by_name = {f"{d.flow_name}/{d.name}": d for d in deps}
    assert "build-plan/paper" in by_name
    paper = by_name["build-plan/paper"]
    assert paper.parameters == {"spec": "paper", "data_dir": str((tmp_path / "data").resolve())}
    assert paper.enforce_parameter_schema and paper.entrypoint == "pipeline.flows.build_plan"
    (sched,) = paper.schedules
    assert sched.schedule.cron == D.DEFAULT_BUILD_CRON and sched.schedule.timezone == "UTC"
    schema = paper._parameter_openapi_schema.model_dump()["properties"]
    assert {"spec", "overrides", "data_dir", "runner", "dask_address"} <= set(schema)
    assert "dask" in json.dumps(schema["runner"])  # the runner kinds are an enum the server enforces
    # what is not there yet is skipped with a reason, not an error
    has_validate = hasattr(flows, "validate_plan")
    has_sample = (REPO / "pipeline" / "specs" / "paper-sample.toml").is_file()
    assert ("validate-plan/nightly" in by_name) == has_validate
    assert ("build-plan/paper-sample" in by_name) == has_sample
    assert any("validate-plan/nightly" in s for s in skipped) != has_validate
    if has_validate:
        assert by_name["validate-plan/nightly"].schedules == []  # RPLAN_VALIDATE_CRON=off
    # schedules off, and a bad cron string is one line naming the setting
    assert all(d.schedules == [] for d in D.build_deployments(tmp_path, schedules=False)[0])
    monkeypatch.setenv(D.BUILD_CRON_ENV, "every night")
    with pytest.raises(D.ServeError, match=D.BUILD_CRON_ENV):
        D.build_deployments(tmp_path)


def test_serve_without_a_server_is_a_one_line_error(tmp_path):
    env = base_env(tmp_path / "home")
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", "serve", "--data-dir", str(tmp_path / "d")], env=env,
                       capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "PREFECT_API_URL" in r.stderr
    env["PREFECT_API_URL"] = f"http://127.0.0.1:{free_port()}/api"
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", "serve", "--data-dir", str(tmp_path / "d")], env=env,
                       capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "cannot reach the Prefect server" in r.stderr and env["PREFECT_API_URL"] in r.stderr


def test_artifacts_are_noops_outside_a_run(tmp_path, recwarn):
    import pandas as pd

    from pipeline import prefect_reports as A

    assert not A.in_run()
    assert A.publish_transitions_summary("paper", tmp_path) is None  # no manifest there: not even read
    assert A.publish_table1("paper", pd.DataFrame({"sbm": [1]})) is None
    assert A.publish_variants("paper", pd.DataFrame({"v": [1]})) is None
    assert A.publish_validation("paper", {"lattice": {"n": 1}}) is None
    assert A.publish_dashboard_link("paper", tmp_path / "index.html") is None
    assert not [w for w in recwarn if "Artifact creation outside" in str(w.message)]
    assert A.artifact_key("Paper_Sample", "transitions summary") == "paper-sample-transitions-summary"
    assert all(A.KEY_RE.match(A.artifact_key(p, "table-1")) for p in ("paper", "tiny.v2", "__x__", "A B"))


ARTIFACT_FLOW = """
import sys, warnings
import pandas as pd
from prefect import flow, task
from pipeline import prefect_reports as A

warnings.simplefilter("error", FutureWarning)   # no run-less artifacts
manifest = {"dataset_id": "0123456789abcdef", "spec_hash": "feedc0de", "code_version": "t", "created": "now",
            "summary": {"configurations": 10, "transitions": 30, "behaviour_mix": {"forward": 0.5}},
            "astar_audit": {"n": 2, "suboptimal": 1}, "timings_s": {"wall": 1.0}}

@task
def variants():
    return A.publish_variants("art", pd.DataFrame({"variant": ["exact", "astar"], "dbms": [10, 11],
                                                   "gap": [float("nan"), 0.5]}))

@flow
def art(dash: str) -> dict:
    t1 = pd.DataFrame({"sbm": ["forward"], "dbms_before": [100], "dbms_after": [10], "paper": [12]})
    return {
        "summary": A.publish_transitions_summary("art", manifest),
        "table1": A.publish_table1("art", t1),
        "variants": variants(),
        "validation": A.publish_validation("art", {"lattice": {"n": 10, "successes": 9, "success_rate": 0.9,
                                                               "success_ci95": [0.6, 0.98], "failures": {"stuck": 1}}}),
        "dashboard": A.publish_dashboard_link("art", dash),
        # bad inputs: logged, never raised
        "bad_table1": A.publish_table1("art", t1.drop(columns=["paper"])),
        "bad_summary": A.publish_transitions_summary("art", "/nonexistent/dataset"),
    }

out = art(sys.argv[1])
print({k: (v is not None) for k, v in out.items()})
"""


# --- against a real server ------------------------------------------------
@pytest.fixture(scope="module")
def server(tmp_path_factory):
    d = tmp_path_factory.mktemp("prefect-server")
    port = free_port()
    env = base_env(d / "home")
    log = d / "server.log"
    proc = None
    try:
        with open(log, "w") as out:
            t0 = time.monotonic()
            proc = subprocess.Popen([PREFECT, "server", "start", "--host", "127.0.0.1", "--port", str(port)], env=env,
                                    stdout=out, stderr=subprocess.STDOUT, start_new_session=True, cwd=d)
        url = f"http://127.0.0.1:{port}/api"
        wait_for(lambda: healthy(url), 90, "prefect server /api/health", proc, log)
        print(f"\nprefect server healthy after {time.monotonic() - t0:.1f} s")
        yield {"url": url, "env": {**env, "PREFECT_API_URL": url}, "dir": d, "proc": proc, "log": log}
    finally:
        stop(proc)


@pytest.fixture(scope="module")
def served(server):
    data = server["dir"] / "data"
    log = server["dir"] / "serve.log"
    proc = None
    try:
        with open(log, "w") as out:
            proc = subprocess.Popen([sys.executable, "-m", "pipeline.cli", "serve", "--data-dir", str(data)],
                                    env=server["env"], stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
                                    cwd=REPO)
        wait_for(lambda: "build-plan/paper" in deployments(server["url"]), 90, "deployment build-plan/paper", proc, log)
        # registration happens before polling starts; wait for the runner's "being served" banner
        wait_for(lambda: "being served" in log.read_text(), 60, "rplan serve polling", proc, log)
        yield {**server, "data": data, "serve": proc, "serve_log": log}
    finally:
        stop(proc)


@pytest.mark.slow
def test_every_artifact_kind_publishes_under_its_key(server, tmp_path):
    script = tmp_path / "art_flow.py"
    script.write_text(ARTIFACT_FLOW)
    r = subprocess.run([sys.executable, str(script), str(tmp_path / "dash" / "index.html")], env=server["env"],
                       cwd=REPO, capture_output=True, text=True, timeout=180)
    assert r.returncode == 0, r.stderr[-3000:]
    got = eval(r.stdout.strip().splitlines()[-1])  # noqa: S307 - our own dict of bools
    assert got == {"summary": True, "table1": True, "variants": True, "validation": True, "dashboard": True,
                   "bad_table1": False, "bad_summary": False}
    assert "artifact table1 not published" in r.stderr and "/nonexistent/dataset" in r.stderr
    url = server["url"]
    kinds = {k: artifacts(url, k) for k in ("art-transitions-summary", "art-table-1", "art-variants",
                                            "art-validation-metrics", "art-validation-report", "art-dashboard")}
    assert all(len(v) == 1 and v[0]["flow_run_id"] for v in kinds.values()), kinds
    assert kinds["art-variants"][0]["task_run_id"]  # created in a task: belongs to the task run
    assert "| forward | 100 | 10 | 12 | -2 |" in kinds["art-table-1"][0]["data"]
    assert (tmp_path / "dash" / "index.html").as_uri() in kinds["art-dashboard"][0]["data"]
    assert json.loads(kinds["art-variants"][0]["data"])[0]["gap"] is None  # NaN made JSON-safe


@pytest.mark.slow
def test_deployments_registered_with_nightly_schedules(served):
    deps = deployments(served["url"])
    paper = deps["build-plan/paper"]
    assert not paper["paused"] and paper["enforce_parameter_schema"]
    assert [s["schedule"]["cron"] for s in paper["schedules"] if s["active"]] == ["0 2 * * *"]
    assert paper["parameters"]["data_dir"] == str(served["data"].resolve())
    log = served["serve_log"].read_text()
    if "build-plan/paper-sample" not in deps:
        assert "build-plan/paper-sample: skipped" in log
    if "validate-plan/nightly" not in deps:
        assert "validate-plan/nightly: skipped" in log


@pytest.mark.slow
def test_served_build_writes_artefacts_and_artifacts(served):
    from pipeline.spec import load_spec

    env, url = served["env"], served["url"]
    t0 = time.monotonic()
    r = run_deployment(env, "build-plan/paper", {"overrides": SMALL}, "--watch", "--watch-timeout", "600")
    took = time.monotonic() - t0
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:] + served["serve_log"].read_text()[-3000:]
    assert "Completed" in r.stdout
    print(f"\nserved build (trigger to Completed): {took:.1f} s")
    run1 = flow_run_id(r.stdout)

    ds = served["data"] / "transitions" / load_spec("paper", SMALL).dataset_id()
    m = json.loads((ds / "manifest.json").read_text())
    assert m["rows"]["configurations"] == 2000 and m["astar_audit"]["n"] == 3
    assert all((ds / f).is_file() for f in m["files"])
    assert not list(ds.parent.glob(".tmp-*"))

    # the same run again: the dataset is reused, and each run adds an artifact version
    r2 = run_deployment(env, "build-plan/paper", {"overrides": SMALL}, "--watch", "--watch-timeout", "300")
    assert r2.returncode == 0, r2.stdout[-2000:]
    run2 = flow_run_id(r2.stdout)
    subflows = api(url, "/flow_runs/filter", {"flow_runs": {"parent_flow_run_id": {"any_": [run2]}}})
    ids = [run2] + [x["id"] for x in subflows]  # build-stages logs under its own (sub)flow run
    logs = " ".join(x["message"] for x in api(url, "/logs/filter", {"logs": {"flow_run_id": {"any_": ids}}}))
    assert f"transitions {ds.name}: reused" in logs, logs[-2000:]

    key = "paper-transitions-summary"
    versions = artifacts(url, key)
    assert [a["flow_run_id"] for a in versions][:2] == [run2, run1]
    rows = json.loads(versions[0]["data"])
    got = {(x["section"], x["metric"]): x["value"] for x in rows}
    assert got[("dataset", "dataset_id")] == ds.name
    assert got[("summary", "configurations")] == 2000 and got[("astar_audit", "n")] == 3
    # the CLI users are told to use shows the same history
    r = subprocess.run([PREFECT, "artifact", "inspect", key, "--output", "json"], env=env, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert {run1, run2} <= {a["flow_run_id"] for a in json.loads(r.stdout)}


@pytest.mark.slow
def test_bad_parameters_fail_at_once_naming_them(served):
    env, url = served["env"], served["url"]
    # ill-typed: refused by the server when the run is created, naming the parameter
    r = run_deployment(env, "build-plan/paper", {"runner": "gpu"}, timeout=120)
    assert r.returncode != 0 and "runner" in r.stdout + r.stderr, r.stdout + r.stderr
    # well-typed but an invalid spec: the run fails at its first step, its state message names the field
    t0 = time.monotonic()
    r = run_deployment(env, "build-plan/paper", {"overrides": {"world.cell_px": 7}}, "--watch", "--watch-timeout",
                       "120", timeout=180)
    assert r.returncode == 1 and "Failed" in r.stdout, r.stdout[-2000:]
    assert time.monotonic() - t0 < 60
    run = api(url, "/flow_runs/filter", {"flow_runs": {"id": {"any_": [flow_run_id(r.stdout)]}}})[0]
    assert run["state"]["type"] == "FAILED"
    assert "cell_px" in run["state"]["message"] and "7" in run["state"]["message"], run["state"]["message"]
    assert not (served["data"] / "transitions").exists() or not list((served["data"] / "transitions").glob(".tmp-*"))


@pytest.mark.slow
def test_schedules_survive_stopping_serve(served):
    stop(served["serve"])
    # it stopped on SIGTERM by itself: stop() sends SIGKILL only after its timeout
    assert served["serve"].returncode != -signal.SIGKILL, "rplan serve ignored SIGTERM"
    paper = deployments(served["url"])["build-plan/paper"]
    assert not paper["paused"]
    assert all(s["active"] for s in paper["schedules"]) and paper["schedules"]
    assert "Traceback" not in served["serve_log"].read_text().split("SIGTERM received")[-1]
