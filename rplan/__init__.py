"""rplan: reactive plans for a box-pushing mobile robot.

Pure domain code (no Prefect), in layers whose imports point down only:

* :mod:`rplan.lattice` -- the lattice world, the 6-D configuration space, nearest neighbours under
  ``D``, configurations, search and transitions (imports nothing else of rplan);
* :mod:`rplan.store` -- atomic, checksummed artefacts, the transitions dataset, the data-dir catalog;
* :mod:`rplan.plan` -- back-tracking, consolidation, the BM-tree plan, its policy, closed loops;
* :mod:`rplan.physics` -- the pymunk world, its executor, the Gymnasium environment, validation suites;
* :mod:`rplan.export` -- the plan as BehaviorTree.CPP XML and py_trees trees.

The Prefect wiring lives in the sibling package ``pipeline``. Importing ``rplan`` registers the
Gymnasium environment ``rplan/BoxPush-v0`` by an entry-point string (no physics module loads): at
once if Gymnasium is loaded, else the moment it is (``import rplan`` itself does not load Gymnasium,
0.3 s of a command's start-up on a 2-core machine; ``rplan --help`` loads no numpy at all).
"""

import importlib.abc
import importlib.util
import sys

__version__ = "0.1.0"

#: The Gymnasium id of the physics world (:class:`rplan.physics.env.BoxPushEnv`).
ENV_ID = "rplan/BoxPush-v0"
#: Made by the suites (the default start distribution: the ``unseen`` suite), not by the env itself.
ENV_ENTRY_POINT = "rplan.physics.suites:make_env"


def _register(gym) -> None:
    """Register :data:`ENV_ID` with the loaded ``gymnasium`` module (idempotent)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point=ENV_ENTRY_POINT)


class _RegisterWithGymnasium(importlib.abc.MetaPathFinder):
    """Registers :data:`ENV_ID` right after Gymnasium's first import finishes, then leaves ``sys.meta_path``."""

    def find_spec(self, name, path=None, target=None):
        if name != "gymnasium":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None:
            run = spec.loader.exec_module

            def exec_module(module) -> None:
                run(module)
                _register(module)

            spec.loader.exec_module = exec_module
        return spec


if "gymnasium" in sys.modules:
    _register(sys.modules["gymnasium"])
elif not any(isinstance(f, _RegisterWithGymnasium) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWithGymnasium())
