"""The sweep's long runs (:mod:`bench.sweep`): builds and validations killed (SIGKILL, SIGTERM) at a few
points and re-run until one completes and verifies; concurrent builds and validations into one data
dir; a second clean build compared byte for byte with the first (and with the one assembled across
kills). Every process's listening sockets are watched while it runs (127.0.0.1 only).

Each long run is one pool job that returns several cases (one per kill, per concurrent process, per
comparison), classified here: ``clean``, or ``survivor`` (a process of the killed command still alive
10 s later), ``silent`` (SIGTERM without its one line), ``damaged left`` (``verify`` fails after the
kill), ``wrong refusal`` (a re-run or concurrent run that failed), ``unsafe`` (a socket not on
loopback), ``not deterministic`` (files of two clean builds differ), ``data loss`` (two concurrent
builds published two validation runs of one key)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path

import psutil

from sweep_proc import RPLAN, rplan

TINY = "tiny"
LOOPBACK = ("127.0.0.1", "::1")
#: Kill points (signal, seconds after the start): early (start-up), search, plans, validation.
BUILD_KILLS = {"SIGKILL": [(signal.SIGKILL, s) for s in (3, 20, 60, 120)],
               "SIGTERM": [(signal.SIGTERM, s) for s in (4, 30, 90, 150)]}
VALIDATE_KILLS = [(signal.SIGKILL, 6), (signal.SIGTERM, 8), (signal.SIGTERM, 3)]
#: With a measured time (the sweep's own tiny build; a first validate of the chain), the kills land at these
#: fractions of it instead, so that they come while the command runs whatever the machine's speed (a re-run
#: resumes what the killed one published, so each later kill comes sooner than the work left would end).
BUILD_FRACTIONS = {"SIGKILL": (0.2, 0.35, 0.5, 0.6), "SIGTERM": (0.25, 0.4, 0.5, 0.6)}
VALIDATE_FRACTIONS = (0.5, 0.7, 0.3)
MIN_KILL_S = 1.5


def kill_times(kills: list[tuple[int, float]], fractions, measured: float | None) -> list[tuple[int, float]]:
    """``kills``' signals, at ``fractions`` of ``measured`` seconds (at least :data:`MIN_KILL_S`) when known."""
    if not measured:
        return kills
    return [(sig, round(max(MIN_KILL_S, f * measured), 1)) for (sig, _), f in zip(kills, fractions)]


def plans(quick: bool) -> list[dict]:
    """The long runs, the most telling first (a run cut short by ``--deadline`` starts the first ones)."""
    chain = {"kills": len(BUILD_KILLS["SIGKILL"]) + 1, "determinism": len(COMPARED), "security": 1}
    out = [{"cat": "kills", "kind": "validate chain", "counts": {"kills": len(VALIDATE_KILLS) + 1}},
           {"cat": "determinism", "kind": "rebuild", "counts": {"determinism": len(COMPARED), "security": 1}},
           {"cat": "kills", "kind": "build chain", "sig": "SIGKILL", "counts": chain},
           {"cat": "concurrency", "kind": "validates", "n": 2, "counts": {"concurrency": 3, "security": 1}}]
    if not quick:
        out += [{"cat": "kills", "kind": "build chain", "sig": "SIGTERM", "counts": chain},
                {"cat": "concurrency", "kind": "builds", "n": 3, "fresh": True, "counts": {"concurrency": 5, "security": 1}},
                {"cat": "concurrency", "kind": "builds", "n": 2, "fresh": False, "counts": {"concurrency": 3, "security": 1}},
                {"cat": "security", "kind": "prefect sockets", "counts": {"security": 1}}]
    return [{**p, "count": sum(p["counts"].values())} for p in out]


def _case(plan: dict, name: str, outcome: str, why: str = "", argv=(), rc=None, err: str = "") -> dict:
    return {"cat": plan["cat"], "name": name, "expect": "long", "outcome": outcome, "why": why, "argv": list(argv),
            "rc": rc, "err": err.strip()[-600:], "s": None}


