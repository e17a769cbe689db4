"""Where a command's own output may go (``plan predict --out``, ``plan export --out``, ``validate --out``):
never inside the data dir's layout, symlinks resolved first, with or without ``--force``
(:meth:`rplan.store.catalog.Catalog.owning_dir`)."""

from __future__ import annotations

from pathlib import Path

from rplan.store.catalog import Catalog

from .cli_common import CLIError


def refuse_inside_layout(root: Path, out: Path, what: str) -> None:
    """A one-line :class:`CLIError` if ``out`` lands inside the layout of the data dir ``root``."""
    cat = Catalog(root)
    owner = cat.owning_dir(out)
    if owner is not None:
        raise CLIError(f"{out}: {what} lands inside the data dir's {owner.name}/ (its artefacts are never "
                       f"written over, even with --force); choose a path outside {cat.root}")
