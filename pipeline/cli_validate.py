"""``rplan validate``: a new physics validation run of an existing plan (the ``validate-plan`` flow).

The ``--configs`` rows, the plan and ``--out`` are checked before Prefect starts or anything is written.
"""

from __future__ import annotations

import json
from pathlib import Path

from . import plan_steps, validation_steps
from .cli_build import check_writable, engine_of, override_pairs, run_flow
from .cli_common import CLIError
from .data_dir import data_root
from .outputs import refuse_inside_layout
from .spec import load_spec


def cmd_validate(a) -> int:
    spec = load_spec(a.spec or a.preset, a.overrides)
    root = data_root(a.data_dir)
    if a.configs:  # every row checked before anything is written or simulated
        validation_steps.user_suite(a.configs, spec.world.build(), spec.validation.physics_params,
                                     max_rows=spec.validation.max_episodes)
    plan_set = plan_steps.resolve_plan_set(root, a.plan, a.preset)  # fail fast on an unknown plan
    if a.out:
        refuse_inside_layout(root, Path(a.out), "--out")
    if a.out and Path(a.out).exists():
        raise CLIError(f"{a.out}: already exists (a validation run is never overwritten)")
    check_writable(root)
    plan = plan_set.get("dir") or a.plan  # a plan directory is used where it is
    r = run_flow(a, root, "validation", "validate_plan", engine_of(a, spec), plan=plan, preset=a.preset, spec=spec.source, overrides=dict(override_pairs(a.overrides)),
                      suite=a.suite, configs=str(Path(a.configs).resolve()) if a.configs else None,
                      out=str(Path(a.out).resolve()) if a.out else None, data_dir=str(root), runner=a.runner,
                      ablation=a.ablation)
    print(json.dumps(r, indent=2))
    return 0
