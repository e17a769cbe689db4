"""Why the behaviour-faithful rung fails: its failed tuning episodes classified by how they end, and how far its
forwards and turns land from the lattice behaviour the winning filter state stands for.

    nice -n 10 .venv/bin/python bench/faithful_failures.py PLAN_DIR [--tuning-seed 100] [--episodes 200] \
        [--lever NAME ...] [--workers 2]

Runs the ``behaviour_faithful`` rung with the overrides of each ``--lever`` (rows of
:data:`bench.faithful_levers.LEVERS`; default: the rung alone and with the lever the tuning rows chose) on ``--episodes`` unseen starts of tuning seed ``--tuning-seed`` with
traces, then classifies every failed episode by its last :data:`TAIL` decisions:

* ``turn cycle at a standstill``: only turns, the robot's position unchanged (a memoryless plan alternating
  left and right at a state it holds no forward for);
* ``box carried beside the robot``: forwards with the box in contact beside the robot (bearing at least
  :data:`SIDE_DEG` off its heading) and moving: the straight drive clips the box and drags it;
* ``push into a wall or corner``: forwards with the box in contact ahead but not moving;
* ``forward blocked``: forwards, the robot not moving (a wall);
* ``other``.

Over all episodes (failed and successful apart): a forward's heading off its target frame's lattice heading
(the drift a straight forward keeps), a turn's end off the heading it aimed at (overshoot), and the plan's
distance D to the winning filter state at each decision. Writes Markdown to stdout and
``bench/faithful_failures.md``.
"""

from __future__ import annotations

import argparse
import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from executor_levers import CHUNK, suites_frame, md_table  # bench/, beside this script
from faithful_levers import LEVERS
from rplan.lattice.world import FORWARD, TURN_LEFT, TURN_RIGHT
from rplan.physics.ablation import Variant
from rplan.physics.metrics import wilson_interval
from rplan.physics.params import PhysicsParams
from rplan.physics.runs import run_chunk
from rplan.plan.io import load_plan
from tuning import TUNING_SEEDS  # bench/tuning.py, beside this script

OUT = Path(__file__).with_name("faithful_failures.md")
#: The decisions at an episode's end that name its failure pattern.
TAIL = 10
#: A box in contact at least this far off the robot's heading is beside it, not ahead (deg).
SIDE_DEG = 30.0
#: Contact: the robot-box distance within this much of the robot radius plus half the box side (px).
CONTACT_SLACK_PX = 3.0
#: The robot or box "moved" over the tail when its path there is longer than this (px).
MOVED_PX = 2.0
#: The rows run by default: the rung alone and with the lever the tuning rows chose.
DEFAULT_LEVERS = ("behaviour_faithful (no lever)", "(1) re-decide every 5 ticks during a forward")
PATTERNS = ("turn cycle at a standstill", "box carried beside the robot", "push into a wall or corner",
            "forward blocked", "other")


def _wrap(deg):
    return (np.asarray(deg, float) + 180.0) % 360.0 - 180.0


def _path(t: pd.DataFrame, x: str, y: str) -> float:
    return float(np.hypot(np.diff(t[x].to_numpy()), np.diff(t[y].to_numpy())).sum())


def classify(trace: pd.DataFrame, contact_px: float) -> str:
    """The failure pattern (:data:`PATTERNS`) of one failed episode's trace."""
    dec = trace[trace.decision]
    tail = dec.tail(TAIL)
    span = trace[trace.t >= tail.t.iloc[0]]
    robot_moved = _path(span, "robot_x", "robot_y") > MOVED_PX
    box_moved = _path(span, "box_x", "box_y") > MOVED_PX
    beh = tail.behaviour.to_numpy()
    if np.isin(beh, (TURN_LEFT, TURN_RIGHT)).all() and not robot_moved:
        return PATTERNS[0]
    fwd = span[span.behaviour == FORWARD]
    if len(fwd):
        contact = fwd[fwd.d_rb <= contact_px + CONTACT_SLACK_PX]
        side = (np.abs(_wrap(contact.a_rb)) >= SIDE_DEG).mean() if len(contact) else 0.0
        if len(contact) >= 0.5 * len(fwd) and box_moved and side >= 0.5:
            return PATTERNS[1]
        if len(contact) >= 0.5 * len(fwd) and not box_moved:
            return PATTERNS[2]
        if not robot_moved:
            return PATTERNS[3]
    return PATTERNS[4]


def behaviour_errors(trace: pd.DataFrame) -> pd.DataFrame:
    """Per decision: the behaviour, the plan's distance D, and (forward) the heading off the target frame's
    lattice heading / (turn) the heading reached at the next decision off the one aimed at (deg)."""
    dec = trace[trace.decision].reset_index(drop=True)
    frame_h = dec.lattice_rot_deg + 45.0 * dec.lattice_heading
    d = np.where(dec.behaviour == TURN_LEFT, 1.0, np.where(dec.behaviour == TURN_RIGHT, -1.0, 0.0))
    reached = dec.heading_deg.shift(-1)
    err = np.where(dec.behaviour == FORWARD, np.abs(_wrap(dec.heading_deg - frame_h)),
                   np.abs(_wrap(reached - (frame_h + 45.0 * d))))
    return pd.DataFrame({"behaviour": dec.behaviour, "distance": dec.distance, "error_deg": err})


