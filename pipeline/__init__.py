"""Prefect wiring of the rplan stages: specs, tasks, flows, deployments, CLI.

Prefect settings that keep a serverless run quiet are set here, for the
project rather than on the user's machine (an explicit environment value wins).
"""

import os

_QUIET_PREFECT = {
    # Offline machines: no "Failed to send telemetry" at every start.
    "PREFECT_SERVER_ANALYTICS_ENABLED": "false",
    "DO_NOT_TRACK": "1",
}
for _k, _v in _QUIET_PREFECT.items():
    os.environ.setdefault(_k, _v)
