"""The sweep's process primitives (:mod:`bench.sweep`): ``rplan`` in a new process, and the SHA-256
of every file under a few roots (to see what a command changed or lost)."""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import time
from pathlib import Path

RPLAN = str(Path(sys.executable).parent / "rplan")
#: Files a command may rewrite as its work (its logs, the dashboard's pages and cache, build records).
SCRATCH_PARTS = ("logs", "dashboard", "builds", ".locks")
#: Runs a user without root's power over file modes would make (read-only and unreadable data dirs).
DROP_CAPS = ["setpriv", "--inh-caps=-dac_override,-dac_read_search", "--bounding-set=-dac_override,-dac_read_search",
             "--"]


def rplan(argv: list[str], cwd: Path, timeout: float = 600, env: dict | None = None, drop_caps: bool = False) -> dict:
    """``rplan ARGV`` in a new process (its own session): exit code, both streams, seconds."""
    full = {k: v for k, v in os.environ.items() if k not in ("RPLAN_DATA_DIR", "PREFECT_API_URL", "RPLAN_ENGINE")}
    full.update(env or {})
    t = time.monotonic()
    try:
        r = subprocess.run([*(DROP_CAPS if drop_caps else []), RPLAN, *argv], cwd=cwd, capture_output=True, text=True, timeout=timeout, env=full,
                           start_new_session=True, stdin=subprocess.DEVNULL)
        rc, out, err = r.returncode, r.stdout, r.stderr
    except subprocess.TimeoutExpired as e:
        rc, out, err = None, _text(e.stdout), _text(e.stderr) + f"\n[sweep: timed out after {timeout:g} s]"
    return {"rc": rc, "out": out, "err": err, "s": round(time.monotonic() - t, 2)}


def _text(b) -> str:
    return b.decode(errors="replace") if isinstance(b, bytes) else (b or "")


def hashes(*roots: Path, skip: tuple[str, ...] = SCRATCH_PARTS) -> dict[str, str]:
    """SHA-256 of every regular file under ``roots`` (symlinks not followed), keyed by path."""
    out = {}
    for root in roots:
        if root.is_file() and not root.is_symlink():
            out[str(root)] = hashlib.sha256(root.read_bytes()).hexdigest()
            continue
        if not root.is_dir() or root.is_symlink():
            continue
        for p in root.rglob("*"):
            rel = p.relative_to(root).parts
            if p.is_file() and not p.is_symlink() and not (set(rel) & set(skip)):
                out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def lost(before: dict[str, str], after: dict[str, str], allowed: tuple[str, ...] = ()) -> list[str]:
    """Files present before and changed or gone after (outside ``allowed`` prefixes)."""
    return sorted(p for p, h in before.items() if after.get(p) != h and not p.startswith(allowed))
