// The smartswarm viewer page: a recording (timeline, play, scrub) or a live run (WebSocket).
// Data formats: deploy/viewer/data.py. A small API for tests and scripts is window.viewer.

import { View, drawFrame, labelColours, ROLE_COLOURS } from "./draw.js";
import { StateClock, distortion, workerIndex, centroidOf, outline } from "./figures.js";

const $ = (id) => document.getElementById(id);
const canvas = $("arena");
const ctx = canvas.getContext("2d");
const view = new View(canvas);
const params = new URLSearchParams(location.search);

const S = {
  meta: null, live: false, k: 0, n: 0,
  frames: null, codes: null,            // recording: Float32Array k*n*3, Uint8Array k*n
  frame: 0, simTime: 0, playing: false, speed: 10,
  xs: new Float64Array(0), ys: new Float64Array(0), th: new Float64Array(0), cur: new Uint8Array(0),
  colours: [], selected: -1, robotsDrawn: 0, dirty: true,
  opts: { links: false, targets: true, ids: false, outline: true },
  clock: null, workers: [], tsFrame: -1, distortion: null, distAt: -1,
  liveStep: null, liveTime: 0, liveFrames: 0, fitted: false, robotState: null, ready: false,
};

// ---- data --------------------------------------------------------------------------------
function setMeta(meta) {
  const first = !S.meta;
  S.meta = meta;
  S.live = meta.mode === "live";
  S.colours = labelColours(meta);
  if (first || !S.clock || S.clock.guides.length !== meta.roles.filter((r) => r === "guide").length) {
    S.clock = new StateClock(meta);
  } else S.clock.meta = meta;
  S.workers = workerIndex(meta);
  $("title").textContent = `${meta.mission || "run"} ${meta.run ? "(" + meta.run + ")" : ""}`;
  $("subtitle").textContent = (S.live ? "live · " : "recording · ") + `${meta.ids.length} robots` +
    (meta.description ? ` · ${meta.description}` : "");
  legend();
  if (S.live) for (const id of ["play", "step-back", "step-fwd", "speed", "timeline"]) $(id).disabled = true;
}

async function loadRecording(meta) {
  const [fr, co] = await Promise.all([fetch("/api/frames"), fetch("/api/codes")]);
  S.frames = new Float32Array(await fr.arrayBuffer());
  S.codes = new Uint8Array(await co.arrayBuffer());
  S.k = meta.frames; S.n = meta.ids.length;
  alloc(S.n);
  // figures at every frame, once: per-state seconds so far, and t_s
  S.stateAt = [];
  for (let f = 0; f < S.k; f++) {
    const c = S.codes.subarray(f * S.n, (f + 1) * S.n);
    S.clock.add(meta.times[f], c);
    S.stateAt.push(new Map(S.clock.seconds));
    if (S.tsFrame < 0 && S.clock.allIn(c, "movement")) S.tsFrame = f;
  }
  const tl = $("timeline");
  tl.max = String(Math.max(0, S.k - 1));
  const t = params.has("t") ? parseFloat(params.get("t")) : 0;
  seekTime(Number.isFinite(t) ? t : 0);
}

function alloc(n) {
  if (S.xs.length === n) return;
  S.xs = new Float64Array(n); S.ys = new Float64Array(n); S.th = new Float64Array(n); S.cur = new Uint8Array(n);
}

function showFrame(f) {
  f = Math.max(0, Math.min(S.k - 1, f | 0));
  S.frame = f;
  const base = f * S.n * 3;
  for (let i = 0; i < S.n; i++) {
    S.xs[i] = S.frames[base + 3 * i]; S.ys[i] = S.frames[base + 3 * i + 1]; S.th[i] = S.frames[base + 3 * i + 2];
  }
  S.cur.set(S.codes.subarray(f * S.n, (f + 1) * S.n));
  $("timeline").value = String(f);
  dirty();
}

