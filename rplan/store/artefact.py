"""Content-addressed, atomically published artefact directories.

Every artefact (dataset, plan, validation run) is a directory with a
``manifest.json`` written last. It is built under a temporary name beside its
final place and renamed into place in one step, so a reader either sees a
whole artefact or none, and a run killed half-way leaves only a ``.tmp-*``
directory that the next run removes. An existing complete artefact is never
overwritten: if two runs race, the second one's rename fails and it adopts the
first one's (identical, content-addressed) result.

Integrity: :func:`publish` records in the manifest a ``files`` map
``{relative path: {"bytes": n, "sha256": hex}}`` of every file in the
directory except the manifest (sorted; a caller may add per-file fields such
as a dataset's ``rows``). :func:`verify` lists what differs (a missing file, an
extra one such as a copied-in partition, a size or a SHA-256 mismatch) and
:func:`check` raises a one-line ``ValueError`` naming the first bad file.
Every reuse hashes every file in full, with no cache: SHA-256 runs at about
0.8 GB/s on one core here (100 MB in 0.12 s), and the ``paper`` dataset is
about 25 MB, so a cache keyed by mtime would save ~30 ms and could be fooled
by a same-size edit that keeps the mtime.

Each manifest (and each plan-set file) also checks itself: :func:`seal` stores in it
``self_sha256``, the SHA-256 of the canonical JSON of every other field, and
:func:`read_sealed` refuses a document whose content no longer gives it (a same-size edit
of a number, say). A manifest also proves its address (:data:`ADDRESSES`): the id it
records is the directory's name and, where the manifest holds the id's inputs (a
dataset's ``dataset_key``), their hash. The self-digest enters no id. A damaged artefact is never
repaired or overwritten: the caller fails, naming the file, and the user
deletes the directory (it is content-addressed, so the next run rebuilds it)
after looking at it, e.g. with ``rplan verify``.

Staging (the temporary names, their owners, clearing dead runs' leftovers, the directory
:func:`publish` renames into place) is :mod:`rplan.store.staging`.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import uuid
from functools import lru_cache
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from rplan import __version__
from rplan.store.jsonio import MAX_JSON_DEPTH, canonical_json, content_hash, json_default, json_depth, json_safe
from rplan.store.staging import TMP_PREFIX, naming_the_path, clean_stale

MANIFEST = "manifest.json"
#: The field of a sealed document (:func:`seal`) that holds the SHA-256 of the rest of it.
SELF_DIGEST = "self_sha256"
#: Per manifest ``kind``: the field holding the artefact's id (its directory's name) and the field whose
#: :func:`~rplan.store.jsonio.content_hash` the id is (``None``: the id's inputs are elsewhere, e.g. a plan's
#: in ``plan.json``).
ADDRESSES: dict[str, tuple[str, str | None]] = {"transitions-dataset": ("dataset_id", "dataset_key"),
                                                "plan": ("plan_id", None), "validation-run": ("run_id", None)}


def file_hash(path: str | Path, length: int = 16) -> str:
    """A short hash of a file's bytes (the start of :func:`file_sha256`)."""
    return file_sha256(path)[:length]


