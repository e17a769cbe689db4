"""Benchmark: the README's first command, ``make run``, in a fresh clone: cold, then warm.

    .venv/bin/python bench/bench_make.py [--keep] [--spec paper]

Clones this repository's HEAD into a temporary directory, then times, as a user runs them:

* the install (``make .venv/.installed-stamp``: a new venv, ``pip install -e '.[dev]'`` with this
  machine's pip cache as it is, Prefect's database migration);
* the build (``make run`` once the venv exists: ``rplan build --spec paper`` into the clone's empty
  ``data/``);
* a warm re-run (``make run`` again: every artefact exists and verifies, so it exits from the
  up-to-date check without a flow run, ``pipeline/uptodate.py``).

"cold make run" is install + build. Writes section ``make`` of bench/results.json and .md.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import machine, run_command  # noqa: E402
from _results import record  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def _step(name: str, cmd: list[str]) -> dict:
    r = run_command(cmd)
    print(f"  {name:<10} {r['seconds']:8.1f} s  rc {r['rc']}  peak {r['peak_rss_gib']:.2f} GiB", flush=True)
    if r["rc"]:
        sys.stderr.write(r["stderr_tail"])
        raise SystemExit(f"bench_make: {name} failed (exit {r['rc']})")
    return r


def _up_to_date(warm: dict, logs_before: int, clone: Path) -> bool:
    """Did the warm run exit from the up-to-date check (its line, and no flow run's log)?"""
    return "up to date" in warm["stderr_tail"] and len(list((clone / "data" / "logs").glob("*.log"))) == logs_before


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spec", default="paper")
    ap.add_argument("--keep", action="store_true", help="keep the clone (it holds a ~1 GB venv)")
    a = ap.parse_args(argv)
    mach = machine()
    tmp = Path(tempfile.mkdtemp(prefix="rplan-make-"))
    clone = tmp / "rplan"
    try:
        subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True)
        make = ["make", "-C", str(clone), f"SPEC={a.spec}"]
        install = _step("install", [*make, ".venv/.installed-stamp"])
        build = _step("build", [*make, "run"])
        logs_before = len(list((clone / "data" / "logs").glob("*.log")))
        warm = _step("warm", [*make, "run"])
        reused = _up_to_date(warm, logs_before, clone)
        text = build["stdout"]
        out = json.JSONDecoder().raw_decode(text, text.index("{"))[0] if "{" in text else {}  # make echoes first
    finally:
        if not a.keep:
            shutil.rmtree(tmp, ignore_errors=True)
    cold = install["seconds"] + build["seconds"]
    rows = [
        ("cold make run (fresh clone)", f"{cold:.1f} s", f"install {install['seconds']:.1f} s + build "
         f"{build['seconds']:.1f} s; target < 180 s"),
        ("build alone (make run, venv present)", f"{build['seconds']:.1f} s",
         f"peak {build['peak_rss_gib']:.2f} GiB (process tree)"),
        ("warm re-run (make run again)", f"{warm['seconds']:.1f} s",
         f"{'up to date: every artefact verified, no flow run' if reused else 'NOT up to date'}; target < 15 s"),
    ]
    for r in rows:
        print(f"  {r[0]:<40} {r[1]:>10}  {r[2]}")
    record("make", mach, rows, {"install_s": install["seconds"], "build_s": build["seconds"],
                                "warm_s": warm["seconds"], "cold_s": cold, "reused": reused,
                                "build_peak_gib": build["peak_rss_gib"], "artefacts": sorted(out)})
    return 0 if reused else 1


if __name__ == "__main__":
    sys.exit(main())
