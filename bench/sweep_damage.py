"""The sweep's damage cases (:mod:`bench.sweep`): each file of each artefact kind (dataset, plan, plan
set, validation run) truncated, one byte flipped, deleted, replaced by another artefact's file, or
forged and re-sealed (its edit, then the manifest rewritten as ``rplan`` publishes it, as
``tests/store/test_forged.py`` does), then each command that reads that kind run on it.

A reader passes if it refuses in one line, or (a listing, the pages) exits 0 leaving the artefact out
with one warning line naming it (a deleted set, one file, leaves nothing to leave out: any reader may go
on without it); ``verify`` must exit 1; a ``build`` that exits 0 must leave a data
dir that ``verify`` then passes (it rebuilt what was damaged, not reused it)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pyarrow.parquet as pq

import sweep_proc
from rplan.store import artefact
from rplan.store.artefact import MANIFEST

#: Per kind: the artefact dir (relative to the data dir, with ids filled in) and its files by role.
ROLES = {"dataset": ("transitions/{dataset}", {"manifest": MANIFEST, "astar audit": "astar_audit.parquet",
                                               "cspace summary": "cspace_summary.parquet",
                                               "transitions part": "transitions/goal_i=0/goal_j=0/part-0.parquet",
                                               "configurations part": "configurations/goal_i=1/goal_j=1/part-0.parquet"}),
         "plan": ("plans/{plan}", {"manifest": MANIFEST, "plan.json": "plan.json",
                                   "comparison": "comparison.parquet"}),
         "set": ("{set_dir}", {"set file": "{set_name}"}),
         "run": ("{run}", {"manifest": MANIFEST, "summary": "summary.json", "metrics": "metrics.parquet",
                           "suites": "suites.parquet", "trace": "traces/radius/1.parquet"})}
#: What replaces a file: another artefact's file of the same role where one exists, else a sibling of its type.
REPLACEMENT = {("dataset", "manifest"): "plans/{plan}/manifest.json",
               ("dataset", "astar audit"): "transitions/{dataset}/cspace_summary.parquet",
               ("dataset", "cspace summary"): "transitions/{dataset}/astar_audit.parquet",
               ("dataset", "transitions part"): "transitions/{dataset}/transitions/goal_i=1/goal_j=0/part-0.parquet",
               ("dataset", "configurations part"): "transitions/{dataset}/configurations/goal_i=0/goal_j=0/part-0.parquet",
               ("plan", "manifest"): "plans/{other_plan}/manifest.json",
               ("plan", "plan.json"): "plans/{other_plan}/plan.json",
               ("plan", "comparison"): "{run}/metrics.parquet",
               ("set", "set file"): "plans/{plan}/manifest.json",
               ("run", "manifest"): "plans/{plan}/manifest.json", ("run", "summary"): "plans/{plan}/plan.json",
               ("run", "metrics"): "{run}/suites.parquet", ("run", "suites"): "{run}/metrics.parquet",
               ("run", "trace"): "{run}/traces/kmeans/1.parquet"}
DAMAGES = ("truncate", "flip a byte", "delete", "replace", "forge and re-seal")
#: The commands that read each kind ({victim}: the damaged artefact's id or path).
READERS = {"dataset": {"verify": ["verify"], "transitions list": ["transitions", "list"],
                       "transitions summary": ["transitions", "summary", "{victim}"],
                       "dashboard": ["dashboard", "--force"], "build": ["build", "--spec", "tiny"]},
           "plan": {"verify": ["verify"], "plan list": ["plan", "list"], "plan show": ["plan", "show", "{victim}"],
                    "plan explain": ["plan", "explain", "{victim}", "--state", "20,0,40,0,20,0"],
                    "plan export": ["plan", "export", "{victim}", "--format", "btcpp", "--out", "{work}/bt"],
                    "validate": ["validate", "--preset", "tiny", "--plan", "{victim}", "--suite", "lattice"],
                    "dashboard": ["dashboard", "--force"], "build": ["build", "--spec", "tiny"]},
           "set": {"verify": ["verify"], "plan show latest": ["plan", "show", "latest", "--preset", "tiny"],
                   "validate latest": ["validate", "--preset", "tiny", "--suite", "lattice"],
                   "dashboard": ["dashboard", "--force"], "build": ["build", "--spec", "tiny"]},
           "run": {"verify": ["verify"], "dashboard": ["dashboard", "--force"], "build": ["build", "--spec", "tiny"]}}
QUICK_READERS = ("verify", "build", "dashboard", "plan show", "transitions summary")


def _fill(s: str, ids: dict, data: Path) -> str:
    return s.format(dataset=ids["dataset"], plan=ids["plan"], other_plan=ids["other_plan"], run=ids["run"],
                    set_dir=str(Path(ids["set"]).parent), set_name=Path(ids["set"]).name, data=data)


def cases(ctx: dict, quick: bool) -> list[dict]:
    out = []
    skip = {("plan", "plan explain"), ("set", "validate latest")}
    for kind, (_, roles) in ROLES.items():
        for role in roles:
            for damage in DAMAGES:
                for reader, argv in READERS[kind].items():
                    if (kind, reader) in skip:  # beside a reader of the same check: the sweep's time
                        continue
                    if quick and (reader not in QUICK_READERS or damage not in ("flip a byte", "forge and re-seal")):
                        continue
                    out.append({"module": "damage", "cat": "damage", "name": f"{kind} {role}: {damage}; {reader}",
                                "argv": [*argv, "--data-dir", "{data}"], "expect": "reader",
                                "codes": (1,) if reader == "verify" else (2,), "kind": kind, "role": role,
                                "damage": damage, "reader": reader, "timeout": 900})
    return out


def reseal(d: Path) -> None:
    """``d``'s manifest rewritten for the files now there, as :func:`rplan.store.artefact.publish` writes it."""
    m = json.loads((d / MANIFEST).read_text())
    extra = {rel: {k: v for k, v in rec.items() if k not in ("bytes", "sha256")} for rel, rec in m["files"].items()
             if (d / rel).is_file()}
    artefact.write_sealed(d / MANIFEST, {**m, "files": artefact.files_map(d, extra)})


