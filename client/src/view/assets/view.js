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

// Canvas sizes, measured once and again on resize (reading a layout box every frame forces
// a layout each time).
const sizes = new Map();
window.addEventListener("resize", () => sizes.clear());
function fit(canvas) {
  let r = sizes.get(canvas);
  if (!r) {
    const b = canvas.getBoundingClientRect();
    r = { width: b.width, height: b.height };
    sizes.set(canvas, r);
  }
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(r.width * dpr)), h = Math.max(1, Math.round(r.height * dpr));
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  // Opaque: the browser composites it without blending.
  const ctx = canvas.getContext("2d", { alpha: false });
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

// Each plot's axes (grid, labels, legend) drawn once into an offscreen canvas and copied at
// every frame; drawn again only when the range or the size changes. Text and grid lines
// drawn anew at 30 frames a second were most of the page's cost in a browser without a GPU.
const axesCache = new Map();
function axes(id, w, h, lo, hi, labels, L, R, T, B) {
  const key = [w, h, lo, hi].join(",");
  const c = axesCache.get(id);
  if (c && c.key === key) return c.canvas;
  const dpr = window.devicePixelRatio || 1;
  const canvas = document.createElement("canvas");
  canvas.width = Math.round(w * dpr); canvas.height = Math.round(h * dpr);
  const ctx = canvas.getContext("2d", { alpha: false });
  ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, canvas.width, canvas.height);
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  const y = v => T + (hi - v) / (hi - lo) * (h - T - B);
  const x = s => L + s / WINDOW_S * (w - L - R);
  ctx.strokeStyle = "#e3e6ea"; ctx.fillStyle = "#556"; ctx.font = "11px sans-serif"; ctx.lineWidth = 1;
  for (const v of niceTicks(lo, hi, 5)) {
    ctx.beginPath(); ctx.moveTo(L, y(v)); ctx.lineTo(w - R, y(v)); ctx.stroke();
    ctx.fillText(v.toFixed(Math.abs(hi - lo) < 5 ? 2 : 1), 2, y(v) + 4);
  }
  for (let s = 0; s <= WINDOW_S; s++) ctx.fillText(s === WINDOW_S ? "now" : `-${WINDOW_S - s} s`, x(s) - (s === WINDOW_S ? 22 : 10), h - 4);
  labels.forEach((l, i) => { ctx.fillStyle = COLORS[i % COLORS.length]; ctx.fillText(l, L + 8 + i * 120, T + 12); });
  axesCache.set(id, { key, canvas });
  return canvas;
}

// A range that moves in whole steps of its own grid, so that the axes stay put while the
// values wander inside it.
function steadyRange(lo, hi) {
  if (!isFinite(lo)) return [0, 1];
  const span = Math.max(hi - lo, 0.5);
  const step0 = span / 5, mag = Math.pow(10, Math.floor(Math.log10(step0)));
  const step = [1, 2, 5, 10].map(m => m * mag).find(s => s >= step0);
  return [Math.floor(lo / step - 0.25) * step, Math.ceil(hi / step + 0.25) * step];
}

// A time plot of `names` over the window ending at `now`.
function timePlot(id, names, labels, now) {
  const { ctx, w, h } = fit(document.getElementById(id));
  const L = 52, R = 8, T = 6, B = 20;
  let lo = Infinity, hi = -Infinity;
  for (const n of names) for (const v of (series[n] || { v: [] }).v) { if (v < lo) lo = v; if (v > hi) hi = v; }
  [lo, hi] = steadyRange(lo, hi);
  const x = t => L + (t - (now - WINDOW_S)) / WINDOW_S * (w - L - R);
  const y = v => T + (hi - v) / (hi - lo) * (h - T - B);
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.drawImage(axes(id, w, h, lo, hi, labels, L, R, T, B), 0, 0);
  const dpr = window.devicePixelRatio || 1;
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  names.forEach((n, i) => {
    const s = series[n]; if (!s || s.t.length === 0) return;
    ctx.strokeStyle = COLORS[i % COLORS.length]; ctx.lineWidth = 1; ctx.beginPath();
    // One vertical stroke per pixel column (its first, lowest, highest and last values), not
    // a segment per sample: the same picture for far fewer path points, which is what a
    // browser without a GPU pays for.
    let col = -1, first = 0, vlo = 0, vhi = 0, last = 0, started = false;
    const flush = () => {
      if (col < 0) return;
      if (!started) { ctx.moveTo(col, y(first)); started = true; } else ctx.lineTo(col, y(first));
      // The column's extremes only where they span a pixel.
      if (y(vlo) - y(vhi) > 1) { ctx.lineTo(col, y(vlo)); ctx.lineTo(col, y(vhi)); }
      if (last !== first) ctx.lineTo(col, y(last));
    };
    for (let k = 0; k < s.t.length; k++) {
      const X = Math.round(x(s.t[k])), v = s.v[k];
      if (X !== col) { flush(); col = X; first = vlo = vhi = last = v; }
      else { if (v < vlo) vlo = v; if (v > vhi) vhi = v; last = v; }
    }
    flush();
    ctx.stroke();
  });
}

