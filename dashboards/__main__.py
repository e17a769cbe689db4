"""``python -m dashboards [--data-dir D] [--out O] [--preset P ...]``: build the dashboard."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .pages import build


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dashboards", description="Write the static rplan dashboard.")
    ap.add_argument("--data-dir", default=os.environ.get("RPLAN_DATA_DIR"), help="artefact root (default: ./data)")
    ap.add_argument("--out", default=None, help="output directory (default: <data-dir>/dashboard)")
    ap.add_argument("--preset", action="append", default=None, help="preset page(s) to build (default: all)")
    ap.add_argument("--force", action="store_true", help="rebuild even when no artefact changed since the last build")
    a = ap.parse_args(argv)
    root = Path(a.data_dir) if a.data_dir else Path(__file__).resolve().parent.parent / "data"
    index = build(root, Path(a.out) if a.out else None, a.preset, force=a.force)
    print(index)
    return 0


if __name__ == "__main__":
    sys.exit(main())
