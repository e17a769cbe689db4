"""A plan as a BehaviorTree.CPP v4 XML document, and back.

:func:`write_btcpp` writes ``bt_plan.xml`` (and ``bt_filters.parquet`` when the
filters hold more than ``inline_limit`` states); :func:`read_btcpp` reads the
document into a :class:`~rplan.plan.Plan` with the same ``plan_id``.

Layout (node semantics: :mod:`rplan.export.nodes`)::

    <root BTCPP_format="4" main_tree_to_execute="BMTree">
      <BehaviorTree ID="BMTree">           Sequence: SubTree Perceive, ReactiveFallback over SubTree SBM_s
      <BehaviorTree ID="Perceive">         PerceiveNearest (ports: state in, sbm_id/dbm_id/distance and the
                                           winning filter state target_d_rb..target_a_bg out; literal:
                                           plan_id, filters = "inline" or the sidecar Parquet's file name,
                                           angle_weight, box_weight, min_turn_deg, min_forward_px)
      <BehaviorTree ID="SBM_s">            ReactiveFallback over SubTree DBM_<Action>, one per DBM, whose
                                           ports hold the DBM's row (sbm, dbm, support, ..., filter states)
      <BehaviorTree ID="DBM_Forward">      Sequence: IsNearestDBM, Forward (and TurnLeft, TurnRight)
      <PlanMetadata plan_id=...>           JSON: params, provenance, summary, table1, stats
      <TreeNodesModel>                     every custom node and every SubTree with its ports

The python bindings of BT.CPP (``behaviortreepy``) register nodes without
ports, so per-DBM values travel as SubTree ports (literal values land in the
SubTree's blackboard, ``_autoremap`` reaches the root's keys): the document
runs unchanged in the engine.

The plan's selection and execution parameters are literal ports of the
``Perceive`` SubTree: ``angle_weight`` (lambda of eq. 2) and the plan's
``params["execution"]`` (``box_weight``, ``min_turn_deg``, ``min_forward_px``: how a behaviour is
laid onto the perceived box and goal, :mod:`rplan.physics.targets`), the
values ``PlanMetadata`` holds, checked against it by :func:`read_btcpp`;
:func:`document_parameters` reads them.
"""

from __future__ import annotations

import datetime as _dt
import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from rplan.export import nodes as N
from rplan.lattice.cspace import STATE_COLUMNS
from rplan.lattice.world import BEHAVIOURS
from rplan.plan.io import INLINE_LIMIT
from rplan.plan.model import (
    DBM_COLUMNS,
    PROTOTYPE_COLUMNS,
    origin_columns,
    SCHEMA_VERSION,
    Plan,
    filters_sha256,
    jsonable,
    table1_records,
)
from rplan.store import artefact

XML_FILE = "bt_plan.xml"
SIDECAR_FILE = "bt_filters.parquet"
MAIN_TREE = "BMTree"
PERCEIVE_TREE = "Perceive"
INLINE = "inline"
DBM_PORTS = ("sbm", "dbm", "support", "members", "n_prototypes", "radius", "diameter", "filter", "filter_support")


def sbm_tree_id(sbm: int) -> str:
    return f"SBM_{int(sbm)}"


def dbm_tree_id(action: str) -> str:
    return f"DBM_{action}"


def _num(x: float) -> str:
    """Shortest text that reads back as the same float64."""
    return repr(float(x) + 0.0)


def _states_text(states: np.ndarray) -> str:
    return ";".join(",".join(_num(v) for v in row) for row in states)


def _parse_states(text: str) -> np.ndarray:
    if not text:
        return np.zeros((0, len(STATE_COLUMNS)))
    rows = [[float(v) for v in r.split(",")] for r in text.split(";")]
    a = np.asarray(rows, dtype=float)
    if a.ndim != 2 or a.shape[1] != len(STATE_COLUMNS):
        raise ValueError(f"filter states must have {len(STATE_COLUMNS)} values each")
    return a


def _sub(parent: ET.Element, tag: str, **attrs) -> ET.Element:
    return ET.SubElement(parent, tag, {k: str(v) for k, v in attrs.items()})


# --- writing -----------------------------------------------------------------
def _main_tree(root: ET.Element, plan: Plan, filters: str) -> None:
    bt = _sub(root, "BehaviorTree", ID=MAIN_TREE)
    seq = _sub(bt, "Sequence", name="decide")
    keys = (*N.STATE_KEYS, N.NEAREST_SBM, N.NEAREST_DBM, N.NEAREST_DISTANCE, *N.TARGET_KEYS)
    ports = {k: f"{{{k}}}" for k in keys}  # remapped to the root blackboard's key of the same name
    params = {k: _num(v) for k, v in N.plan_parameters(plan).items()}
    _sub(seq, "SubTree", ID=PERCEIVE_TREE, name="perceive nearest filter", plan_id=plan.plan_id, filters=filters,
         filters_sha256=plan.filters_sha256, **params, **ports)
    fb = _sub(seq, "ReactiveFallback", name="BM tree")
    for sbm in sorted(plan.dbms.sbm.unique()):
        _sub(fb, "SubTree", ID=sbm_tree_id(sbm), name=f"SBM {int(sbm)}", _autoremap="true")
    pt = _sub(root, "BehaviorTree", ID=PERCEIVE_TREE)
    _sub(pt, N.PERCEIVE)


