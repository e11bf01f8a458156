// A recording's figures up to the frame shown, computed in the page from its frames (a live
// run's come from the bridge, deploy/viewer/live.py, which sees every frame since the start):
// time per guide state (the union over guides, as world/metrics.py: a state counts while at
// least one guide is in it; at frame resolution) and the distortion of the workers since the
// first frame with every guide in "movement" (Υ = (1/N) Σ_i Σ_{j≠i} | |x_ij(t_s)| − |x_ij(t)| |).

export class StateClock {
  constructor(meta) {
    this.guides = meta.roles.map((r, i) => (r === "guide" ? i : -1)).filter((i) => i >= 0);
    this.reset(meta);
  }
  reset(meta) {
    this.meta = meta;
    this.seconds = new Map(); // label -> s
    this.lastTime = null;
    this.lastPresent = [];
  }
  // add the frame at time t (frames in time order)
  add(t, codes) {
    if (this.lastTime !== null && t > this.lastTime) {
      for (const c of this.lastPresent) {
        const name = this.meta.labels[c];
        this.seconds.set(name, (this.seconds.get(name) || 0) + (t - this.lastTime));
      }
    }
    const present = new Set();
    for (const i of this.guides) if (codes[i]) present.add(codes[i]);
    this.lastPresent = [...present].filter((c) => this.meta.labels[c] !== "done");
    this.lastTime = t;
  }
  allIn(codes, label) {
    if (!this.guides.length) return false;
    const c = this.meta.labels.indexOf(label);
    return c > 0 && this.guides.every((i) => codes[i] === c);
  }
}

export function workerIndex(meta) {
  return meta.roles.map((r, i) => (r === "worker" ? i : -1)).filter((i) => i >= 0);
}

export function distortion(ws, xs0, ys0, xs, ys) {
  const n = ws.length;
  if (n < 2) return 0;
  let sum = 0;
  for (let a = 0; a < n; a++) {
    const i = ws[a];
    for (let b = a + 1; b < n; b++) {
      const j = ws[b];
      const d0 = Math.hypot(xs0[j] - xs0[i], ys0[j] - ys0[i]);
      const d1 = Math.hypot(xs[j] - xs[i], ys[j] - ys[i]);
      const d = Math.abs(d0 - d1);
      if (Number.isFinite(d)) sum += d;
    }
  }
  return (2 * sum) / n;
}

export function centroidOf(ws, xs, ys) {
  let sx = 0, sy = 0, k = 0;
  for (const i of ws) {
    if (Number.isFinite(xs[i]) && Number.isFinite(ys[i])) { sx += xs[i]; sy += ys[i]; k++; }
  }
  return k ? [sx / k, sy / k] : null;
}

// The workers' outline as the shape check sees it (agents/shapecheck.py, `outline`): per sector
// of `sectors` around the worker centroid, the q-th percentile (numpy's linear interpolation)
// of the distances of the workers within ±halfWidth of its angle. [[x, y], ...] in m, CCW from +x.
export function outline(ws, xs, ys, sectors = 72, halfWidth = Math.PI / 24, q = 90) {
  const c = centroidOf(ws, xs, ys);
  if (!c) return [];
  const ang = [], dist = [];
  for (const i of ws) {
    if (!Number.isFinite(xs[i]) || !Number.isFinite(ys[i])) continue;
    const dx = xs[i] - c[0], dy = ys[i] - c[1];
    ang.push(Math.atan2(dy, dx)); dist.push(Math.hypot(dx, dy));
  }
  const out = [];
  for (let s = 0; s < sectors; s++) {
    const a = (s * 2 * Math.PI) / sectors, sel = [];
    for (let k = 0; k < ang.length; k++) {
      const off = ((((ang[k] - a + Math.PI) % (2 * Math.PI)) + 2 * Math.PI) % (2 * Math.PI)) - Math.PI;
      if (Math.abs(off) < halfWidth) sel.push(dist[k]);
    }
    let r = 0;
    if (sel.length) {
      sel.sort((u, v) => u - v);
      const pos = (q / 100) * (sel.length - 1), lo = Math.floor(pos), hi = Math.min(lo + 1, sel.length - 1);
      r = sel[lo] + (sel[hi] - sel[lo]) * (pos - lo);
    }
    out.push([c[0] + r * Math.cos(a), c[1] + r * Math.sin(a)]);
  }
  return out;
}
