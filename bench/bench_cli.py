"""Benchmark: the command line as a user feels it, whole processes, beside the bare solve in the same run.

Run: .venv/bin/python bench/bench_cli.py [--pairs 3] [--repeat 5] [--dataset-only [--baseline SRC]]

``--dataset-only`` runs only the two ratios below on the local engine, pair by pair (section ``cli-dataset``);
with ``--baseline SRC`` (a source tree of the code before, ``git archive REV | tar -x -C SRC``) the code
before's dataset command runs in the same rounds, and its stage and CPU stand beside this code's.
The dashboard page has its own script, ``bench/bench_dashboard.py`` (section ``dashboard``).

* ``rplan --help``, ``rplan plan export --help``: median of ``--repeat`` runs (target < 0.3 s);
* read-only commands on the paper dataset this script builds (``plan show`` on the plan ``make run``
  left in data/ when there is one): ``transitions summary ID``, ``verify ID``, ``plan list`` (target < 1 s);
* the dataset command, ``rplan build --spec paper --set plan.enabled=false --set validation.enabled=false``,
  in a fresh data dir, on the local engine (the default with no server) and with ``--engine prefect``
  (a temporary Prefect server), alternating ``--pairs`` times with the bare solve (``bench/bare_solve.py``: the
  exact cost of every configuration with scipy's Dijkstra, one process); medians of wall time, CPU
  time (the process tree's user + system) and peak memory, their ratios pair by pair and their medians
  (target: wall <= 2.0x the bare solve), and the dataset stage inside the command (its "written (X s)"
  line; target <= 0.75x); a dataset-only build draws no dashboard page;
* the same command with ``PREFECT_API_URL`` naming a server already running (no temporary server);
* the same command again in the last data dir: every artefact exists and verifies, so it runs no flow
  (target < 2 s); ``--run-flow`` beside it (the flow runs and reuses every stage);
* a profile of one dataset command per engine: seconds from its start to each phase its log marks.

Nothing here changes an artefact. Section ``cli`` of bench/results.json and bench/results.md.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _measure import PeakMemory, machine  # noqa: E402
from _results import record  # noqa: E402

from pipeline.temp_server import TemporaryServer  # noqa: E402

REPO = HERE.parent
PYTHON = str(REPO / ".venv" / "bin" / "python")
RPLAN = [str(REPO / ".venv" / "bin" / "rplan")]  # the console script a user types
DATASET = ["build", "--spec", "paper", "--set", "plan.enabled=false", "--set", "validation.enabled=false"]


def timed(cmd: list[str], env: dict | None = None, cwd: Path = REPO) -> dict:
    """One process to completion: wall s, CPU s of its tree (reaped children included), peak tree RSS."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    p = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env={**os.environ, **(env or {})})
    with PeakMemory(p.pid) as mem:
        out, err = p.communicate(timeout=3600)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)}: exit {p.returncode}: {err[-800:]}")
    return {"wall": wall, "cpu": cpu, "peak_mib": mem.peak / 2**20, "stdout": out, "stderr": err}


def median(rows: list[dict], key: str) -> float:
    return statistics.median(r[key] for r in rows)


#: The log lines that mark the phases of one dataset command (the profiles in docs/benchmarks.md), per engine.
MARKS = {
    "local": (("imports and spec done; stages start", "engine: data dir"),
              ("search starts", "search + extract: 35 goals on"),
              ("search + extraction + Parquet done", "search + extract: 35/35 goals in"),
              ("dataset published", "transitions ")),
    "prefect": (("imports and spec done; waiting for the server", "Starting temporary server on"),
                ("temporary server answers", "temporary server ready:"),
                ("flow run created and started", "Beginning flow run"),
                ("search starts", "search + extract: 35 goals on"),
                ("search + extraction + Parquet done", "search + extract: 35/35 goals in"),
                ("dataset published", "transitions "),
                ("flow finished", "Flow run '")),
}
ENGINE_FLAGS = {"local": [], "prefect": ["--engine", "prefect"]}  # local: the default 'auto' with no server