function frameAt(t) { // last frame with time <= t
  const times = S.meta.times;
  let lo = 0, hi = times.length - 1;
  if (t <= times[0]) return 0;
  while (lo < hi) { const mid = (lo + hi + 1) >> 1; if (times[mid] <= t + 1e-9) lo = mid; else hi = mid - 1; }
  return lo;
}
function seekTime(t) { S.simTime = t; showFrame(frameAt(t)); }
function seekFrame(f) { showFrame(f); S.simTime = S.meta.times[S.frame]; }

function onLiveFrame(buf) {
  const dv = new DataView(buf);
  const magic = String.fromCharCode(dv.getUint8(0), dv.getUint8(1), dv.getUint8(2), dv.getUint8(3));
  if (magic !== "SSF1") return;
  const step = dv.getUint32(4, true), time = dv.getFloat64(8, true), n = dv.getUint32(16, true);
  const ids = new Int32Array(buf, 24, n);
  const pose = new Float32Array(buf, 24 + 4 * n, 3 * n);
  const codes = new Uint8Array(buf, 24 + 16 * n, n);
  alloc(n); S.n = n;
  for (let i = 0; i < n; i++) { S.xs[i] = pose[3 * i]; S.ys[i] = pose[3 * i + 1]; S.th[i] = pose[3 * i + 2]; }
  S.cur.set(codes);
  S.liveIds = ids;
  S.liveStep = step; S.liveTime = time; S.liveFrames++;
  dirty();
}

function connectLive() {
  const ws = new WebSocket(`ws://${location.host}/ws`);
  ws.binaryType = "arraybuffer";
  ws.onmessage = (ev) => {
    if (typeof ev.data === "string") { setMeta(JSON.parse(ev.data)); dirty(); return; }
    onLiveFrame(ev.data);
  };
  ws.onclose = () => { S.wsClosed = true; dirty(); };
  S.ws = ws;
}

// ---- figures, legend, robot panel -----------------------------------------------------------
function fmt(v, unit = "") { return v === null || v === undefined ? "–" : (typeof v === "number" ? v.toFixed(1) : String(v)) + unit; }

function figures() {
  const m = S.meta, rows = [];
  const now = S.live ? S.liveTime : m.times[S.frame];
  const lf = m.figures || {};  // live: sampled by the bridge since the run's start
  const secs = S.live ? new Map(Object.entries(lf.state_seconds || {})) : S.stateAt[S.frame];
  for (const st of m.guide_states) rows.push([`${st.replace(/_/g, " ")} (s)`, fmt(secs.get(st) ?? null)]);
  // distortion of the workers since t_s, recomputed at most a few times a second
  let ref = null;
  if (S.live) {
    rows.push(["distortion Υ so far (m)", lf.t_s === null || lf.t_s === undefined
      ? "– (not all guides in movement yet)" : `${fmt(lf.distortion)} (since t = ${fmt(lf.t_s)} s)`]);
  } else if (S.tsFrame >= 0 && S.frame >= S.tsFrame) {
    const b = S.tsFrame * S.n * 3, xs0 = new Float64Array(S.n), ys0 = new Float64Array(S.n);
    for (let i = 0; i < S.n; i++) { xs0[i] = S.frames[b + 3 * i]; ys0[i] = S.frames[b + 3 * i + 1]; }
    ref = [xs0, ys0, m.times[S.tsFrame]];
  }
  if (!S.live) {
    // O(N²): while playing, at most four times a second
    if (ref && S.distAt !== S.frame && (!S.playing || performance.now() - (S.distWhen || 0) > 250)) {
      S.distortion = distortion(S.workers, ref[0], ref[1], S.xs, S.ys); S.distAt = S.frame; S.distWhen = performance.now();
    }
    rows.push(["distortion Υ so far (m)", ref ? `${fmt(S.distortion)} (since t = ${fmt(ref[2])} s)` : "– (not all guides in movement yet)"]);
  }
  if (S.live) {
    const p = m.progress || {};
    rows.push(["robot-steps/s", fmt(p.rsps)]);
    rows.push(["step", S.liveStep ?? "–"], ["frames received", S.liveFrames]);
    if (m.ended || S.wsClosed) rows.push(["run", m.ended ? "ended" : "connection closed"]);
  } else {
    const s = m.summary || {};
    rows.push(["robot-steps/s (run)", fmt(s.robot_steps_per_second)]);
    rows.push(["end", s.reason ? `${s.reason}${s.completed ? " (completed)" : ""} at ${fmt(s.sim_seconds, " s")}` : "–"]);
    if (s.distortion && s.distortion.raw !== undefined) rows.push(["distortion Υ (run, m)", fmt(s.distortion.raw)]);
  }
  rows.push(["time (s)", fmt(now)]);
  $("figures").innerHTML = rows.map(([a, b]) => `<tr><td>${a}</td><td>${b}</td></tr>`).join("");
}

