"""Page assembly: self-contained static HTML (inline CSS, SVG and script).

Nothing here reads artefacts: it turns the views of :mod:`dashboards.data`
into markup, calling :mod:`dashboards.charts` for the figures.
"""

from __future__ import annotations

import json
import math
from html import escape
from typing import Any, Iterable

import numpy as np
import pandas as pd

from . import charts
from .assets import CSS, REPLAY_JS
from .data import (BEHAVIOURS, MAP_BOUNDS, MAX_TRACE_FRAMES, PAPER_TABLE1, Catalogue, Episode, PresetView,
                   ValidationView, fmt_time, is_baseline, short_id, slug)


def e(x: Any) -> str:
    return escape("" if x is None else str(x))


def _json_script(obj: Any, id_: str) -> str:
    s = json.dumps(obj, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    return f'<script type="application/json" id="{id_}">{s}</script>'


def page(title: str, header: str, body: str, nav: Iterable[tuple[str, str]] = (), scripts: str = "") -> str:
    nav_html = "".join(f'<a href="{e(h)}">{e(t)}</a>' for h, t in nav)
    return (
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
        "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n"
        # no network at all: everything is inline; forbid any fetch the markup might imply
        "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; img-src data:; "
        "style-src 'unsafe-inline'; script-src 'unsafe-inline'\">\n"
        f"<title>{e(title)}</title>\n<style>{CSS}</style>\n</head>\n<body>\n"
        f"<header class=\"top\">{header}</header>\n"
        + (f"<nav class=\"sections\">{nav_html}</nav>\n" if nav_html else "")
        + f"<main>\n{body}\n</main>\n{scripts}\n</body>\n</html>\n"
    )


def missing(what: str, detail: str, key: str) -> str:
    return (f'<div class="panel missing" data-missing="{e(key)}"><strong>{e(what)}: not run yet</strong>'
            f"{detail}</div>")


def error_panel(msg: str) -> str:
    return f'<div class="panel error">{e(msg)}</div>'


def figure(c: charts.Chart | None, wide: bool = False) -> str:
    if c is None:
        return ""
    return (f'<figure class="chart{" wide" if wide else ""}" data-chart="{e(c.name)}">{c.svg}'
            f"<figcaption>{e(c.caption)}</figcaption></figure>")


def cards(items: Iterable[tuple[str, Any]]) -> str:
    return '<div class="cards">' + "".join(
        f'<div class="card"><div class="v">{e(v)}</div><div class="k">{e(k)}</div></div>' for k, v in items) + "</div>"


def table(df: pd.DataFrame, left: Iterable[str] = (), cls: str = "data", row_cls=None) -> str:
    left = set(left)
    head = "".join(f'<th class="{"l" if c in left else ""}">{e(c)}</th>' for c in df.columns)
    rows = []
    for i, r in enumerate(df.itertuples(index=False)):
        rc = row_cls(i, r) if row_cls else ""
        rows.append(f'<tr class="{rc}">' + "".join(
            f'<td class="{"l" if c in left else ""}">{e(_fmt(v))}</td>' for c, v in zip(df.columns, r)) + "</tr>")
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def _fmt(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            return "–"
        return f"{v:,.3g}" if abs(v) < 1000 else f"{v:,.0f}"
    if isinstance(v, (int, np.integer)):
        return f"{int(v):,}"
    return "–" if v is None else str(v)


def _pct(x: float | None) -> str:
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}%"


def _json_block(title: str, obj: Any) -> str:
    if not obj:
        return ""
    txt = json.dumps(obj, indent=2, sort_keys=True, default=str)
    return f"<details><summary>{e(title)}</summary><pre class=\"mono\">{e(txt)}</pre></details>"


# --------------------------------------------------------------------------
# sections of a preset page
# --------------------------------------------------------------------------


def _variant_label(pv: PresetView) -> str:
    """How the page names the plan's variant: ``radius (default variant)`` for a plan set's default."""
    v = pv.plan.variant if pv.plan else None
    if pv.plan_set is not None:
        return f"{v or 'default'} (default variant)"
    return v or "–"


def variants_block(pv: PresetView) -> str:
    """The plan set's other variants, each named by its variant (they are not the plan)."""
    if not pv.variants:
        return ""
    rows = [{"variant": name, "plan id": short_id(v.plan_id) if v else "(not readable)",
             "SBMs": v.n_sbms if v else None, "DBMs": v.n_dbms if v else None,
             "filter states": int(v.dbms.n_prototypes.sum()) if v and len(v.dbms) else None,
             "created": fmt_time(v.created) if v else "–"} for name, v in pv.variants.items()]
    sid = (pv.plan_set or {}).get("set_id") or "–"
    return (f"<h3>Other variants of plan set <code>{e(sid)}</code></h3>"
            '<p class="muted">Alternative consolidations of the same back-tracked tree; the plan above is the '
            "set's default variant (<code>rplan plan show latest</code>); these are shown with <code>--variant "
            "NAME</code>.</p>" + '<div data-table="variants">'
            + table(pd.DataFrame(rows, dtype=object), left=["variant", "plan id"]) + "</div>")


def plan_section(pv: PresetView) -> str:
    p = pv.plan
    pid = f' data-plan-id="{e(p.plan_id)}"' if p is not None else ""
    out = [f'<section class="section" id="plan" data-section="plan"{pid}><h2>Plan</h2>']
    if p is None:
        note = f"<p>{e(pv.plan_note)}</p>" if pv.plan_note else ""
        out.append(missing("Plan", f"<p>No plan of preset <code>{e(pv.name)}</code> under <code>plans/</code> yet. "
                           f"The plan stage (back-tracking and consolidation) writes one; then rebuild the "
                           f"dashboard.</p>{note}", "plan"))
        return "".join(out) + "</section>"
    if p.error:
        out.append(error_panel(p.error))
    if pv.plan_note:
        out.append(f'<p class="muted" data-note="plan">{e(pv.plan_note)}</p>')
    n_proto = int(p.dbms.n_prototypes.sum()) if len(p.dbms) else 0
    out.append(cards([("plan id", short_id(p.plan_id)), ("variant", _variant_label(pv)),
                      ("created", fmt_time(p.created)), ("SBMs", p.n_sbms),
                      ("DBMs", f"{p.n_dbms:,}"), ("filter states", f"{n_proto:,}"),
                      ("dataset", p.dataset_id or "–"), ("code version", p.code_version or "–")]))
    out.append(f'<p class="muted">plan <code id="plan-id">{e(p.plan_id)}</code> in <code>{e(p.dir.name)}/</code>, '
               f"read with {e(p.loaded_with)}</p>")
    if p.n_sbms:
        out.append('<div class="grid wide">' + figure(charts.bm_tree(p), wide=True) + "</div>")
    else:
        out.append(error_panel("this plan has no SBMs (empty table 1)"))
    # Table 1 beside the paper's
    t = p.table1
    before = "dbms_before" in t.columns
    k = max(len(t), len(PAPER_TABLE1))
    rows = []
    for i in range(k):
        mine = int(t.dbms.iloc[i]) if i < len(t) else None
        paper = PAPER_TABLE1[i] if i < len(PAPER_TABLE1) else None
        row = {"SBM": int(t.sbm.iloc[i]) if i < len(t) else i + 1}
        if before:
            row["before consolidation"] = int(t.dbms_before.iloc[i]) if i < len(t) else None
        row.update({"this plan (DBMs)": mine, "paper (DBMs)": paper,
                    "difference": (mine - paper) if mine is not None and paper is not None else None})
        rows.append(row)
    tot = {"SBM": "total"}
    if before:
        tot["before consolidation"] = int(t.dbms_before.sum())
    tot.update({"this plan (DBMs)": int(t.dbms.sum()), "paper (DBMs)": sum(PAPER_TABLE1),
                "difference": int(t.dbms.sum()) - sum(PAPER_TABLE1)})
    rows.append(tot)
    df = pd.DataFrame(rows, dtype=object)
    out.append("<h3>Table 1: DBMs per SBM, this plan beside the paper's</h3>")
    out.append('<div class="side"><div data-table="table1">'
               + table(df, left=["SBM"])
               + "</div>" + figure(charts.table1_chart(p)) + "</div>")
    if pv.name not in ("paper", "paper-sample"):
        out.append('<p class="muted">The paper\'s Table 1 is for its own sample of the 120 x 80 px map; compare '
                   'with presets <code>paper</code> and <code>paper-sample</code>.</p>')
    if p.comparison is not None and not p.comparison.empty:
        out.append("<h3>Consolidation variants</h3>")
        out.append('<div class="side">' + table(p.comparison.head(50), left=[p.comparison.columns[0]])
                   + figure(charts.comparison_chart(p.comparison)) + "</div>")
    out.append(variants_block(pv))
    out.append(_json_block("plan parameters", p.params))
    out.append(_json_block("plan provenance", p.provenance))
    out.append(_json_block("plan summary", p.summary))
    out.append(_json_block("plan statistics", p.stats))
    return "".join(out) + "</section>"


def transitions_section(pv: PresetView) -> str:
    out = ['<section class="section" id="transitions" data-section="transitions"><h2>Transitions</h2>']
    tv = pv.transitions
    if tv is None:
        out.append(missing("Transitions dataset", f"<p>No transitions dataset of preset <code>{e(pv.name)}</code> "
                           f"under <code>transitions/</code> yet: run <code>rplan build --spec {e(pv.name)}</code>.</p>",
                           "transitions"))
        return "".join(out) + "</section>"
    m = tv.info.manifest
    rows = tv.info.rows
    seg = (tv.summary.get("segments_per_path") or {})
    cost = (tv.summary.get("cost") or {})
    a = tv.audit or {}
    items = [("dataset id", tv.info.dataset_id), ("created", fmt_time(tv.info.created)),
             ("configurations", f"{rows.get('configurations', tv.summary.get('configurations', 0)):,}"),
             ("solved", f"{tv.n_solved:,}"), ("transitions", f"{rows.get('transitions', 0):,}"),
             ("segments / path (mean)", seg.get("mean", "–")), ("optimal cost median (px)", cost.get("median", "–"))]
    if a.get("n"):
        items.append(("A* suboptimal", f"{a.get('suboptimal', 0)} of {a['n']} ({_pct(a.get('suboptimal_rate'))})"))
        items.append(("A* max excess", _pct(a.get("max_excess"))))
    out.append(cards(items))
    for err in tv.errors:
        out.append(error_panel(err))
    figs = [charts.behaviour_mix(tv) if tv.behaviour_mix else None,
            charts.segments_chart(tv) if tv.segments is not None and len(tv.segments) else None,
            charts.cost_chart(tv) if tv.cost_hist is not None else None,
            charts.audit_chart(tv)]
    out.append('<div class="grid">' + "".join(figure(f) for f in figs if f is not None) + "</div>")
    if tv.cspace:
        out.append("<h3>Configuration space</h3>")
        out.append('<div class="grid wide">' + figure(charts.cspace_chart(tv), wide=True) + "</div>")
    if a:
        audit = {k: v for k, v in a.items()}
        out.append("<h3>The paper's A* heuristic against the exact optimum</h3>")
        out.append(table(pd.DataFrame([{"audited": audit.get("n"), "suboptimal": audit.get("suboptimal"),
                                        "suboptimal rate": _pct(audit.get("suboptimal_rate")),
                                        "max excess": _pct(audit.get("max_excess")),
                                        "mean excess when suboptimal": _pct(audit.get("mean_excess_when_suboptimal")),
                                        "mean expansions": audit.get("mean_expansions"),
                                        "seconds": audit.get("seconds")}])))
    out.append(_json_block("dataset spec", m.get("spec")))
    out.append(_json_block("dataset timings (s)", m.get("timings_s")))
    return "".join(out) + "</section>"


def validation_section(pv: PresetView) -> str:
    out = ['<section class="section" id="validation" data-section="validation"><h2>Validation</h2>']
    vv = pv.validation
    if pv.run is None:
        what = f"for plan <code>{e(short_id(pv.plan.plan_id))}</code>" if pv.plan else f"for preset <code>{e(pv.name)}</code>"
        out.append(missing("Validation", f"<p>No validation run {what} under <code>validation/</code> yet. The "
                           "validation stage replays the plan in pymunk physics and writes "
                           "<code>validation/&lt;plan_id&gt;/&lt;run_id&gt;/</code>.</p>", "validation"))
        return "".join(out) + "</section>"
    if vv is None:
        out.append(error_panel(f"validation run {pv.run.run_id}: {pv.validation_error}"))
        out.append(history_block(pv))
        return "".join(out) + "</section>"
    r = vv.run
    mp = vv.metrics[vv.metrics.variant == vv.primary]
    out.append(cards([("run id", short_id(r.run_id)), ("plan id", short_id(r.plan_id)), ("started", fmt_time(r.started)),
                      ("finished", fmt_time(r.finished)), ("episodes", f"{len(vv.metrics):,}"),
                      (f"success ({vv.primary})", f"{_pct(mp.success.mean() if len(mp) else None)}"),
                      ("variants", ", ".join(vv.variants)), ("code version", r.code_version or "–")]))
    for err in vv.errors:
        out.append(error_panel(err))
    df = pd.DataFrame([{"variant": s.variant, "suite": s.suite, "episodes": s.n, "successes": s.k,
                        "success rate": _pct(s.rate), "95% interval": f"{_pct(s.lo)} – {_pct(s.hi)}",
                        "median time (s)": s.time_median, "p95 time (s)": s.time_p95,
                        "failures": ", ".join(f"{k} {v}" for k, v in sorted(s.failures.items())) or "–"}
                       for s in vv.stats])
    out.append('<div data-table="suites">' + table(df, left=["variant", "suite", "failures"]) + "</div>")
    figs = [charts.success_chart(vv.stats, vv.variants), charts.failures_chart(vv.stats, vv.variants),
            charts.heatmap_chart(vv.heat, vv.primary) if vv.heat else None, charts.time_chart(vv.metrics, vv.primary)]
    out.append('<div class="grid">' + "".join(figure(f) for f in figs if f is not None) + "</div>")
    if not vv.heat:
        out.append('<p class="muted">No start positions in this run\'s metrics (robot_x, robot_y): no heat map.</p>')
    out.append(history_block(pv, vv.primary))
    out.append(_json_block("run summary.json", r.summary))
    return "".join(out) + "</section>"


def history_block(pv: PresetView, variant: str | None = None) -> str:
    out = ["<h3>History across validation runs</h3>"]
    variant = variant or "plan"
    c = charts.history_chart(pv.history, variant)
    if c is None:
        out.append(missing("History", "<p>No validation run with readable metrics yet.</p>", "history"))
    else:
        out.append('<div class="grid wide">' + figure(c, wide=True) + "</div>")
        df = pd.DataFrame([{"run": short_id(h.run_id), "plan": short_id(h.plan_id), "started": fmt_time(h.started),
                            "episodes": sum(s.n for s in h.stats),
                            **{s.suite: _pct(s.rate) for s in h.stats if s.variant == variant or
                               (not is_baseline(s.variant) and not any(t.variant == variant for t in h.stats))}}
                           for h in pv.history[::-1]])
        out.append(f"<details><summary>all {len(pv.history)} runs</summary>{table(df, left=['run', 'plan', 'started'])}"
                   "</details>")
    return "".join(out)


def _episode_json(ep: Episode, tau: float, box: float, r: float) -> dict:
    t = ep.trace
    n = len(t)
    idx = np.arange(n)
    if n > MAX_TRACE_FRAMES:
        idx = np.unique(np.r_[np.linspace(0, n - 1, MAX_TRACE_FRAMES).astype(int), n - 1])
    s = t.iloc[idx]

    def col(c, nd=1):
        return [round(float(v), nd) if np.isfinite(v) else 0.0 for v in s[c].to_numpy(float)]

    dist = [None if not np.isfinite(v) else round(float(v), 1) for v in s.distance.to_numpy(float)]
    res = ("✓" if ep.success else "✗ " + ep.failure)
    return {"key": ep.key, "label": f"{ep.suite} #{ep.config_index} · {ep.variant} · {res}", "suite": ep.suite,
            "variant": ep.variant, "config_index": ep.config_index, "success": ep.success, "failure": ep.failure,
            "time_s": ep.time_s if ep.time_s is not None and math.isfinite(ep.time_s) else None,
            "arena": [float(x) for x in ep.arena], "map": list(MAP_BOUNDS),
            "goal": [round(float(g), 2) for g in ep.goal] if ep.goal and all(map(math.isfinite, ep.goal)) else None, "tau": tau, "box": box, "r": r,
            "t": col("t", 2), "rx": col("robot_x"), "ry": col("robot_y"), "rh": col("heading_deg"),
            "bx": col("box_x"), "by": col("box_y"), "b": [int(v) for v in s.behaviour],
            "sbm": [int(v) for v in s.sbm], "dbm": [int(v) for v in s.dbm], "d": dist, "frames_total": ep.frames_total}


def _physics(vv: ValidationView) -> tuple[float, float, float]:
    from .data import _first  # local: a helper of the data layer

    s = vv.run.summary
    tau = _first(s, "physics.tau", "params.tau", "physics_params.tau", "spec.physics.tau") or 5.0
    box = _first(s, "physics.box_side", "params.box_side", "physics_params.box_side") or 16.0
    r = _first(s, "physics.robot_radius", "params.robot_radius", "physics_params.robot_radius") or 7.0
    return float(tau), float(box), float(r)


def episodes_section(pv: PresetView) -> tuple[str, str]:
    """(section html, scripts html)."""
    out = ['<section class="section" id="episodes" data-section="episodes"><h2>Episodes</h2>']
    vv = pv.validation
    if vv is None:
        out.append(missing("Episodes", "<p>Episodes come from a validation run's traces; there is none yet.</p>",
                           "episodes"))
        return "".join(out) + "</section>", ""
    if not vv.episodes:
        out.append(missing("Episode traces", f"<p>Run <code>{e(vv.run.run_id)}</code> recorded no traces "
                           "(<code>traces/</code> is empty or missing).</p>", "episodes"))
        return "".join(out) + "</section>", ""
    tau, box, r = _physics(vv)
    samples = [x for x in vv.episodes if x.success]
    fails = [x for x in vv.episodes if not x.success]
    if samples:
        out.append(figure(charts.episodes_chart(
            "episodes-sample", samples, f"Sample successful episodes ({len(samples)} of "
            f"{int(vv.metrics.success.sum())} successes, seeded)",
            "Like the paper's Fig. 7: robot path (blue), box path (brown), goal (green star, circle: success "
            "radius), start pose hollow, end pose filled; dashed: the paper's map. Look for direct pushes.",
            tau, box, r)))
    if fails:
        more = (f" (first {len(fails)} of {vv.failures_traced} traced)" if vv.failures_traced > len(fails) else "")
        out.append(figure(charts.episodes_chart(
            "episodes-failures", fails, f"Failed episodes{more}: {vv.failures_total} failures in the run",
            "Every traced failure: where the robot lost the box, got stuck against a wall or circled. "
            "Replay one below to see which DBM fired.", tau, box, r)))
    elif vv.failures_total == 0:
        out.append('<p class="ok">No failures in this run.</p>')
    if len(vv.untraced_failures):
        out.append(f"<details><summary>{len(vv.untraced_failures)} failures not drawn (no trace or over the "
                   f"{len(fails)}-panel limit)</summary>"
                   + table(vv.untraced_failures.head(500), left=["variant", "suite", "failure"]) + "</details>")
    # replay
    data = [_episode_json(x, tau, box, r) for x in vv.episodes]
    initial = next((i for i, x in enumerate(vv.episodes) if not x.success), 0)
    opts = "".join(f'<option value="{i}">{e(d["label"])}</option>' for i, d in enumerate(data))
    out.append("<h3>Replay an episode</h3>")
    out.append(
        f'<div class="replay" id="replay" data-state="paused" data-initial="{initial}">'
        '<div><div class="controls">'
        f'<select id="replay-select" aria-label="episode">{opts}</select>'
        '<button id="replay-play" type="button">▶ play</button>'
        '<input id="replay-scrub" type="range" min="0" max="0" value="0" step="1" aria-label="tick">'
        '<select id="replay-speed" aria-label="speed"><option value="1">1×</option><option value="2" selected>2×'
        '</option><option value="5">5×</option><option value="10">10×</option></select></div>'
        '<canvas id="replay-canvas" width="720" height="470"></canvas></div>'
        '<div class="readout"><div id="replay-result"></div><div id="replay-tick">tick –</div>'
        '<div id="replay-time">t = –</div><div>behaviour: <span id="replay-behaviour">–</span></div>'
        '<div id="replay-dbm">–</div><div id="replay-distance">–</div><div id="replay-pose">–</div>'
        '<p class="muted">Space: play/pause; ← →: step one tick. The strip under the arena shows the behaviour '
        'fired at each tick (colour) and the SBM it came from (numbers).</p>'
        + "".join(f'<div><span class="chip" style="background:{charts.BEHAVIOUR_COLOURS[b]}"></span>{b}</div>'
                  for b in BEHAVIOURS)
        + "</div></div>")
    scripts = _json_script(data, "episode-data") + f"<script>{REPLAY_JS}</script>"
    return "".join(out) + "</section>", scripts


# --------------------------------------------------------------------------
# pages
# --------------------------------------------------------------------------


def render_preset(pv: PresetView, built_by: str = "") -> str:
    ids = []
    if pv.dataset:
        ids.append(f"dataset <code>{e(pv.dataset.dataset_id)}</code> ({e(fmt_time(pv.dataset.created))})")
    if pv.plan:
        var = f", variant {e(pv.plan.variant)}" if pv.plan.variant else ""
        ids.append(f"plan <code>{e(short_id(pv.plan.plan_id))}</code> ({e(fmt_time(pv.plan.created))}{var})")
    if pv.run:
        ids.append(f"validation run <code>{e(pv.run.run_id)}</code> ({e(fmt_time(pv.run.started))})")
    header = (f'<h1>rplan · preset {e(pv.name)}</h1><div class="meta"><a href="index.html">← all presets</a> · '
              + (" · ".join(ids) if ids else "nothing built yet") + "</div>")
    ep_html, scripts = episodes_section(pv)
    body = plan_section(pv) + transitions_section(pv) + validation_section(pv) + ep_html
    body += f'<footer>Static page, no network needed. {e(built_by)}</footer>'
    nav = [("#plan", "Plan"), ("#transitions", "Transitions"), ("#validation", "Validation"), ("#episodes", "Episodes"),
           ("index.html", "All presets")]
    return page(f"rplan dashboard · {pv.name}", header, body, nav, scripts)


def render_index(cat: Catalogue, views: list[PresetView], built: set[str], built_by: str = "") -> str:
    rows = []
    for pv in views:
        link = (f'<a href="{e(slug(pv.name))}.html">{e(pv.name)}</a>' if pv.name in built
                else f"{e(pv.name)} <span class=\"muted\">(page not built)</span>")

        def nr(what):
            return f'<span class="muted" data-missing="{what}">not run yet</span>'

        def a(anchor, text):
            return (f'<a href="{e(slug(pv.name))}.html#{anchor}"><code>{e(text)}</code></a>' if pv.name in built
                    else f"<code>{e(text)}</code>")

        d = pv.dataset
        dcell = (f"{a('transitions', d.dataset_id)}<br>{e(fmt_time(d.created))}<br>"
                 f"{d.rows.get('transitions', 0):,} transitions" if d else nr("transitions"))
        p = pv.plan
        pcell = (f"{a('plan', short_id(p.plan_id))}" + (f" ({e(p.variant)})" if p.variant else "")
                 + f"<br>{e(fmt_time(p.created))}<br>{p.n_sbms} SBMs, {p.n_dbms:,} DBMs"
                 + (f"<br>+ {len(pv.variants)} variant(s)" if pv.variants else "") if p else nr("plan"))
        r = pv.run
        if r is not None:
            rate = _overall(r)
            rcell = (f"{a('validation', r.run_id)}<br>{e(fmt_time(r.started))}"
                     + (f" → {e(fmt_time(r.finished))}" if r.finished else "")
                     + (f"<br>success {rate}" if rate else "") + f"<br>{len(pv.runs)} run(s) in history")
        else:
            rcell = nr("validation")
        prov = []
        if d:
            prov.append(f"spec {e(d.manifest.get('spec_hash', '–'))}, code {e(d.manifest.get('code_version', '–'))}")
        if p and p.code_version:
            prov.append(f"plan code {e(p.code_version)}")
        if r and r.code_version:
            prov.append(f"run code {e(r.code_version)}")
        rows.append(f"<tr><td class=\"l\">{link}</td><td class=\"l\">{dcell}</td><td class=\"l\">{pcell}</td>"
                    f"<td class=\"l\">{rcell}</td><td class=\"l mono\">{'<br>'.join(prov) or '–'}</td></tr>")
    tbl = ('<table class="data index"><thead><tr><th class="l">preset</th><th class="l">transitions dataset</th>'
           '<th class="l">plan (rplan plan show latest)</th><th class="l">latest validation run</th><th class="l">provenance</th>'
           f"</tr></thead><tbody>{''.join(rows)}</tbody></table>")
    body = ("<section class=\"section\" id=\"presets\" data-section=\"index\"><h2>Presets</h2>" + tbl + "</section>")
    bad = [p for p in cat.plans if p.error and p.preset is None]
    if bad:
        body += ("<section class=\"section\"><h2>Artefacts that could not be read</h2>"
                 + "".join(error_panel(f"{p.dir}: {p.error}") for p in bad) + "</section>")
    if cat.runs:
        df = pd.DataFrame([{"run": short_id(r.run_id), "plan": short_id(r.plan_id), "preset": r.preset or "–",
                            "started": fmt_time(r.started), "finished": fmt_time(r.finished)} for r in cat.runs[::-1]])
        body += ("<section class=\"section\"><h2>All validation runs</h2>"
                 + table(df, left=list(df.columns)) + "</section>")
    body += f"<footer>Data dir <code>{e(cat.root)}</code>. Static pages, no network needed. {e(built_by)}</footer>"
    header = "<h1>rplan dashboard</h1><div class=\"meta\">The plan, its data and its validation, per preset</div>"
    return page("rplan dashboard", header, body)


def _overall(r) -> str | None:
    from .data import load_metrics

    m, _ = load_metrics(r)
    if m is None or m.empty:
        return None
    vs = [v for v in m.variant.unique() if not is_baseline(v)] or list(m.variant.unique())
    from .data import order_variants

    v = order_variants(vs)[0]
    g = m[m.variant == v]
    return f"{g.success.mean():.1%} of {len(g)} ({v})"
