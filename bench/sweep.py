"""A reproducible fresh-clone sweep of the ``rplan`` command line, as a careless and then a hostile
user would try it (issue 29's hand sweep, scripted).

    .venv/bin/python bench/sweep.py [--data-dir BUILT_TINY] [--quick] [--only CATEGORY ...]

Every case is a real subprocess of the installed ``rplan`` console script (beside this interpreter),
on a private copy of one ``tiny`` build (built here into a temporary directory unless
``--data-dir`` names one), under ``nice``, two cases at a time. Each case is classified from what
the process did, never from a recorded answer:

* ``clean``: a refusal with the expected exit code and exactly one ``rplan...: error:`` line and no
  traceback, or success where success is right (and, where a damaged artefact was present, left
  out with one warning line naming it);
* ``traceback``: a Python traceback on either stream;
* ``silent``: exit 0 where the command should refuse, or a non-zero exit with no error line;
* ``unclear``: a refusal with several error lines, or another exit code than the expected one;
* ``wrong refusal``: a refusal where success is right;
* ``damaged use``: a reader exited 0 having used a damaged artefact (its id in the output without a
  warning, or ``verify`` still failing after a ``build`` that exited 0);
* ``data loss``: a file of a sound artefact or of the user changed or vanished (SHA-256 of every file
  before and after).

The case tables are in ``bench/sweep_cases.py`` (command line, spec values, data dirs, ids,
``--configs`` files, overwrites, security), ``bench/sweep_damage.py`` (damage of every file of every
artefact kind, then each reader) and ``bench/sweep_long.py`` (kills and re-runs, concurrent builds,
determinism). Writes ``bench/sweep.json`` (every case) and ``bench/sweep.md`` (the counts, and every
unclean case).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(HERE))

import sweep_cases  # noqa: E402
import sweep_more  # noqa: E402
import sweep_damage  # noqa: E402
import sweep_long  # noqa: E402
from sweep_proc import hashes, lost, rplan  # noqa: E402

TINY_SPEC = REPO / "pipeline" / "specs" / "tiny.toml"
OUTCOMES = ("clean", "traceback", "silent", "unclear", "wrong refusal", "damaged use", "data loss", "unsafe",
            "survivor", "damaged left", "not deterministic")
ERROR_LINE = re.compile(r"^rplan( [\w-]+)*: error: \S")


def error_lines(err: str) -> list[str]:
    return [ln for ln in err.splitlines() if ERROR_LINE.match(ln)]


def refusal(r: dict, codes=(2,)) -> str:
    """The outcome of a run that should refuse."""
    errs = error_lines(r["err"])
    if r["rc"] == 1 and 1 in codes and not errs and sum(": BAD: " in ln for ln in r["out"].splitlines()) == 1:
        return "clean"  # verify's refusal: the one BAD line on stdout, exit 1
    if r["rc"] == 0:
        return "silent"
    if r["rc"] is None:
        return "unclear"
    if not errs:
        return "silent"
    if len(errs) != 1 or r["rc"] not in codes:
        return "unclear"
    return "clean"


def classify(case: dict, r: dict, loss: list[str], damaged: str | None = None) -> str:
    """The case's outcome (:data:`OUTCOMES`) from its run, the files it changed and what it was expected to do."""
    if loss:
        return "data loss"
    if "Traceback (most recent call last)" in r["out"] + r["err"]:
        return "traceback"
    expect = case.get("expect", "refuse")
    codes = tuple(case.get("codes", (2,)))
    if expect == "refuse":
        return refusal(r, codes)
    if expect == "ok":
        return "clean" if r["rc"] == 0 else "wrong refusal"
    if expect == "either":  # success, or a clean refusal
        return "clean" if r["rc"] == 0 else refusal(r, codes)
    if expect == "reader":  # a damaged artefact present: refuse it, or leave it out with one warning naming it
        if r["rc"] != 0:
            return refusal(r, codes)
        return "clean" if r.get("left_out", False) else "damaged use"
    raise ValueError(f"unknown expectation {expect!r}")