function legend() {
  const m = S.meta, out = [];
  out.push(`<div><span class="swatch" style="background:${ROLE_COLOURS.worker}"></span>worker (no mode yet: no CP)</div>`);
  out.push(`<div><span class="swatch tri" style="background:${ROLE_COLOURS.guide}"></span>guide (triangle)</div>`);
  m.labels.forEach((name, i) => {
    if (i === 0) return;
    out.push(`<div><span class="swatch" style="background:${S.colours[i]}"></span>${name.replace(/_/g, " ")}</div>`);
  });
  out.push(`<div><span class="swatch" style="background:#fff;border-color:#55a868"></span>shape target (around the worker centroid)</div>`);
  out.push(`<div><span class="swatch" style="background:rgba(76,114,176,0.2);border-color:#4c72b0"></span>workers' outline (the shape check's)</div>`);
  out.push(`<div><span style="color:#c44e52;font-weight:bold">&times;</span>&nbsp;goal</div>`);
  $("legend").innerHTML = out.join("");
}

async function selectRobot(i) {
  S.selected = i; dirty();
  if (i < 0) { $("robot-head").textContent = "click a robot"; $("robot-state").textContent = ""; S.robotState = null; return; }
  const id = S.live ? S.liveIds[i] : S.meta.ids[i];
  $("robot-head").textContent = `robot ${id} (${S.meta.roles[i]}) · loading…`;
  const r = await fetch(`/api/robot/${id}?frame=${S.frame}`);
  if (!r.ok) { $("robot-head").textContent = `robot ${id}: ${await r.text()}`; return; }
  const st = await r.json();
  S.robotState = st;
  const p = st.pose || {};
  $("robot-head").innerHTML = `<b>robot ${st.id}</b> · ${st.role} · x ${p.x?.toFixed(3) ?? "–"} m, y ${p.y?.toFixed(3) ?? "–"} m, θ ${p.theta?.toFixed(2) ?? "–"} rad` +
    `<br><small>${st.source || ""}, at t = ${fmt(st.time ?? p.time)} s</small>`;
  const show = { status: st.status };
  if (st.stigmergy) {
    const cp = st.stigmergy[String(S.meta.cp_stigmergy)];
    if (cp) show.CPs = Object.fromEntries(Object.entries(cp.entries).filter(([, e]) => !e.deleted).map(([k, e]) => [k, e.value]));
    show.stigmergy = st.stigmergy;
  }
  for (const k of ["swarms", "barriers", "events", "done", "stats"]) if (st[k] !== undefined) show[k] = st[k];
  $("robot-state").textContent = JSON.stringify(show, null, 1);
}

// ---- loop ---------------------------------------------------------------------------------
// An animation frame is requested only when something changed or while playing: an idle page,
// or a live page between two frames, costs the browser nothing.
let lastWall = performance.now(), pending = false;
function dirty() {
  S.dirty = true;
  if (!pending) { pending = true; requestAnimationFrame(tick); }
}
function tick(now) {
  pending = false;
  const dt = Math.min(0.25, (now - lastWall) / 1000); lastWall = now;
  if (S.meta && !S.live && S.playing && S.k) {
    S.simTime += dt * S.speed;
    const end = S.meta.times[S.k - 1];
    if (S.simTime >= end) { S.simTime = end; S.playing = false; $("play").innerHTML = "&#9654;"; }
    const f = frameAt(S.simTime);
    if (f !== S.frame) showFrame(f);
  }
  if (S.meta && S.dirty && S.xs.length === S.meta.roles.length) render();
  if (S.playing) { pending = true; requestAnimationFrame(tick); }
}