class Watched:
    """``rplan ARGV`` started in its own session, its listening sockets sampled while it runs."""

    def __init__(self, argv: list[str], cwd: Path):
        self.argv = argv
        self.p = subprocess.Popen([RPLAN, *argv], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                  start_new_session=True, stdin=subprocess.DEVNULL,
                                  env={k: v for k, v in os.environ.items()
                                       if k not in ("RPLAN_DATA_DIR", "PREFECT_API_URL", "RPLAN_ENGINE")})
        self.sid = self.p.pid
        self.sockets: set[str] = set()

    def session(self) -> list[psutil.Process]:
        out = []
        for proc in psutil.process_iter():
            try:
                if os.getsid(proc.pid) == self.sid:
                    out.append(proc)
            except (ProcessLookupError, PermissionError, psutil.Error):
                pass
        return out

    def sample(self) -> None:
        for proc in self.session():
            try:
                for c in proc.net_connections(kind="inet"):
                    if c.status == psutil.CONN_LISTEN:
                        self.sockets.add(c.laddr.ip)
            except psutil.Error:
                pass

    def run_for(self, seconds: float | None) -> bool:
        """Sample until it ends (True) or ``seconds`` pass (False)."""
        end = None if seconds is None else time.monotonic() + seconds
        while self.p.poll() is None:
            if end is not None and time.monotonic() >= end:
                return False
            self.sample()
            time.sleep(0.5)
        return True

    def finish(self, timeout: float = 1800) -> tuple[int | None, str, str]:
        try:
            out, err = self.p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill_all()
            out, err = self.p.communicate()
            return None, out, err + "\n[sweep: timed out]"
        return self.p.returncode, out, err

    def survivors(self, grace: float = 10) -> list[str]:
        end = time.monotonic() + grace
        while time.monotonic() < end and self.session():
            time.sleep(0.5)
        left = [" ".join(p.cmdline()[:3]) for p in self.session() if p.is_running()]
        self.kill_all()
        return left

    def kill_all(self) -> None:
        for proc in self.session():  # only this command's own processes (its session)
            try:
                proc.kill()
            except psutil.Error:
                pass

    def unsafe_sockets(self) -> list[str]:
        return sorted(ip for ip in self.sockets if ip not in LOOPBACK)


def _verify(data: Path, cwd: Path) -> dict:
    return rplan(["verify", "--data-dir", str(data)], cwd=cwd, timeout=900)


def _kill_case(plan: dict, name: str, w: Watched, sig: int, data: Path, cwd: Path) -> dict:
    w.p.send_signal(sig)
    rc, _, err = w.finish(timeout=300)
    left = w.survivors()
    v = _verify(data, cwd)
    lines = [ln for ln in err.splitlines() if ln.startswith("rplan: error: ")]
    if left:
        return _case(plan, name, "survivor", f"still running: {left[0]}", w.argv, rc, err)
    if "Traceback (most recent call last)" in err:
        return _case(plan, name, "traceback", "", w.argv, rc, err)
    if sig == signal.SIGTERM and rc not in (0, 128 + signal.SIGTERM) or (sig == signal.SIGTERM and rc != 0
                                                                           and len(lines) != 1):
        return _case(plan, name, "silent", f"SIGTERM: exit {rc}, {len(lines)} error lines", w.argv, rc, err)
    if v["rc"] != 0:
        return _case(plan, name, "damaged left", f"verify after the kill: {v['out'][-300:]}", w.argv, rc, err)
    return _case(plan, name, "clean", "", w.argv, rc, err)


def _socket_case(plan: dict, name: str, watched: list[Watched]) -> list[dict]:
    bad = sorted({ip for w in watched for ip in w.unsafe_sockets()})
    seen = sorted({ip for w in watched for ip in w.sockets})
    return [{"cat": "security", "name": f"listening sockets: {name}", "expect": "long",
             "outcome": "unsafe" if bad else "clean", "why": f"listening on {bad}" if bad else f"listening on {seen}",
             "argv": watched[0].argv, "rc": None, "err": "", "s": None}]


