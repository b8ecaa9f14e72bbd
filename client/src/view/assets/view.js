// microgrip's live page (gripctl view, docs/view.md): frames arrive over /ws at the page
// rate; each plot keeps WINDOW_S of decimated samples and redraws when a frame arrives.
// Plain canvas: no library, nothing fetched from elsewhere. `window.view` is what the tests
// (tests/view.rs, headless Chromium) read.
"use strict";
const WINDOW_S = 5;
const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"];
const view = { frames: 0, draws: 0, skipped: 0, lastSeq: 0, lastTick: 0, replies: [], hello: null, state: null };
window.view = view;

// Series: name -> {t: [], v: []}; trimmed to the window on each frame.
const series = {};
function push(name, ts, vs) {
  const s = series[name] || (series[name] = { t: [], v: [] });
  for (let i = 0; i < ts.length; i++) { s.t.push(ts[i]); s.v.push(vs[i]); }
}
function trim(now) {
  for (const s of Object.values(series)) {
    let k = 0;
    while (k < s.t.length && s.t[k] < now - WINDOW_S) k++;
    if (k > 0) { s.t.splice(0, k); s.v.splice(0, k); }
  }
}

function fit(canvas) {
  const r = canvas.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(r.width * dpr)), h = Math.max(1, Math.round(r.height * dpr));
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return { ctx, w: r.width, h: r.height };
}

function niceTicks(lo, hi, n) {
  const span = hi - lo || 1;
  const step0 = span / n, mag = Math.pow(10, Math.floor(Math.log10(step0)));
  const step = [1, 2, 5, 10].map(m => m * mag).find(s => s >= step0);
  const out = [];
  for (let x = Math.ceil(lo / step) * step; x <= hi + 1e-12; x += step) out.push(x);
  return out;
}

// A time plot of `names` over the window ending at `now`.
function timePlot(id, names, labels, now) {
  const { ctx, w, h } = fit(document.getElementById(id));
  const L = 52, R = 8, T = 6, B = 20;
  ctx.clearRect(0, 0, w, h);
  let lo = Infinity, hi = -Infinity;
  for (const n of names) for (const v of (series[n] || { v: [] }).v) { if (v < lo) lo = v; if (v > hi) hi = v; }
  if (!isFinite(lo)) { lo = 0; hi = 1; }
  const pad = (hi - lo) * 0.08 || 0.5; lo -= pad; hi += pad;
  const x = t => L + (t - (now - WINDOW_S)) / WINDOW_S * (w - L - R);
  const y = v => T + (hi - v) / (hi - lo) * (h - T - B);
  ctx.strokeStyle = "#e3e6ea"; ctx.fillStyle = "#556"; ctx.font = "11px sans-serif"; ctx.lineWidth = 1;
  for (const v of niceTicks(lo, hi, 5)) {
    ctx.beginPath(); ctx.moveTo(L, y(v)); ctx.lineTo(w - R, y(v)); ctx.stroke();
    ctx.fillText(v.toFixed(Math.abs(hi - lo) < 5 ? 2 : 1), 2, y(v) + 4);
  }
  for (let s = 0; s <= WINDOW_S; s++) ctx.fillText(s === WINDOW_S ? "now" : `-${WINDOW_S - s} s`, x(now - WINDOW_S + s) - (s === WINDOW_S ? 22 : 10), h - 4);
  names.forEach((n, i) => {
    const s = series[n]; if (!s || s.t.length === 0) return;
    ctx.strokeStyle = COLORS[i % COLORS.length]; ctx.lineWidth = 1.4; ctx.beginPath();
    for (let k = 0; k < s.t.length; k++) { const X = x(s.t[k]), Y = y(s.v[k]); k ? ctx.lineTo(X, Y) : ctx.moveTo(X, Y); }
    ctx.stroke();
    ctx.fillStyle = COLORS[i % COLORS.length]; ctx.fillText(labels[i], L + 8 + i * 120, T + 12);
  });
}

function histogram(counts, bucketUs, period_us) {
  const { ctx, w, h } = fit(document.getElementById("p-hist"));
  const L = 40, R = 8, T = 6, B = 20;
  ctx.clearRect(0, 0, w, h);
  const n = counts.length, maxLog = Math.log10(Math.max(10, ...counts));
  const bw = (w - L - R) / n;
  ctx.fillStyle = "#1f77b4";
  for (let i = 0; i < n; i++) {
    if (!counts[i]) continue;
    const hh = Math.log10(counts[i] + 1) / maxLog * (h - T - B);
    ctx.fillRect(L + i * bw, h - B - hh, Math.max(1, bw - 0.5), hh);
  }
  ctx.fillStyle = "#556"; ctx.font = "11px sans-serif";
  for (let us = 0; us < (n - 1) * bucketUs - 10; us += 25) ctx.fillText(`${us}`, L + us / bucketUs * bw - 6, h - 4);
  ctx.fillText(`≥${(n - 1) * bucketUs} µs`, w - R - 44, h - 4);
  ctx.fillText("log count", 2, T + 10);
  ctx.strokeStyle = "#d62728"; ctx.beginPath();
  const xp = L + period_us / bucketUs * bw; ctx.moveTo(xp, T); ctx.lineTo(xp, h - B); ctx.stroke();
}

