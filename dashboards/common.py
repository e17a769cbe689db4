"""Constants and small helpers every dashboard module shares (nothing here reads artefacts).

The domain constants are rplan's, never re-declared here, and each dashboard module imports them
from where rplan defines them: the behaviours (:data:`rplan.lattice.world.BEHAVIOURS`), the
paper's Table 1 (:data:`rplan.plan.model.PAPER_TABLE1`), the paper's map
(:data:`rplan.physics.configs.MAP_BOUNDS`), the decision provenances
(:data:`rplan.physics.decisions.PROVENANCES`), the ablation ladder's rungs
(:data:`rplan.physics.rungs.RUNG_NAMES`).
"""

from __future__ import annotations

import re
from datetime import datetime, timezone
from typing import Any, Iterable

from rplan.lattice.world import World
from rplan.physics.rungs import RUNG_NAMES
from rplan.physics.metrics import wilson_interval
from rplan.plan.plan_params import VARIANT_METHODS

__all__ = ["fmt_time", "is_baseline", "order_variants", "parse_time", "short_id", "slug", "wilson", "world_bounds"]

SEED = 0
#: Limits that keep a page small however large the data.
MAX_SCATTER_POINTS = 5000
MAX_FAILURE_EPISODES = 36
MAX_SAMPLE_EPISODES = 8
MAX_TRACE_FRAMES = 600
MAX_PATH_POINTS = 160
HEAT_CELL_PX = 20.0

#: Variant names of baselines (not plans; the oracle rungs of the ablation ladder): drawn grey, listed last.
BASELINES = ("open_loop", "optimal_lattice")
#: The plan in charge (the reactive rung) first, then the plan variants, then an ablation run's other rungs
#: in ladder order.
_VARIANT_ORDER = ("reactive", "radius", "context", *VARIANT_METHODS, *(r for r in RUNG_NAMES if r != "reactive"))
SUITE_ORDER = ("lattice", "unseen", "outside_map", "robustness", "user")
EPOCH = datetime.fromtimestamp(0, tz=timezone.utc)


def world_bounds(world: World | None = None) -> tuple[float, float, float, float]:
    """The searched world (map plus margin) in px: ``(xmin, ymin, xmax, ymax)``."""
    w = world or World()
    m = w.margin * w.cell
    return (-float(m), -float(m), float(w.width_px + m), float(w.height_px + m))


def parse_time(v: str | None) -> datetime | None:
    """An ISO 8601 timestamp as the stages write it (``2026-01-01T00:00:00Z``), ``None`` if absent."""
    if not v:
        return None
    try:
        t = datetime.fromisoformat(str(v).replace("Z", "+00:00"))
    except ValueError:
        return None
    return t if t.tzinfo else t.replace(tzinfo=timezone.utc)


def short_id(x: Any, n: int = 16) -> str:
    """Ids as shown: content hashes cut to ``n`` characters (the full id is in the provenance blocks)."""
    s = "" if x is None else str(x)
    return s[:n] if len(s) > n + 4 and re.fullmatch(r"[0-9a-fA-F]+", s) else s


def fmt_time(t: datetime | None) -> str:
    return t.astimezone(timezone.utc).strftime("%Y-%m-%d %H:%M UTC") if t else "unknown"


def slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", name).strip("-.") or "preset"


def is_baseline(variant: str) -> bool:
    return str(variant) in BASELINES


def order_variants(names: Iterable[str]) -> list[str]:
    """Plan variants first (radius rule, context, then the clustering ones), baselines last."""
    def key(n: str):
        rank = _VARIANT_ORDER.index(n) if n in _VARIANT_ORDER else len(_VARIANT_ORDER)
        return (is_baseline(n), rank, n)
    return sorted({str(n) for n in names}, key=key)


def suite_rank(s: str) -> int:
    return SUITE_ORDER.index(s) if s in SUITE_ORDER else len(SUITE_ORDER)


def wilson(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval (:func:`rplan.physics.metrics.wilson_interval`; (0, 1) when n <= 0)."""
    return wilson_interval(int(k), int(n)) if n > 0 else (0.0, 1.0)
