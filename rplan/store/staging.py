"""Staging: the temporary names artefacts and files are built under, and clearing dead runs' leftovers.

Every temporary name (:func:`rplan.store.artefact.atomic_file`'s files, :func:`staging_dir`'s directories)
is ``.tmp-<final name>.`` followed by its owner's pid and a random part; a failed write
removes it, and the next writer into the same directory removes every one whose owner is
dead (:func:`clean_stale`). A write that fails names the path it was writing. A directory is
built in :func:`building` and renamed into place by :func:`rplan.store.artefact.publish`.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import uuid
from pathlib import Path
from typing import Iterator

TMP_PREFIX = ".tmp-"
#: A staging file ``.tmp-<name>.<pid>.<8 hex>`` or directory ``.tmp-<name>.<8 hex>.<pid>.d``.
_STAGING = re.compile(r"^\.tmp-.+\.(?:(\d+)\.[0-9a-f]{8}|[0-9a-f]{8}\.(\d+)\.d)$")


def naming_the_path(e: OSError, path: Path) -> OSError:
    """``e`` as an ``OSError`` that names ``path`` (a full disk raises one that names no file)."""
    if e.filename and not Path(e.filename).name.startswith(TMP_PREFIX):
        return e
    out = OSError(e.errno, e.strerror or str(e), str(path))
    out.__cause__ = e
    return out


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def staging_owner(name: str) -> int | None:
    """The pid in a staging name (:func:`rplan.store.artefact.atomic_file`, :func:`staging_dir`); ``None``
    for any other name."""
    m = _STAGING.match(name)
    return int(m.group(1) or m.group(2)) if m else None


def clean_stale(parent: str | Path) -> list[Path]:
    """Remove the staging files and directories in ``parent`` whose owner process is gone."""
    parent = Path(parent)
    removed: list[Path] = []
    try:
        entries = list(parent.iterdir()) if parent.is_dir() else []
    except OSError:
        return removed
    for d in entries:
        pid = staging_owner(d.name)
        if pid is not None and pid != os.getpid() and not _pid_alive(pid):
            shutil.rmtree(d, ignore_errors=True) if d.is_dir() and not d.is_symlink() else d.unlink(missing_ok=True)
            removed.append(d)
    return removed


def staging_dir(final: str | Path) -> Path:
    """A fresh temporary directory beside ``final`` (same filesystem); the dead owners' leftovers
    beside it go first (:func:`clean_stale`)."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    clean_stale(final.parent)
    tmp = final.parent / f"{TMP_PREFIX}{final.name}.{uuid.uuid4().hex[:8]}.{os.getpid()}.d"
    try:
        tmp.mkdir()
    except OSError as e:
        raise naming_the_path(e, final) from None
    return tmp


@contextlib.contextmanager
def building(final: str | Path) -> Iterator[Path]:
    """Context manager: yields a staging dir (:func:`staging_dir`); removes it if the block fails (an
    ``OSError`` that names no file then names ``final``)."""
    tmp = staging_dir(final)
    try:
        yield tmp
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise (e if e.filename else naming_the_path(e, Path(final))) from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
