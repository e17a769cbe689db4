"""``rplan build``'s up-to-date check: a rebuild whose artefacts all exist and verify runs no flow.

Like ``make``, the check runs before anything starts. Each successful ``build-plan`` flow run
(from the CLI or a deployment) leaves a *build record* (:meth:`rplan.store.catalog.Catalog.build_record`):
keyed by what its artefact ids are computed from (the spec file's bytes, the ``--set`` overrides, the
code version), it lists the artefacts the run published or reused, the SHA-256 of every file the
spec names (``configurations.file``) and of the dashboard page. The next ``rplan build`` with the
same key clears dead runs' staging leftovers (as a flow run does first), re-verifies every listed artefact in full, as ``rplan verify`` does
(:mod:`rplan.physics.integrity`), re-hashes the named files and the page, and if all hold prints the
record's result and exits without importing Prefect. Anything else (no record, a changed spec file,
another commit, a damaged or missing artefact, a rebuilt page) runs the flow, which reuses what it
can as before; ``rplan build --run-flow`` always runs it. Records are a cache, not artefacts: they
are replaced atomically, and deleting them costs one flow run.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from rplan.physics import integrity
from rplan.store import artefact, jsonio
from rplan.store.catalog import Catalog

from .presets import spec_file

RECORD_VERSION = "1"


def build_key(spec: str, overrides: dict[str, Any] | None) -> str | None:
    """The record key of ``rplan build --spec spec --set ...``; None when there can be no record (the spec
    names no readable file, an override is malformed or not JSON: the spec check then says what is wrong)."""
    f = spec_file(spec)
    if f is None or overrides is None:
        return None
    try:
        return jsonio.content_hash({"spec_file": artefact.file_hash(f, 64), "overrides": overrides,
                                    "code": artefact.code_version(), "record": RECORD_VERSION}, 32)
    except (OSError, ValueError, TypeError):
        return None


def record(root: Path, key: str | None, result: dict, files: list[str]) -> None:
    """After a successful build: the record of ``key`` (its result, and the hashes of ``files``)."""
    if key is None:
        return
    page = result.get("dashboard")
    home = root.resolve()
    doc = {"key": key, "result": _paths(result, lambda p: _rel(p, home)),
           "files": {_rel(f, home): artefact.file_hash(f, 64) for f in files},
           "dashboard_sha256": artefact.file_hash(page, 64) if page and Path(page).is_file() else None}
    target = Catalog(root).build_record(key)
    target.parent.mkdir(parents=True, exist_ok=True)
    with artefact.atomic_file(target) as tmp:
        tmp.write_text(json.dumps(doc, indent=1))  # the result in the order the flow printed it


def check(root: Path, key: str | None) -> dict | None:
    """The recorded result of ``key`` if every artefact it lists exists and verifies, else None."""
    if key is None:
        return None
    f = Catalog(root).build_record(key)
    try:
        doc = json.loads(f.read_text())
        home = root.resolve()  # paths relative to it are the copied data dir's own
        result = _paths(doc["result"], lambda p: str(home / p))
        files, page = {str(home / p): sha for p, sha in doc["files"].items()}, doc["dashboard_sha256"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError, RecursionError):
        return None
    if doc.get("key") != key or not _sound(result):
        return None
    Catalog(root).clean_staging()  # dead runs' leftovers go, as at the start of every flow run
    try:
        if any(artefact.file_hash(p, 64) != sha for p, sha in files.items()):
            return None
        if "dashboard" in result and (page is None or artefact.file_hash(result["dashboard"], 64) != page):
            return None
    except (OSError, KeyError, TypeError):
        return None
    return result


PATH_KEYS = ("transitions", "dashboard", "validation")  # and every value of "plans"


def _paths(result: dict, fn) -> dict:
    """``result`` (a build's brief) with ``fn`` applied to each artefact path in it."""
    out = {k: (fn(v) if k in PATH_KEYS and isinstance(v, str) else v) for k, v in result.items()}
    if isinstance(result.get("plans"), dict):
        out["plans"] = {k: fn(v) for k, v in result["plans"].items()}
    return out


def _rel(path: str, home: Path) -> str:
    """A path relative to the data dir when inside it (a configurations file may live anywhere)."""
    p = Path(path).resolve()
    return str(p.relative_to(home)) if p.is_relative_to(home) else str(p)


def _sound(result: dict) -> bool:
    """Every artefact directory of a build's result exists and verifies in full."""
    dirs = [result.get("transitions"), *(result.get("plans") or {}).values(), result.get("validation")]
    dirs = [Path(d) for d in dirs if d]
    try:
        return bool(dirs) and all(d.is_dir() and not integrity.problems(d) for d in dirs)
    except OSError:
        return False
