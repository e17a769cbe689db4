"""Plan-set files (``plans/sets/<set_id>.json``: which plans one build made): read sealed, at their
address, and held to what they record twice; and the two questions every reader asks of one.

Pure (stdlib and :mod:`rplan.store.artefact`, :mod:`rplan.store.manifests`); :class:`rplan.store.catalog.Catalog`
lists them through :func:`read_set_file`.
"""

from __future__ import annotations

from pathlib import Path

from rplan.store.artefact import address_problem, read_sealed
from rplan.store.manifests import PlanSet

#: The variant a plan set names as its ``default`` (what ``latest`` resolves to without ``--variant``).
DEFAULT_VARIANT = "radius"


def read_set_file(f: Path) -> dict:
    """A plan-set file's dict: sealed, and named by its ``set_id``, the hash of its ``key``; a one-line
    ``ValueError`` naming the file otherwise."""
    s = read_sealed(f)
    problem = address_problem(f, f.stem, s, "set_id", "key") or _set_problem(f, s)
    if problem:
        raise ValueError(problem)
    return s


def _set_problem(f: Path, s: dict) -> str | None:
    """What a set records twice that disagrees: its ``variants`` and the plans its ``comparison`` compared,
    its ``default`` and its :data:`DEFAULT_VARIANT`'s plan (the check a re-sealed edit cannot pass)."""
    variants, rows = s.get("variants"), s.get("comparison")
    if not isinstance(variants, dict):
        return None  # not a set's shape: read_plan_set's one line
    if isinstance(rows, list) and all(isinstance(r, dict) for r in rows):
        compared = {r.get("variant"): r.get("plan_id") for r in rows}  # a policy row (context) shares a plan
        if any(compared.get(k, v) != v for k, v in variants.items()) or set(compared.values()) - set(variants.values()):
            return f"{f}: variants are not the plans its comparison compared (edited since it was written?)"
    if DEFAULT_VARIANT in variants and s.get("default") != variants[DEFAULT_VARIANT]:
        return (f"{f}: default is {str(s.get('default'))[:16]}, its {DEFAULT_VARIANT} variant "
                f"{str(variants[DEFAULT_VARIANT])[:16]} (edited since it was written?)")
    return None


def default_plan_id(plan_set: dict | PlanSet) -> str:
    """The plan id of a set's default variant (what ``latest`` resolves to without ``--variant``)."""
    return str(plan_set.default if isinstance(plan_set, PlanSet) else plan_set["default"])


def variant_of(plan_set: dict | PlanSet, plan_id: str) -> str | None:
    """The variant name under which ``plan_set`` lists ``plan_id`` (``None`` if it does not)."""
    s = plan_set if isinstance(plan_set, PlanSet) else PlanSet.model_validate({"default": "", **plan_set})
    return s.variant_of(plan_id)


def read_plan_set(f: Path) -> dict:
    """A plan-set file, sealed, at its address (:func:`read_set_file`) and checked for shape; one-line
    ``ValueError`` naming it otherwise."""
    try:
        s = read_set_file(f)
    except ValueError as e:
        raise ValueError(f"{e}; delete it to rebuild the plans") from None
    ok = isinstance(s, dict) and isinstance(s.get("variants"), dict) and s.get("default") in s["variants"].values()
    if not ok or not all(isinstance(v, str) and v for v in s["variants"].values()):
        raise ValueError(f"{f}: not a plan set (needs 'variants' naming plan ids and a 'default' among them)")
    return s