def run_case(case: dict, ctx: dict) -> dict:
    """One case: its own scratch dir and copy of the build, its preparation, the run, the checks."""
    work = Path(tempfile.mkdtemp(prefix=f"{case['cat']}-", dir=ctx["tmp"]))
    data = work / "data"
    if case.get("data", "copy") == "copy":
        shutil.copytree(ctx["base"], data, symlinks=True)
    env = {"work": work, "data": data, **{k: v for k, v in ctx.items() if k in ("ids", "base", "spec")}}
    try:
        prep = MODULES[case["module"]].prepare(case, env) or {}
    except Exception as e:  # the sweep's own preparation failed: reported, not counted as the command's
        return {**_public(case), "outcome": "sweep error", "why": f"prepare: {type(e).__name__}: {e}"}
    fill = {**env, **prep}
    argv = [str(a).format(**fill) for a in case["argv"]]
    before = hashes(work)  # the user's files, the copy of the build, everything the case made
    r = rplan(argv, cwd=work / case.get("cwd", ""), timeout=case.get("timeout", 600), env=case.get("env"),
              drop_caps=case.get("drop_caps", False))
    allowed = tuple(str(Path(str(p).format(**fill))) for p in prep.get("may_change", ()))
    loss = lost(before, hashes(work), allowed)
    r.update(MODULES[case["module"]].after(case, env, prep, r) or {})
    outcome = r.pop("outcome", None) or classify(case, r, loss)
    shutil.rmtree(work, ignore_errors=True)
    return {**_public(case), "argv": argv, "rc": r["rc"], "s": r["s"], "outcome": outcome,
            "why": r.get("why", ""), "lost": loss[:5], "err": _tail(r["err"]), "out": _tail(r["out"], 300)}


def _public(case: dict) -> dict:
    return {"cat": case["cat"], "name": case["name"], "expect": case.get("expect", "refuse")}


def _tail(s: str, n: int = 600) -> str:
    s = s.strip()
    return s if len(s) <= n else "..." + s[-n:]


MODULES = {"cases": sweep_cases, "more": sweep_more, "damage": sweep_damage}