function render() {
  S.dirty = false;
  if (!S.fitted && S.xs.length) { view.fit(S.xs, S.ys); S.fitted = true; }
  const stages = S.meta.stages || [];
  const si = S.live ? 0 : (S.meta.stage_of_frame ? S.meta.stage_of_frame[S.frame] : 0);
  S.robotsDrawn = drawFrame(ctx, view, {
    meta: S.meta, xs: S.xs, ys: S.ys, th: S.th, codes: S.cur, colours: S.colours, selected: S.selected,
    opts: S.opts, stage: stages[Math.min(si, stages.length - 1)], centroid: centroidOf(S.workers, S.xs, S.ys),
    outline: S.opts.outline && S.workers.length >= 3 ? (S.outline = outline(S.workers, S.xs, S.ys)) : (S.outline = []),
  });
  canvas.dataset.robotsDrawn = String(S.robotsDrawn);
  canvas.dataset.frame = String(S.frame);
  const t = S.live ? S.liveTime : S.meta.times[S.frame];
  $("clock").textContent = S.live ? `live · step ${S.liveStep ?? "–"} · t = ${t.toFixed(1)} s`
    : `t = ${t.toFixed(1)} s / ${S.meta.times[S.k - 1].toFixed(1)} s · frame ${S.frame + 1}/${S.k}`;
  $("hud").textContent = `${S.robotsDrawn} robots drawn · ${view.scale.toFixed(1)} px/m · drag to pan, wheel to zoom`;
  // the figures table (a DOM update): at most four times a second while frames stream in
  const now = performance.now();
  if (!(S.live || S.playing) || now - (S.figWhen || 0) > 250) { figures(); S.figWhen = now; }
}

// ---- input --------------------------------------------------------------------------------
function nearest(px, py) {
  let best = -1, bd = Infinity;
  for (let i = 0; i < S.xs.length; i++) {
    if (!Number.isFinite(S.xs[i])) continue;
    const [sx, sy] = view.toScreen(S.xs[i], S.ys[i]);
    const d = Math.hypot(sx - px, sy - py);
    if (d < bd) { bd = d; best = i; }
  }
  return bd <= Math.max(10, S.meta.world.radius * view.scale + 4) ? best : -1;
}

let drag = null;
canvas.addEventListener("mousedown", (e) => { drag = { x: e.offsetX, y: e.offsetY, cx: view.cx, cy: view.cy, moved: false }; });
window.addEventListener("mousemove", (e) => {
  if (!drag) return;
  const r = canvas.getBoundingClientRect(), x = e.clientX - r.left, y = e.clientY - r.top;
  if (Math.hypot(x - drag.x, y - drag.y) > 3) drag.moved = true;
  view.cx = drag.cx - (x - drag.x) / view.scale; view.cy = drag.cy + (y - drag.y) / view.scale;
  dirty();
});
window.addEventListener("mouseup", (e) => {
  if (drag && !drag.moved && e.target === canvas) selectRobot(nearest(e.offsetX, e.offsetY));
  drag = null;
});
canvas.addEventListener("wheel", (e) => { e.preventDefault(); view.zoomAt(e.offsetX, e.offsetY, Math.exp(-e.deltaY * 0.0015)); dirty(); }, { passive: false });
window.addEventListener("resize", () => { view.resize(); dirty(); });

