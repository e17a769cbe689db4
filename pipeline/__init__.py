"""Prefect wiring of the rplan stages: specs, tasks, flows, deployments, CLI.

Prefect settings that keep a serverless run quiet (and let it start on a loaded
machine) are set here, for the project rather than on the user's machine (an
explicit environment value wins).
"""

import os

_QUIET_PREFECT = {
    # Offline machines: no "Failed to send telemetry" at every start.
    "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
    "DO_NOT_TRACK": "1",
    # The temporary API server must answer within this many seconds (Prefect's default, 20, is
    # less than its imports and SQLite migrations take on a loaded 2-core machine: 17.7 s measured).
    "PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS": "150",
}
for _k, _v in _QUIET_PREFECT.items():
    os.environ.setdefault(_k, _v)
