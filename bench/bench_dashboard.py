"""Benchmark: the dashboard page of a paper build, cold and warm, and where its time goes.

Run: .venv/bin/python bench/bench_dashboard.py [--data-dir data] [--repeat 3] [--baseline SRC]

On a copy of DATA_DIR (read only; default ``data/``, the paper build ``make run`` leaves; its
``dashboard/`` and logs are not copied):

* cold: ``rplan dashboard --data-dir COPY`` with no page and no kept chart (``<COPY>/dashboard`` deleted
  before each run), whole process, median of ``--repeat`` (target <= 3 s);
* warm: ``rplan dashboard --force --data-dir COPY`` right after, every chart kept by its content digest
  (:func:`dashboards.chart_base.reused`), median of ``--repeat``;
* one cold page in a child process, phase by phase: importing the dashboard (matplotlib, pandas, jinja2),
  verifying every artefact, reading the preset's tables (the Parquet reads), each section's context (its
  charts drawn), the whole page rendered again with every chart kept, then each chart's drawing seconds
  (:data:`dashboards.chart_base.DRAWN`).

``--baseline SRC`` (a source tree of the code before, e.g. ``git archive REV | tar -x -C SRC``) adds the cold
page of that code on the same copy, in turn with this code's, ``--repeat`` pairs (this venv, ``SRC`` first on
``PYTHONPATH``): the ratios of wall and CPU seconds pair by pair, which a loaded machine distorts less than
either figure alone.

Wall and CPU seconds (the process's user + system) with the load average at start and end: on a shared
machine only the CPU seconds and a quiet run's wall mean much. Section ``dashboard`` of
bench/results.json and bench/results.md.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _measure import machine  # noqa: E402
from _results import record  # noqa: E402

REPO = HERE.parent
RPLAN = str(REPO / ".venv" / "bin" / "rplan")
PRESET = "paper"


def timed(cmd: list[str], src: Path = REPO) -> dict:
    """One process to completion in source tree ``src``: wall and CPU seconds (its own and its children's)."""
    env = {**os.environ, "PYTHONPATH": str(src)} if src != REPO else None
    before = os.times()
    t = time.perf_counter()
    p = subprocess.run(cmd, cwd=src, capture_output=True, text=True, timeout=1800, env=env)
    wall = time.perf_counter() - t
    after = os.times()
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {p.returncode}: {p.stderr[-800:]}")
    cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    return {"wall": wall, "cpu": cpu, "stdout": p.stdout}


def phases(root: Path) -> dict:
    """One cold page in this process (the ``--phases`` child): seconds per phase and per drawn chart."""
    out: list[tuple[str, float, float]] = []
    t, c = time.perf_counter(), time.process_time()

    def lap(what: str) -> None:
        nonlocal t, c
        t1, c1 = time.perf_counter(), time.process_time()
        out.append((what, t1 - t, c1 - c))
        t, c = t1, c1

    from dashboards import chart_base, data, html, pages  # deferred: the import is the first phase measured
    from dashboards.first_screen import first_screen_context  # deferred: as above
    lap("import dashboards (matplotlib, pandas, jinja2)")
    shutil.rmtree(root / "dashboard", ignore_errors=True)
    view = data.data_dir_view(root)
    lap("verify every artefact")
    pv = data.preset_view(view, PRESET, heavy=True)
    lap("read the preset's tables (Parquet)")
    page_dir = root / "dashboard"
    with chart_base.reuse_in(page_dir / pages.CHARTS / PRESET):
        for name, call in (("first screen", lambda: first_screen_context(pv, root)),
                           ("plan section", lambda: html.plan_context(pv, root, page_dir)),
                           ("transitions section", lambda: html.transitions_context(pv)),
                           ("validation section", lambda: html.validation_context(pv)),
                           ("episodes section", lambda: html.episodes_context(pv))):
            call()
            lap(f"{name} (its charts drawn)")
        html.render_preset(pv, root, page_dir)  # every chart now kept: the contexts again and the template
    lap("whole page rendered again (every chart kept)")
    return {"phases": out, "charts": dict(sorted(chart_base.DRAWN, key=lambda kv: -kv[1]))}


def runs(src: Path, repeat: int, baseline: Path | None) -> dict:
    cold, warm, before, after = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp) / "data"
        shutil.copytree(src, d, ignore=shutil.ignore_patterns("dashboard", "logs"))
        for _ in range(repeat):
            shutil.rmtree(d / "dashboard", ignore_errors=True)
            cold.append(timed([RPLAN, "dashboard", "--data-dir", str(d)]))
            warm.append(timed([RPLAN, "dashboard", "--force", "--data-dir", str(d)]))
        for _ in range(repeat if baseline else 0):  # the code before and this code, cold, in turn
            for code, out in ((baseline, before), (REPO, after)):
                shutil.rmtree(d / "dashboard", ignore_errors=True)
                out.append(timed([sys.executable, "-m", "pipeline.cli", "dashboard", "--data-dir", str(d)], code))
        child = timed([sys.executable, __file__, "--phases", str(d)])
    return {"cold": cold, "warm": warm, "before": before, "after": after,
            **json.loads(child["stdout"].splitlines()[-1])}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data-dir", type=Path, default=REPO / "data", help="a paper build (read only; default data/)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", type=Path, help="a source tree of the code before: its cold page in turn with this one")
    ap.add_argument("--phases", type=Path, help=argparse.SUPPRESS)  # the child: one page, phase by phase
    a = ap.parse_args()
    if a.phases:
        print(json.dumps(phases(a.phases)))
        return 0
    if not (a.data_dir / "plans").is_dir():
        print(f"bench_dashboard: {a.data_dir} has no plans/: build the paper preset first (make run)", file=sys.stderr)
        return 2
    m = machine()
    r = runs(a.data_dir, a.repeat, a.baseline)
    load_end = [round(x, 2) for x in os.getloadavg()]

    def med(key: str, what: str) -> str:
        return f"{statistics.median(x[what] for x in r[key]):.2f} s"

    def each(key: str) -> str:
        return ", ".join(f"{x['wall']:.2f}" for x in r[key])

    rows = [("rplan dashboard, cold (no page, no kept chart)", med("cold", "wall"),
             f"wall, median of {a.repeat}: {each('cold')}; CPU {med('cold', 'cpu')}; target <= 3 s"),
            ("rplan dashboard --force, warm (every chart kept)", med("warm", "wall"),
             f"wall, median of {a.repeat}: {each('warm')}; CPU {med('warm', 'cpu')}")]
    for what in ("wall", "cpu") if a.baseline else ():
        ratios = [y[what] / x[what] for x, y in zip(r["before"], r["after"])]
        rows.append((f"cold page, this code over the code before ({what})", f"{statistics.median(ratios):.2f}x",
                     f"median of {a.repeat} pairs in turn: " + ", ".join(f"{q:.2f}" for q in ratios) + "; before "
                     + ", ".join(f"{x[what]:.2f}" for x in r["before"]) + " s, now "
                     + ", ".join(f"{y[what]:.2f}" for y in r["after"]) + " s"))
    rows += [(f"cold page, phase: {name}", f"{w:.2f} s", f"CPU {cpu:.2f} s (one run)") for name, w, cpu in r["phases"]]
    rows += [(f"cold page, chart drawn: {name}", f"{s:.3f} s", "wall (one run)") for name, s in r["charts"].items()]
    rows.append(("load average", f"{m['loadavg']} at start, {load_end} at end", f"{m['nproc']} cores"))
    rows.append(("compiled modules kept (.pyc)", "no" if os.environ.get("PYTHONDONTWRITEBYTECODE") else "yes",
                 "make unexports PYTHONDONTWRITEBYTECODE; under it every import compiles from source"))
    record("dashboard", m, rows, {"cold": [x["wall"] for x in r["cold"]], "warm": [x["wall"] for x in r["warm"]],
                                  "cold_cpu": [x["cpu"] for x in r["cold"]], "warm_cpu": [x["cpu"] for x in r["warm"]],
                                  "phases": r["phases"], "charts": r["charts"], "source": str(a.data_dir),
                                  "load_end": load_end, "baseline": str(a.baseline) if a.baseline else None,
                                  "before": [{k: x[k] for k in ("wall", "cpu")} for x in r["before"]],
                                  "after": [{k: x[k] for k in ("wall", "cpu")} for x in r["after"]]})
    for row in rows:
        print(" | ".join(row))
    return 0


if __name__ == "__main__":
    sys.exit(main())
