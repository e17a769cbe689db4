"""Check a build's artefacts against a golden record (``tests/golden/<preset>.json``).

    python bench/check_golden.py paper [--data-dir DIR] [--record NOTE]

builds ``--spec <preset> --set validation.enabled=false`` into DIR (a temporary directory by
default; an existing build there is reused) and prints every dataset file whose SHA-256 differs
and every plan id that is missing; exit 1 on any difference. ``--record NOTE`` instead writes the
build's record as the golden one (every dataset Parquet file's SHA-256 and every plan id, with NOTE
appended to the record's note): for a change that alters the bytes on purpose, said in its commit.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def compare(golden: dict, data: Path) -> list[str]:
    """Differences between a golden record and the artefacts under ``data`` (one line each)."""
    problems = []
    for rel, want in sorted(golden["files"].items()):
        p = data / rel
        got = hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else None
        if got != want:
            problems.append(f"{rel}: {'missing' if got is None else 'sha256 ' + got[:16] + ' != ' + want[:16]}")
    plans = data / "plans"
    have = {d.name for d in plans.iterdir()} if plans.is_dir() else set()
    problems += [f"plans/{pid}: missing" for pid in golden.get("plan_ids", []) if pid not in have]
    return problems


def record(data: Path, preset: str, note: str, old: dict) -> dict:
    """The golden record of the build under ``data``: its datasets' Parquet files and its plan ids."""
    files = {p.relative_to(data).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
             for p in sorted((data / "transitions").glob("*/**/*.parquet"))}
    plans = data / "plans"
    ids = sorted(d.name for d in plans.iterdir() if d.is_dir() and (d / "manifest.json").is_file()) if plans.is_dir() else []
    return {"files": files, "note": f"{old.get('note', '')} {note}".strip(), "plan_ids": ids, "preset": preset}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("preset")
    ap.add_argument("--data-dir", default=None)
    ap.add_argument("--record", metavar="NOTE", default=None, help="write this build's record as the golden one")
    a = ap.parse_args(argv)
    where = REPO / "tests" / "golden" / f"{a.preset}.json"
    golden = json.loads(where.read_text())
    data = Path(a.data_dir or tempfile.mkdtemp(prefix=f"golden-{a.preset}-"))
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", "build", "--spec", a.preset, "--set",
                        "validation.enabled=false", "--data-dir", str(data)], cwd=REPO)
    if r.returncode:
        return r.returncode
    if a.record is not None:
        new = record(data, a.preset, a.record, golden)
        where.write_text(json.dumps(new, indent=1, sort_keys=True) + "\n")
        print(f"{a.preset}: recorded {len(new['files'])} files, {len(new['plan_ids'])} plans in {where}")
        return 0
    problems = compare(golden, data)
    for p in problems:
        print(p)
    print(f"{a.preset}: {len(golden['files'])} files, {len(golden.get('plan_ids', []))} plans, "
          f"{len(problems)} differences ({data})")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
