"""Inline CSS and JavaScript of the dashboard pages (no files to ship, no network)."""

CSS = r"""
:root { --fg:#1f2328; --muted:#59636e; --line:#d1d9e0; --bg:#ffffff; --panel:#f6f8fa; --accent:#0072B2;
        --ok:#1a7f37; --bad:#b42318; --warn:#9a6700; }
* { box-sizing: border-box; }
body { margin:0; font: 14px/1.45 -apple-system, "Segoe UI", "DejaVu Sans", "Liberation Sans", Arial, sans-serif;
       color:var(--fg); background:var(--bg); }
header.top { background:#24292f; color:#fff; padding:14px 24px; }
header.top h1 { margin:0 0 4px; font-size:20px; }
header.top .meta { color:#c9d1d9; font-size:12px; }
header.top a { color:#9ecbff; }
nav.sections { position:sticky; top:0; z-index:5; background:#fff; border-bottom:1px solid var(--line);
               padding:6px 24px; display:flex; gap:18px; flex-wrap:wrap; }
nav.sections a { color:var(--accent); text-decoration:none; font-weight:600; }
main { max-width:1320px; margin:0 auto; padding:8px 24px 48px; }
section.section { border-top:2px solid var(--line); margin-top:26px; padding-top:6px; }
section.section > h2 { font-size:19px; margin:10px 0 8px; }
h3 { font-size:15px; margin:18px 0 6px; }
.grid { display:grid; grid-template-columns: repeat(auto-fit, minmax(430px, 1fr)); gap:16px; align-items:start; }
.grid.wide { grid-template-columns: 1fr; }
figure.chart { margin:0; background:#fff; border:1px solid var(--line); border-radius:6px; padding:8px; }
figure.chart svg { display:block; margin:0 auto; }
figure.chart figcaption { color:var(--muted); font-size:12px; margin-top:4px; }
.panel { background:var(--panel); border:1px solid var(--line); border-radius:6px; padding:10px 14px; }
.panel.missing { border:2px dashed #afb8c1; background:#fbfbfc; color:var(--muted); padding:18px; }
.panel.missing strong { color:var(--fg); font-size:15px; display:block; margin-bottom:4px; }
.panel.error { border-color:#f5c2c0; background:#fff5f5; color:var(--bad); }
.cards { display:flex; flex-wrap:wrap; gap:12px; margin:8px 0; }
.card { background:var(--panel); border:1px solid var(--line); border-radius:6px; padding:8px 12px; min-width:150px; }
.card .v { font-size:20px; font-weight:700; }
.card .k { color:var(--muted); font-size:12px; }
table.data { border-collapse:collapse; font-size:12.5px; margin:6px 0; }
table.data th, table.data td { border:1px solid var(--line); padding:3px 8px; text-align:right; }
table.data th { background:var(--panel); }
table.data td.l, table.data th.l { text-align:left; }
table.data tr.diff td { background:#fff8c5; }
.side { display:flex; gap:18px; flex-wrap:wrap; align-items:flex-start; }
.ok { color:var(--ok); font-weight:600; } .bad { color:var(--bad); font-weight:600; }
code, .mono { font-family: "DejaVu Sans Mono", Menlo, Consolas, monospace; font-size:12px; }
details { margin:6px 0; } summary { cursor:pointer; color:var(--accent); }
.replay { display:flex; gap:16px; flex-wrap:wrap; align-items:flex-start; }
.replay canvas { border:1px solid var(--line); border-radius:6px; background:#fff; width:720px; max-width:100%; }
.replay .controls { display:flex; gap:8px; align-items:center; flex-wrap:wrap; margin:6px 0; }
.replay .controls input[type=range] { width:360px; max-width:60vw; }
.replay button { font:inherit; padding:3px 12px; border:1px solid var(--line); border-radius:5px; background:#fff;
                 cursor:pointer; min-width:70px; }
.replay .readout { font-family:"DejaVu Sans Mono", Menlo, monospace; font-size:12.5px; background:var(--panel);
                   border:1px solid var(--line); border-radius:6px; padding:8px 12px; flex:0 1 380px; min-width:280px; }
.side > figure.chart { flex:1 1 520px; }
.replay .readout div { margin:2px 0; }
.chip { display:inline-block; width:10px; height:10px; border-radius:2px; margin-right:5px; vertical-align:middle; }
table.index td .muted, .muted { color:var(--muted); }
footer { color:var(--muted); font-size:12px; border-top:1px solid var(--line); margin-top:32px; padding-top:8px; }
"""

