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
by a same-size edit that keeps the mtime. A damaged artefact is never
repaired or overwritten: the caller fails, naming the file, and the user
deletes the directory (it is content-addressed, so the next run rebuilds it)
after looking at it, e.g. with ``rplan verify``.
"""

from __future__ import annotations

import contextlib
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

MANIFEST = "manifest.json"
TMP_PREFIX = ".tmp-"


def _default(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def canonical_json(obj: Any) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_default, allow_nan=False)


def content_hash(obj: Any, length: int = 16) -> str:
    """Stable short hash of a JSON-able object (sorted keys, no whitespace)."""
    return hashlib.sha256(canonical_json(obj).encode()).hexdigest()[:length]


def file_hash(path: str | Path, length: int = 16) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:length]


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


def json_safe(obj: Any) -> Any:
    """JSON has no NaN or infinity: they become ``null`` (recursively)."""
    if isinstance(obj, float | np.floating):
        return float(obj) if np.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


@contextlib.contextmanager
def atomic_file(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success it is fsynced and renamed to ``path``
    in one step, on failure removed. The one way rplan writes a single file."""
    path = Path(path)
    tmp = path.with_name(f"{TMP_PREFIX}{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}")
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_json(path: str | Path, obj: Any) -> None:
    """Write JSON atomically (:func:`atomic_file`). NaN and infinite floats are written as ``null``."""
    obj = json_safe(obj)
    with atomic_file(path) as tmp, open(tmp, "w") as f:
        json.dump(obj, f, indent=2, sort_keys=True, default=_default, allow_nan=False)
        f.write("\n")


def read_manifest(directory: str | Path) -> dict:
    """The manifest of a complete artefact; one-line ValueError otherwise."""
    p = Path(directory) / MANIFEST
    if not p.is_file():
        raise ValueError(f"{directory}: not a complete artefact (no {MANIFEST})")
    try:
        m = json.loads(p.read_text())
    except (OSError, ValueError, RecursionError) as e:
        raise ValueError(f"{p}: unreadable manifest ({e})") from None
    if not isinstance(m, dict):
        raise ValueError(f"{p}: unreadable manifest (not a JSON object)")
    return m


def is_complete(directory: str | Path) -> bool:
    try:
        read_manifest(directory)
        return True
    except ValueError:
        return False


def tree_fingerprint(roots: list[Path], salt: str = "") -> str:
    """A digest of every file's relative path, size and modification time under ``roots`` (``.tmp-*``
    skipped): it changes whenever a file is added, removed, rewritten or damaged, without reading any."""
    h = hashlib.sha256(salt.encode())
    for root in roots:
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames[:] = sorted(d for d in dirnames if not d.startswith(TMP_PREFIX))
            for f in sorted(filenames):
                if f.startswith(TMP_PREFIX):
                    continue
                p = Path(dirpath) / f
                st = p.stat()
                h.update(f"{p.relative_to(root.parent).as_posix()}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:32]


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
    problems = verify(directory)
    if problems:
        more = f" (+{len(problems) - 1} more)" if len(problems) > 1 else ""
        raise ValueError(f"{problems[0]}{more}; artefact {directory} is damaged: delete it to rebuild it "
                         f"('rplan verify' lists every problem)")
    return read_manifest(directory)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def clean_stale(parent: str | Path) -> list[Path]:
    """Remove temporary directories of runs whose process is gone."""
    parent = Path(parent)
    removed = []
    if not parent.is_dir():
        return removed
    for d in parent.iterdir():
        if not d.name.startswith(TMP_PREFIX):
            continue
        try:
            pid = int(d.name.split(".")[-2])
        except (ValueError, IndexError):
            continue
        if pid != os.getpid() and not _pid_alive(pid):
            shutil.rmtree(d, ignore_errors=True) if d.is_dir() else d.unlink(missing_ok=True)
            removed.append(d)
    return removed


def staging_dir(final: str | Path) -> Path:
    """A fresh temporary directory beside ``final`` (same filesystem)."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.parent / f"{TMP_PREFIX}{final.name}.{uuid.uuid4().hex[:8]}.{os.getpid()}.d"
    tmp.mkdir()
    return tmp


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
    write_json(tmp / MANIFEST, {**manifest, "files": files_map(tmp, manifest.get("files"))})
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


@contextlib.contextmanager
def building(final: str | Path) -> Iterator[Path]:
    """Context manager: yields a staging dir; removes it if the block fails."""
    tmp = staging_dir(final)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
