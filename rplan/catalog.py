"""Which artefacts of a data dir are current: one answer for the CLI, the flows and the dashboard.

Pure (no Prefect, no pandas): it only reads the plan-set files the plan stage
(:func:`pipeline.plan_stages.build_plan_set`) writes,
``<root>/plans/sets/<set_id>.json``, each naming the plans one build made::

    {"set_id": ..., "preset": "paper", "dataset_id": ..., "created": "2026-01-01T00:00:00Z",
     "default": <plan id of the default variant>, "variants": {"radius": <plan id>, "kmeans": <plan id>, ...}}

"The latest plan of a preset" (``rplan plan show latest``) is the default
variant of the preset's newest set; the other variants of that set are
variants, never "the plan". A set is newer by its ``created`` timestamp (ISO
8601 UTC, so string order is time order); on a tie the first file in name
order wins.
"""

from __future__ import annotations

import json
from pathlib import Path

#: Where the plan sets live, relative to the data dir.
SETS_DIR = Path("plans") / "sets"


def sets_dir(root: Path) -> Path:
    return Path(root) / SETS_DIR


def plan_sets(root: Path) -> list[dict]:
    """Every readable plan set under ``root``, in file-name order (unreadable files are skipped)."""
    d = sets_dir(root)
    out = []
    for f in sorted(d.glob("*.json")) if d.is_dir() else []:
        if f.name.startswith("."):
            continue
        try:
            s = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        if isinstance(s, dict):
            out.append(s)
    return out


def latest_set(root: Path, preset: str) -> dict | None:
    """The newest plan set of ``preset`` (by ``created``), ``None`` if the preset has none."""
    best = None
    for s in plan_sets(root):
        if s.get("preset") == preset and (best is None or str(s.get("created", "")) > str(best.get("created", ""))):
            best = s
    return best


def default_plan_id(plan_set: dict) -> str:
    """The plan id of a set's default variant (what ``latest`` resolves to without ``--variant``)."""
    return str(plan_set["default"])


def variant_of(plan_set: dict, plan_id: str) -> str | None:
    """The variant name under which ``plan_set`` lists ``plan_id`` (``None`` if it does not)."""
    return next((name for name, pid in (plan_set.get("variants") or {}).items() if pid == plan_id), None)