def _chunk(job):
    plan_dir, ov, seed, n, positions = job
    agent, params = Variant("bf", "rung", plan_dir, "behaviour_faithful").make(PhysicsParams())
    params = replace(params, executor=replace(params.executor, **ov))
    m, traces = run_chunk(suites_frame(seed, n, 0, 0), positions, agent, params, seed, record_trace_for=True)
    contact = params.body.robot_radius + 0.5 * params.body.box_side
    rows, errs = [], []
    for rec in m.itertuples():
        tr = traces[rec.config_index]
        e = behaviour_errors(tr)
        e["failed"] = not rec.success
        errs.append(e)
        if not rec.success:
            dec = tr[tr.decision]
            rows.append({"config_index": rec.config_index, "failure": rec.failure, "pattern": classify(tr, contact),
                         "tail_D_median": float(dec.distance.tail(TAIL).median())})
    return m, pd.DataFrame(rows), pd.concat(errs, ignore_index=True)


def _q(x: pd.Series) -> str:
    return "-" if not len(x) else f"{x.median():.1f} / {x.quantile(0.9):.1f} / {x.max():.1f}"


def report(plan_id: str, a, lever: str, m: pd.DataFrame, fails: pd.DataFrame, errs: pd.DataFrame) -> str:
    n, k = len(m), int(m.success.sum())
    lo, hi = wilson_interval(k, n)
    body = []
    for p in PATTERNS:
        f = fails[fails.pattern == p] if len(fails) else fails
        reasons = ", ".join(f"{r or 'success'} {c}" for r, c in f.failure.value_counts().items()) if len(f) else "-"
        body.append([p, str(len(f)), f"{100 * len(f) / n:.1f}%", reasons,
                     "-" if not len(f) else f"{f.tail_D_median.median():.1f}"])
    err_body = []
    for beh, name in ((FORWARD, "forward: heading off the frame's lattice heading"),
                      (TURN_LEFT, "turn left: end off the heading aimed at"),
                      (TURN_RIGHT, "turn right: end off the heading aimed at")):
        for failed, who in ((False, "successful"), (True, "failed")):
            e = errs[(errs.behaviour == beh) & (errs.failed == failed)]
            err_body.append([name, who, str(len(e)), _q(e.error_deg.dropna()), _q(e.distance.dropna())])
    return "\n".join([
        f"## Behaviour-faithful failures (plan `{plan_id[:8]}`, tuning seed {a.tuning_seed}, row `{lever}`)", "",
        f"{n} unseen starts, {k} successes ({100 * k / n:.1f}%, 95% CI {100 * lo:.1f}-{100 * hi:.1f}). Each failed "
        f"episode by how its last {TAIL} decisions look; D: the plan's distance to the winning filter state over "
        "those decisions (median). Printed by `bench/faithful_failures.py`.", "",
        md_table(["pattern", "episodes", "of all", "failure reasons", "D at the end (median)"], body), "",
        "Per behaviour: median / 90th percentile / max of the error (deg) and of D at its decision.", "",
        md_table(["behaviour", "episodes", "behaviours", "error deg", "D"], err_body), ""])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("plan")
    ap.add_argument("--tuning-seed", type=int, default=100)
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--lever", action="append", help="a row name of bench/faithful_levers.py's LEVERS (repeatable)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=str(OUT))
    a = ap.parse_args(argv)
    if a.tuning_seed not in TUNING_SEEDS:
        raise SystemExit(f"faithful_failures: --tuning-seed {a.tuning_seed} is not a tuning seed ({TUNING_SEEDS})")
    if not Path(a.plan, "plan.json").is_file():
        raise SystemExit(f"faithful_failures: {a.plan} is not a plan directory (no plan.json)")
    levers = {name: ov for name, _, ov in LEVERS}
    chosen = a.lever or list(DEFAULT_LEVERS)
    unknown = [x for x in chosen if x not in levers]
    if unknown:
        raise SystemExit(f"faithful_failures: unknown --lever {unknown[0]!r} (rows: {', '.join(levers)})")
    t = time.perf_counter()
    plan_id = load_plan(a.plan).plan_id
    sections = []
    for lever in chosen:
        jobs = [(a.plan, levers[lever], a.tuning_seed, a.episodes, range(i, min(a.episodes, i + CHUNK)))
                for i in range(0, a.episodes, CHUNK)]
        with ProcessPoolExecutor(a.workers) as ex:
            parts = list(ex.map(_chunk, jobs))
        m, fails, errs = (pd.concat([p[i] for p in parts], ignore_index=True) for i in range(3))
        sections.append(report(plan_id, a, lever, m, fails, errs))
    text = "\n".join(sections)
    print(text)
    print(f"({time.perf_counter() - t:.0f} s)")
    Path(a.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