def _sbm_trees(root: ET.Element, plan: Plan, inline: bool) -> None:
    groups = {k: g for k, g in plan.prototypes.groupby(["sbm", "dbm"], sort=False)} if inline else {}
    for sbm, grp in plan.dbms.groupby("sbm", sort=True):
        bt = _sub(root, "BehaviorTree", ID=sbm_tree_id(sbm))
        fb = _sub(bt, "ReactiveFallback", name=f"SBM {int(sbm)}")
        for r in grp.itertuples(index=False):
            attrs = {"ID": dbm_tree_id(N.action_for(r.behaviour)), "name": f"DBM {int(sbm)}.{int(r.dbm)}",
                     "sbm": int(sbm), "dbm": int(r.dbm), "support": int(r.support), "members": int(r.members),
                     "n_prototypes": int(r.n_prototypes), "radius": _num(r.radius), "diameter": _num(r.diameter)}
            if inline:
                g = groups.get((sbm, r.dbm))
                st = np.zeros((0, 6)) if g is None else g[list(STATE_COLUMNS)].to_numpy(float)
                sp = [] if g is None else g.support.tolist()
                attrs.update(filter=_states_text(st), filter_support=",".join(str(int(v)) for v in sp))
            attrs["_autoremap"] = "true"
            _sub(fb, "SubTree", **attrs)
    for action in N.ACTION_NODES:
        bt = _sub(root, "BehaviorTree", ID=dbm_tree_id(action))
        seq = _sub(bt, "Sequence", name=f"{N.IS_NEAREST} then {action}")
        _sub(seq, N.IS_NEAREST)
        _sub(seq, action)


def _port(parent: ET.Element, direction: str, name: str, typ: str, doc: str) -> None:
    p = _sub(parent, f"{direction}_port", name=name, type=typ)
    p.text = doc


def _models(root: ET.Element, plan: Plan) -> None:
    m = _sub(root, "TreeNodesModel")
    a = _sub(m, "Action", ID=N.PERCEIVE)
    a.text = ("nearest filter to the state on the blackboard (eq. 2 under angle_weight) -> sbm_id, dbm_id, "
              "distance, target_d_rb..target_a_bg")
    _sub(m, "Condition", ID=N.IS_NEAREST).text = "SUCCESS iff this DBM's (sbm, dbm) is (sbm_id, dbm_id)"
    for action in N.ACTION_NODES:
        _sub(m, "Action", ID=action).text = f"behaviour = {N.BEHAVIOUR_OF_ACTION[action]} (code {N.ACTION_CODE[action]})"
    p = _sub(m, "SubTree", ID=PERCEIVE_TREE)
    _port(p, "input", "plan_id", "std::string", "SHA-256 of the plan")
    _port(p, "input", "filters", "std::string", f"'{INLINE}' (DBM ports) or the sidecar Parquet of filter states")
    _port(p, "input", "filters_sha256", "std::string", "content hash of the filter states")
    _port(p, "input", N.ANGLE_WEIGHT, "double", "lambda of the distance D (eq. 2), px per degree")
    for k in N.EXECUTION_KEYS:
        _port(p, "input", k, "double", N.EXECUTION_DOC[k])
    for k in N.STATE_KEYS:
        _port(p, "input", k, "double", "perceived state component (px / deg)")
    _port(p, "output", N.NEAREST_SBM, "int", "SBM of the nearest filter")
    _port(p, "output", N.NEAREST_DBM, "int", "DBM of the nearest filter")
    _port(p, "output", N.NEAREST_DISTANCE, "double", "distance D to it")
    for k, c in zip(N.TARGET_KEYS, N.STATE_KEYS):
        _port(p, "output", k, "double", f"{c} of the winning filter state (the behaviour's target; NaN: none)")
    for sbm in sorted(plan.dbms.sbm.unique()):
        _sub(m, "SubTree", ID=sbm_tree_id(sbm))
    for action in N.ACTION_NODES:
        s = _sub(m, "SubTree", ID=dbm_tree_id(action))
        for k, typ in zip(DBM_PORTS, ("int", "int", "int", "int", "int", "double", "double", "std::string", "std::string")):
            _port(s, "input", k, typ, "DBM table column" if k not in ("filter", "filter_support")
                  else "inline filter states 'd_rb,a_rb,d_rg,a_rg,d_bg,a_bg;...' / their supports")


