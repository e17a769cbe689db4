"""Cells and tables as the page shows them: numbers formatted once, for every section."""

from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np
import pandas as pd


def fmt_cell(v: Any) -> str:
    """A cell: ints with separators, floats to 3 significant digits, missing values as a dash."""
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            return "–"
        return f"{v:,.3g}" if abs(v) < 1000 else f"{v:,.0f}"
    if isinstance(v, (int, np.integer)):
        return f"{int(v):,}"
    return "–" if v is None or v is pd.NA else str(v)


def pct(x: float | None) -> str:
    """A fraction as a percentage with one decimal (a dash when missing)."""
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}%"


def tbl(df: pd.DataFrame, left: Iterable[str] = ()) -> dict:
    """A table for the ``table`` macro: column names, left-aligned columns, formatted cells."""
    return {"columns": [str(c) for c in df.columns], "left": {str(c) for c in left},
            "rows": [[fmt_cell(v) for v in r] for r in df.itertuples(index=False)]}
