// Drawing the arena on a 2D canvas: one path per colour, so 1000 robots are a few fill calls.
// World coordinates are metres (y up); the view maps them to CSS pixels (y down).

export const ROLE_COLOURS = { worker: "#7f7f7f", guide: "#111111", robot: "#1f77b4" };
const OTHER = ["#8172b3", "#937860", "#da8bc3", "#64b5cd", "#ccb974", "#2ca02c", "#17becf", "#bcbd22"];

export function labelColours(meta) {
  // a colour per state label: the report's for the guide states, then a palette
  const out = [];
  let k = 0;
  meta.labels.forEach((name, i) => {
    if (i === 0) out.push(null);
    else out.push(meta.colours[name] || OTHER[k++ % OTHER.length]);
  });
  return out;
}

export class View {
  constructor(canvas) {
    this.canvas = canvas;
    this.cx = 0; this.cy = 0; this.scale = 40; // px per metre
    this.dpr = window.devicePixelRatio || 1;
  }
  resize() {
    const r = this.canvas.getBoundingClientRect();
    this.w = Math.max(1, r.width); this.h = Math.max(1, r.height);
    this.canvas.width = Math.round(this.w * this.dpr);
    this.canvas.height = Math.round(this.h * this.dpr);
  }
  toScreen(x, y) { return [this.w / 2 + (x - this.cx) * this.scale, this.h / 2 - (y - this.cy) * this.scale]; }
  toWorld(px, py) { return [this.cx + (px - this.w / 2) / this.scale, this.cy - (py - this.h / 2) / this.scale]; }
  fit(xs, ys) {
    let x0 = Infinity, x1 = -Infinity, y0 = Infinity, y1 = -Infinity;
    for (let i = 0; i < xs.length; i++) {
      if (!Number.isFinite(xs[i]) || !Number.isFinite(ys[i])) continue;
      x0 = Math.min(x0, xs[i]); x1 = Math.max(x1, xs[i]); y0 = Math.min(y0, ys[i]); y1 = Math.max(y1, ys[i]);
    }
    if (!Number.isFinite(x0)) return;
    this.cx = (x0 + x1) / 2; this.cy = (y0 + y1) / 2;
    const span = Math.max(x1 - x0, y1 - y0, 2) + 2;
    this.scale = Math.min(this.w, this.h) / span;
  }
  zoomAt(px, py, factor) {
    const [wx, wy] = this.toWorld(px, py);
    this.scale = Math.min(5000, Math.max(0.5, this.scale * factor));
    this.cx = wx - (px - this.w / 2) / this.scale;
    this.cy = wy + (py - this.h / 2) / this.scale;
  }
}

function grid(ctx, view) {
  const raw = 80 / view.scale; // about 80 px between lines
  const pow = Math.pow(10, Math.floor(Math.log10(raw)));
  const step = [1, 2, 5, 10].map((m) => m * pow).find((s) => s >= raw);
  const [wx0, wy1] = view.toWorld(0, 0);
  const [wx1, wy0] = view.toWorld(view.w, view.h);
  ctx.lineWidth = 1;
  ctx.strokeStyle = "#eee";
  ctx.fillStyle = "#aaa";
  ctx.font = "10px system-ui, sans-serif";
  ctx.beginPath();
  for (let x = Math.ceil(wx0 / step) * step; x <= wx1; x += step) {
    const [sx] = view.toScreen(x, 0); ctx.moveTo(sx, 0); ctx.lineTo(sx, view.h);
  }
  for (let y = Math.ceil(wy0 / step) * step; y <= wy1; y += step) {
    const [, sy] = view.toScreen(0, y); ctx.moveTo(0, sy); ctx.lineTo(view.w, sy);
  }
  ctx.stroke();
  ctx.strokeStyle = "#ccc";
  ctx.beginPath();
  const [ox, oy] = view.toScreen(0, 0);
  ctx.moveTo(ox, 0); ctx.lineTo(ox, view.h); ctx.moveTo(0, oy); ctx.lineTo(view.w, oy);
  ctx.stroke();
  ctx.fillText(`grid ${+step.toPrecision(3)} m`, 6, 12);
}