def _metadata(root: ET.Element, plan: Plan, created_at: str) -> None:
    prov = plan.provenance
    md = _sub(root, "PlanMetadata", plan_id=plan.plan_id, schema_version=SCHEMA_VERSION, created_at=created_at,
              **{k: prov[k] for k in ("preset", "variant", "dataset_id", "code_version") if k in prov})
    md.text = json.dumps({"params": jsonable(plan.params), "provenance": jsonable(plan.provenance),
                          "summary": jsonable(plan.summary), "table1": table1_records(plan.table1),
                          "stats": jsonable(plan.stats), "created_at": plan.created_at}, sort_keys=True, allow_nan=False)


def btcpp_document(plan: Plan, inline_limit: int = INLINE_LIMIT, created_at: str | None = None) -> tuple[str, bool]:
    """``(xml text, inline)``: the document, and whether the filters are in it."""
    # a grown plan's origin and target columns live in the sidecar only (as plan.json keeps them in filters.parquet)
    inline = len(plan.prototypes) <= inline_limit and not origin_columns(plan.prototypes)
    created = created_at or _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    root = ET.Element("root", {"BTCPP_format": "4", "main_tree_to_execute": MAIN_TREE})
    _main_tree(root, plan, INLINE if inline else SIDECAR_FILE)
    _sbm_trees(root, plan, inline)
    _metadata(root, plan, created)
    _models(root, plan)
    ET.indent(root, space="  ")
    prov = plan.provenance
    head = (f"rplan BM tree, plan_id {plan.plan_id}: {plan.n_sbms} SBMs, {len(plan.dbms)} DBMs, "
            f"{len(plan.prototypes)} filter states ({'inline' if inline else SIDECAR_FILE}); "
            f"preset {prov.get('preset', '?')}, variant {prov.get('variant', '?')}, "
            f"dataset {prov.get('dataset_id', '?')}, code {prov.get('code_version', '?')}; exported {created}")
    text = ('<?xml version="1.0" encoding="UTF-8"?>\n<!-- ' + head.replace("--", "- -") + " -->\n"
            + ET.tostring(root, encoding="unicode") + "\n")
    return text, inline


def write_btcpp(plan: Plan, out_dir: str | Path, inline_limit: int = INLINE_LIMIT,
                created_at: str | None = None) -> Path:
    """Write ``bt_plan.xml`` (+ ``bt_filters.parquet`` when large) into ``out_dir``; returns the XML path.
    Each file is written atomically (:func:`rplan.store.artefact.atomic_file`): a failed write leaves none."""
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    text, inline = btcpp_document(plan, inline_limit, created_at)
    if inline:
        (d / SIDECAR_FILE).unlink(missing_ok=True)
    else:
        tbl = pa.Table.from_pandas(plan.prototypes.reset_index(drop=True), preserve_index=False)
        with artefact.atomic_file(d / SIDECAR_FILE) as tmp:
            pq.write_table(tbl, tmp, compression="zstd")
    path = d / XML_FILE
    artefact.write_text(path, text)
    return path


# --- reading -----------------------------------------------------------------
def _dbm_rows(root: ET.Element, where: str):
    """DBM rows and inline filter rows from the SBM subtrees, in document order."""
    rows, protos = [], []
    action_of = {dbm_tree_id(a): a for a in N.ACTION_NODES}
    for bt in root.findall("BehaviorTree"):
        if not bt.get("ID", "").startswith("SBM_"):
            continue
        for st in bt.iter("SubTree"):
            if st.get("ID") not in action_of:
                raise ValueError(f"{where}: {bt.get('ID')}: unknown DBM subtree {st.get('ID')!r}")
            beh = N.BEHAVIOUR_OF_ACTION[action_of[st.get("ID")]]
            try:
                sbm, dbm = int(st.get("sbm")), int(st.get("dbm"))
                rows.append((sbm, dbm, beh, BEHAVIOURS.index(beh), int(st.get("support")), int(st.get("members")),
                             int(st.get("n_prototypes")), float(st.get("radius")), float(st.get("diameter"))))
                if st.get("filter") is not None:
                    states = _parse_states(st.get("filter"))
                    sup = [int(v) for v in st.get("filter_support").split(",")] if st.get("filter_support") else []
                    if len(sup) != len(states):
                        raise ValueError("filter and filter_support differ in length")
                    protos.extend((sbm, dbm, s, *row) for s, row in zip(sup, states))
            except (TypeError, ValueError) as e:
                raise ValueError(f"{where}: {st.get('name', st.get('ID'))}: bad DBM ports ({e})") from None
    return pd.DataFrame(rows, columns=list(DBM_COLUMNS)), protos


