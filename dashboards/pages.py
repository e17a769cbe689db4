"""``build(root, out, presets)``: write the static dashboard of a data dir."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

from rplan.store.artefact import code_version, write_text
from rplan.store.catalog import Catalog

from . import chart_base, data, html
from .common import slug


def _write(path: Path, text: str) -> None:
    """A reader sees the old page or the new one, never half (:func:`rplan.store.artefact.write_text`: a failed
    write leaves no temporary file and names the page)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text(path, text)


def preset_page(root: Path, preset: str, out: Path | None = None) -> Path:
    """Where :func:`build` writes the page of ``preset`` (``<out>/<slug>.html``)."""
    out = Path(out) if out is not None else Catalog(root).dashboard_dir
    return out / f"{slug(preset)}.html"


BUILD_KEY = ".build-key.json"
CHARTS = ".charts"


def _key(view: data.DataDirView, wanted: list[str], out: Path) -> str:
    return json.dumps({"artefacts": view.catalog.fingerprint(view.entries), "errors": view.errors, "presets": wanted,
                       "out": str(out.resolve())})


def _unchanged(out: Path, key: str, pages: list[Path]) -> bool:
    """The pages exist and were built from exactly the artefacts there are now."""
    if not all(p.is_file() for p in pages):
        return False
    try:
        return (out / BUILD_KEY).read_text(encoding="utf-8") == key
    except (OSError, UnicodeDecodeError):
        return False


def build(root: Path, out: Path | None = None, presets: list[str] | None = None, force: bool = False,
          warn: Callable[[str], None] | None = None) -> Path:
    """Render the dashboard of data dir ``root``; return the path of its ``index.html``.

    Writes ``<out>/index.html`` (every preset some artefact on disk names) and ``<out>/<preset>.html`` for each of
    ``presets`` (default: all known). ``out`` defaults to ``<root>/dashboard``.
    Missing artefacts render as "not run yet" panels; nothing here raises for
    missing or partial data. Every artefact is verified first (:func:`dashboards.data.data_dir_view`): a damaged
    one is left out, shown as its one-line error and passed to ``warn``. When no artefact changed since the last
    build of the same pages (by content: :meth:`rplan.store.catalog.Catalog.fingerprint` of the verified
    artefacts), the pages are kept as they are, unless ``force``; a page that is drawn again draws only the charts
    whose content changed (:func:`dashboards.chart_base.reused`, kept in ``<out>/.charts/<preset>/``).
    """
    root = Path(root)
    out = Path(out) if out is not None else Catalog(root).dashboard_dir
    cat = data.data_dir_view(root)
    for line in cat.errors if warn else []:
        warn(line)
    wanted = list(dict.fromkeys(presets)) if presets else (cat.presets() or ["paper"])
    index = out / "index.html"
    key = _key(cat, wanted, out)
    if not force and _unchanged(out, key, [out / f"{slug(n)}.html" for n in wanted] + [index]):
        return index
    known = cat.presets()
    built_by = f"rplan {code_version()}"
    for name in wanted:
        pv = data.preset_view(cat, name, heavy=True)
        kept = out / CHARTS / slug(name)  # the page's charts by content digest: drawn only when they changed
        with chart_base.reuse_in(kept) as used:
            _write(out / f"{slug(name)}.html", html.render_preset(pv, root, out, built_by))
        chart_base.prune(kept, used)
    names = list(dict.fromkeys([*known, *wanted]))
    built = {n for n in names if (out / f"{slug(n)}.html").is_file()}
    views = [data.preset_view(cat, n, heavy=False) for n in names]
    _write(index, html.render_index(cat, views, built, built_by))
    _write(out / BUILD_KEY, key)
    return index
