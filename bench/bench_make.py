"""Benchmark: the README's first command, ``make run``, in a fresh clone: cold, then warm.

    .venv/bin/python bench/bench_make.py [--keep] [--spec paper]

Clones this repository's HEAD into a temporary directory, then times, as a user runs them:

* the install, in two parts: uv (``make .tools/bin/uv``: a small venv and ``pip install uv``, what a
  user without uv waits for; ``--uv-on-path`` uses the one on PATH instead and skips it), then the
  venv (``make .venv/.installed-stamp``: ``uv sync --locked`` from uv.lock with this machine's uv
  cache as it is, or an empty one with ``--empty-cache``, and numba's compile of the kernels);
* the build (``make run`` once the venv exists: ``rplan build --spec paper`` into the clone's empty
  ``data/``);
* a warm re-run (``make run`` again: every artefact exists and verifies, so it exits from the
  up-to-date check without a flow run, ``pipeline/uptodate.py``).

"cold make run" is install + build. Writes section ``make`` of bench/results.json and .md.
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _measure import machine, run_command  # noqa: E402
from _results import record  # noqa: E402

REPO = Path(__file__).resolve().parent.parent


def _children_cpu() -> float:
    u = resource.getrusage(resource.RUSAGE_CHILDREN)
    return u.ru_utime + u.ru_stime


def _step(name: str, cmd: list[str], env: dict | None = None) -> dict:
    """Run one make step; its wall time and the CPU seconds of its process tree (what a loaded machine
    does not inflate)."""
    cpu = _children_cpu()
    r = run_command(cmd, env)
    r["cpu_s"] = round(_children_cpu() - cpu, 1)
    print(f"  {name:<10} {r['seconds']:8.1f} s  cpu {r['cpu_s']:7.1f} s  rc {r['rc']}  peak {r['peak_rss_gib']:.2f} GiB",
          flush=True)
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
    ap.add_argument("--uv-on-path", action="store_true", help="install with the uv on PATH (no .tools/ bootstrap)")
    ap.add_argument("--empty-cache", action="store_true", help="a new, empty uv cache (downloads every wheel)")
    a = ap.parse_args(argv)
    mach = machine()
    tmp = Path(tempfile.mkdtemp(prefix="rplan-make-"))
    clone = tmp / "rplan"
    try:
        subprocess.run(["git", "clone", "-q", str(REPO), str(clone)], check=True)
        make = ["make", "-C", str(clone), f"SPEC={a.spec}"]
        if not a.uv_on_path:
            make.append("UV=.tools/bin/uv")  # make's own bootstrap (relative: make runs in the clone)
        env = {"UV_CACHE_DIR": str(tmp / "uv-cache")} if a.empty_cache else None
        uv = _step("uv", [*make, ".tools/bin/uv"]) if not a.uv_on_path else {"seconds": 0.0, "cpu_s": 0.0}
        venv = _step("venv", [*make, ".venv/.installed-stamp"], env)
        install = {k: round(uv[k] + venv[k], 2) for k in ("seconds", "cpu_s")}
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
    cache = "an empty" if a.empty_cache else "this machine's"
    rows = [
        ("cold make run (fresh clone)", f"{cold:.1f} s", f"install {install['seconds']:.1f} s + build "
         f"{build['seconds']:.1f} s; target <= 90 s"),
        ("install (uv, then the locked venv)", f"{install['seconds']:.1f} s",
         f"uv {uv['seconds']:.1f} s ({'on PATH' if a.uv_on_path else 'pip install uv into .tools/'}) + venv "
         f"{venv['seconds']:.1f} s (uv sync --locked, {cache} uv cache, "
         f"numba's compile); CPU {install['cpu_s']:.1f} s"),
        ("build alone (make run, venv present)", f"{build['seconds']:.1f} s",
         f"CPU {build['cpu_s']:.1f} s; peak {build['peak_rss_gib']:.2f} GiB (process tree)"),
        ("warm re-run (make run again)", f"{warm['seconds']:.1f} s",
         f"{'up to date: every artefact verified, no flow run' if reused else 'NOT up to date'}; target < 15 s"),
    ]
    for r in rows:
        print(f"  {r[0]:<40} {r[1]:>10}  {r[2]}")
    record("make", mach, rows, {"install_s": install["seconds"], "uv_s": uv["seconds"], "venv_s": venv["seconds"],
                                "install_cpu_s": install["cpu_s"], "build_cpu_s": build["cpu_s"],
                                "uv_on_path": a.uv_on_path, "empty_cache": a.empty_cache, "build_s": build["seconds"],
                                "warm_s": warm["seconds"], "cold_s": cold, "reused": reused,
                                "build_peak_gib": build["peak_rss_gib"], "artefacts": sorted(out)})
    return 0 if reused else 1


if __name__ == "__main__":
    sys.exit(main())