def _perceive_ports(root: ET.Element, where: str) -> ET.Element:
    main = root.find(f"BehaviorTree[@ID='{MAIN_TREE}']")
    sub = None if main is None else main.find(f".//SubTree[@ID='{PERCEIVE_TREE}']")
    if sub is None:
        raise ValueError(f"{where}: no {MAIN_TREE} tree with a {PERCEIVE_TREE} subtree")
    return sub


def _parameters(perceive: ET.Element, where: str) -> dict[str, float]:
    out = {}
    for k in N.PARAM_KEYS:
        v = perceive.get(k)
        if v is None:
            continue
        try:
            out[k] = float(v)
        except ValueError:
            raise ValueError(f"{where}: {PERCEIVE_TREE} port {k}={v!r} is not a number") from None
    return out


def document_parameters(path: str | Path) -> dict[str, float]:
    """The plan parameters the document's ``Perceive`` ports state (:data:`rplan.export.nodes.PARAM_KEYS`
    present: ``angle_weight`` and, when the plan stores them, ``box_weight`` and ``min_turn_deg``); what
    a robot stack reads to execute the plan as the ``reactive`` rung does."""
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except (OSError, ET.ParseError) as e:
        raise ValueError(f"{p}: cannot read the BT.CPP document ({e})") from None
    return _parameters(_perceive_ports(root, str(p)), str(p))


def remaps_targets(path: str | Path) -> bool:
    """Whether the document's ``Perceive`` SubTree remaps the ``target_*`` ports to the root blackboard
    (every export since they exist; an older one leaves the target inside the SubTree)."""
    perceive = _perceive_ports(ET.parse(Path(path)).getroot(), str(path))
    return all(perceive.get(k) == f"{{{k}}}" for k in N.TARGET_KEYS)


def execution_of(params: dict[str, float]) -> dict[str, float] | None:
    """The plan execution parameters (``plan.params["execution"]``'s form, what
    :meth:`rplan.physics.rungs.Rung.params` takes) among document parameters; ``None`` if none."""
    ex = {k: params[k] for k in N.EXECUTION_KEYS if k in params}
    return ex or None


def read_btcpp(path: str | Path) -> Plan:
    """The plan an exported document (and its sidecar) describes; ``ValueError`` on any defect."""
    p = Path(path)
    try:
        root = ET.parse(p).getroot()
    except (OSError, ET.ParseError) as e:
        raise ValueError(f"{p}: cannot read the BT.CPP document ({e})") from None
    if root.tag != "root" or root.get("BTCPP_format") != "4":
        raise ValueError(f"{p}: not a BehaviorTree.CPP v4 document")
    md = root.find("PlanMetadata")
    if md is None or not md.text:
        raise ValueError(f"{p}: no PlanMetadata (not an rplan export)")
    meta = json.loads(md.text)
    perceive = _perceive_ports(root, str(p))
    dbms, inline_protos = _dbm_rows(root, str(p))
    if perceive.get("filters") == INLINE:
        protos = pd.DataFrame(inline_protos, columns=list(PROTOTYPE_COLUMNS))
    else:
        side = p.parent / perceive.get("filters", "")
        if side.parent != p.parent or not side.is_file():
            raise ValueError(f"{p}: filters sidecar {perceive.get('filters')!r} not found next to it")
        protos = pq.read_table(side).to_pandas()
    if filters_sha256(Plan(dbms, protos, meta["params"]).prototypes) != perceive.get("filters_sha256"):
        raise ValueError(f"{p}: filter states do not match filters_sha256 (hand-edited or wrong sidecar)")
    t1 = pd.DataFrame(meta["table1"], columns=["sbm", "dbms_before", "dbms_after", "paper"])
    plan = Plan(dbms, protos, meta["params"], meta["provenance"], t1, meta["summary"], meta.get("stats", {}),
                created_at=meta.get("created_at"))
    if plan.plan_id != md.get("plan_id") or plan.plan_id != perceive.get("plan_id"):
        raise ValueError(f"{p}: content gives plan_id {plan.plan_id[:12]}..., the document says "
                         f"{str(md.get('plan_id'))[:12]}... (hand-edited?)")
    ports, want = _parameters(perceive, str(p)), N.plan_parameters(plan)
    bad = sorted(k for k in set(ports) | (set(want) if ports else set()) if ports.get(k) != want.get(k))
    if bad:  # an export before these ports has none; otherwise they state exactly the plan's values
        raise ValueError(f"{p}: {PERCEIVE_TREE} ports {', '.join(f'{k}={ports.get(k)!r}' for k in bad)} differ from "
                         f"the plan's {', '.join(f'{k}={want.get(k)!r}' for k in bad)} (hand-edited?)")
    return plan