def build_chain(plan: dict, ctx: dict, work: Path) -> list[dict]:
    data = work / "data"
    argv = ["build", "--spec", TINY, "--data-dir", str(data)]
    out, watched = [], []
    kills = kill_times(BUILD_KILLS[plan["sig"]], BUILD_FRACTIONS[plan["sig"]], ctx.get("build_s"))
    for sig, at in kills:
        w = Watched(argv, work)
        watched.append(w)
        name = f"build killed by {signal.Signals(sig).name} at {at} s"
        if w.run_for(at):  # ended before the kill: a re-run that completes is a re-run too
            rc, _, err = w.finish()
            out.append(_case(plan, name + " (had finished)", "clean" if rc == 0 else "wrong refusal", "", argv, rc, err))
            continue
        out.append(_kill_case(plan, name, w, sig, data, work))
    w = Watched(argv, work)
    watched.append(w)
    w.run_for(None)
    rc, _, err = w.finish()
    v = _verify(data, work)
    ok = rc == 0 and v["rc"] == 0
    out.append(_case(plan, f"re-run after {len(kills)} {plan['sig']}s completes and verifies", "clean" if ok else
                     "wrong refusal", f"build {rc}, verify {v['rc']}", argv, rc, err))
    out += compare(plan, Path(ctx["base"]), data, f"assembled across {plan['sig']} kills")
    return out + _socket_case(plan, f"build chain ({plan['sig']})", watched)


def validate_chain(plan: dict, ctx: dict, work: Path) -> list[dict]:
    data = work / "data"
    shutil.copytree(ctx["base"], data, symlinks=True)
    argv = ["validate", "--preset", TINY, "--suite", "lattice", "--data-dir", str(data)]
    out = []
    timed = rplan(argv, cwd=work, timeout=1800)  # how long one takes here (not a case: the kills' clock)
    for sig, at in kill_times(VALIDATE_KILLS, VALIDATE_FRACTIONS, timed["s"] if timed["rc"] == 0 else None):
        w = Watched(argv, work)
        name = f"validate killed by {signal.Signals(sig).name} at {at} s"
        if w.run_for(at):
            rc, _, err = w.finish()
            out.append(_case(plan, name + " (had finished)", "clean" if rc == 0 else "wrong refusal", "", argv, rc, err))
            continue
        out.append(_kill_case(plan, name, w, sig, data, work))
    r = rplan(argv, cwd=work, timeout=1800)
    v = _verify(data, work)
    ok = r["rc"] == 0 and v["rc"] == 0
    out.append(_case(plan, "validate re-run after the kills completes and verifies", "clean" if ok else
                     "wrong refusal", f"validate {r['rc']}, verify {v['rc']}", argv, r["rc"], r["err"]))
    return out


def concurrent(plan: dict, ctx: dict, work: Path) -> list[dict]:
    data = work / "data"
    if not plan.get("fresh", True):
        shutil.copytree(ctx["base"], data, symlinks=True)
    if plan["kind"] == "builds":
        argv = ["build", "--spec", TINY, "--data-dir", str(data), *([] if plan.get("fresh", True) else ["--run-flow"])]
    else:
        shutil.copytree(ctx["base"], data, symlinks=True)
        argv = ["validate", "--preset", TINY, "--suite", "lattice", "--data-dir", str(data)]
    ws = [Watched(argv, work) for _ in range(plan["n"])]
    while any(w.p.poll() is None for w in ws):
        for w in ws:
            w.sample()
        time.sleep(0.5)
    out = []
    for i, w in enumerate(ws):
        rc, _, err = w.finish()
        bad = "Traceback (most recent call last)" in err
        out.append(_case(plan, f"{plan['n']} {plan['kind']} at once{' (fresh)' if plan.get('fresh') else ''}: #{i + 1}",
                         "traceback" if bad else "clean" if rc == 0 else "wrong refusal", "", argv, rc, err))
    v = _verify(data, work)
    out.append(_case(plan, f"{plan['n']} {plan['kind']} at once: verify after", "clean" if v["rc"] == 0 else
                     "damaged left", v["out"][-300:], ["verify"], v["rc"], v["err"]))
    if plan["kind"] == "builds" and plan.get("fresh"):
        keys = {}
        for m in data.glob("validation/*/*/manifest.json"):
            keys.setdefault(json.loads(m.read_text()).get("key"), []).append(m.parent.name)
        dup = {k: v for k, v in keys.items() if len(v) > 1}
        out.append(_case(plan, f"{plan['n']} builds at once: one validation run per key", "clean" if not dup else
                         "data loss", f"{len(keys)} keys, duplicates {dup}" if dup else f"{len(keys)} keys"))
    return out + _socket_case(plan, f"{plan['n']} {plan['kind']} at once", ws)


