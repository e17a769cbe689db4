"""``rplan grow``: grow a plan by a rule over training episodes in physics (the ``grow-plan`` flow).

The spec (its ``[growth]`` table, with ``--rule``, ``--parent`` and ``--episodes`` as shorthands for
``--set growth.*``) and the data dir are checked before Prefect starts or anything is written; the
stage is :mod:`pipeline.grow_steps`. Prints the grown plan's id, its parent, the rule and the
training run's figures as JSON.
"""

from __future__ import annotations

import json

from .cli_build import check_writable, engine_of, override_pairs, run_flow
from .data_dir import data_root
from .spec import load_spec

#: The shorthand options and the [growth] keys they set.
SHORTHANDS = {"rule": "growth.rule", "parent": "growth.parent", "episodes": "growth.episodes"}


def grow_overrides(a) -> list[str]:
    """``--set`` pairs with the shorthands appended (a shorthand wins over a ``--set`` of its key)."""
    return list(a.overrides) + [f"{key}={getattr(a, opt)}" for opt, key in SHORTHANDS.items()
                                if getattr(a, opt) is not None]


def cmd_grow(a) -> int:
    overrides = grow_overrides(a)
    spec = load_spec(a.spec, overrides)  # validate before Prefect starts or anything is written
    root = data_root(a.data_dir)
    check_writable(root)
    r = run_flow(a, root, "growth", "grow_plan", engine_of(a, spec), spec=spec.source,
                 overrides=dict(override_pairs(overrides)), data_dir=str(root))
    print(json.dumps(r, indent=2))
    return 0
