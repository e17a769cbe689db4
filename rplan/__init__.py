"""rplan: reactive plans for a box-pushing mobile robot.

Pure domain code (no Prefect): the lattice world, the 6-D configuration space,
search, transition extraction, the BM-tree plan, its policy and the pymunk
simulation. The Prefect wiring lives in the sibling package ``pipeline``.
"""

from rplan.physics import register_envs as _register_envs

__version__ = "0.1.0"

_register_envs()  # gymnasium.make("rplan/BoxPush-v0"); the env module loads on first make