function badge(id, text, cls) { const e = document.getElementById(id); e.textContent = text; e.className = "badge " + (cls || ""); }
function set(id, text) { document.getElementById(id).textContent = text; }

function onFrame(f) {
  if (view.lastSeq && f.seq > view.lastSeq + 1) view.skipped += f.seq - view.lastSeq - 1;
  view.lastSeq = f.seq; view.frames++;
  const t = f.t_s;
  if (t.length) view.lastTick = f.tick[f.tick.length - 1];
  push("opening", t, f.opening_um); push("opening_set", t, f.opening_setpoint_um);
  for (const arm of ["left", "right"]) {
    const a = f[arm];
    push(arm + ".measured", t, a.measured_um); push(arm + ".reference", t, a.reference_um);
    push(arm + ".setpoint", t, a.setpoint_um); push(arm + ".command_v", t, a.command_v);
    push(arm + ".feedforward_v", t, a.feedforward_v);
  }
  const now = t.length ? t[t.length - 1] : (series.opening && series.opening.t.length ? series.opening.t[series.opening.t.length - 1] : 0);
  trim(now);
  const s = f.state; view.state = s;
  badge("mode", "mode " + s.mode + (s.shaping ? " (shaped)" : ""), s.mode === "off" ? "warn" : "ok");
  badge("fault", s.fault ? "fault: " + s.fault : "no fault", s.fault ? "bad" : "ok");
  badge("rt", s.realtime ? "real time" : "NOT real time", s.realtime ? "ok" : "bad");
  badge("lifecycle", s.lifecycle, s.lifecycle === "running" ? "ok" : "warn");
  set("n-tick", String(s.tick));
  set("n-late", [s.lateness_p50_us, s.lateness_p99_us, s.lateness_p999_us, s.lateness_max_us].map(v => v.toFixed(1)).join(" / "));
  set("n-missed", String(s.missed_periods));
  set("n-cmds", `${s.commands_accepted} / ${s.commands_rejected}`);
  set("n-lost", `${f.lost_batches} / ${f.lost_ticks}`);
  set("n-frames", `${view.frames} / ${view.skipped}`);
  set("n-rt", s.rt_missing.length ? s.rt_missing.join(", ") : "none");
  timePlot("p-opening", ["opening", "opening_set"], ["measured", "setpoint"], now);
  timePlot("p-left", ["left.measured", "left.reference", "left.setpoint"], ["measured", "reference", "setpoint"], now);
  timePlot("p-right", ["right.measured", "right.reference", "right.setpoint"], ["measured", "reference", "setpoint"], now);
  timePlot("p-volts", ["left.command_v", "left.feedforward_v", "right.command_v", "right.feedforward_v"], ["left cmd", "left ff", "right cmd", "right ff"], now);
  histogram(f.interval_counts, f.interval_bucket_us, 1e6 / s.rate_hz);
  view.draws++;
}

let socket = null, nextId = 1;
const pending = {};
function send(op, extra) {
  if (!socket || socket.readyState !== 1) { set("reply", "not connected"); return; }
  const id = nextId++;
  pending[id] = op;
  socket.send(JSON.stringify(Object.assign({ id, op }, extra || {})));
}
function onReply(r) {
  view.replies.push(r);
  const op = pending[r.id] || "?"; delete pending[r.id];
  set("reply", r.ok ? `${op}: accepted, tick ${r.effective_tick}` : `${op}: ${r.error}`);
  document.getElementById("reply").style.color = r.ok ? "#1f7a3a" : "#b3261e";
}

function connect() {
  socket = new WebSocket(`ws://${location.host}/ws`);
  socket.onopen = () => badge("conn", "connected", "ok");
  socket.onclose = () => { badge("conn", "disconnected", "bad"); setTimeout(connect, 1000); };
  socket.onmessage = ev => {
    const m = JSON.parse(ev.data);
    if (m.op === "frame") onFrame(m);
    else if (m.op === "reply") onReply(m);
    else if (m.op === "hello") {
      view.hello = m;
      set("gripper", m.gripper + " — viewed by " + m.viewer);
      const o = document.getElementById("open-um"), c = document.getElementById("close-um");
      if (!o.value) o.value = (m.rest_gap_um - 2).toFixed(1);
      if (!c.value) c.value = (m.rest_gap_um - 10).toFixed(1);
      for (const b of document.querySelectorAll("#controls button")) b.disabled = !m.can_command;
      if (!m.can_command) set("reply", "read-only: " + (m.read_only_because || ""));
    } else if (m.op === "ended") { badge("conn", "ended: " + (m.why || ""), "bad"); }
  };
}

document.getElementById("set-mode").onclick = () => send("mode", { mode: document.getElementById("mode-select").value });
document.getElementById("open").onclick = () => send("open", { opening_um: parseFloat(document.getElementById("open-um").value) });
document.getElementById("close").onclick = () => send("open", { opening_um: parseFloat(document.getElementById("close-um").value) });
document.getElementById("stop").onclick = () => send("stop");
document.getElementById("clear-fault").onclick = () => send("clear_fault");
connect();