#: What a plan.json records of its making, not of the plan (outside its id): when, how long, which code.
VOLATILE = ("created_at", "stats.backtrack_seconds", "stats.consolidation_seconds", "provenance.code_version")


def _plan_content(p: Path) -> bytes:
    doc = json.loads(p.read_text())
    for key in VOLATILE:
        *parents, last = key.split(".")
        d = doc
        for k in parents:
            d = d.get(k, {})
        d.pop(last, None)
    return json.dumps(doc, sort_keys=True).encode()


#: What two builds must hold byte for byte: a label, the files, how each is read, its key across the builds.
COMPARED = (("dataset Parquet", "transitions/*/**/*.parquet", Path.read_bytes, lambda r: r),
            ("plans (ids; plan.json but when and how long)", "plans/*/plan.json", _plan_content, lambda r: r),
            ("plan comparison Parquet", "plans/*/comparison.parquet", Path.read_bytes, lambda r: r),
            ("validation metrics Parquet", "validation/*/*/metrics.parquet", Path.read_bytes,
             lambda r: r.split("/")[1]))  # one run per plan here; the run's id is its start time


def compare(plan: dict, a: Path, b: Path, what: str) -> list[dict]:
    """Byte-identical dataset files and plan-set comparison, the same plans (ids, and plan.json apart
    from :data:`VOLATILE`), byte-identical validation metrics, between two builds."""
    def files(root: Path, pattern: str, read=Path.read_bytes, key=lambda rel: rel) -> dict[str, bytes]:
        return {key(str(p.relative_to(root))): read(p) for p in sorted(root.glob(pattern)) if p.is_file()}

    out = []
    for label, pattern, read, key in COMPARED:
        fa, fb = files(a, pattern, read, key), files(b, pattern, read, key)
        diff = sorted(k for k in set(fa) | set(fb) if fa.get(k) != fb.get(k))
        out.append({"cat": "determinism", "name": f"{label}: {what} vs the first build", "expect": "long",
                    "outcome": "clean" if fa and not diff else "not deterministic", "argv": [], "rc": None,
                    "err": "", "why": f"{len(fa)} files, {len(diff)} differ" + (f" (first {diff[0]})" if diff else ""),
                    "s": None})
    return out


def rebuild(plan: dict, ctx: dict, work: Path) -> list[dict]:
    data = work / "data"
    w = Watched(["build", "--spec", TINY, "--data-dir", str(data)], work)
    w.run_for(None)
    rc, _, err = w.finish()
    if rc != 0:
        return [_case(plan, "second clean build", "wrong refusal", "", w.argv, rc, err)]
    return compare(plan, Path(ctx["base"]), data, "a second clean build") + _socket_case(plan, "a clean build", [w])


def prefect_sockets(plan: dict, ctx: dict, work: Path) -> list[dict]:
    data = work / "data"
    shutil.copytree(ctx["base"], data, symlinks=True)
    w = Watched(["build", "--spec", TINY, "--engine", "prefect", "--run-flow", "--data-dir", str(data)], work)
    w.run_for(None)
    rc, _, err = w.finish()
    cases = _socket_case(plan, "build on the Prefect engine (its temporary server)", [w])
    if rc != 0:
        cases[0].update(outcome="wrong refusal", why=f"build exit {rc}: {err.strip()[-300:]}")
    elif not w.sockets:
        cases[0].update(why="no listening socket was seen (the server ran too briefly to sample)")
    return cases


RUNS = {"build chain": build_chain, "validate chain": validate_chain, "builds": concurrent, "validates": concurrent,
        "rebuild": rebuild, "prefect sockets": prefect_sockets}


def run_plan(plan: dict, ctx: dict) -> list[dict]:
    work = Path(tempfile.mkdtemp(prefix=f"{plan['kind'].replace(' ', '-')}-", dir=ctx["tmp"]))
    try:
        return RUNS[plan["kind"]](plan, ctx, work)
    except Exception as e:  # the sweep's own failure: reported, not counted as the command's
        return [_case(plan, plan["kind"], "sweep error", f"{type(e).__name__}: {e}")]
    finally:
        shutil.rmtree(work, ignore_errors=True)
