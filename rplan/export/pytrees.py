"""The exported BM tree as ``py_trees`` behaviours, run by py_trees' own ticking.

:func:`build_tree` reads the BehaviorTree.CPP document written by
:func:`rplan.export.btcpp.write_btcpp` and builds the same tree node for
node (``Sequence`` -> ``Sequence``, ``ReactiveFallback`` -> ``Selector``,
both without memory; ``SubTree`` expanded with its ports; the project's
leaves as :class:`PerceiveNearest`, :class:`IsNearestDBM`,
:class:`BehaviourAction`), with the state and the chosen DBM on a py_trees
blackboard. :class:`PyTreesAgent` ticks it per decision (``select(state)``
like :class:`rplan.export.engine.BTCppAgent`, the winning filter state
``target`` included); :func:`write_pytrees` writes a module that builds it;
:func:`tree_text` is ``py_trees.display`` output.

The blackboard (namespace: :func:`build_tree`'s third value) holds the
plan's parameters from the ``Perceive`` SubTree's literal ports, written
once when the tree is built: ``angle_weight``, ``box_weight``,
``min_turn_deg``, ``min_forward_px`` (:data:`rplan.export.nodes.PARAM_KEYS`); per tick the state,
``sbm_id``, ``dbm_id``, ``distance``, ``target_d_rb`` ... ``target_a_bg``,
``behaviour``, ``active_sbm``, ``active_dbm``.
"""

from __future__ import annotations

import itertools
import xml.etree.ElementTree as ET
from pathlib import Path

import py_trees
from py_trees.common import Access, Status

from rplan.export import nodes as N
from rplan.export.btcpp import MAIN_TREE, XML_FILE, document_parameters, execution_of, read_btcpp, write_btcpp
from rplan.plan import INLINE_LIMIT, Plan
from rplan.store import artefact

_SEQ = itertools.count()


class _Leaf(py_trees.behaviour.Behaviour):
    def __init__(self, name: str, namespace: str, keys: dict[str, Access]) -> None:
        super().__init__(name)
        self.bb = self.attach_blackboard_client(name=name, namespace=namespace)
        for k, access in keys.items():
            self.bb.register_key(k, access=access)


class PerceiveNearest(_Leaf):
    """The nearest filter to the blackboard's state -> ``sbm_id, dbm_id, distance`` and its winning
    filter state ``target_*``; ``parameters`` (the ``Perceive`` ports' plan parameters) go on the
    blackboard when it is built."""

    def __init__(self, name: str, namespace: str, perception: N.Perception,
                 parameters: dict[str, float] | None = None) -> None:
        params = dict(parameters or {})
        if params.get(N.ANGLE_WEIGHT, perception.angle_weight) != perception.angle_weight:
            raise ValueError(f"{name}: angle_weight port differs from the loaded filters'")
        keys = {k: Access.READ for k in N.STATE_KEYS}
        keys.update({k: Access.WRITE for k in (N.NEAREST_SBM, N.NEAREST_DBM, N.NEAREST_DISTANCE, *N.TARGET_KEYS,
                                               *params)})
        super().__init__(name, namespace, keys)
        self.perception = perception
        for k, v in params.items():
            self.bb.set(k, v)

    def update(self) -> Status:
        sbm, dbm, dist, target = self.perception.nearest([self.bb.get(k) for k in N.STATE_KEYS])
        self.bb.set(N.NEAREST_SBM, sbm)
        self.bb.set(N.NEAREST_DBM, dbm)
        self.bb.set(N.NEAREST_DISTANCE, dist)
        for k, v in zip(N.TARGET_KEYS, target or (float("nan"),) * len(N.TARGET_KEYS)):
            self.bb.set(k, v)
        return Status.SUCCESS


