"""The physics world as a Gymnasium environment (``rplan/BoxPush-v0``).

* :mod:`rplan.physics.params` -- the body / execution / limit parameters;
* :mod:`rplan.physics.env` -- :class:`~rplan.physics.env.BoxPushEnv`;
* :mod:`rplan.physics.agents` -- agents on top (a plan or any policy, random)
  and :func:`~rplan.physics.agents.run_episode`;
* :mod:`rplan.physics.wrappers` -- per-tick tracing.

Importing this package is cheap: it only names the environment;
:func:`register_envs` (called when ``rplan`` is imported) registers it by an
entry-point string, so the environment module loads on the first
``gymnasium.make``.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

ENV_ID = "rplan/BoxPush-v0"
ENTRY_POINT = "rplan.physics.env:BoxPushEnv"


def register_envs() -> None:
    """Register ``rplan/BoxPush-v0`` with Gymnasium (idempotent)."""
    if ENV_ID not in registry:
        register(id=ENV_ID, entry_point=ENTRY_POINT)
