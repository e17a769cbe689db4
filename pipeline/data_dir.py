"""Where artefacts live: ``data/`` by default, ``--data-dir`` / ``RPLAN_DATA_DIR``."""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def data_root(data_dir: str | os.PathLike | None = None) -> Path:
    """The artefact root; ``ValueError`` (one line) if it exists and is not a directory."""
    if data_dir:
        root, how = Path(data_dir).expanduser().resolve(), "--data-dir"
    elif os.environ.get("RPLAN_DATA_DIR"):
        root, how = Path(os.environ["RPLAN_DATA_DIR"]).expanduser().resolve(), "RPLAN_DATA_DIR"
    else:
        root, how = (REPO / "data").resolve(), "the default data directory"
    if root.exists() and not root.is_dir():
        raise ValueError(f"{root}: not a directory ({how} must name a directory of artefacts, or a new one)")
    return root


def ensure_writable(root: Path, error: type[Exception] = ValueError) -> None:
    """Create the data root if needed; raise ``error`` with one line naming it if it cannot be written."""
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise error(f"{root}: cannot create data directory ({e.strerror})") from None
    if not os.access(root, os.W_OK):
        raise error(f"{root}: data directory is not writable")