def build_tiny(root: Path) -> tuple[Path, float]:
    """A fresh ``rplan build --spec tiny`` into ``root`` (exit 0 or the sweep stops), and its seconds."""
    data = root / "built-tiny"
    print(f"sweep: building tiny into {data} ...", flush=True)
    r = rplan(["build", "--spec", str(TINY_SPEC), "--data-dir", str(data)], cwd=root, timeout=1800)
    if r["rc"] != 0:
        raise SystemExit(f"sweep: the tiny build failed ({r['rc']}): {r['err'][-2000:]}")
    print(f"sweep: built in {r['s']:.0f} s", flush=True)
    return data, r["s"]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data-dir", type=Path, help="a tiny build to copy (default: build one)")
    ap.add_argument("--quick", action="store_true", help="a subset: every category, fewer cases")
    ap.add_argument("--only", nargs="*", default=None, help="only these categories")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--deadline", type=float, default=0, help="minutes: then run no new case, report what ran")
    ap.add_argument("--rerun", type=Path, help="an earlier run's .json or .partial.jsonl: run again only its unclean "
                                               "cases (their long runs whole) and report it with them replaced")
    ap.add_argument("--sample", type=int, default=1, help="every Nth case only (a smoke test of the sweep)")
    ap.add_argument("--out", type=Path, default=HERE / "sweep")
    a = ap.parse_args(argv)
    a.argv = sys.argv[1:] if argv is None else argv
    a.not_run, a.not_run_by, a.rerun_names, a.dropped, a.never_ran = 0, Counter(), [], [], 0
    os.nice(10)
    a.niceness, a.load_before, a.commit = os.nice(0), os.getloadavg(), _commit()
    t0 = time.monotonic()
    tmp = Path(tempfile.mkdtemp(prefix="rplan-sweep-"))
    base, build_s = (a.data_dir.resolve(), None) if a.data_dir else build_tiny(tmp)
    ctx = {"tmp": str(tmp), "base": str(base), "ids": sweep_cases.ids_of(base), "spec": str(TINY_SPEC),
           "build_s": build_s}  # the kills land at fractions of it (sweep_long.kill_times)
    cases = sweep_cases.cases(ctx, a.quick) + sweep_more.cases(ctx, a.quick) + sweep_damage.cases(ctx, a.quick)
    long_runs = sweep_long.plans(a.quick)
    if a.only:
        cases = [c for c in cases if c["cat"] in a.only]
        long_runs = [p for p in long_runs if p["cat"] in a.only]
    cases = cases[::a.sample]
    a.planned = Counter(c["cat"] for c in cases)
    for p in long_runs:
        a.planned.update(p["counts"])
    earlier, a.earlier = load_results(a.rerun) if a.rerun else (None, {})
    if earlier is not None:
        known = {(c["cat"], c["name"]) for c in cases}
        a.dropped = [r for r in earlier if r.get("expect") != "long" and (r["cat"], r["name"]) not in known]
        earlier = [r for r in earlier if r not in a.dropped]
        ran = {(r["cat"], r["name"]) for r in earlier}
        a.never_ran = len(known - ran)  # cut off by the earlier run's --deadline: run now
        again = {(r["cat"], r["name"]) for r in earlier if r["outcome"] != "clean"} | (known - ran)
        long_again = {r["cat"] for r in earlier if r["outcome"] != "clean" and r.get("expect") == "long"}
        cases = [c for c in cases if (c["cat"], c["name"]) in again]
        long_runs = [p for p in long_runs if p["cat"] in long_again or (p["cat"] == "security" and any(
            r["name"].startswith("listening sockets") for r in earlier if (r["cat"], r["name"]) in again))]
    print(f"sweep: {len(cases)} cases + {sum(p['count'] for p in long_runs)} in long runs, "
          f"{a.workers} workers", flush=True)
    jobs = [("case", c) for c in cases]
    random.Random(0).shuffle(jobs)  # every category advances together: a run cut short by --deadline still covers each
    for i, p in enumerate(long_runs):  # one long run at a time, early, so a short run still has some
        jobs.insert(i * 25, ("long", p))
    results, log = [], a.out.with_suffix(".partial.jsonl").open("w")
    with ProcessPoolExecutor(a.workers) as pool:
        futs = [(kind, pool.submit(sweep_long.run_plan if kind == "long" else run_case, job, ctx)) for kind, job in jobs]
        for i, f in enumerate(as_completed([f for _, f in futs]), 1):
            if f.cancelled():
                continue
            for r in (got if isinstance(got := f.result(), list) else [got]):
                results.append(r)
                log.write(json.dumps(r) + "\n")
            log.flush()
            if i % 25 == 0:
                print(f"sweep: {i}/{len(futs)} done, {time.monotonic() - t0:.0f} s", flush=True)
            left = a.deadline * 60 - (time.monotonic() - t0) if a.deadline else None
            if left is not None and left < LONG_RUN_S:  # no long run starts that would end past the deadline
                a.not_run = sum(fut.cancel() for kind, fut in futs if kind == "long")
            if left is not None and left < 0:
                a.not_run = sum(fut.cancel() for _, fut in futs)
        a.not_run_by = Counter()
        for (kind, job), (_, fut) in zip(jobs, futs):
            if fut.cancelled():
                a.not_run_by.update(job["counts"] if kind == "long" else {job["cat"]: 1})
    shutil.rmtree(tmp, ignore_errors=True)
    if earlier is not None:  # the earlier run's cases, those run again replaced by their new outcome
        a.rerun_names = sorted({(r["cat"], r["name"]) for r in results})
        fresh = {(r["cat"], r["name"]): r for r in results}
        results = [fresh.pop((r["cat"], r["name"]), r) for r in earlier] + list(fresh.values())
    a.load_after = os.getloadavg()
    report(results, time.monotonic() - t0, a)
    return 0


def load_results(path: Path) -> tuple[list[dict], dict]:
    """The cases of a finished run (``.json``) or of one stopped early (``.partial.jsonl``), and what the
    finished run recorded of itself (command, date, load, commit)."""
    text = path.read_text()
    if path.suffix != ".json":
        return [json.loads(ln) for ln in text.splitlines() if ln], {}
    doc = json.loads(text)
    return doc.pop("cases"), doc


