"""The Plan section's exported documents: links to what ``rplan plan export`` wrote, else the command that writes it.

The files come from :meth:`rplan.store.catalog.Catalog.exports` (the default output
``exports/<plan_id>/<format>/`` of every format of :data:`rplan.store.formats.EXPORT_FORMATS`);
links are relative to the page, so they open from disk wherever the data dir is.
"""

from __future__ import annotations

import os
from pathlib import Path
from urllib.parse import quote

from rplan.store.formats import EXPORT_FORMATS, export_format


def export_command(plan_id: str, fmt: str, root: Path) -> str:
    """The command that writes ``fmt``'s documents of ``plan_id`` where the page looks for them."""
    return f"rplan plan export {plan_id} --format {fmt} --data-dir {Path(root).resolve()}"


def href(file: Path, page_dir: Path) -> str:
    """``file`` as a URL relative to a page in ``page_dir``."""
    rel = os.path.relpath(Path(file).resolve(), Path(page_dir).resolve())
    return quote(Path(rel).as_posix())


def exports_context(plan_id: str, exports: dict[str, list[Path]], root: Path, page_dir: Path) -> list[dict]:
    """One entry per format: its title, directory, links to its files (``[]`` if not exported) and the command."""
    out = []
    for fmt in EXPORT_FORMATS:
        files = exports.get(fmt, [])
        out.append({"format": fmt, "title": export_format(fmt).title, "command": export_command(plan_id, fmt, root),
                    "dir": f"exports/{plan_id}/{fmt}/",
                    "files": [{"name": f.name, "href": href(f, page_dir)} for f in files]})
    return out
