"""Run an exported document in BehaviorTree.CPP v4 (through ``behaviortreepy``).

:class:`BTCppAgent` loads ``bt_plan.xml`` into the real engine with the
project's nodes registered (:func:`register_nodes`) and ticks it once per
decision: the 6-D state goes on the root blackboard, the engine walks the
tree, the behaviour action that fires writes ``behaviour`` back. It speaks
:func:`rplan.physics.agents.run_episode`'s ``select(state)`` protocol, so physics
runs it like any policy; with each decision it returns the winning filter
state (``target``, from the ``target_*`` keys ``PerceiveNearest`` writes), so
the ``reactive`` rung runs through it as through the plan's ``FilterPolicy``.
"""

from __future__ import annotations

from pathlib import Path

import behaviortreepy as bt

from rplan.export import nodes as N
from rplan.export.btcpp import document_parameters, execution_of, read_btcpp, remaps_targets

SUCCESS, FAILURE = bt.NodeStatus.SUCCESS, bt.NodeStatus.FAILURE
_NAN = float("nan")


class _Callbacks:
    """The node callbacks; a raised error is kept (the bindings would only log it)."""

    def __init__(self, perception: N.Perception, parameters: dict[str, float] | None = None) -> None:
        self.perception = perception
        self.parameters = dict(parameters or {})  # the document's Perceive parameter ports, as read from the XML
        self.error: BaseException | None = None
        self._dbm_of: dict[int, tuple[int, int]] = {}  # node uid -> its DBM (literal SubTree ports)
        self._bb: dict[int, object] = {}  # node uid -> its blackboard (config() copies the node's config)
        self._checked: set[int] = set()

    def _guard(self, fn, node):
        try:
            return fn(node)
        except BaseException as e:  # noqa: BLE001 - re-raised by the agent after the tick
            self.error = self.error or e
            return FAILURE

    def perceive(self, node):
        bb = self._blackboard(node)
        uid = node.uid()
        if uid not in self._checked:  # the document names the plan the filters belong to, and its parameters
            if bb.get_string("plan_id") != self.perception.plan_id:
                raise ValueError(f"{node.full_path()}: document plan_id differs from the loaded filters'")
            seen = {k: bb.get_double(k) for k in self.parameters}  # what the engine's blackboard holds
            if seen != self.parameters:
                raise ValueError(f"{node.full_path()}: parameter ports {seen} differ from the document's "
                                 f"{self.parameters}")
            if seen.get(N.ANGLE_WEIGHT, self.perception.angle_weight) != self.perception.angle_weight:
                raise ValueError(f"{node.full_path()}: angle_weight port differs from the loaded filters'")
            self._checked.add(uid)
        state = [bb.get_double(k) for k in N.STATE_KEYS]
        sbm, dbm, dist, target = self.perception.nearest(state)
        bb.set_int(N.NEAREST_SBM, sbm)
        bb.set_int(N.NEAREST_DBM, dbm)
        bb.set_double(N.NEAREST_DISTANCE, dist)
        for k, v in zip(N.TARGET_KEYS, target or (_NAN,) * len(N.TARGET_KEYS)):
            bb.set_double(k, v)
        return SUCCESS

    def _blackboard(self, node):
        uid = node.uid()
        bb = self._bb.get(uid)
        if bb is None:
            bb = self._bb[uid] = node.config().blackboard
        return bb

    def _dbm(self, node) -> tuple[int, int]:
        uid = node.uid()
        got = self._dbm_of.get(uid)
        if got is None:
            bb = self._blackboard(node)
            got = self._dbm_of[uid] = (bb.get_int("sbm"), bb.get_int("dbm"))
        return got

    def is_nearest(self, node):
        bb = self._blackboard(node)
        return SUCCESS if self._dbm(node) == (bb.get_int(N.NEAREST_SBM), bb.get_int(N.NEAREST_DBM)) else FAILURE

    def action(self, code: int):
        def act(node):
            sbm, dbm = self._dbm(node)
            bb = self._blackboard(node)
            bb.set_int(N.BEHAVIOUR_KEY, code)
            bb.set_int(N.ACTIVE_SBM, sbm)
            bb.set_int(N.ACTIVE_DBM, dbm)
            return SUCCESS
        return act