function histogram(counts, bucketUs, period_us) {
  const { ctx, w, h } = fit(document.getElementById("p-hist"));
  const L = 40, R = 8, T = 6, B = 20;
  ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, w, h);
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

// The text of the page is written only when it changes: each write costs a layout and a
// paint, which a browser without a GPU pays for in software (BENCHMARKS.md).
const shown = new Map();
function set(id, text, cls) {
  const key = text + "|" + (cls === undefined ? "" : cls);
  if (shown.get(id) === key) return;
  shown.set(id, key);
  const e = document.getElementById(id);
  e.textContent = text;
  if (cls !== undefined) e.className = cls;
}
function badge(id, text, cls) { set(id, text, "badge " + (cls || "")); }
// The numbers change every tick; read by people, they are written 4 times a second, and the
// histogram redrawn once a second. The plots are redrawn at every frame.
const NUMBERS_EVERY_MS = 250, HISTOGRAM_EVERY_MS = 1000;
let numbersAt = 0, histogramAt = 0;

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
  const ms = performance.now();
  timePlot("p-opening", ["opening", "opening_set"], ["measured", "setpoint"], now);
  timePlot("p-left", ["left.measured", "left.reference", "left.setpoint"], ["measured", "reference", "setpoint"], now);
  timePlot("p-right", ["right.measured", "right.reference", "right.setpoint"], ["measured", "reference", "setpoint"], now);
  timePlot("p-volts", ["left.command_v", "left.feedforward_v", "right.command_v", "right.feedforward_v"], ["left cmd", "left ff", "right cmd", "right ff"], now);
  view.draws++;
  if (ms - histogramAt >= HISTOGRAM_EVERY_MS) {
    histogramAt = ms;
    histogram(f.interval_counts, f.interval_bucket_us, 1e6 / s.rate_hz);
  }
  badge("mode", "mode " + s.mode + (s.shaping ? " (shaped)" : ""), s.mode === "off" ? "warn" : "ok");
  badge("fault", s.fault ? "fault: " + s.fault : "no fault", s.fault ? "bad" : "ok");
  badge("rt", s.realtime ? "real time" : "NOT real time", s.realtime ? "ok" : "bad");
  badge("lifecycle", s.lifecycle, s.lifecycle === "running" ? "ok" : "warn");
  if (ms - numbersAt < NUMBERS_EVERY_MS) return;
  numbersAt = ms;
  set("n-tick", String(s.tick));
  set("n-late", [s.lateness_p50_us, s.lateness_p99_us, s.lateness_p999_us, s.lateness_max_us].map(v => v.toFixed(1)).join(" / "));
  set("n-missed", String(s.missed_periods));
  set("n-cmds", `${s.commands_accepted} / ${s.commands_rejected}`);
  set("n-lost", `${f.lost_batches} / ${f.lost_ticks}`);
  set("n-frames", `${view.frames} / ${view.skipped}`);
  set("n-rt", s.rt_missing.length ? s.rt_missing.join(", ") : "none");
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
      // The daemon's modes, from its vocabulary; HAC/LAC first chosen, as the paper's.
      const sel = document.getElementById("mode-select");
      if (!sel.options.length) {
        for (const name of m.modes) sel.add(new Option(name, name));
        if (m.modes.includes("hac-lac")) sel.value = "hac-lac";
      }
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
