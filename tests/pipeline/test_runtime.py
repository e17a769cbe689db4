"""The serverless Prefect path: a generous start-up deadline, one-line failures, no child left behind.

Children are found by a marker in their environment (every descendant inherits it, also
those started after a snapshot and those re-parented to init), zombies count as gone.
The kill tests use ``rplan build`` / ``rplan validate`` on the tiny preset with a temporary
Prefect server in a PREFECT_HOME of their own (the first build also migrates its database):
``RPLAN_ENGINE=prefect`` (the default ``auto`` would run them on the local engine, no server);
the SIGTERM test runs on the local engine too.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import pytest
from conftest import REPO

from pipeline import children, runtime
from pipeline.cli import build_parser

MARK = "RPLAN_TEST_MARK"


# --- helpers ----------------------------------------------------------------------
def clean_env(home: Path, engine: str = "prefect", **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PREFECT_", "RPLAN_"))}
    env.update(PREFECT_HOME=str(home), PREFECT_SERVER_ANALYTICS_ENABLED="false", RPLAN_ENGINE=engine,
               **{MARK: uuid.uuid4().hex}, **extra)
    return env


def marked(env: dict) -> list[int]:
    """Live processes carrying this env's marker (the command and every descendant)."""
    needle = f"{MARK}={env[MARK]}".encode()
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit() and int(d.name) != os.getpid():
            with contextlib.suppress(OSError):
                if needle in (d / "environ").read_bytes().split(b"\0") and children.alive(int(d.name)):
                    out.append(int(d.name))
    return out


def poll(cond, timeout: float, step: float = 0.2):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        v = cond()
        if v:
            return v
        time.sleep(step)
    return cond()


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def rplan(*args, env: dict, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *map(str, args)], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout, check=False)


def start(args: list, env: dict, log: Path) -> subprocess.Popen:
    with open(log, "w") as err, open(f"{log}.out", "w") as out:
        return subprocess.Popen([sys.executable, "-m", "pipeline.cli", *map(str, args)], cwd=REPO, env=env,
                                stdout=out, stderr=err, start_new_session=True)


def wait_for_workers(p: subprocess.Popen, log: Path, n: int = 1, timeout: float = 400,
                     also=lambda: True, server: bool = True) -> list[int]:
    """Poll until the command runs its temporary API server (``server``) and ``n`` process-pool workers
    (and ``also()``)."""
    def ready():
        kids = children.descendants(p.pid)
        cmds = [cmdline(k) for k in kids]
        ok = (not server or any("uvicorn" in c for c in cmds)) and sum("multiprocessing.spawn" in c for c in cmds) >= n
        return kids if ok and also() else None

    kids = poll(lambda: ready() or p.poll() is not None, timeout, 0.05)
    assert kids is not True and kids, f"never saw its server and workers (exit {p.poll()}):\n" + log.read_text()[-3000:]
    return kids


def reap_all(env: dict) -> None:
    for pid in marked(env):
        with contextlib.suppress(OSError):
            os.kill(pid, signal.SIGKILL)


def staging(data: Path, pid: int) -> list[Path]:
    """The validation staging dirs of ``pid`` (named ``.tmp-<run>.<nonce>.<pid>.d``)."""
    return [s for s in data.glob("validation/*/.tmp-*") if s.name.split(".")[-2] == str(pid)]


def one_error_line(stderr: str) -> str:
    lines = stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("rplan: error: "), stderr[-3000:]
    assert "Traceback" not in stderr
    return lines[0]


# --- fast: flags, settings, routing, children of a killed parent ---------------------
def test_verbose_is_global_and_accepted_after_the_command():
    ap = build_parser()
    assert ap.parse_args(["build"]).verbose is False
    assert ap.parse_args(["--verbose", "build"]).verbose is True
    assert ap.parse_args(["build", "--spec", "tiny", "--verbose"]).verbose is True
    assert ap.parse_args(["validate", "-v"]).verbose is True
    assert ap.parse_args(["plan", "show", "latest", "--verbose"]).verbose is True


def _prefect_setting(env: dict) -> int:
    code = ("import pipeline\nfrom prefect.settings import get_current_settings\n"
            "print(get_current_settings().server.ephemeral.startup_timeout_seconds)")
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=120,
                       check=False)
    assert r.returncode == 0, r.stderr[-2000:]
    return int(r.stdout.strip())


def test_startup_timeout_is_prefects_own_setting_and_the_users_value_wins(tmp_path):
    """The name must be the installed Prefect's: a misspelt one would be ignored, leaving 20 s."""
    assert _prefect_setting(clean_env(tmp_path)) == 150
    assert _prefect_setting(clean_env(tmp_path, **{runtime.STARTUP_ENV: "77"})) == 77


