"""Prefect deployments of rplan, served by ``rplan serve``.

``rplan serve`` registers these deployments with the Prefect server in
``PREFECT_API_URL`` and runs their flow runs (each in a subprocess of the
serving process) until it is stopped:

================================  =====================================  ==========================
deployment                        what                                   default schedule (cron)
================================  =====================================  ==========================
``build-plan/paper``              the whole build of the ``paper``       ``RPLAN_BUILD_CRON``
                                  preset (reuses unchanged artefacts)     = ``0 2 * * *``
``build-plan/paper-sample``       the same for ``paper-sample``           ``RPLAN_BUILD_CRON``
                                  (skipped while its preset file is
                                  missing)
``validate-plan/nightly``         ``pipeline.flows.validate_plan``        ``RPLAN_VALIDATE_CRON``
                                  (skipped while the flow is missing)     = ``0 4 * * *``
``grow-plan/paper-sample``        the paper-size plan (``paper-sample``   ``RPLAN_GROW_CRON``
                                  radius) grown by the ``paper``          = ``0 3 * * *``
                                  preset's ``[growth]`` table (an
                                  unchanged run reuses its plan)
================================  =====================================  ==========================

Settings (environment variables, read when ``rplan serve`` starts):

* ``RPLAN_BUILD_CRON`` / ``RPLAN_VALIDATE_CRON`` / ``RPLAN_GROW_CRON``: cron strings; ``off``
  removes that schedule (the deployment stays, for manual runs).
* ``RPLAN_SCHEDULE_TZ``: IANA time zone of the cron strings (default ``UTC``).
* ``RPLAN_SERVE_LIMIT``: most flow runs this process runs at once (default 1;
  further runs wait, they are not dropped).
* ``PREFECT_RUNNER_POLL_FREQUENCY`` (Prefect's own): seconds between polls
  for runs to start (default 10); tests use 1.

Schedules are not paused when ``rplan serve`` stops (``pause_on_shutdown=False``),
so a restart of the serving process resumes the nightly runs by itself; runs due
while nothing serves stay ``Scheduled`` (then ``Late``) and start when it is back.

Parameters are the flows' typed signatures, enforced by the server
(``enforce_parameter_schema``): a run with an ill-typed parameter (``runner="gpu"``)
is refused when it is created, naming the parameter; a well-typed but invalid
spec override (``{"world.cell_px": 7}``) fails the run at its first step with
the spec's one-line message naming the field.
"""

from __future__ import annotations

import inspect
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
from prefect import serve as prefect_serve
from prefect.client.schemas.schedules import CronSchedule
from prefect.logging import get_logger
from prefect.settings import get_current_settings
from prefect.types.entrypoint import EntrypointType

from . import flows
from .data_dir import data_root, ensure_writable
from .presets import SPEC_DIR

BUILD_CRON_ENV = "RPLAN_BUILD_CRON"
VALIDATE_CRON_ENV = "RPLAN_VALIDATE_CRON"
GROW_CRON_ENV = "RPLAN_GROW_CRON"
TZ_ENV = "RPLAN_SCHEDULE_TZ"
LIMIT_ENV = "RPLAN_SERVE_LIMIT"

DEFAULT_BUILD_CRON = "0 2 * * *"      # nightly regeneration, 02:00
DEFAULT_VALIDATE_CRON = "0 4 * * *"   # nightly validation, 04:00 (after the build)
DEFAULT_GROW_CRON = "0 3 * * *"       # nightly growth, 03:00 (after the build, whose plans it grows)
DEFAULT_TZ = "UTC"
DEFAULT_LIMIT = 1


class ServeError(ValueError):
    """``rplan serve`` cannot start; the message is one line."""


@dataclass(frozen=True)
class DeploymentDef:
    flow_attr: str             # attribute of pipeline.flows
    name: str                  # deployment name (the part after "<flow>/")
    cron_env: str
    default_cron: str
    parameters: dict[str, Any] = field(default_factory=dict)
    preset: str | None = None  # a spec preset that must exist
    description: str = ""

    @property
    def flow_name(self) -> str:
        return self.flow_attr.replace("_", "-")

    @property
    def full_name(self) -> str:
        return f"{self.flow_name}/{self.name}"


DEPLOYMENTS: tuple[DeploymentDef, ...] = (
    DeploymentDef("build_plan", "paper", BUILD_CRON_ENV, DEFAULT_BUILD_CRON, {"spec": "paper"}, preset="paper",
                  description="Nightly build of the paper preset: transitions, plan, validation, dashboard "
                              "(unchanged artefacts are reused)."),
    DeploymentDef("build_plan", "paper-sample", BUILD_CRON_ENV, DEFAULT_BUILD_CRON, {"spec": "paper-sample"},
                  preset="paper-sample",
                  description="Nightly build of the paper-sample preset (the paper-scale hand-moved sample)."),
    DeploymentDef("validate_plan", "nightly", VALIDATE_CRON_ENV, DEFAULT_VALIDATE_CRON, {"spec": "paper", "ablation": False},
                  description="Nightly validation of the paper plan in the physics simulator."),
    DeploymentDef("grow_plan", "paper-sample", GROW_CRON_ENV, DEFAULT_GROW_CRON,
                  {"spec": "paper", "overrides": {"growth.parent": "paper-sample:radius"}}, preset="paper",
                  description="Nightly growth of the paper-size plan (paper-sample radius) over the paper "
                              "preset's training episodes (an unchanged run reuses its grown plan)."),
)


