"""Where artefacts live: ``data/`` by default, ``--data-dir`` / ``RPLAN_DATA_DIR``."""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def data_root(data_dir: str | os.PathLike | None = None) -> Path:
    if data_dir:
        return Path(data_dir).expanduser().resolve()
    env = os.environ.get("RPLAN_DATA_DIR")
    if env:
        return Path(env).expanduser().resolve()
    return (REPO / "data").resolve()


def ensure_writable(root: Path, error: type[Exception] = ValueError) -> None:
    """Create the data root if needed; raise ``error`` with one line naming it if it cannot be written."""
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise error(f"{root}: cannot create data directory ({e.strerror})") from None
    if not os.access(root, os.W_OK):
        raise error(f"{root}: data directory is not writable")