def report(results: list[dict], seconds: float, a) -> None:
    results.sort(key=lambda r: (r["cat"], r["name"]))
    cats = sorted({r["cat"] for r in results} | set(a.planned), key=lambda c: CATEGORY_ORDER.index(c) if c in CATEGORY_ORDER else 99)
    by = Counter((r["cat"], r["outcome"]) for r in results)
    outcomes = [o for o in (*OUTCOMES, "sweep error") if any(k[1] == o for k in by)] or ["clean"]
    lines = [f"# The scripted sweep ({'quick' if a.quick else 'full'})", "",
             f"`.venv/bin/python bench/sweep.py {' '.join(a.argv)}`: {len(results)} cases in "
             f"{seconds / 60:.1f} min ({a.workers} workers, nice {a.niceness}, {os.cpu_count()} cores, load average "
             f"{_load(a.load_before)} at the start and {_load(a.load_after)} at the end), on "
             f"{time.strftime('%Y-%m-%d %H:%M %Z')}, code {a.commit}"
             + (f"; stopped by --deadline {a.deadline:g} min: {sum(a.not_run_by.values())} cases not run ("
                + ", ".join(f"{c} {n}" for c, n in sorted(a.not_run_by.items())) + ")" if a.not_run else "")
             + ".", "",
             "| category | planned | ran | " + " | ".join(outcomes) + " |", "|---|---:|---:|" + "---:|" * len(outcomes)]
    for c in cats:
        n = sum(v for (k, _), v in by.items() if k == c)
        lines.append(f"| {c} | {a.planned.get(c, 0)} | {n} | " + " | ".join(str(by.get((c, o), 0)) for o in outcomes)
                     + " |")
    total = Counter(r["outcome"] for r in results)
    lines.append(f"| **all** | **{sum(a.planned.values())}** | **{len(results)}** | "
                 + " | ".join(f"**{total.get(o, 0)}**" for o in outcomes) + " |")
    kills = [r for r in results if r["cat"] == "kills" and " killed by " in r["name"]]
    if kills:
        late = [r for r in kills if "(had finished)" in r["name"]]
        lines += ["", f"Of the {len(kills)} kills, {len(kills) - len(late)} landed while the command ran; {len(late)} "
                  "came after it had finished (a re-run of a build killed earlier reuses what that one published, "
                  "so it ends sooner) and count only as a re-run that completed."]
    if a.rerun_names:
        e = a.earlier
        lines += ["", f"Of these, {len(a.rerun_names)} cases (the earlier run's unclean ones, every case of the "
                  f"long runs that had one, and {a.never_ran} it had not reached) were run in this second run after "
                  f"the fixes (`--rerun {a.rerun.name}`); the table counts their new outcome. The earlier run: "
                  + (f"`.venv/bin/python bench/sweep.py {' '.join(e.get('argv', []))}`, {e.get('seconds', 0) / 60:.1f} "
                     f"min, nice {e.get('nice')}, load average {_load(e['load']['start'])} at the start and "
                     f"{_load(e['load']['end'])} at the end, on {e.get('date')}, code {e.get('commit', 'not recorded')}"
                     if e.get("load") else "not recorded") + ". Run again:", ""]
        lines += [f"- `{c}` {n}" for c, n in a.rerun_names]
    if a.dropped:
        lines += ["", f"Left out of the earlier run ({len(a.dropped)}: cases the tables no longer hold):", ""]
        lines += [f"- `{r['cat']}` {r['name']} (was {r['outcome']})" for r in a.dropped]
    unclean = [r for r in results if r["outcome"] != "clean"]
    lines += ["", f"## Every unclean case ({len(unclean)})", ""]
    for r in unclean:
        lines.append(f"- **{r['outcome']}** `{r['cat']}` {r['name']}: `rplan {' '.join(r.get('argv', []))}` "
                     f"-> {r.get('rc')}; {r.get('why') or ''} {_one(r.get('err', ''))}")
    text = "\n".join(lines) + "\n"
    print(text)
    a.out.with_suffix(".md").write_text(text)
    a.out.with_suffix(".json").write_text(json.dumps({"seconds": round(seconds), "quick": a.quick, "argv": a.argv,
                                                      "date": time.strftime("%Y-%m-%d %H:%M %Z"), "nice": a.niceness, "commit": a.commit,
                                                      "load": {"start": a.load_before, "end": a.load_after},
                                                      "counts": {f"{c}/{o}": v for (c, o), v in sorted(by.items())},
                                                      "cases": results}, indent=1) + "\n")


def _commit() -> str:
    """The commit the sweep ran (``+dirty`` when the working tree had uncommitted changes to tracked files)."""
    head = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=REPO, capture_output=True, text=True)
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO, capture_output=True,
                           text=True).stdout.strip()
    return (head.stdout.strip() or "unknown") + ("+dirty" if dirty else "")


def _load(avg: tuple[float, float, float]) -> str:
    return " / ".join(f"{x:.1f}" for x in avg) + " (1 / 5 / 15 min)"


def _one(err: str) -> str:
    s = " / ".join(ln for ln in err.strip().splitlines()[-3:])
    return s.replace("|", "\\|")[:300]


#: About how long a long run (a kill chain, concurrent builds) takes on a loaded two-core machine.
LONG_RUN_S = 20 * 60
CATEGORY_ORDER = ["command line", "spec values", "data dirs", "ids", "configs", "damage", "overwrites", "kills",
                  "concurrency", "determinism", "security"]

if __name__ == "__main__":
    raise SystemExit(main())