function togglePlay() {
  if (S.live) return;
  if (!S.playing && S.frame >= S.k - 1) seekFrame(0);
  S.playing = !S.playing;
  $("play").innerHTML = S.playing ? "&#10074;&#10074;" : "&#9654;";
  lastWall = performance.now();
  dirty();
}
$("play").onclick = togglePlay;
$("step-back").onclick = () => { S.playing = false; $("play").innerHTML = "&#9654;"; seekFrame(S.frame - 1); };
$("step-fwd").onclick = () => { S.playing = false; $("play").innerHTML = "&#9654;"; seekFrame(S.frame + 1); };
$("speed").onchange = (e) => { S.speed = parseFloat(e.target.value); };
$("timeline").oninput = (e) => seekFrame(parseInt(e.target.value, 10));
$("show-links").onchange = (e) => { S.opts.links = e.target.checked; dirty(); };
$("show-targets").onchange = (e) => { S.opts.targets = e.target.checked; dirty(); };
$("show-ids").onchange = (e) => { S.opts.ids = e.target.checked; dirty(); };
$("show-outline").onchange = (e) => { S.opts.outline = e.target.checked; dirty(); };
$("fit").onclick = () => { view.fit(S.xs, S.ys); dirty(); };
window.addEventListener("keydown", (e) => {
  // the timeline (a range input) and the speed box handle their own keys
  if ((e.target.tagName === "INPUT" && e.target.type !== "checkbox") || e.target.tagName === "SELECT") return;
  if (e.key === " ") { e.preventDefault(); togglePlay(); }
  else if (e.key === "ArrowRight") $("step-fwd").click();
  else if (e.key === "ArrowLeft") $("step-back").click();
  else if (e.key === "f") $("fit").click();
  else if (e.key === "l") $("show-links").click();
  else if (e.key === "o") $("show-outline").click();
});

// ---- start --------------------------------------------------------------------------------
window.viewer = {
  get ready() { return S.ready; },
  get robotsDrawn() { return S.robotsDrawn; },
  get frame() { return S.frame; },
  get time() { return S.live ? S.liveTime : S.meta.times[S.frame]; },
  get step() { return S.live ? S.liveStep : S.meta.steps[S.frame]; },
  get liveFrames() { return S.liveFrames; },
  get robotState() { return S.robotState; },
  get meta() { return S.meta; },
  // the workers' outline drawn in the frame shown ([[x m, y m], ...]; empty when off)
  get outline() { return S.outline || []; },
  seekTime(t) { seekTime(t); render(); },
  seekFrame(f) { seekFrame(f); render(); },
  // [id, x m, y m] of every robot in the frame shown
  positions() { return Array.from(S.xs, (x, i) => [S.live ? S.liveIds[i] : S.meta.ids[i], x, S.ys[i]]); },
  // where robot `id` is drawn, in page pixels (for clicking it)
  screenOf(id) {
    const ids = S.live ? Array.from(S.liveIds) : S.meta.ids, i = ids.indexOf(id);
    if (i < 0) return null;
    const [sx, sy] = view.toScreen(S.xs[i], S.ys[i]), r = canvas.getBoundingClientRect();
    return [r.left + sx, r.top + sy];
  },
  // the label (state or mode) and colour robot `id` is drawn with in the frame shown
  drawnAs(id) {
    const ids = S.live ? Array.from(S.liveIds) : S.meta.ids, i = ids.indexOf(id);
    if (i < 0) return null;
    const c = S.cur[i], role = S.meta.roles[i];
    return { label: S.meta.labels[c], colour: S.colours[c] || ROLE_COLOURS[role] || ROLE_COLOURS.robot };
  },
  fit() { view.fit(S.xs, S.ys); render(); },
  select: (id) => selectRobot((S.live ? Array.from(S.liveIds) : S.meta.ids).indexOf(id)),
  options: S.opts,
};

async function main() {
  view.resize();
  const meta = await (await fetch("/api/meta")).json();
  setMeta(meta);
  if (S.live) connectLive();
  else await loadRecording(meta);
  S.ready = true;
  document.body.dataset.ready = "1";
  dirty();
}
main().catch((err) => { $("subtitle").textContent = `error: ${err}`; console.error(err); });
