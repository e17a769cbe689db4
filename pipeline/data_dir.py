"""Where artefacts live: ``--data-dir``, else ``RPLAN_DATA_DIR``, else ``./data`` under the working directory.

The default is the working directory's, not the package's: an installed rplan (a wheel in
site-packages) writes where it is run, as a checkout run from its top does.
"""

from __future__ import annotations

import os
from pathlib import Path

#: The data directory, relative to the working directory, when neither ``--data-dir`` nor ``RPLAN_DATA_DIR`` names one.
DEFAULT_DATA_DIR = "data"


def data_root(data_dir: str | os.PathLike | None = None) -> Path:
    """The artefact root, resolved; a one-line ``ValueError`` if it is named empty, cannot be resolved
    (a symlink loop), exists and is not a directory, or lies under a file."""
    if data_dir is not None:
        raw, how = os.fspath(data_dir), "--data-dir"
    elif os.environ.get("RPLAN_DATA_DIR"):  # set but empty: unset, as the shell convention has it
        raw, how = os.environ["RPLAN_DATA_DIR"], "RPLAN_DATA_DIR"
    else:
        raw, how = DEFAULT_DATA_DIR, "the default data directory"
    if not raw.strip():
        raise ValueError(f"{how} is empty: name a directory of artefacts, or a new one")
    try:
        root = Path(raw).expanduser().resolve()
    except (RuntimeError, OSError) as e:  # RuntimeError: a symlink loop (pathlib, Python < 3.13)
        raise ValueError(f"{raw}: cannot be resolved ({str(e).splitlines()[0] if str(e) else type(e).__name__}; "
                         f"{how} must name a directory)") from None
    if root.exists() and not root.is_dir():
        raise ValueError(f"{root}: not a directory ({how} must name a directory of artefacts, or a new one)")
    above = next((p for p in root.parents if p.exists()), None)
    if not root.exists() and above is not None and not above.is_dir():
        raise ValueError(f"{root}: lies under {above}, which is not a directory ({how} must name a directory)")
    return root


def ensure_writable(root: Path, error: type[Exception] = ValueError) -> None:
    """Create the data root if needed; raise ``error`` with one line naming it if it cannot be written."""
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise error(f"{root}: cannot create data directory ({e.strerror})") from None
    if not os.access(root, os.W_OK):
        raise error(f"{root}: data directory is not writable")
