"""rplan: reactive plans for a box-pushing mobile robot.

Pure domain code (no Prefect): the lattice world, the 6-D configuration space,
search, transition extraction, the BM-tree plan, its policy and the pymunk
simulation. The Prefect wiring lives in the sibling package ``pipeline``.
"""

__version__ = "0.1.0"