def phases(data_dir: Path, t0_wall: float, t1_wall: float, engine: str) -> list[tuple[str, float]]:
    """Seconds from the command's start to each mark in its log (wall-clock stamps), then to its exit."""
    lines = "\n".join(f.read_text() for f in sorted((data_dir / "logs").glob("*.log"))).splitlines()
    day = time.strftime("%Y-%m-%d", time.localtime(t0_wall))
    out = []
    for label, needle in MARKS[engine]:
        hits = [ln for ln in lines if needle in ln and (needle != "Flow run '" or "Finished in state" in ln)
                and (not needle.endswith(" ") or ": written (" in ln)]
        if hits:
            stamp = time.mktime(time.strptime(f"{day} {hits[-1][:8]}", "%Y-%m-%d %H:%M:%S")) + float(hits[-1][8:12])
            out.append((label, stamp - t0_wall))
    out.append(("process exits" + (" (server stopped)" if engine == "prefect" else ""), t1_wall - t0_wall))
    return out


def stage_seconds(data_dir: Path) -> float:
    """The dataset stage's own time, from the build's log: 'transitions <id>: written (X s)'."""
    text = "\n".join(f.read_text() for f in sorted((data_dir / "logs").glob("*.log")))
    m = re.findall(r"transitions \w+: written \(([\d.]+) s\)", text)
    return float(m[-1]) if m else float("nan")


def dataset_runs(pairs: int, engines: tuple[str, ...] = tuple(ENGINE_FLAGS)
                 ) -> tuple[list[dict], dict[str, list[dict]], Path, tempfile.TemporaryDirectory]:
    """``pairs`` rounds of the bare solve, then the dataset command on each of ``engines``, alternating."""
    bare: list[dict] = []
    cmd: dict[str, list[dict]] = {e: [] for e in engines}
    keep = tempfile.TemporaryDirectory()
    for i in range(pairs):
        bare.append(timed([PYTHON, str(HERE / "bare_solve.py")]))
        for engine in engines:
            flags = ENGINE_FLAGS[engine]
            d = Path(keep.name) / f"data-{engine}-{i}"
            t0 = time.time()
            r = timed([*RPLAN, *DATASET, *flags, "--data-dir", str(d)])
            r["stage"], r["phases"] = stage_seconds(d), phases(d, t0, time.time(), engine)
            cmd[engine].append(r)
    return bare, cmd, d, keep


def with_running_server(pairs: int) -> list[dict]:
    """The dataset command with ``PREFECT_API_URL`` naming a server that is already up (``make server``'s
    case): the same command without the temporary server's start-up. The server's CPU is not counted."""
    server = TemporaryServer().start()
    try:
        server.wait_ready(300)
        with tempfile.TemporaryDirectory() as d:
            return [timed([*RPLAN, *DATASET, "--data-dir", str(Path(d) / f"data{i}")],
                          env={"PREFECT_API_URL": server.api_url}) for i in range(pairs)]
    finally:
        server.stop()


def repeat(argv: list[str], n: int) -> float:
    return statistics.median(timed([*RPLAN, *argv])["wall"] for _ in range(n))


def pair_ratios(bare: list[dict], cmd: list[dict]) -> list[tuple[str, str, str]]:
    """The two ratios of each pair (command and stage over the bare solve of the same round), and their medians."""
    wall = [c["wall"] / b["wall"] for b, c in zip(bare, cmd)]
    stage = [c["stage"] / b["wall"] for b, c in zip(bare, cmd)]
    each = ", ".join(f"{w:.2f}x / {s:.2f}x" for w, s in zip(wall, stage))
    return [("dataset command / bare solve, pair by pair", each, "wall / wall; stage / bare wall, each pair in turn"),
            ("dataset command / bare solve (median of pairs)", f"{statistics.median(wall):.2f}x wall",
             "target <= 2.0x"),
            ("dataset stage / bare solve (median of pairs)", f"{statistics.median(stage):.2f}x", "target <= 0.75x")]


