"""Where an executed behaviour comes from: the plan's choice, or the rule that rewrote it (reversal guard,
blocked alternative), a state clamped at the range limit, or no lattice counterpart (decision provenance).
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

import numpy as np

from rplan.lattice.world import FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from rplan.physics.perception import LatticeView

# --------------------------------------------------------------------------
# Decision guards
# --------------------------------------------------------------------------


def guard_reversal(b: int, last: int | None, mode: str) -> int:
    """``no_reversal``: the behaviour to run instead of undoing turn ``last``."""
    if mode == "off" or last not in (TURN_LEFT, TURN_RIGHT) or b not in (TURN_LEFT, TURN_RIGHT) or b == last:
        return b
    if mode == "continue":
        return last
    return FORWARD  # "forward"


def alternative_behaviour(policy: Any, state: np.ndarray, exclude: set[int]) -> tuple[int, dict] | None:
    """The nearest filter of a DBM whose behaviour is not in ``exclude``: the policy's
    ``nearest_excluding(state, exclude)`` (:meth:`rplan.plan.filter_policy.FilterPolicy.nearest_excluding`;
    an exported plan's agent offers its filter policy as ``base_``); ``None`` for any other policy or
    when nothing is left."""
    find = getattr(policy, "nearest_excluding", None) or getattr(getattr(policy, "base_", None),
                                                                 "nearest_excluding", None)
    alt = find(state, exclude) if callable(find) else None
    if alt is None:
        return None
    return alt.behaviour_code, {"sbm": alt.sbm, "dbm": alt.dbm, "distance": alt.distance}


class Decision(int):
    """A behaviour code (an ``int``) with what its agent knows about it.

    ``info``: the agent's account of the choice (``sbm``, ``dbm``,
    ``distance`` for a plan; ``None`` when it has none). ``alternatives``:
    ``exclude -> (behaviour, info) | None``, the agent's best choice among the
    other behaviours (used by ``blocked_alternative``; ``None``: no
    alternatives). A plain ``int`` action is a decision without either.
    """

    info: Mapping[str, Any] | None
    alternatives: Callable[[set[int]], tuple[int, Mapping[str, Any]] | None] | None

    def __new__(cls, behaviour: int, info: Mapping[str, Any] | None = None,
                alternatives: Callable[[set[int]], tuple[int, Mapping[str, Any]] | None] | None = None):
        obj = super().__new__(cls, behaviour)
        obj.info = info
        obj.alternatives = alternatives
        return obj


#: Where an executed behaviour came from (one per decision): the agent's choice unchanged
#: (``plan``), that choice made on a state clamped at the range limit, a rule that rewrote it,
#: or an agent that had nothing to choose from (``no_counterpart``: no lattice configuration of
#: the oracle agents' world, see :mod:`rplan.physics.oracle`).
PROVENANCES = ("plan", "perception_clamp", "reversal_guard", "blocked_alternative", "no_counterpart")


def agent_provenance(action: Any) -> str:
    """``"plan"`` unless the agent's info names a provenance of :data:`PROVENANCES` itself."""
    info = getattr(action, "info", None)
    p = info.get("provenance") if isinstance(info, Mapping) else None
    if p is not None and p not in PROVENANCES:
        raise ValueError(f"agent provenance {p!r} is not one of {PROVENANCES}")
    return p or "plan"


def decide(action: int, params, ex, view: LatticeView) -> tuple[int, Mapping[str, Any] | None, str]:
    """The behaviour to execute for an agent's ``action`` (lattice execution).

    Applies ``no_reversal`` then ``blocked_alternative`` (see the module
    docstring). Returns ``(behaviour, info, provenance)``: ``info`` is the
    agent's (or the alternative's); ``provenance`` the rule that set the
    behaviour: ``"blocked_alternative"``, ``"reversal_guard"``, else
    ``"perception_clamp"`` when the agent saw a state clamped at range, else
    the agent's own (:func:`agent_provenance`: ``"plan"``, the choice as given).
    """
    b = int(action)
    info = getattr(action, "info", None)
    last = ex.b if ex.primitives else None
    guarded = guard_reversal(b, last, params.executor.no_reversal)
    own = agent_provenance(action)
    clamp = "perception_clamp" if view.clamped and own == "plan" else own
    provenance = "reversal_guard" if guarded != b else clamp
    b = guarded
    if params.executor.blocked_alternative and ex.blocked and not ex.detoured and b == ex.b and b != STOP:
        alternatives = getattr(action, "alternatives", None)
        alt = alternatives({b}) if alternatives is not None else None
        if alt is not None:
            b, info = alt
            provenance = "blocked_alternative"
    return b, info, provenance