@lru_cache(maxsize=1)
def code_version() -> str:
    """Package version plus the git commit when run from a checkout."""
    here = Path(__file__).resolve().parent.parent
    try:
        sha = subprocess.run(["git", "-C", str(here), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                             text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return f"{__version__}+g{sha}{'.dirty' if dirty else ''}"
    except Exception:  # noqa: BLE001 - no git, not a checkout
        return __version__


@contextlib.contextmanager
def atomic_file(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is fsynced and renamed to ``path``
    in one step, on failure removed (an ``OSError`` then names ``path``). The dead owners'
    leftovers beside it go first (:func:`rplan.store.staging.clean_stale`). The one way rplan writes a single file."""
    path = Path(path)
    clean_stale(path.parent)
    tmp = path.with_name(f"{TMP_PREFIX}{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}")
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise naming_the_path(e, path) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def exclusive(lock: str | Path) -> Iterator[None]:
    """Hold the exclusive lock of the file ``lock`` (created if need be) for the ``with`` block, waiting
    for another process that holds it: for work two commands must not do at once (two builds
    validating the same plans: the second waits, then reuses the first's run). The lock goes with its
    holder, even one killed outright (``flock``); the empty file stays."""
    lock = Path(lock)
    lock.parent.mkdir(parents=True, exist_ok=True)
    with open(lock, "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _json_text(obj: Any) -> str:
    """The one text form of every JSON document rplan writes (sorted keys, 2-space indent)."""
    return json.dumps(obj, indent=2, sort_keys=True, default=json_default, allow_nan=False) + "\n"


def write_json(path: str | Path, obj: Any) -> None:
    """Write JSON atomically (:func:`atomic_file`). NaN and infinite floats are written as ``null``."""
    text = _json_text(json_safe(obj))
    with atomic_file(path) as tmp:
        tmp.write_text(text)


def write_text(path: str | Path, text: str) -> None:
    """Write a text file (UTF-8) atomically (:func:`atomic_file`)."""
    with atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


# --- documents that check themselves, artefacts that prove their address ---
def _self_digest(doc: dict) -> str:
    body = json.loads(canonical_json({k: v for k, v in doc.items() if k != SELF_DIGEST}))  # as a reader parses it
    return hashlib.sha256(canonical_json(body).encode()).hexdigest()


def seal(doc: dict) -> dict:
    """``doc`` (JSON-safe) with :data:`SELF_DIGEST`: the SHA-256 of the canonical JSON of its other fields."""
    doc = json_safe({k: v for k, v in doc.items() if k != SELF_DIGEST})
    return {**doc, SELF_DIGEST: _self_digest(doc)}


def write_sealed(path: str | Path, doc: dict) -> None:
    """Write :func:`seal` of ``doc`` as JSON, atomically."""
    write_json(path, seal(doc))


def read_sealed(path: str | Path) -> dict:
    """A JSON object written by :func:`write_sealed` whose content still gives its digest; a one-line
    ``ValueError`` naming the file otherwise (unreadable, not an object, no digest, edited)."""
    p = Path(path)
    try:
        text = p.read_text()
    except (OSError, ValueError) as e:
        raise ValueError(f"{p}: unreadable ({_first_line(e)})") from None
    if (depth := json_depth(text)) > MAX_JSON_DEPTH:
        raise ValueError(f"{p}: unreadable (JSON nested too deeply: {depth} levels, rplan reads at most {MAX_JSON_DEPTH})")
    try:
        doc = json.loads(text)
    except (ValueError, RecursionError) as e:
        raise ValueError(f"{p}: unreadable ({_first_line(e)})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{p}: unreadable (not a JSON object)")
    if not isinstance(doc.get(SELF_DIGEST), str):
        raise ValueError(f"{p}: records no {SELF_DIGEST} (written by an older rplan, so it cannot be checked)")
    try:
        digest = _self_digest(doc)
    except (ValueError, TypeError, RecursionError) as e:
        raise ValueError(f"{p}: unreadable ({_first_line(e)})") from None
    if digest != doc[SELF_DIGEST]:
        raise ValueError(f"{p}: content differs from its {SELF_DIGEST} (edited since it was written)")
    if _json_text(doc) != text:  # an edit that parses to the same values (a float's 18th digit, spacing)
        raise ValueError(f"{p}: bytes differ from the form rplan writes (edited since it was written)")
    return doc


def _first_line(e: Exception) -> str:
    text = str(e).strip()
    return text.splitlines()[0] if text else type(e).__name__


def check_derived(where: Path, field: str, claimed: Any, derived: Any) -> None:
    """A one-line ``ValueError`` naming the first figure of ``field`` (read from ``where``) that is not what
    the content gives (``derived``, compared as JSON holds it): the check a re-sealed edit cannot pass.

    A figure the record does not hold is no claim (a run written before a figure existed shows it as
    "not in this run"); every figure it holds must be the content's."""
    derived = json.loads(canonical_json(json_safe(derived)))
    if claimed == derived:
        return
    if isinstance(claimed, dict) and isinstance(derived, dict):
        for k in sorted(claimed, key=str):
            if k not in derived or claimed[k] != derived[k]:
                check_derived(where, f"{field}.{k}", claimed[k], derived.get(k))
        return
    raise ValueError(f"{where}: {field} is {_short(claimed)}, the content gives {_short(derived)} "
                     "(edited since it was written?)")


def _short(v: Any, limit: int = 60) -> str:
    text = repr(v)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def address_problem(where: Path, name: str, doc: dict, id_field: str, key_field: str | None = None) -> str | None:
    """Why ``doc`` (read from ``where``) is not the artefact named ``name``: its ``id_field`` is another
    id, or it is not the :func:`content_hash` of ``doc[key_field]``. ``None`` when it is."""
    claimed = doc.get(id_field)
    if claimed != name:
        return (f"{where}: {id_field} {str(claimed)[:16]!r} is not its name {name[:16]!r} "
                "(another artefact copied or moved here?)")
    try:
        derived = content_hash(doc.get(key_field), len(name)) if key_field else name
    except (TypeError, ValueError):
        derived = None
    if derived != name:
        return f"{where}: {id_field} {name[:16]} is not the hash of its {key_field} (edited?)"
    return None


def read_manifest(directory: str | Path) -> dict:
    """The manifest of a complete artefact: sealed (:func:`read_sealed`) and, for a content-addressed
    kind (:data:`ADDRESSES`), at its address; one-line ValueError otherwise."""
    d = Path(directory)
    p = d / MANIFEST
    if not p.is_file():
        raise ValueError(f"{directory}: not a complete artefact (no {MANIFEST})")
    m = read_sealed(p)
    rule = ADDRESSES.get(m.get("kind"))  # type: ignore[arg-type]
    problem = address_problem(p, d.name, m, *rule) if rule else None
    if problem:
        raise ValueError(problem)
    return m


def is_complete(directory: str | Path) -> bool:
    try:
        read_manifest(directory)
        return True
    except ValueError:
        return False


def file_sha256(path: str | Path) -> str:
    """Full hex SHA-256 of a file's bytes."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def list_files(directory: str | Path) -> list[str]:
    """Relative POSIX paths of every file under ``directory`` but the top-level
    manifest, sorted (symbolic links count as files and are not followed)."""
    d = Path(directory)
    out = []
    for base, dirs, names in os.walk(d):
        b = Path(base)
        names += [n for n in dirs if (b / n).is_symlink()]
        out += [(b / n).relative_to(d).as_posix() for n in names]
    return sorted(r for r in out if r != MANIFEST)


def files_map(directory: str | Path, extra: dict[str, dict] | None = None) -> dict[str, dict]:
    """``{relative path: {"bytes", "sha256", **extra[path]}}`` of every file but the manifest.

    ``extra`` adds per-file fields; each of its paths must exist.
    """
    d = Path(directory)
    rels = list_files(d)
    extra = extra or {}
    unknown = sorted(set(extra) - set(rels))
    if unknown:
        raise ValueError(f"{d / unknown[0]}: listed for the manifest but not in the artefact")
    return {r: {**extra.get(r, {}), "bytes": (d / r).stat().st_size, "sha256": file_sha256(d / r)} for r in rels}


def _safe_rel(rel: str) -> bool:
    parts = Path(rel).parts
    return bool(parts) and not Path(rel).is_absolute() and ".." not in parts and rel != MANIFEST


def _check_entry(d: Path, rel: str, rec: Any) -> str | None:
    p = d / rel
    if not (isinstance(rec, dict) and isinstance(rec.get("bytes"), int) and isinstance(rec.get("sha256"), str)):
        return f"{d / MANIFEST}: malformed checksum entry for {rel!r}"
    if not p.is_file():
        return f"{p}: missing (listed in {MANIFEST})"
    try:
        size = p.stat().st_size
        if size != rec["bytes"]:
            return f"{p}: {size} bytes, {MANIFEST} says {rec['bytes']} (truncated or replaced)"
        if file_sha256(p) != rec["sha256"]:
            return f"{p}: SHA-256 differs from {MANIFEST} (content changed since it was published)"
    except OSError as e:
        return f"{p}: cannot read ({e.strerror or e})"
    return None


def verify(directory: str | Path) -> list[str]:
    """Every integrity problem of an artefact, one line each (empty when sound).

    Checks the manifest, then each file it lists (present, same size, same
    SHA-256, hashed in full) and that no file it does not list is there.
    """
    d = Path(directory)
    try:
        m = read_manifest(d)
    except ValueError as e:
        return [str(e)]
    files = m.get("files")
    if not isinstance(files, dict) or not all(isinstance(v, dict) for v in files.values()):
        return [f"{d / MANIFEST}: records no checksums (written by an older rplan; delete {d} to rebuild it)"]
    bad_paths = [r for r in files if not _safe_rel(r)]
    if bad_paths:
        return [f"{d / MANIFEST}: file path {bad_paths[0]!r} points outside the artefact"]
    problems = [e for rel, rec in sorted(files.items()) if (e := _check_entry(d, rel, rec))]
    problems += [f"{d / r}: not listed in {MANIFEST} (copied in after publishing?)"
                 for r in list_files(d) if r not in files]
    return problems


def check(directory: str | Path) -> dict:
    """The manifest of a sound artefact; else a one-line ``ValueError`` naming the first bad file."""
    if not (Path(directory) / MANIFEST).is_file():  # not damaged: not (or not yet) an artefact at all
        raise ValueError(f"{directory}: not an artefact, or one whose build never finished (no {MANIFEST})")
    problems = verify(directory)
    if problems:
        more = f" (+{len(problems) - 1} more)" if len(problems) > 1 else ""
        raise ValueError(f"{problems[0]}{more}; artefact {directory} is damaged: delete it to rebuild it "
                         f"('rplan verify' lists every problem)")
    return read_manifest(directory)


def publish(tmp: str | Path, final: str | Path, manifest: dict) -> Path:
    """Record the files' checksums, write the manifest last, rename ``tmp`` to ``final``.

    ``manifest["files"]``, if given, maps relative paths to extra per-file
    fields (e.g. ``{"rows": n}``); sizes and SHA-256s are added to them.
    If ``final`` already holds a complete artefact (a concurrent run won),
    ``tmp`` is discarded and ``final`` returned: content addressing makes the
    two equal. Anything else under the final name (a damaged artefact: the
    rename is atomic, so no run leaves one) is never replaced: one-line
    ``ValueError``.
    """
    tmp, final = Path(tmp), Path(final)
    write_sealed(tmp / MANIFEST, {**manifest, "files": files_map(tmp, manifest.get("files"))})
    _fsync_dir(tmp)
    try:
        os.rename(tmp, final)
    except OSError:
        if is_complete(final):
            shutil.rmtree(tmp, ignore_errors=True)
            return final
        if final.exists():
            shutil.rmtree(tmp, ignore_errors=True)
            raise ValueError(f"{final / MANIFEST}: {final} exists but is not a complete artefact; "
                             "delete it to rebuild it (it is never overwritten)") from None
        raise
    _fsync_dir(final.parent)
    return final


def _fsync_dir(d: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(d, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
