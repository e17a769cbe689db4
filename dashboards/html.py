"""Page assembly: jinja2 templates (``dashboards/templates/``, autoescaped) fed with plain context.

Nothing here reads artefacts: it turns the views of :mod:`dashboards.data`
into template context, calling the chart modules (``dashboards.charts_*``, on
:mod:`dashboards.chart_base`) for the figures.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from jinja2 import Environment, FileSystemLoader, StrictUndefined

from rplan.lattice.world import BEHAVIOURS
from rplan.physics.configs import MAP_BOUNDS
from rplan.plan.model import PAPER_TABLE1
from rplan.store.catalog import SUMMARY

from .assets import CSS, REPLAY_JS
from .chart_base import BEHAVIOUR_COLOURS, Chart
from .charts_episodes import episodes_chart
from .charts_motion import motion_chart
from .charts_plan import bm_tree, comparison_chart, table1_chart
from .charts_transitions import audit_chart, behaviour_mix, cost_chart, cspace_chart, segments_chart
from .charts_validation import failures_chart, heatmap_chart, history_chart, success_chart, time_chart
from .common import MAX_TRACE_FRAMES, fmt_time, short_id, slug
from .data import DataDirView, PresetView
from .decision_panels import ladder_context, provenance_context
from .episodes import TracedEpisode, ValidationView
from .exports import exports_context
from .first_screen import first_screen_context
from .tables import fmt_cell, pct, tbl

TEMPLATES = Path(__file__).resolve().parent / "templates"
ENV = Environment(loader=FileSystemLoader(TEMPLATES), autoescape=True, undefined=StrictUndefined,
                  keep_trailing_newline=True)
ENV.globals["zip"] = zip


def _dump(obj: Any) -> str:
    if hasattr(obj, "model_dump"):
        obj = obj.model_dump(mode="json", exclude={"files"})
    return json.dumps(obj, indent=2, sort_keys=True, default=str) if obj else ""


# --------------------------------------------------------------------------
# sections of a preset page
# --------------------------------------------------------------------------


def _table1_rows(p) -> pd.DataFrame:
    t = p.table1
    rows = []
    for i in range(max(len(t), len(PAPER_TABLE1))):
        mine = int(t.dbms.iloc[i]) if i < len(t) else None
        paper = PAPER_TABLE1[i] if i < len(PAPER_TABLE1) else None
        rows.append({"SBM": int(t.sbm.iloc[i]) if i < len(t) else i + 1,
                     "before consolidation": int(t.dbms_before.iloc[i]) if i < len(t) else None,
                     "this plan (DBMs)": mine, "paper (DBMs)": paper,
                     "difference": (mine - paper) if mine is not None and paper is not None else None})
    rows.append({"SBM": "total", "before consolidation": int(t.dbms_before.sum()), "this plan (DBMs)": int(t.dbms.sum()),
                 "paper (DBMs)": sum(PAPER_TABLE1), "difference": int(t.dbms.sum()) - sum(PAPER_TABLE1)})
    return pd.DataFrame(rows, dtype=object)


def _variant_rows(pv: PresetView) -> dict | None:
    if not pv.variants:
        return None
    sbms = (pv.plan_set.backtrack or {}).get("sbms") if pv.plan_set else None
    rows = [{"variant": name, "plan id": short_id(v.plan_id) if v else "(not readable)", "SBMs": sbms,
             "DBMs": v.n_dbms if v else None, "filter states": v.n_filter_states if v else None,
             "created": fmt_time(v.created) if v else "–"} for name, v in pv.variants.items()]
    return tbl(pd.DataFrame(rows, dtype=object), left=["variant", "plan id"])


def plan_context(pv: PresetView, root: Path, page_dir: Path) -> dict | None:
    p = pv.plan
    if p is None:
        return None
    label = f"{p.variant or 'default'} (default variant)" if pv.plan_set is not None else (p.variant or "–")
    loaded = p.plan is not None and len(p.table1) > 0
    comp = p.comparison
    return {
        "plan_id": p.plan_id, "dir": p.dir.name, "error": p.error, "short_id": short_id(p.plan_id),
        "cards": [("plan id", short_id(p.plan_id)), ("variant", label), ("created", fmt_time(p.created)),
                  ("SBMs", fmt_cell(p.n_sbms)), ("DBMs", fmt_cell(p.n_dbms)), ("filter states", fmt_cell(p.n_filter_states)),
                  ("dataset", p.dataset_id or "–"), ("code version", p.code_version or "–")],
        "tree": bm_tree(p) if loaded else None,
        "table1": tbl(_table1_rows(p), left=["SBM"]) if loaded else None,
        "table1_chart": table1_chart(p) if loaded else None,
        "comparison": tbl(comp.head(50), left=[comp.columns[0]]) if comp is not None and len(comp) else None,
        "comparison_chart": comparison_chart(comp) if comp is not None and len(comp) else None,
        "variants": _variant_rows(pv), "set_id": (pv.plan_set.set_id if pv.plan_set else None) or "–",
        "exports": exports_context(p.plan_id, pv.exports, root, page_dir),
        "blocks": [("plan parameters", _dump(p.params)), ("plan provenance", _dump(p.provenance)),
                   ("plan summary", _dump(p.summary)), ("plan statistics", _dump(p.stats))],
    }


def transitions_context(pv: PresetView) -> dict | None:
    tv = pv.transitions
    if tv is None:
        return None
    m, s, a = tv.info.manifest, tv.summary, tv.audit
    items = [("dataset id", tv.info.dataset_id), ("created", fmt_time(tv.info.created)),
             ("configurations", fmt_cell(m.rows.get("configurations", s.configurations))), ("solved", fmt_cell(tv.n_solved)),
             ("transitions", fmt_cell(m.rows.get("transitions", 0))),
             ("segments / path (mean)", fmt_cell(s.segments_per_path.mean)),
             ("optimal cost median (px)", fmt_cell(s.cost.median))]
    if a.n:
        items += [("A* suboptimal", f"{a.suboptimal} of {a.n} ({pct(a.suboptimal_rate)})"),
                  ("A* max excess", pct(a.max_excess))]
    figs = [behaviour_mix(tv) if tv.behaviour_mix else None,
            segments_chart(tv) if tv.segments is not None and len(tv.segments) else None,
            cost_chart(tv) if tv.cost_hist is not None else None, audit_chart(tv)]
    audit = pd.DataFrame([{"audited": a.n, "suboptimal": a.suboptimal, "suboptimal rate": pct(a.suboptimal_rate),
                           "max excess": pct(a.max_excess),
                           "mean excess when suboptimal": pct(a.mean_excess_when_suboptimal),
                           "mean expansions": a.mean_expansions, "seconds": a.seconds}])
    return {"cards": items, "errors": tv.errors, "charts": [f for f in figs if f is not None],
            "cspace": cspace_chart(tv) if tv.cspace else None, "cspace_source": tv.cspace_source,
            "audit": tbl(audit) if a.n else None,
            "blocks": [("dataset spec", _dump(m.spec)), ("dataset timings (s)", _dump(m.timings_s))]}


def _history(pv: PresetView, variant: str) -> tuple[Chart | None, dict]:
    c = history_chart(pv.history, variant)
    rows = [{"run": short_id(h.run_id), "plan": short_id(h.plan_id), "started": fmt_time(h.started),
             "episodes": sum(s.n for s in h.stats if s.variant == variant),
             **{s.suite: pct(s.rate) for s in h.stats if s.variant == variant}} for h in pv.history[::-1]]
    return c, tbl(pd.DataFrame(rows, dtype=object), left=["run", "plan", "started"])


def validation_context(pv: PresetView) -> dict | None:
    if pv.run is None:
        return None
    vv, r = pv.validation, pv.run
    errors = [e for e in (r.error, None if vv else f"validation run {r.run_id}: {pv.validation_error}") if e]
    primary = vv.primary if vv else "radius"
    hist, hist_table = _history(pv, primary)
    out = {"errors": errors + (vv.errors if vv else []), "cards": None, "suites": None, "charts": [],
           "no_heat": False, "history": hist, "history_table": hist_table,
           "blocks": [(f"run {SUMMARY}", _dump(r.summary))],
           "provenance": provenance_context(r.stats()), "ladder": ladder_context(r, r.stats())}
    if vv is None:
        return out
    mp = vv.metrics[vv.metrics.variant == vv.primary]
    out["cards"] = [("run id", short_id(r.run_id)), ("plan id", short_id(r.plan_id)), ("started", fmt_time(r.started)),
                    ("finished", fmt_time(r.finished)), ("episodes", fmt_cell(len(vv.metrics))),
                    (f"success ({vv.primary})", pct(mp.success.mean() if len(mp) else None)),
                    ("variants", ", ".join(vv.variants)), ("code version", r.code_version or "–")]
    df = pd.DataFrame([{"variant": s.variant, "suite": s.suite, "episodes": s.n, "successes": s.k,
                        "success rate": pct(s.rate), "95% interval": f"{pct(s.lo)} – {pct(s.hi)}",
                        "median time (s)": s.time_median, "p95 time (s)": s.time_p95,
                        "failures": ", ".join(f"{k} {v}" for k, v in sorted(s.failures.items())) or "–"}
                       for s in vv.stats], dtype=object)
    out["suites"] = tbl(df, left=["variant", "suite", "failures"])
    figs = [success_chart(vv.stats, vv.variants), failures_chart(vv.stats, vv.variants),
            heatmap_chart(vv.heat, vv.primary) if vv.heat else None, time_chart(vv.metrics, vv.primary), motion_chart(r)]
    out["charts"], out["no_heat"] = [f for f in figs if f is not None], not vv.heat
    return out


def _episode_json(ep: TracedEpisode, tau: float, box: float, r: float) -> dict:
    t, n = ep.trace, len(ep.trace)
    idx = np.arange(n)
    if n > MAX_TRACE_FRAMES:
        idx = np.unique(np.r_[np.linspace(0, n - 1, MAX_TRACE_FRAMES).astype(int), n - 1])
    s = t.iloc[idx]

    def rounded(c, nd, bad):  # on Python floats: a numpy scalar per frame was most of the episodes' time
        a = s[c].to_numpy(float)
        return [round(v, nd) if ok else bad for v, ok in zip(a.tolist(), np.isfinite(a).tolist())]

    def col(c, nd=1):
        return rounded(c, nd, 0.0)

    dist = rounded("distance", 1, None)
    res = "✓" if ep.success else "✗ " + ep.failure
    goal = [round(float(g), 2) for g in ep.goal] if all(map(math.isfinite, ep.goal)) else None
    return {"key": ep.key, "label": f"{ep.suite} #{ep.config_index} · {ep.variant} · {res}", "suite": ep.suite,
            "variant": ep.variant, "config_index": ep.config_index, "success": ep.success, "failure": ep.failure,
            "time_s": ep.time_s, "arena": [float(x) for x in ep.arena], "map": list(MAP_BOUNDS), "goal": goal,
            "tau": tau, "box": box, "r": r, "t": col("t", 2), "rx": col("robot_x"), "ry": col("robot_y"),
            "rh": col("heading_deg"), "bx": col("box_x"), "by": col("box_y"), "b": s.behaviour.to_numpy(int).tolist(),
            "sbm": s.sbm.to_numpy(int).tolist(), "dbm": s.dbm.to_numpy(int).tolist(), "d": dist, "frames_total": ep.frames_total}


def _episode_charts(vv: ValidationView, tau: float, box: float, r: float) -> list[Chart]:
    samples = [x for x in vv.episodes if x.success]
    fails = [x for x in vv.episodes if not x.success]
    out = []
    if samples:
        out.append(episodes_chart(
            "episodes-sample", samples, f"Sample successful episodes ({len(samples)} of "
            f"{int(vv.metrics.success.sum())} successes, seeded)",
            "Like the paper's Fig. 7: robot path (blue), box path (brown), goal (green star, circle: success "
            "radius), start pose hollow, end pose filled; dashed: the paper's map. Look for direct pushes.",
            tau, box, r))
    if fails:
        more = f" (first {len(fails)} of {vv.failures_traced} traced)" if vv.failures_traced > len(fails) else ""
        out.append(episodes_chart(
            "episodes-failures", fails, f"Failed episodes{more}: {vv.failures_total} failures in the run",
            "Every traced failure: where the robot lost the box, got stuck against a wall or circled. "
            "Replay one below to see which DBM fired.", tau, box, r))
    return out


def episodes_context(pv: PresetView) -> dict | None:
    vv = pv.validation
    if vv is None:
        return None
    if not vv.episodes:
        return {"data": [], "run_id": vv.run.run_id}
    ph = vv.run.physics
    tau, box, r = float(ph.limits.tau), float(ph.body.box_side), float(ph.body.robot_radius)
    data = [_episode_json(x, tau, box, r) for x in vv.episodes]
    un = vv.untraced_failures
    return {"data": data, "run_id": vv.run.run_id, "charts": _episode_charts(vv, tau, box, r),
            "no_failures": vv.failures_total == 0, "limit": vv.failures_shown,
            "untraced": tbl(un.head(500), left=["variant", "suite", "failure"]) if len(un) else None,
            "initial": next((i for i, x in enumerate(vv.episodes) if not x.success), 0),
            "chips": [(b, BEHAVIOUR_COLOURS[b]) for b in BEHAVIOURS],
            "json": json.dumps(data, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")}


# --------------------------------------------------------------------------
# pages
# --------------------------------------------------------------------------

NAV = [("#summary", "Achieves"), ("#plan", "Plan"), ("#transitions", "Transitions"), ("#validation", "Validation"), ("#episodes", "Episodes"),
       ("index.html", "All presets")]


def render_preset(pv: PresetView, root: Path, page_dir: Path, built_by: str = "") -> str:
    """The page of one preset, written into ``page_dir`` (links to data-dir files are relative to it)."""
    ids = []
    if pv.dataset:
        ids.append({"what": "dataset", "id": pv.dataset.dataset_id, "when": fmt_time(pv.dataset.created)})
    if pv.plan:
        var = f", variant {pv.plan.variant}" if pv.plan.variant else ""
        ids.append({"what": "plan", "id": short_id(pv.plan.plan_id), "when": fmt_time(pv.plan.created) + var})
    if pv.run:
        ids.append({"what": "validation run", "id": pv.run.run_id, "when": fmt_time(pv.run.started)})
    plan = plan_context(pv, root, page_dir)
    return ENV.get_template("preset.html.j2").render(
        title=f"rplan dashboard · {pv.name}", css=CSS, nav=NAV, name=pv.name, ids=ids, plan=plan,
        plan_note=pv.plan_note, transitions=transitions_context(pv), validation=validation_context(pv),
        episodes=episodes_context(pv), first=first_screen_context(pv, root), replay_js=REPLAY_JS,
        built_by=built_by, damaged=pv.damaged)


def _index_row(pv: PresetView, built: set[str]) -> dict:
    d, p, r = pv.dataset, pv.plan, pv.run
    prov = []
    if d:
        prov.append(f"spec {d.manifest.spec_hash or '–'}, code {d.manifest.code_version or '–'}")
    if p and p.code_version:
        prov.append(f"plan code {p.code_version}")
    if r and r.code_version:
        prov.append(f"run code {r.code_version}")
    return {
        "name": pv.name, "slug": slug(pv.name), "built": pv.name in built, "provenance": prov,
        "dataset": d and {"dataset_id": d.dataset_id, "created": fmt_time(d.created),
                          "transitions": fmt_cell(d.rows.get("transitions", 0))},
        "plan": p and {"id": short_id(p.plan_id), "variant": p.variant, "created": fmt_time(p.created),
                       "size": f"{fmt_cell(p.n_dbms)} DBMs, {fmt_cell(p.n_filter_states)} filter states",
                       "variants": len(pv.variants)},
        "run": r and {"run_id": r.run_id, "started": fmt_time(r.started),
                      "finished": fmt_time(r.finished) if r.finished else None, "rate": r.overall(),
                      "count": len(pv.runs)},
    }


def render_index(cat: DataDirView, views: list[PresetView], built: set[str], built_by: str = "") -> str:
    runs = pd.DataFrame([{"run": short_id(r.run_id), "plan": short_id(r.plan_id), "preset": r.preset or "–",
                          "started": fmt_time(r.started), "finished": fmt_time(r.finished)} for r in cat.runs[::-1]])
    return ENV.get_template("index.html.j2").render(
        title="rplan dashboard", css=CSS, nav=[], rows=[_index_row(pv, built) for pv in views], errors=cat.errors,
        runs=tbl(runs, left=list(runs.columns)) if len(runs) else None, root=str(cat.root), built_by=built_by)