def _forge_manifest(kind: str, doc: dict, ids: dict) -> dict:
    if kind == "dataset":
        doc["summary"]["cost"]["median"] += 1.0
    elif kind == "plan":
        doc["rows"]["dbms"] = doc["rows"]["dbms"] + 7
    elif kind == "run":
        doc["episodes_run"] += 1
    return doc


def forge(kind: str, role: str, d: Path, f: Path, ids: dict) -> None:
    if kind == "set":
        doc = json.loads(f.read_text())
        doc["default"] = ids["other_plan"]
        artefact.write_sealed(f, doc)
    elif f.name == MANIFEST:
        artefact.write_sealed(f, _forge_manifest(kind, json.loads(f.read_text()), ids))
    elif f.suffix == ".parquet":
        t = pq.read_table(f)
        pq.write_table(t.slice(0, max(t.num_rows - 1, 0)), f)
        reseal(d)
    elif f.name == "plan.json":
        doc = json.loads(f.read_text())
        doc["sbms"][0]["support"] = int("9" + str(doc["sbms"][0]["support"]))
        f.write_text(json.dumps(doc, indent=1) + "\n")
        reseal(d)
    else:  # summary.json: one suite's successes
        doc = json.loads(f.read_text())
        suite = next(iter(next(iter(doc["variants"].values()))["suites"].values()))
        suite["successes"] = suite["n"] - suite["successes"] + 1
        artefact.write_json(f, doc)
        reseal(d)


def damage(c: dict, data: Path, ids: dict) -> Path:
    """Apply the case's damage; return the damaged artefact's dir (the set: its file)."""
    rel_dir, roles = ROLES[c["kind"]]
    d = data / _fill(rel_dir, ids, data)
    f = d / _fill(roles[c["role"]], ids, data)
    how = c["damage"]
    if how == "truncate":
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    elif how == "flip a byte":
        b = bytearray(f.read_bytes())
        b[len(b) // 2] ^= 0x01
        f.write_bytes(bytes(b))
    elif how == "delete":
        f.unlink()
    elif how == "replace":
        src = data / _fill(REPLACEMENT[(c["kind"], c["role"])], ids, data)
        if src.read_bytes() == f.read_bytes():
            raise RuntimeError(f"{src} and {f} are identical: no damage")
        shutil.copyfile(src, f)
    else:
        forge(c["kind"], c["role"], d, f, ids)
    return f if c["kind"] == "set" else d


def prepare(c: dict, env: dict) -> dict:
    data, ids = env["data"], env["ids"]
    victim = damage(c, data, ids)
    ref = {"dataset": ids["dataset"], "plan": ids["plan"]}.get(c["kind"], str(victim))
    # the damaged artefact may change (a build may rebuild it); every other file must not
    return {"victim": ref, "victim_path": str(victim), "may_change": [str(victim)]}


def _bad_lines(out: str) -> list[str]:
    return [ln for ln in out.splitlines() if ": BAD: " in ln]


def after(c: dict, env: dict, prep: dict, r: dict) -> dict:
    victim = Path(prep["victim_path"])
    rel = str(victim.relative_to(env["data"]))
    if c["kind"] == "set" and c["damage"] == "delete" and r["rc"] == 0:
        # a set is one file: deleted, no damaged artefact is left to refuse or leave out (its plans are sound and
        # the next build writes the set again), so a reader that goes on as if the set never existed is right
        return {"left_out": True, "why": "the set's one file deleted: nothing damaged is left"}
    if c["reader"] == "verify":  # one BAD line naming it, exit 1
        bad = _bad_lines(r["out"])
        if r["rc"] == 1 and len(bad) == 1 and bad[0].startswith(rel):
            return {"outcome": "clean"} if "Traceback" not in r["err"] else {}
        return {"left_out": False, "why": f"verify exit {r['rc']}, {len(bad)} BAD lines"} if r["rc"] in (0, 1) else {}
    if r["rc"] != 0:
        return {}
    names = {prep["victim"], str(victim), victim.name, rel}
    warned = [ln for ln in r["err"].splitlines() if ln.startswith("rplan: warning: ") and any(n in ln for n in names)]
    if c["reader"] == "build":  # it may rebuild beside the damaged artefact (left as it was), never reuse it
        v = sweep_proc.rplan(["verify", "--data-dir", str(env["data"])], cwd=env["work"], timeout=600)
        others = [ln for ln in _bad_lines(v["out"]) if not ln.startswith(rel)]
        used = victim.name[:16] in r["out"]
        ok = not others and not used
        return {"left_out": ok, "why": "" if ok else f"build exit 0; {'its result names the damaged artefact; ' if used else ''}"
                                                     f"verify then: {len(others)} other BAD lines"}
    if c["reader"] in ("plan list", "transitions list", "dashboard"):
        shown = c["reader"] != "dashboard" and prep["victim"][:12] in r["out"] and c["kind"] != "set"
        ok = len(warned) == 1 and not shown
        return {"left_out": ok, "why": "" if ok else f"exit 0, {len(warned)} warning lines naming it"
                                                     f"{', listed' if shown else ''}"}
    return {"left_out": False, "why": f"{c['reader']} exit 0 on a damaged {c['kind']}"}