class IsNearestDBM(_Leaf):
    """SUCCESS iff this DBM is the nearest one."""

    def __init__(self, name: str, namespace: str, sbm: int, dbm: int) -> None:
        super().__init__(name, namespace, {N.NEAREST_SBM: Access.READ, N.NEAREST_DBM: Access.READ})
        self.dbm_key = (sbm, dbm)

    def update(self) -> Status:
        hit = (self.bb.get(N.NEAREST_SBM), self.bb.get(N.NEAREST_DBM)) == self.dbm_key
        return Status.SUCCESS if hit else Status.FAILURE


class BehaviourAction(_Leaf):
    """``Forward`` / ``TurnLeft`` / ``TurnRight``: writes the behaviour and the executing DBM."""

    def __init__(self, name: str, namespace: str, code: int, sbm: int, dbm: int) -> None:
        super().__init__(name, namespace, {k: Access.WRITE for k in (N.BEHAVIOUR_KEY, N.ACTIVE_SBM, N.ACTIVE_DBM)})
        self.code, self.sbm, self.dbm = code, sbm, dbm

    def update(self) -> Status:
        self.bb.set(N.BEHAVIOUR_KEY, self.code)
        self.bb.set(N.ACTIVE_SBM, self.sbm)
        self.bb.set(N.ACTIVE_DBM, self.dbm)
        return Status.SUCCESS


class _Builder:
    def __init__(self, doc: ET.Element, namespace: str, perception: N.Perception) -> None:
        self.trees = {bt.get("ID"): bt for bt in doc.findall("BehaviorTree")}
        self.ns = namespace
        self.perception = perception

    def subtree(self, tree_id: str, ports: dict, name: str | None = None) -> py_trees.behaviour.Behaviour:
        if tree_id not in self.trees:
            raise ValueError(f"SubTree {tree_id!r} is not defined in the document")
        body = list(self.trees[tree_id])
        if len(body) != 1:
            raise ValueError(f"BehaviorTree {tree_id} must have one root node")
        return self.node(body[0], ports, name)

    def node(self, el: ET.Element, ports: dict, name: str | None = None) -> py_trees.behaviour.Behaviour:
        tag, name = el.tag, name or el.get("name") or el.tag
        if tag in ("Sequence", "ReactiveSequence"):
            return py_trees.composites.Sequence(name, memory=False, children=[self.node(c, ports) for c in el])
        if tag in ("Fallback", "ReactiveFallback"):
            return py_trees.composites.Selector(name, memory=False, children=[self.node(c, ports) for c in el])
        if tag == "SubTree":
            sub = {k: v for k, v in el.attrib.items() if k not in ("ID", "name") and not k.startswith("_")}
            return self.subtree(el.get("ID"), {**ports, **sub}, el.get("name"))
        if tag == N.PERCEIVE:
            params = {k: float(ports[k]) for k in N.PARAM_KEYS if k in ports}
            return PerceiveNearest(name, self.ns, self.perception, params)
        sbm, dbm = int(ports["sbm"]), int(ports["dbm"])
        if tag == N.IS_NEAREST:
            return IsNearestDBM(f"{tag} {sbm}.{dbm}", self.ns, sbm, dbm)
        if tag in N.ACTION_CODE:
            return BehaviourAction(f"{tag} {sbm}.{dbm}", self.ns, N.ACTION_CODE[tag], sbm, dbm)
        raise ValueError(f"node <{tag}> has no py_trees counterpart")


def build_tree(xml_path: str | Path, perception: N.Perception | None = None,
               namespace: str | None = None) -> tuple[py_trees.behaviour.Behaviour, Plan, str]:
    """``(root, plan, namespace)`` of the py_trees tree of an exported document."""
    path = Path(xml_path)
    plan = read_btcpp(path)
    perception = perception or N.Perception(plan)
    ns = namespace or f"/rplan_{plan.plan_id[:12]}_{next(_SEQ)}"
    doc = ET.parse(path).getroot()
    root = _Builder(doc, ns, perception).subtree(doc.get("main_tree_to_execute", MAIN_TREE), {})
    return root, plan, ns