def _logger():
    return get_logger("rplan.serve")


def schedule_for(d: DeploymentDef) -> list:
    """The deployment's schedules from the environment ([] when ``off``)."""
    cron = os.environ.get(d.cron_env, "").strip() or d.default_cron
    if cron.lower() in ("off", "none", "-"):
        return []
    tz = os.environ.get(TZ_ENV, "").strip() or DEFAULT_TZ
    try:
        return [CronSchedule(cron=cron, timezone=tz)]
    except ValueError as e:  # pydantic ValidationError is a ValueError
        first = getattr(e, "errors", lambda: [{"msg": str(e)}])()[0]["msg"]
        raise ServeError(f"{d.cron_env}={cron!r} / {TZ_ENV}={tz!r}: {first}") from None


def build_deployments(data_dir: str | os.PathLike | None = None, schedules: bool = True,
                      defs: tuple[DeploymentDef, ...] = DEPLOYMENTS) -> tuple[list, list[str]]:
    """The served deployments and, for each one left out, a one-line reason.

    Nothing here talks to the server: ``to_deployment`` only builds objects.
    """
    root = str(data_root(data_dir))
    out, skipped = [], []
    for d in defs:
        fl = getattr(flows, d.flow_attr, None)
        if fl is None:
            skipped.append(f"{d.full_name}: skipped, pipeline.flows.{d.flow_attr} does not exist yet")
            continue
        if d.preset and not (SPEC_DIR / f"{d.preset}.toml").is_file():
            skipped.append(f"{d.full_name}: skipped, preset file {SPEC_DIR / (d.preset + '.toml')} is missing")
            continue
        if fl.name != d.flow_name:
            skipped.append(f"{d.full_name}: skipped, pipeline.flows.{d.flow_attr} is flow {fl.name!r}")
            continue
        accepted = inspect.signature(fl.fn).parameters
        params = {k: v for k, v in {**d.parameters, "data_dir": root}.items() if k in accepted}
        out.append(fl.to_deployment(
            name=d.name,
            schedules=schedule_for(d) if schedules else [],
            parameters=params,
            description=d.description,
            tags=["rplan"] + ([d.preset] if d.preset else []),
            enforce_parameter_schema=True,
            entrypoint_type=EntrypointType.MODULE_PATH,  # pipeline.flows.<flow>, independent of the cwd
        ))
    return out, skipped


def _api_url() -> str:
    url = get_current_settings().api.url
    if not url:
        raise ServeError("PREFECT_API_URL is not set: start a server (prefect server start --host 127.0.0.1) "
                         "and export PREFECT_API_URL=http://127.0.0.1:4200/api")
    return str(url).rstrip("/")


def _check_server(url: str, timeout: float = 10.0) -> None:
    try:
        httpx.get(f"{url}/health", timeout=timeout)
    except httpx.TransportError as e:  # an HTTP status (e.g. Cloud's 401 without a key) is left to Prefect
        raise ServeError(f"cannot reach the Prefect server at {url} ({type(e).__name__}: {e})".splitlines()[0]) from None


def _limit() -> int | None:
    raw = os.environ.get(LIMIT_ENV, "").strip()
    if not raw:
        return DEFAULT_LIMIT
    try:
        n = int(raw)
    except ValueError:
        raise ServeError(f"{LIMIT_ENV}={raw!r}: expected a whole number (0 = no limit)") from None
    if n < 0:
        raise ServeError(f"{LIMIT_ENV}={raw!r}: expected a whole number (0 = no limit)")
    return n or None


def serve(data_dir: str | os.PathLike | None = None, schedules: bool = True) -> int:
    """Register the deployments with the server in PREFECT_API_URL and run them until stopped.

    Returns the exit code (0 after SIGINT / SIGTERM). Raises :class:`ServeError`
    (a ``ValueError``, printed by the CLI as one line) when it cannot start.
    """
    url = _api_url()
    _check_server(url)
    root = data_root(data_dir)
    ensure_writable(root, ServeError)
    limit = _limit()
    deps, skipped = build_deployments(root, schedules)
    log = _logger()
    for s in skipped:
        log.warning(s)
    if not deps:
        raise ServeError("no deployments to serve")
    log.info("serving %s against %s (data %s, schedules %s, at most %s run(s) at once)",
             ", ".join(f"{d.flow_name}/{d.name}" for d in deps), url, root, "on" if schedules else "off",
             limit or "any")
    sys.stdout.flush()
    # pause_on_shutdown=False: a stop or restart of this process leaves the schedules on.
    prefect_serve(*deps, pause_on_shutdown=False, limit=limit, print_starting_message=True)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(serve(Path(sys.argv[1]) if len(sys.argv) > 1 else None))
