"""Export a plan to behaviour-tree engines (BehaviorTree.CPP v4, py_trees) and run it there."""

from __future__ import annotations

import importlib
from pathlib import Path

from rplan.store.formats import export_format


def write(fmt: str, plan, out_dir: str | Path) -> Path:
    """Export ``plan`` into ``out_dir`` in the format called ``fmt`` (its row of
    :data:`rplan.store.formats.FORMATS` names the writer, imported here); returns the main file written."""
    module, function = export_format(fmt).writer.split(":")
    return getattr(importlib.import_module(module), function)(plan, out_dir)