def register_nodes(factory: bt.BehaviorTreeFactory, callbacks: _Callbacks) -> None:
    """Register ``PerceiveNearest``, ``IsNearestDBM`` and the three behaviour actions."""
    g = callbacks._guard
    factory.register_simple_action(N.PERCEIVE, lambda n: g(callbacks.perceive, n))
    factory.register_simple_condition(N.IS_NEAREST, lambda n: g(callbacks.is_nearest, n))
    for name, code in N.ACTION_CODE.items():
        act = callbacks.action(code)
        factory.register_simple_action(name, lambda n, act=act: g(act, n))


class BTCppAgent:
    """A plan document ticked by BehaviorTree.CPP.

    ``select(state)`` -> ``{"behaviour", "sbm", "dbm", "distance", "target"}``
    where ``sbm``/``dbm`` are those of the behaviour action that fired (the
    tree's walk), ``distance`` the nearest filter's and ``target`` its winning
    filter state (6 floats, the ``target_*`` keys of the root blackboard;
    ``None`` when there is none). ``base_`` is the filter policy
    ``PerceiveNearest`` uses (the controller's ``blocked_alternative`` guard
    reads it; see :func:`rplan.physics.decisions.alternative_behaviour`).
    ``parameters``: the document's ``Perceive`` parameter ports
    (``angle_weight`` and the plan's execution parameters); ``execution``: the
    execution ones in ``plan.params["execution"]``'s form (``None`` for a
    document without them), what :meth:`rplan.physics.rungs.Rung.params`
    takes.
    """

    def __init__(self, xml_path: str | Path) -> None:
        path = Path(xml_path)
        self.plan = read_btcpp(path)
        self.perception = N.Perception(self.plan)
        self.base_ = self.perception.policy
        self.parameters = document_parameters(path)
        self.execution = execution_of(self.parameters)
        self._cb = _Callbacks(self.perception, self.parameters)
        self.factory = bt.BehaviorTreeFactory()
        register_nodes(self.factory, self._cb)
        self.blackboard = bt.Blackboard.create()
        self.tree = self.factory.create_tree_from_text(path.read_text(), self.blackboard)
        # PerceiveNearest's target reaches the root blackboard only where the document remaps it (every tick
        # that succeeds has written it: a failed PerceiveNearest fails the tick)
        self._targets = remaps_targets(path)
        self.ticks = 0

    def tick(self, state) -> dict:
        bb = self.blackboard
        for k, v in zip(N.STATE_KEYS, state):
            bb.set_double(k, float(v))
        bb.set_int(N.BEHAVIOUR_KEY, N.NO_DBM)
        bb.set_int(N.ACTIVE_SBM, N.NO_DBM)
        bb.set_int(N.ACTIVE_DBM, N.NO_DBM)
        status = self.tree.tick_once()
        self.ticks += 1
        if self._cb.error is not None:
            err, self._cb.error = self._cb.error, None
            raise N.TickFailure(f"BT.CPP tick {self.ticks}: a node raised {type(err).__name__}: {err}") from err
        if status != SUCCESS:
            raise N.TickFailure(f"BT.CPP tick {self.ticks}: tree returned {status} (no DBM fired)")
        return {"behaviour": bb.get_int(N.BEHAVIOUR_KEY), "sbm": bb.get_int(N.ACTIVE_SBM),
                "dbm": bb.get_int(N.ACTIVE_DBM), "distance": bb.get_double(N.NEAREST_DISTANCE),
                "target": N.target_of(bb.get_double(k) for k in N.TARGET_KEYS) if self._targets else None}

    def select(self, state) -> dict:
        return self.tick(state)
