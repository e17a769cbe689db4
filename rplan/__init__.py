"""rplan: reactive plans for a box-pushing mobile robot.

Pure domain code (no Prefect), in layers whose imports point down only:

* :mod:`rplan.lattice` -- the lattice world, the 6-D configuration space, nearest neighbours under
  ``D``, configurations, search and transitions (imports nothing else of rplan);
* :mod:`rplan.store` -- atomic, checksummed artefacts, the transitions dataset, the data-dir catalog;
* :mod:`rplan.plan` -- back-tracking, consolidation, the BM-tree plan, its policy, closed loops;
* :mod:`rplan.physics` -- the pymunk world, its executor, the Gymnasium environment, validation suites;
* :mod:`rplan.export` -- the plan as BehaviorTree.CPP XML and py_trees trees.

The Prefect wiring lives in the sibling package ``pipeline``. Importing ``rplan`` registers the
Gymnasium environment ``rplan/BoxPush-v0`` by an entry-point string (no physics module loads).
"""

from gymnasium.envs.registration import register, registry

__version__ = "0.1.0"

#: The Gymnasium id of the physics world (:class:`rplan.physics.env.BoxPushEnv`).
ENV_ID = "rplan/BoxPush-v0"
#: Made by the suites (the default start distribution: the ``unseen`` suite), not by the env itself.
ENV_ENTRY_POINT = "rplan.physics.suites:make_env"

if ENV_ID not in registry:
    register(id=ENV_ID, entry_point=ENV_ENTRY_POINT)