REPLAY_JS = r"""
(function () {
  "use strict";
  var dataEl = document.getElementById("episode-data");
  var root = document.getElementById("replay");
  if (!dataEl || !root) { return; }
  var episodes = JSON.parse(dataEl.textContent);
  var BEH = ["forward", "turn_left", "turn_right"];
  var COL = {"forward": "#0072B2", "turn_left": "#E69F00", "turn_right": "#009E73", "stop": "#555555"};
  var canvas = document.getElementById("replay-canvas");
  var ctx = canvas.getContext("2d");
  var sel = document.getElementById("replay-select");
  var play = document.getElementById("replay-play");
  var scrub = document.getElementById("replay-scrub");
  var speedSel = document.getElementById("replay-speed");
  var out = {
    tick: document.getElementById("replay-tick"), time: document.getElementById("replay-time"),
    beh: document.getElementById("replay-behaviour"), dbm: document.getElementById("replay-dbm"),
    dist: document.getElementById("replay-distance"), pose: document.getElementById("replay-pose"),
    result: document.getElementById("replay-result")
  };
  var ep = null, i = 0, timer = null, t0 = 0, wall0 = 0;
  var W = 720, H = 470, STRIP = 46, view = null;

  function behName(c) { return c >= 0 && c < BEH.length ? BEH[c] : "stop"; }

  function setupCanvas() {
    var dpr = window.devicePixelRatio || 1;
    canvas.width = Math.round(W * dpr); canvas.height = Math.round(H * dpr);
    canvas.style.height = "auto";
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  }

  function fit() {
    var a = ep.arena, pad = 14, h = H - STRIP - 8;
    var s = Math.min((W - 2 * pad) / (a[2] - a[0]), (h - 2 * pad) / (a[3] - a[1]));
    var ox = (W - s * (a[2] - a[0])) / 2, oy = (h - s * (a[3] - a[1])) / 2;
    view = {s: s, x: function (x) { return ox + (x - a[0]) * s; }, y: function (y) { return oy + (a[3] - y) * s; }};
  }

  function trail(xs, ys, upto, colour, width) {
    ctx.beginPath();
    ctx.strokeStyle = colour; ctx.lineWidth = width;
    for (var k = 0; k <= upto; k++) {
      var px = view.x(xs[k]), py = view.y(ys[k]);
      if (k === 0) { ctx.moveTo(px, py); } else { ctx.lineTo(px, py); }
    }
    ctx.stroke();
  }

  function draw() {
    var a = ep.arena, m = ep.map, s = view.s, n = ep.t.length;
    ctx.clearRect(0, 0, W, H);
    ctx.fillStyle = "#fbfbfb"; ctx.fillRect(view.x(a[0]), view.y(a[3]), (a[2] - a[0]) * s, (a[3] - a[1]) * s);
    ctx.strokeStyle = "#444"; ctx.lineWidth = 2;
    ctx.strokeRect(view.x(a[0]), view.y(a[3]), (a[2] - a[0]) * s, (a[3] - a[1]) * s);
    ctx.setLineDash([5, 4]); ctx.strokeStyle = "#999"; ctx.lineWidth = 1;
    ctx.strokeRect(view.x(m[0]), view.y(m[3]), (m[2] - m[0]) * s, (m[3] - m[1]) * s);
    ctx.setLineDash([]);
    if (ep.goal) {
      ctx.beginPath(); ctx.fillStyle = "rgba(0,158,115,0.25)"; ctx.strokeStyle = "#009E73";
      ctx.arc(view.x(ep.goal[0]), view.y(ep.goal[1]), Math.max(3, ep.tau * s), 0, 2 * Math.PI);
      ctx.fill(); ctx.stroke();
      ctx.fillStyle = "#009E73"; ctx.font = "12px sans-serif";
      ctx.fillText("goal", view.x(ep.goal[0]) + ep.tau * s + 3, view.y(ep.goal[1]) - 3);
    }
    trail(ep.bx, ep.by, i, "rgba(160,82,45,0.8)", 2);
    trail(ep.rx, ep.ry, i, "rgba(0,114,178,0.7)", 1.5);
    // box (axis-aligned: the trace has no box angle)
    var hb = ep.box / 2 * s;
    ctx.fillStyle = "rgba(160,82,45,0.85)"; ctx.strokeStyle = "#5b2e14"; ctx.lineWidth = 1;
    ctx.fillRect(view.x(ep.bx[i]) - hb, view.y(ep.by[i]) - hb, 2 * hb, 2 * hb);
    ctx.strokeRect(view.x(ep.bx[i]) - hb, view.y(ep.by[i]) - hb, 2 * hb, 2 * hb);
    // robot with heading
    var b = ep.b[i], colour = COL[behName(b)] || "#333";
    var cx = view.x(ep.rx[i]), cy = view.y(ep.ry[i]), r = ep.r * s, h = ep.rh[i] * Math.PI / 180;
    ctx.beginPath(); ctx.fillStyle = "#ffffff"; ctx.strokeStyle = colour; ctx.lineWidth = 3;
    ctx.arc(cx, cy, r, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(cx, cy); ctx.lineTo(cx + 1.7 * r * Math.cos(h), cy - 1.7 * r * Math.sin(h));
    ctx.strokeStyle = "#222"; ctx.lineWidth = 2; ctx.stroke();
    // behaviour strip: which behaviour (colour) and SBM (number) fired at each tick
    var y0 = H - STRIP, x0 = 10, w = W - 20;
    for (var k = 0; k < n; k++) {
      ctx.fillStyle = COL[behName(ep.b[k])] || "#999";
      ctx.fillRect(x0 + w * k / n, y0 + 4, Math.max(1, w / n + 0.5), 16);
    }
    ctx.fillStyle = "#333"; ctx.font = "10px sans-serif";
    var last = null, lastX = -1e9;
    for (var k2 = 0; k2 < n; k2++) {
      var xk = x0 + w * k2 / n;
      if (ep.sbm[k2] !== last && ep.sbm[k2] >= 0 && xk - lastX >= 16) {
        ctx.fillText("" + ep.sbm[k2], xk, y0 + 34); lastX = xk;
      }
      last = ep.sbm[k2];
    }
    ctx.fillText("SBM", x0 - 8 + w, y0 + 44);
    var cxp = x0 + w * (i + 0.5) / n;
    ctx.strokeStyle = "#000"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.moveTo(cxp, y0); ctx.lineTo(cxp, y0 + 24); ctx.stroke();
    // readout
    out.tick.textContent = "tick " + (i + 1) + " / " + n;
    out.time.textContent = "t = " + ep.t[i].toFixed(1) + " s of " + ep.t[n - 1].toFixed(1) + " s";
    out.beh.innerHTML = '<span class="chip" style="background:' + colour + '"></span>' + behName(b);
    out.dbm.textContent = ep.sbm[i] >= 0 ? ("SBM " + ep.sbm[i] + " · DBM " + ep.dbm[i]) : "(no DBM: not a plan policy)";
    out.dist.textContent = (ep.d[i] === null) ? "filter distance –" : ("filter distance " + ep.d[i].toFixed(1) + " px");
    out.pose.textContent = "robot (" + ep.rx[i].toFixed(0) + ", " + ep.ry[i].toFixed(0) + ") px, " +
      ep.rh[i].toFixed(0) + "°; box (" + ep.bx[i].toFixed(0) + ", " + ep.by[i].toFixed(0) + ") px";
    scrub.value = i;
    root.setAttribute("data-tick", String(i));
  }

  function stop() {
    if (timer !== null) { clearInterval(timer); timer = null; }
    play.textContent = "▶ play"; root.setAttribute("data-state", "paused");
  }

  function start() {
    if (i >= ep.t.length - 1) { i = 0; }
    t0 = ep.t[i]; wall0 = performance.now();
    play.textContent = "❚❚ pause"; root.setAttribute("data-state", "playing");
    timer = setInterval(function () {
      var speed = parseFloat(speedSel.value) || 1;
      var target = t0 + (performance.now() - wall0) / 1000 * speed;
      var n = ep.t.length;
      while (i < n - 1 && ep.t[i + 1] <= target) { i++; }
      draw();
      if (i >= n - 1) { stop(); }
    }, 33);
  }

  function load(k) {
    stop();
    ep = episodes[k]; i = 0;
    scrub.max = String(ep.t.length - 1); scrub.value = "0";
    out.result.innerHTML = ep.success ? '<span class="ok">success</span>' + (ep.time_s !== null ? " in " + ep.time_s.toFixed(1) + " s" : "")
      : '<span class="bad">failed: ' + ep.failure + "</span>";
    if (ep.frames_total > ep.t.length) {
      out.result.innerHTML += ' <span class="muted">(' + ep.t.length + " of " + ep.frames_total + " ticks kept)</span>";
    }
    fit(); draw();
  }

  play.addEventListener("click", function () { if (timer === null) { start(); } else { stop(); } });
  scrub.addEventListener("input", function () { i = parseInt(scrub.value, 10) || 0; if (timer !== null) { t0 = ep.t[i]; wall0 = performance.now(); } draw(); });
  sel.addEventListener("change", function () { load(parseInt(sel.value, 10) || 0); });
  speedSel.addEventListener("change", function () { if (timer !== null) { t0 = ep.t[i]; wall0 = performance.now(); } });
  document.addEventListener("keydown", function (e) {
    if (e.target && (e.target.tagName === "SELECT" || e.target.tagName === "INPUT")) { return; }
    if (e.key === " ") { e.preventDefault(); play.click(); }
    if (e.key === "ArrowRight") { stop(); i = Math.min(ep.t.length - 1, i + 1); draw(); }
    if (e.key === "ArrowLeft") { stop(); i = Math.max(0, i - 1); draw(); }
  });
  setupCanvas();
  var pick = parseInt(root.getAttribute("data-initial") || "0", 10) || 0;
  sel.value = String(pick);
  load(pick);
  root.setAttribute("data-ready", "1");
})();
"""
