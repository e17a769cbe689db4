"""The formats a plan is exported to (``rplan plan export --format``; ``exports/<plan_id>/<format>/``).

Stdlib only, like every name the command line's parser shows: ``rplan --help`` loads no storage code.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ExportFormat:
    """One export format: its name, its writer (``module:function``, called as ``function(plan, out_dir)``
    and returning the main file written; imported only when a plan is exported) and what its documents
    are (the dashboard's title)."""

    name: str
    writer: str
    title: str


#: The export formats, one row each: a new format is a row here and its writer in :mod:`rplan.export`
#: (:func:`rplan.export.write` calls it).
FORMATS: tuple[ExportFormat, ...] = (
    ExportFormat("btcpp", "rplan.export.btcpp:write_btcpp", "BehaviorTree.CPP v4 XML"),
    ExportFormat("pytrees", "rplan.export.pytrees:write_pytrees", "py_trees module"),
)
EXPORT_FORMATS: tuple[str, ...] = tuple(f.name for f in FORMATS)


def export_format(name: str) -> ExportFormat:
    """The format called ``name``."""
    for f in FORMATS:
        if f.name == name:
            return f
    raise ValueError(f"unknown export format {name!r} (formats: {', '.join(EXPORT_FORMATS)})")
