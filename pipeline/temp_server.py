"""Prefect's temporary API server, started by the command as soon as it knows it will run a flow.

Without ``PREFECT_API_URL`` Prefect starts this server itself, inside the first flow call: after the
command has imported Prefect and the stages, and before the first task, so its start-up (a uvicorn
subprocess importing Prefect's server, ~7 CPU-seconds) adds to the command's wall time in full.
:class:`TemporaryServer` runs the same uvicorn command (Prefect's
``prefect.server.api.server:create_app``, UI off, ephemeral settings) the moment the spec is valid,
so it starts on the other core while this process imports Prefect and the stages; the command then
sets ``PREFECT_API_URL`` to it (its workers inherit it), waits for ``/health``, runs the flow and
stops the server. It listens on 127.0.0.1 on a socket this process binds first (``--fd``), so no
port is raced for; like every child it dies with the command (:mod:`pipeline.children`).

Before the server starts (and its start-up clock with it) :func:`migrate_database` brings Prefect's
database up to this Prefect's schema, once per ``PREFECT_HOME`` and Prefect version (a stamp file
records it), so a first run with a new ``PREFECT_HOME`` on a loaded machine does not migrate under the
server's deadline; the install no longer does it, and the local engine never needs it.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import importlib.util
import logging
import os
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

from filelock import FileLock

from .children import DEATHSIG_SHIM, deathsig_supported

#: What Prefect sets for its own temporary server (``SubprocessASGIServer._run_uvicorn_command``).
SERVER_ENV = {"PREFECT_UI_ENABLED": "0", "PREFECT__SERVER_EPHEMERAL": "1", "PREFECT__SERVER_FINAL": "1"}


#: In ``PREFECT_HOME``: the Prefect version and database URL its database was last migrated for.
MIGRATED_STAMP = "rplan-migrated"
DB_URL_ENV = "PREFECT_API_DATABASE_CONNECTION_URL"


class ServerFailed(RuntimeError):
    """The temporary server exited or did not answer in time; the message is one line."""


class TemporaryServer:
    """A uvicorn child serving Prefect's API on 127.0.0.1 (``start``, ``wait_ready``, ``stop``)."""

    def __init__(self) -> None:
        self.process: subprocess.Popen | None = None
        self.port: int | None = None
        self.started = 0.0  # time.monotonic() at start
        self._stderr = None

    @property
    def address(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    @property
    def api_url(self) -> str:
        return f"{self.address}/api"

    def start(self) -> TemporaryServer:
        migrate_database()
        sock = socket.create_server(("127.0.0.1", 0))
        self.port = sock.getsockname()[1]
        app_dir = Path(importlib.util.find_spec("prefect").origin).parent.parent  # no Prefect import here
        cmd = [sys.executable, "-m", "uvicorn", "--app-dir", str(app_dir), "--factory",
               "prefect.server.api.server:create_app", "--fd", str(sock.fileno()), "--log-level", "error",
               "--lifespan", "on"]
        if deathsig_supported():
            cmd = [sys.executable, "-c", DEATHSIG_SHIM, str(os.getpid()), *cmd]
        self.started = time.monotonic()
        self._stderr = tempfile.TemporaryFile()  # not a pipe: a chatty server never blocks on it
        try:
            self.process = subprocess.Popen(cmd, env={**os.environ, **SERVER_ENV}, pass_fds=(sock.fileno(),),
                                            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                            stderr=self._stderr)
        finally:
            sock.close()  # the child holds it now
        return self

    def wait_ready(self, timeout: float) -> None:
        """Until ``/health`` answers; :class:`ServerFailed` if the server exits or ``timeout`` s pass."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            code = self.process.poll()
            if code is not None:
                raise ServerFailed(f"exited with code {code}{_last_line(self._stderr)}")
            try:
                with urllib.request.urlopen(f"{self.api_url}/health", timeout=0.5) as r:
                    if r.status == 200:
                        return
            except (urllib.error.URLError, OSError, TimeoutError):
                pass
            time.sleep(0.05)
        raise ServerFailed(f"did not answer within {timeout:g} s")

    def stop(self, grace: float = 5.0) -> None:
        if self.process is None or self.process.poll() is not None:
            return
        self.process.terminate()
        try:
            self.process.wait(grace)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        with contextlib.suppress(OSError):
            self._stderr.close()


def _last_line(f) -> str:
    with contextlib.suppress(OSError, ValueError):
        f.seek(0)
        lines = [x for x in f.read().decode(errors="replace").splitlines() if x.strip()]
        if lines:
            return f" ({lines[-1].strip()[:200]})"
    return ""


def prefect_home() -> Path:
    return Path(os.environ.get("PREFECT_HOME") or Path.home() / ".prefect").expanduser()


def migrate_database(timeout: float = 600.0) -> bool:
    """Run ``prefect server database upgrade`` unless ``PREFECT_HOME``'s stamp says this Prefect version
    migrated this database already; True if it ran. Concurrent commands with one ``PREFECT_HOME`` take
    turns (a file lock). A failure is logged and left to the server, which migrates on start as before."""
    home = prefect_home()
    key = f"prefect {importlib.metadata.version('prefect')} {os.environ.get(DB_URL_ENV) or 'default'}\n"
    if _migrated(home, key):
        return False
    home.mkdir(parents=True, exist_ok=True)
    with FileLock(home / f"{MIGRATED_STAMP}.lock"):
        if _migrated(home, key):
            return False
        cmd = [sys.executable, "-m", "prefect", "server", "database", "upgrade", "-y"]
        try:
            r = subprocess.run(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                               text=True, timeout=timeout, env={"PREFECT_SERVER_ANALYTICS_ENABLED": "false",
                                                                **os.environ})
        except subprocess.TimeoutExpired:
            r = subprocess.CompletedProcess(cmd, -1, stderr=f"no answer in {timeout:g} s")
        if r.returncode:
            tail = [x for x in r.stderr.splitlines() if x.strip()][-1:] or ["no message"]
            logging.getLogger("prefect.rplan").warning("migrating Prefect's database failed (%s); the server "
                                                       "migrates it as it starts", tail[0].strip()[:200])
            return True
        tmp = home / f".{MIGRATED_STAMP}.{os.getpid()}"
        tmp.write_text(key)
        tmp.replace(home / MIGRATED_STAMP)
    return True


def _migrated(home: Path, key: str) -> bool:
    """The stamp matches, and the default SQLite database (when no URL names another) still exists."""
    try:
        stamp = (home / MIGRATED_STAMP).read_text()
    except OSError:
        return False
    return stamp == key and (bool(os.environ.get(DB_URL_ENV)) or (home / "prefect.db").exists())
