"""Goal partitions of a transitions dataset, read column by column for streamed back-tracking."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from rplan.plan.backtrack_levels import behaviour_codes


@dataclass(frozen=True)
class Partition:
    """One goal's transitions file and its rows in the kept arrays."""

    path: Path
    goal: tuple[int, int]
    start: int
    stop: int
    perm: np.ndarray | None  # file rows in (config_id, segment) order, when the file is not in it


def partition_files(dataset_dir: str | Path) -> list[tuple[Path, tuple[int, int]]]:
    """The transitions files of a dataset with their goals, in (goal_i, goal_j) order."""
    base = Path(dataset_dir) / "transitions"
    files = []
    for f in base.glob("goal_i=*/goal_j=*/part-0.parquet"):
        files.append((f, (int(f.parent.parent.name.split("=")[1]), int(f.parent.name.split("=")[1]))))
    if not files:
        raise ValueError(f"{base}: table 'transitions' not found in dataset")
    return sorted(files, key=lambda x: x[1])


def positions(config_id: np.ndarray, segment: np.ndarray) -> np.ndarray:
    """One int64 per row ordering rows as ``read_table`` does (config_id, then segment)."""
    cid, seg = np.asarray(config_id, np.int64), np.asarray(segment, np.int64)
    if len(cid) and (cid.min() < 0 or cid.max() >= 2**31 or seg.min() < 0 or seg.max() >= 2**16):
        raise ValueError("config_id or segment out of range for row positions")
    return (cid << np.int64(16)) | seg


def read_partition(part: Partition, columns) -> dict[str, np.ndarray]:
    """Columns of one partition as numpy arrays, rows in (config_id, segment) order."""
    try:
        t = pq.read_table(part.path, columns=list(columns))
    except (OSError, ValueError) as e:
        raise ValueError(f"{part.path}: unreadable Parquet ({str(e).splitlines()[0]})") from None
    out = {}
    for c in columns:
        col = t.column(c)
        v = behaviour_codes(col.to_pandas()) if c == "behaviour" else col.to_numpy()
        out[c] = v if part.perm is None else v[part.perm]
    return out


def state_matrix(cols: dict[str, np.ndarray], names) -> np.ndarray:
    """``(n, len(names))`` float array of the named columns."""
    n = len(cols[names[0]])
    out = np.empty((n, len(names)), float)
    for i, c in enumerate(names):
        out[:, i] = cols[c]
    return out