PARENT = """
import concurrent.futures, multiprocessing, os, subprocess, sys, time
from pipeline import children

def pid():
    return os.getpid()

if __name__ == "__main__":
    sleeper = [sys.executable, "-c", "import time; time.sleep(300)", "uvicorn"]
    server = children._DieWithParentPopen(sleeper)  # the temporary server's Popen
    control = subprocess.Popen(sleeper)  # a plain child: must survive, or the test proves nothing
    pool = concurrent.futures.ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"),
                                                  initializer=children.die_with_parent)
    worker = pool.submit(pid).result()
    print(server.pid, control.pid, worker, flush=True)
    time.sleep(300)
"""


def test_server_and_pool_children_die_with_a_sigkilled_parent(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(textwrap.dedent(PARENT))
    env = clean_env(tmp_path)
    p = subprocess.Popen([sys.executable, str(script)], cwd=REPO, env=env, stdout=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        server, control, worker = map(int, p.stdout.readline().split())
        assert "time.sleep(300)" in cmdline(server)  # the shim exec'd the real command in the same process
        os.kill(p.pid, signal.SIGKILL)
        p.wait(30)
        assert poll(lambda: not children.alive(server) and not children.alive(worker), 60), \
            [(q, cmdline(q)) for q in marked(env)]
        assert children.alive(control), "the plain child died too: the check cannot tell"
    finally:
        reap_all(env)
        p.stdout.close()


def test_describe_says_what_to_do(tmp_path, monkeypatch):
    monkeypatch.setenv(runtime.STARTUP_ENV, "150")
    e = RuntimeError("Timed out while attempting to connect to ephemeral Prefect API server. "
                     "Ephemeral server process exited with code 1. stdout: x\nstderr: y")
    msg = runtime.describe(e, "build")
    assert "within 150 s" in msg and "exited with code 1" in msg and runtime.STARTUP_ENV in msg and "\n" not in msg
    monkeypatch.setenv(runtime.API_URL_ENV, "http://127.0.0.1:9/api")
    msg = runtime.describe(RuntimeError("Failed to reach API at http://127.0.0.1:9/api/"), "validation")
    assert msg.startswith("cannot reach the Prefect server at http://127.0.0.1:9/api") and "PREFECT_API_URL" in msg
    log = tmp_path / "run.log"
    assert runtime.describe(KeyError("x"), "build", log) == "build failed: KeyError: 'x'"  # no log file yet
    log.write_text("details\n")
    assert runtime.describe(KeyError("x"), "build", log) == f"build failed: KeyError: 'x' (log: {log})"


def _record(level: int, msg: str, exc: bool = False) -> logging.LogRecord:
    info = None
    if exc:
        try:
            raise ValueError("boom")
        except ValueError:
            info = sys.exc_info()
    return logging.LogRecord("prefect.flow_runs", level, __file__, 1, msg, None, info)


def test_quiet_console_sends_everything_to_the_log_and_progress_to_the_terminal(tmp_path, monkeypatch):
    term = io.StringIO()
    h = runtime.QuietConsoleHandler(stream=term)
    h.setFormatter(logging.Formatter("%(levelname)s %(message)s"))
    log = tmp_path / "run.log"
    monkeypatch.setattr(runtime, "_LAST_SESSION", None)  # as in a child process: the environment decides
    monkeypatch.setenv(runtime.LOG_ENV, str(log))
    monkeypatch.delenv(runtime.VERBOSE_ENV, raising=False)
    for r in (_record(logging.INFO, "chunk 1/3 done"), _record(logging.ERROR, "task failed", exc=True),
              _record(logging.WARNING, "retrying", exc=True), _record(logging.INFO, "Starting temporary server on x")):
        h.handle(r)
    text = log.read_text()
    assert all(s in text for s in ("chunk 1/3 done", "task failed", "Traceback", "ValueError: boom", "retrying"))
    assert "chunk 1/3 done" in term.getvalue()
    assert not any(s in term.getvalue() for s in ("task failed", "Traceback", "retrying", "temporary server"))
    monkeypatch.setenv(runtime.VERBOSE_ENV, "1")
    h.handle(_record(logging.ERROR, "shown when verbose", exc=True))
    assert "shown when verbose" in term.getvalue() and "Traceback" in term.getvalue()


def test_an_unreachable_api_url_is_one_line(tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        url = f"http://127.0.0.1:{s.getsockname()[1]}/api"  # bound, not listening: refused
        env = clean_env(tmp_path / "home", PREFECT_API_URL=url)
        r = rplan("build", "--spec", "tiny", "--data-dir", tmp_path / "data", env=env, timeout=120)
    assert r.returncode == 2, r.stderr[-3000:]
    line = one_error_line(r.stderr)
    assert "cannot reach the Prefect server" in line and url in line
    assert not list((tmp_path / "data").glob("transitions/*"))


# --- slow: a real temporary server -----------------------------------------------
@pytest.mark.slow
def test_a_server_that_misses_its_start_up_deadline_is_one_line(tmp_path):
    env = clean_env(tmp_path / "home", **{runtime.STARTUP_ENV: "0"})
    r = rplan("build", "--spec", "tiny", "--data-dir", tmp_path / "data", env=env, timeout=200)
    assert r.returncode == 2, r.stderr[-3000:]
    line = one_error_line(r.stderr)
    assert "temporary API server did not start within 0 s" in line and runtime.STARTUP_ENV in line
    log = Path(line.rsplit("(log: ", 1)[1].rstrip(")"))
    assert log.parent == tmp_path / "data" / "logs" and "Starting temporary server" in log.read_text()
    assert poll(lambda: not marked(env), 60), [(q, cmdline(q)) for q in marked(env)]  # its server stopped too
    # --verbose: Prefect's logs and the traceback on the terminal, then the same one error line
    v = rplan("--verbose", "build", "--spec", "tiny", "--data-dir", tmp_path / "data", env=env, timeout=200)
    assert v.returncode == 2 and "Traceback" in v.stderr and "Starting temporary server" in v.stderr
    errors = [ln for ln in v.stderr.splitlines() if ln.startswith("rplan: error:")]
    assert len(errors) == 1 and "temporary API server did not start" in errors[0], v.stderr[-2000:]


@pytest.fixture(scope="module")
def killed_build(tmp_path_factory):
    """``rplan build --spec tiny`` SIGKILLed while it validates (server + process-pool workers up)."""
    d = tmp_path_factory.mktemp("killed")
    env = clean_env(d / "home")
    # validation.inline_episodes=0: tiny's few episodes on worker processes, as a large run's are
    p = start(["build", "--spec", "tiny", "--set", "validation.inline_episodes=0", "--data-dir", d / "data"], env,
              d / "build.log")
    try:
        # the dataset stage has process workers too: wait for the validation stage's (its staging dir)
        in_validation = lambda: any((d / "data").glob("validation/*/.tmp-*"))  # noqa: E731
        kids = [cmdline(q) for q in wait_for_workers(p, d / "build.log", also=in_validation)]
        os.kill(p.pid, signal.SIGKILL)
        p.wait(30)
        survivors = poll(lambda: not marked(env), 60) or marked(env)
        yield {"data": d / "data", "home": d / "home", "kids": kids, "rc": p.returncode, "survivors": survivors,
               "log": d / "build.log"}
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait(30)
        reap_all(env)


@pytest.mark.slow
def test_sigkilled_build_leaves_no_process_behind(killed_build):
    k = killed_build
    assert k["rc"] == -signal.SIGKILL
    assert k["survivors"] is True, [(q, cmdline(q)) for q in k["survivors"]]
    cmds = k["kids"]  # what was running when it was killed
    assert any("uvicorn" in c for c in cmds) and any("multiprocessing.spawn" in c for c in cmds), cmds


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["prefect", "local"])
def test_sigterm_of_validate_is_one_line_143_no_staging_no_children(killed_build, tmp_path, engine):
    data = killed_build["data"]
    assert (data / "plans" / "sets").is_dir(), "the killed build should have published its plans"
    env = clean_env(killed_build["home"], engine)
    log = tmp_path / "validate.log"
    p = start(["validate", "--preset", "tiny", "--set", "validation.inline_episodes=0", "--data-dir", data], env, log)
    try:
        wait_for_workers(p, log, server=engine == "prefect")
        assert staging(data, p.pid), "a validation staging dir should be open while its workers run"
        os.kill(p.pid, signal.SIGTERM)
        rc = p.wait(120)
        stderr = log.read_text()
        assert rc == 143, stderr[-3000:]
        errors = [ln for ln in stderr.splitlines() if ln.startswith("rplan: error:")]
        assert len(errors) == 1 and "SIGTERM" in errors[0], stderr[-3000:]
        assert "Traceback" not in stderr, stderr[-3000:]
        assert not staging(data, p.pid), "its staging dir must be removed"
        assert poll(lambda: not marked(env), 60), [(q, cmdline(q)) for q in marked(env)]
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGKILL)
        p.wait(30)
        reap_all(env)