// Pairs of robots within radio range, by a uniform grid of cells of that size.
export function links(xs, ys, alive, range, cap) {
  const cells = new Map();
  const n = xs.length;
  for (let i = 0; i < n; i++) {
    if (!alive[i]) continue;
    const key = Math.floor(xs[i] / range) * 73856093 ^ Math.floor(ys[i] / range) * 19349663;
    let c = cells.get(key);
    if (!c) cells.set(key, (c = []));
    c.push(i);
  }
  const out = [];
  const r2 = range * range;
  for (let i = 0; i < n && out.length < cap; i++) {
    if (!alive[i]) continue;
    const gx = Math.floor(xs[i] / range), gy = Math.floor(ys[i] / range);
    for (let dx = -1; dx <= 1; dx++) for (let dy = -1; dy <= 1; dy++) {
      const c = cells.get((gx + dx) * 73856093 ^ (gy + dy) * 19349663);
      if (!c) continue;
      for (const j of c) {
        if (j <= i) continue;
        const ex = xs[j] - xs[i], ey = ys[j] - ys[i];
        if (ex * ex + ey * ey <= r2) out.push(i, j);
      }
    }
  }
  return out;
}

// Draw one frame; returns the number of robots drawn (those with a finite pose).
export function drawFrame(ctx, view, s) {
  const { meta, xs, ys, th, codes, colours, selected, opts, centroid } = s;
  ctx.setTransform(view.dpr, 0, 0, view.dpr, 0, 0);
  ctx.clearRect(0, 0, view.w, view.h);
  grid(ctx, view);
  const n = xs.length;
  const alive = new Uint8Array(n);
  for (let i = 0; i < n; i++) alive[i] = Number.isFinite(xs[i]) && Number.isFinite(ys[i]) ? 1 : 0;

  if (opts.links) {
    const pairs = links(xs, ys, alive, meta.world.range, 60000);
    ctx.strokeStyle = "rgba(31,119,180,0.12)";
    ctx.lineWidth = 1;
    ctx.beginPath();
    for (let k = 0; k < pairs.length; k += 2) {
      const [ax, ay] = view.toScreen(xs[pairs[k]], ys[pairs[k]]);
      const [bx, by] = view.toScreen(xs[pairs[k + 1]], ys[pairs[k + 1]]);
      ctx.moveTo(ax, ay); ctx.lineTo(bx, by);
    }
    ctx.stroke();
  }
  if (selected >= 0 && alive[selected]) {
    // the selected robot's radio neighbours, always
    const r2 = meta.world.range * meta.world.range;
    ctx.strokeStyle = "rgba(214,39,40,0.45)";
    ctx.lineWidth = 1;
    ctx.beginPath();
    const [ax, ay] = view.toScreen(xs[selected], ys[selected]);
    for (let j = 0; j < n; j++) {
      if (j === selected || !alive[j]) continue;
      const ex = xs[j] - xs[selected], ey = ys[j] - ys[selected];
      if (ex * ex + ey * ey <= r2) { const [bx, by] = view.toScreen(xs[j], ys[j]); ctx.moveTo(ax, ay); ctx.lineTo(bx, by); }
    }
    ctx.stroke();
    const [sx, sy] = view.toScreen(xs[selected], ys[selected]);
    const rr = meta.world.range * view.scale;
    ctx.setLineDash([4, 4]); ctx.strokeStyle = "rgba(214,39,40,0.35)";
    ctx.beginPath(); ctx.arc(sx, sy, rr, 0, 2 * Math.PI); ctx.stroke(); ctx.setLineDash([]);
  }

  if (opts.outline && s.outline && s.outline.length) {
    // the workers' outline as the shape check measures it: the shape the guides pressed
    ctx.fillStyle = "rgba(76,114,176,0.10)"; ctx.strokeStyle = "rgba(76,114,176,0.7)"; ctx.lineWidth = 1.2;
    ctx.beginPath();
    s.outline.forEach(([x, y], k) => { const [px, py] = view.toScreen(x, y); if (k) ctx.lineTo(px, py); else ctx.moveTo(px, py); });
    ctx.closePath(); ctx.fill(); ctx.stroke();
  }
  if (opts.targets && s.stage) {
    const st = s.stage;
    ctx.strokeStyle = "#c44e52"; ctx.fillStyle = "#c44e52"; ctx.lineWidth = 1.5;
    for (const [gx, gy] of st.goals) { // goals: crosses in the world frame
      const [px, py] = view.toScreen(gx, gy);
      ctx.beginPath(); ctx.moveTo(px - 7, py - 7); ctx.lineTo(px + 7, py + 7); ctx.moveTo(px - 7, py + 7); ctx.lineTo(px + 7, py - 7); ctx.stroke();
      ctx.fillText("goal", px + 8, py - 6);
    }
    if (centroid) { // shape targets: rings around the worker centroid
      const [cx, cy] = view.toScreen(centroid[0], centroid[1]);
      ctx.strokeStyle = "#55a868"; ctx.fillStyle = "#55a868";
      ctx.beginPath(); ctx.arc(cx, cy, 3, 0, 2 * Math.PI); ctx.fill();
      for (const [a, d] of st.shape_targets) {
        const [px, py] = view.toScreen(centroid[0] + d * Math.cos(a), centroid[1] + d * Math.sin(a));
        ctx.setLineDash([3, 3]); ctx.beginPath(); ctx.moveTo(cx, cy); ctx.lineTo(px, py); ctx.stroke(); ctx.setLineDash([]);
        ctx.beginPath(); ctx.arc(px, py, 6, 0, 2 * Math.PI); ctx.stroke();
      }
    }
  }

  // robots: bucket by (shape, colour) and fill each bucket with one path
  const rad = Math.max(2, meta.world.radius * view.scale);
  const buckets = new Map();
  let drawn = 0;
  for (let i = 0; i < n; i++) {
    if (!alive[i]) continue;
    const [px, py] = view.toScreen(xs[i], ys[i]);
    drawn++;
    if (px < -20 || py < -20 || px > view.w + 20 || py > view.h + 20) continue;
    const role = meta.roles[i];
    const col = colours[codes[i]] || ROLE_COLOURS[role] || ROLE_COLOURS.robot;
    const key = (role === "guide" ? "g" : "w") + col;
    let b = buckets.get(key);
    if (!b) buckets.set(key, (b = []));
    b.push(i, px, py);
  }
  for (const [key, b] of buckets) {
    const guide = key[0] === "g";
    ctx.fillStyle = key.slice(1);
    ctx.beginPath();
    for (let k = 0; k < b.length; k += 3) {
      const i = b[k], px = b[k + 1], py = b[k + 2];
      if (guide) { // a triangle pointing along the heading
        const r = Math.max(6, rad * 1.8), a = -th[i];
        ctx.moveTo(px + r * Math.cos(a), py + r * Math.sin(a));
        ctx.lineTo(px + r * Math.cos(a + 2.4), py + r * Math.sin(a + 2.4));
        ctx.lineTo(px + r * Math.cos(a - 2.4), py + r * Math.sin(a - 2.4));
        ctx.closePath();
      } else {
        ctx.moveTo(px + rad, py);
        ctx.arc(px, py, rad, 0, 2 * Math.PI);
      }
    }
    ctx.fill();
    if (guide) { ctx.strokeStyle = "#000"; ctx.lineWidth = 1; ctx.stroke(); }
  }
  if (rad >= 5) { // headings once robots are big enough to show them
    ctx.strokeStyle = "rgba(0,0,0,0.6)"; ctx.lineWidth = 1; ctx.beginPath();
    for (let i = 0; i < n; i++) {
      if (!alive[i] || meta.roles[i] === "guide") continue;
      const [px, py] = view.toScreen(xs[i], ys[i]);
      ctx.moveTo(px, py); ctx.lineTo(px + rad * Math.cos(-th[i]), py + rad * Math.sin(-th[i]));
    }
    ctx.stroke();
  }
  if (opts.ids) {
    ctx.fillStyle = "#333"; ctx.font = "10px system-ui, sans-serif";
    for (let i = 0; i < n; i++) {
      if (!alive[i]) continue;
      const [px, py] = view.toScreen(xs[i], ys[i]);
      ctx.fillText(String(meta.ids[i]), px + rad + 1, py - rad - 1);
    }
  }
  if (selected >= 0 && alive[selected]) {
    const [px, py] = view.toScreen(xs[selected], ys[selected]);
    ctx.strokeStyle = "#d62728"; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.arc(px, py, rad + 5, 0, 2 * Math.PI); ctx.stroke();
  }
  return drawn;
}