def baseline_runs(baseline: Path, pairs: int) -> tuple[list[dict], list[dict], list[dict]]:
    """``pairs`` rounds of the bare solve, the dataset command of the code in ``baseline`` (a source tree,
    ``python -m pipeline.cli`` from it) and this code's, in turn: (bare, this code, baseline)."""
    bare, cmd, base = [], [], []
    with tempfile.TemporaryDirectory() as keep:
        for i in range(pairs):
            bare.append(timed([PYTHON, str(HERE / "bare_solve.py")]))
            for out, argv, cwd in ((base, [PYTHON, "-m", "pipeline.cli"], baseline), (cmd, RPLAN, REPO)):
                d = Path(keep) / f"data-{len(out)}-{cwd.name}"
                r = timed([*argv, *DATASET, "--data-dir", str(d)], cwd=cwd)
                r["stage"] = stage_seconds(d)
                out.append(r)
    return bare, cmd, base


def against_baseline(baseline: Path, bare: list[dict], cmd: list[dict], base: list[dict]) -> list[tuple[str, str, str]]:
    """The rows of the code before (``--baseline``) beside this code's, in the same rounds."""
    ratio = [c["stage"] / b["stage"] for c, b in zip(cmd, base)]
    cpu = [c["cpu"] / b["cpu"] for c, b in zip(cmd, base)]
    return [("baseline: dataset stage inside the command", f"{statistics.median(r['stage'] for r in base):.2f} s",
             f"the code in {baseline.name} (python -m pipeline.cli), in turn with this code's; median of {len(base)}"),
            ("baseline: dataset stage / bare solve (median of pairs)",
             f"{statistics.median(b['stage'] / w['wall'] for b, w in zip(base, bare)):.2f}x", "the same rounds"),
            ("dataset stage, this code / baseline (median of pairs)", f"{statistics.median(ratio):.2f}x",
             "pair by pair " + ", ".join(f"{x:.2f}x" for x in ratio)),
            ("dataset command CPU, this code / baseline (median of pairs)", f"{statistics.median(cpu):.2f}x",
             "the process tree's user + system")]


