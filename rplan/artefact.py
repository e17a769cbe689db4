"""Content-addressed, atomically published artefact directories.

Every artefact (dataset, plan, validation run) is a directory with a
``manifest.json`` written last. It is built under a temporary name beside its
final place and renamed into place in one step, so a reader either sees a
whole artefact or none, and a run killed half-way leaves only a ``.tmp-*``
directory that the next run removes. An existing complete artefact is never
overwritten: if two runs race, the second one's rename fails and it adopts the
first one's (identical, content-addressed) result.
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

from . import __version__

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


def write_json(path: str | Path, obj: Any) -> None:
    """Write JSON atomically (temporary file in the same directory, then rename).

    NaN and infinite floats are written as ``null``.
    """
    path = Path(path)
    obj = json_safe(obj)
    tmp = path.with_name(f"{TMP_PREFIX}{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}")
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=2, sort_keys=True, default=_default, allow_nan=False)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_manifest(directory: str | Path) -> dict:
    """The manifest of a complete artefact; one-line ValueError otherwise."""
    p = Path(directory) / MANIFEST
    if not p.is_file():
        raise ValueError(f"{directory}: not a complete artefact (no {MANIFEST})")
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{p}: unreadable manifest ({e})") from None


def is_complete(directory: str | Path) -> bool:
    try:
        read_manifest(directory)
        return True
    except ValueError:
        return False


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
    """Write the manifest last, then rename ``tmp`` to ``final``.

    If ``final`` already holds a complete artefact (a concurrent run won),
    ``tmp`` is discarded and ``final`` returned: content addressing makes the
    two equal.
    """
    tmp, final = Path(tmp), Path(final)
    write_json(tmp / MANIFEST, manifest)
    _fsync_dir(tmp)
    try:
        os.rename(tmp, final)
    except OSError:
        if is_complete(final):
            shutil.rmtree(tmp, ignore_errors=True)
            return final
        if final.exists():  # an incomplete leftover under the final name: replace it
            graveyard = final.parent / f"{TMP_PREFIX}{final.name}.dead.{uuid.uuid4().hex[:8]}.{os.getpid()}.d"
            os.rename(final, graveyard)
            shutil.rmtree(graveyard, ignore_errors=True)
            os.rename(tmp, final)
        else:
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
