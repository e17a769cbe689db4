"""bench/results.json and bench/results.md: every benchmark script adds its section (one run's medians)."""

from __future__ import annotations

import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
JSON = HERE / "results.json"
MD = HERE / "results.md"


def record(section: str, machine: dict, rows: list[tuple[str, str, str]], data: dict) -> None:
    """Store ``section`` (replacing an older one) and rewrite the Markdown from every section."""
    allr = json.loads(JSON.read_text()) if JSON.is_file() else {}
    allr[section] = {"machine": machine, "rows": [list(r) for r in rows], "data": data}
    JSON.write_text(json.dumps(allr, indent=2, sort_keys=True, default=float) + "\n")
    write_markdown(allr)


def _cell(x: str) -> str:
    return str(x).replace("|", "\\|")


def write_markdown(allr: dict) -> None:
    """bench/results.md from the sections of bench/results.json."""
    out = ["# Benchmark results", "", "Written by `make bench` (bench/*.py); medians of the runs stated.", ""]
    for name, sec in sorted(allr.items()):
        m = sec["machine"]
        out += [f"## {name}", "", f"{m.get('nproc')} cores, {m.get('cpu')}, {m.get('mem_gib')} GiB; "
                f"load average at start {m.get('loadavg')}; {m.get('time')}", "",
                "| measure | value | note |", "|---|---|---|"]
        out += [f"| {_cell(a)} | {_cell(b)} | {_cell(c)} |" for a, b, c in sec["rows"]]
        out.append("")
    MD.write_text("\n".join(out))


if __name__ == "__main__":  # rewrite the Markdown from the JSON
    write_markdown(json.loads(JSON.read_text()))