def dataset_only(pairs: int, baseline: Path | None = None) -> None:
    """Only the dataset command on the local engine beside the bare solve: section ``cli-dataset``; with
    ``baseline``, the code before's command in the same rounds too."""
    if baseline is None:
        bare, runs, _last, keep = dataset_runs(pairs, ("local",))
        keep.cleanup()
        cmd, base = runs["local"], []
    else:
        bare, cmd, base = baseline_runs(baseline, pairs)
    rows = [("bare solve (bench/bare_solve.py)", f"{median(bare, 'wall'):.2f} s wall", f"median of {pairs}"),
            ("dataset command, fresh data dir", f"{median(cmd, 'wall'):.2f} s wall",
             f"{' '.join(DATASET)} (local engine); median of {pairs}"),
            ("dataset stage inside the command", f"{statistics.median(r['stage'] for r in cmd):.2f} s", "its log line"),
            *pair_ratios(bare, cmd)]
    if baseline is not None:
        rows += against_baseline(baseline, bare, cmd, base)
    record("cli-dataset", machine(), rows, {"bare": [r["wall"] for r in bare],
                                           "command": [{k: r[k] for k in ("wall", "cpu", "stage")} for r in cmd],
                                           "baseline": [{k: r[k] for k in ("wall", "cpu", "stage")} for r in base]})
    for r in rows:
        print(" | ".join(r))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--dataset-only", action="store_true", help="only the dataset command beside the bare solve")
    ap.add_argument("--baseline", type=Path, default=None,
                    help="with --dataset-only: a source tree of the code before (git archive REV | tar -x -C SRC), its "
                         "dataset command in the same rounds")
    a = ap.parse_args()
    if a.dataset_only:
        return dataset_only(a.pairs, a.baseline)
    m = machine()
    bare, runs, last, keep = dataset_runs(a.pairs)
    cmd, pre = runs["local"], runs["prefect"]
    with keep:
        ds = json.loads(cmd[-1]["stdout"])["transitions"].rsplit("/", 1)[1]
        noop = [timed([*RPLAN, *DATASET, "--data-dir", str(last)]) for _ in range(a.pairs)]
        assert all("up to date" in r["stderr"] for r in noop), noop[-1]["stderr"][-500:]
        forced = {e: timed([*RPLAN, *DATASET, *f, "--data-dir", str(last), "--run-flow"]) for e, f in ENGINE_FLAGS.items()}
        ro = {name: repeat([*argv, "--data-dir", str(last)], a.repeat) for name, argv in (
            ("transitions summary ID", ["transitions", "summary", ds]), ("verify ID (the dataset)", ["verify", ds]),
            ("plan list", ["plan", "list"]))}
    paper = REPO / "data"
    if any((paper / "plans" / "sets").glob("*.json")):
        ro["plan show latest (paper)"] = repeat(["plan", "show", "latest", "--data-dir", str(paper)], a.repeat)
    helps = {h: repeat(h.split()[1:], a.repeat) for h in ("rplan --help", "rplan plan export --help")}
    served = with_running_server(a.pairs)
    bw, cw, pw = median(bare, "wall"), median(cmd, "wall"), median(pre, "wall")
    bc, cc = median(bare, "cpu"), median(cmd, "cpu")
    stage = statistics.median(r["stage"] for r in cmd)
    rows = [(h, f"{t:.2f} s", f"median of {a.repeat}; target < 0.3 s") for h, t in helps.items()]
    rows += [(f"rplan {k}", f"{t:.2f} s", f"median of {a.repeat}; target < 1 s") for k, t in ro.items()]
    rows += [
        ("bare solve (bench/bare_solve.py)", f"{bw:.2f} s wall, {bc:.2f} s CPU",
         f"exact cost of all 323,680 configurations, scipy Dijkstra, 1 process; peak {median(bare, 'peak_mib'):.0f} MiB"),
        ("dataset command, fresh data dir", f"{cw:.2f} s wall, {cc:.2f} s CPU",
         f"{' '.join(DATASET)} (local engine, no server); peak {median(cmd, 'peak_mib'):.0f} MiB; "
         f"median of {a.pairs}, alternating with the bare solve"),
        ("dataset command / bare solve", f"{cw / bw:.2f}x wall, {cc / bc:.2f}x CPU", "target <= 2.0x wall"),
        ("same, --engine prefect (temporary server)", f"{pw:.2f} s wall = {pw / bw:.2f}x, {median(pre, 'cpu'):.2f} s CPU",
         f"the flows on a temporary Prefect server; peak {median(pre, 'peak_mib'):.0f} MiB; median of {a.pairs}"),
        ("same, a Prefect server already running", f"{median(served, 'wall'):.2f} s wall = {median(served, 'wall') / bw:.2f}x",
         f"PREFECT_API_URL set (as with 'make server'): the flows, no temporary server to start; median of {a.pairs}"),
        ("dataset stage inside the command", f"{stage:.2f} s = {stage / bw:.2f}x the bare solve",
         "search + extraction + Parquet + audit + publish on 2 threads (local engine); target <= 0.75x"),
        *pair_ratios(bare, cmd),
        ("rebuild, every artefact sound (no flow)", f"{median(noop, 'wall'):.2f} s",
         f"median of {a.pairs}; target < 2 s"),
        ("same with --run-flow (every stage reused)", f"{forced['local']['wall']:.2f} s local, "
         f"{forced['prefect']['wall']:.2f} s prefect", "the stages run and reuse; nothing is computed"),
    ]
    profs = {e: r[len(r) // 2]["phases"] for e, r in runs.items()}  # of one run each (the middle one)
    rows += [(f"profile ({e}): {label}", f"{t:.1f} s", "from the dataset command's start (one run's log)")
             for e, prof in profs.items() for label, t in prof]
    data = {"helps": helps, "profiles": profs, "read_only": ro,
            "bare": [{k: r[k] for k in ("wall", "cpu", "peak_mib")} for r in bare],
            "command": {e: [{k: r[k] for k in ("wall", "cpu", "peak_mib", "stage")} for r in rs] for e, rs in runs.items()},
            "noop": [r["wall"] for r in noop], "run_flow": {e: r["wall"] for e, r in forced.items()},
            "with_server": [r["wall"] for r in served]}
    record("cli", m, rows, data)
    for r in rows:
        print(" | ".join(r))


if __name__ == "__main__":
    main()
