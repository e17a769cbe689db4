"""The physics layer: the pymunk world, its executor, the Gymnasium environment, validation suites.

* :mod:`rplan.physics.params` -- the body / execution / limit parameters;
* :mod:`rplan.physics.bodies` -- the pymunk bodies, episode configurations and results;
* :mod:`rplan.physics.controller` -- lattice perception and execution of behaviours;
* :mod:`rplan.physics.env` -- :class:`~rplan.physics.env.BoxPushEnv` (``rplan/BoxPush-v0``), run tick by
  tick by :mod:`rplan.physics.episode`;
* :mod:`rplan.physics.agents` -- agents on top (a plan or any policy, random) and
  :func:`~rplan.physics.agents.run_episode`;
* :mod:`rplan.physics.wrappers` -- per-tick tracing;
* :mod:`rplan.physics.suites` -- the validation suites, and the env's start distributions
  (:func:`~rplan.physics.suites.make_env` makes ``rplan/BoxPush-v0``); their episodes run in
  :mod:`rplan.physics.runs`, their summaries are :mod:`rplan.physics.metrics`, and the configuration tables' columns, arenas and
  user files :mod:`rplan.physics.configs`.

The environment is registered with Gymnasium by :mod:`rplan` (:data:`rplan.ENV_ID`).
"""

from rplan import ENV_ID

__all__ = ["ENV_ID"]