class PyTreesAgent:
    """A plan document ticked by py_trees (``select(state)``, ``base_``: as BTCppAgent).

    ``parameters`` / ``execution``: the plan parameters as the tree's blackboard holds them
    (``namespace``), ``execution`` in ``plan.params["execution"]``'s form (as BTCppAgent's).
    """

    def __init__(self, xml_path: str | Path) -> None:
        plan = read_btcpp(xml_path)
        self.perception = N.Perception(plan)
        self.base_ = self.perception.policy
        self.root, self.plan, self.namespace = build_tree(xml_path, self.perception)
        self.bb = py_trees.blackboard.Client(name="rplan agent", namespace=self.namespace)
        for k in (*N.STATE_KEYS, N.BEHAVIOUR_KEY, N.ACTIVE_SBM, N.ACTIVE_DBM, N.NEAREST_DISTANCE):
            self.bb.register_key(k, access=Access.WRITE)
        stated = document_parameters(xml_path)
        for k in (*N.TARGET_KEYS, *stated):
            self.bb.register_key(k, access=Access.READ)
        self.parameters = {k: float(self.bb.get(k)) for k in stated}  # read back from the blackboard
        self.execution = execution_of(self.parameters)
        self.ticks = 0

    def select(self, state) -> dict:
        for k, v in zip(N.STATE_KEYS, state):
            self.bb.set(k, float(v))
        for k in (N.BEHAVIOUR_KEY, N.ACTIVE_SBM, N.ACTIVE_DBM):
            self.bb.set(k, N.NO_DBM)
        self.root.tick_once()
        self.ticks += 1
        if self.root.status != Status.SUCCESS:
            raise N.TickFailure(f"py_trees tick {self.ticks}: tree returned {self.root.status} (no DBM fired)")
        return {"behaviour": int(self.bb.get(N.BEHAVIOUR_KEY)), "sbm": int(self.bb.get(N.ACTIVE_SBM)),
                "dbm": int(self.bb.get(N.ACTIVE_DBM)), "distance": float(self.bb.get(N.NEAREST_DISTANCE)),
                "target": N.target_of(self.bb.get(k) for k in N.TARGET_KEYS)}


def tree_text(root: py_trees.behaviour.Behaviour, unicode: bool = False) -> str:
    """``py_trees.display`` rendering of the tree (ascii by default)."""
    return (py_trees.display.unicode_tree if unicode else py_trees.display.ascii_tree)(root)


MODULE_FILE = "bm_tree.py"
TEXT_FILE = "bm_tree.txt"
_MODULE = '''"""py_trees BM tree of rplan plan {plan_id}.

Generated by ``rplan plan export --format pytrees``: ``build()`` reads
{xml} (the BehaviorTree.CPP document next to this file) into py_trees
behaviours; ``build().select(state)`` ticks it for one 6-D state.
"""

from pathlib import Path

from rplan.export.pytrees import PyTreesAgent

HERE = Path(__file__).resolve().parent


def build() -> PyTreesAgent:
    """The py_trees agent (``.root`` is the tree)."""
    return PyTreesAgent(HERE / "{xml}")


if __name__ == "__main__":
    import py_trees

    print(py_trees.display.ascii_tree(build().root))
'''


def write_pytrees(plan: Plan, out_dir: str | Path, inline_limit: int = INLINE_LIMIT,
                  created_at: str | None = None) -> Path:
    """The document (+ sidecar), a module building its py_trees tree and its display; returns the module path."""
    d = Path(out_dir)
    xml = write_btcpp(plan, d, inline_limit, created_at)
    mod = d / MODULE_FILE
    artefact.write_text(mod, _MODULE.format(plan_id=plan.plan_id, xml=XML_FILE))
    root, _, _ = build_tree(xml)
    artefact.write_text(d / TEXT_FILE, tree_text(root) + "\n")
    return mod
