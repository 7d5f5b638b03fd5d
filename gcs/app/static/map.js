// Top-down site map on a canvas: the proxy raster coloured by label (from /api/map), the
// target's footprint, home, the selected plan's path and zones (or two plans compared), the
// live vehicle and its track. World coordinates are local ENU metres (x east, y north); north
// is up.
//
// Altitude: a path seen from above crosses a roof whether it flies over it or into it, so the
// path is drawn in the colour of its height (ALT_RAMP, legend in the corner) on a white casing
// above everything else, and every waypoint over a roof, tree or car is labelled with its
// height above what is under it ("+6 m"): over, not through.

const ALT_RAMP = [[0, [40, 70, 200]], [0.5, [0, 170, 110]], [1, [230, 60, 20]]];
const OVER = new Set([1, 4, 5]);        // building, tree, car: where "how far above" matters
const LABEL_SPACING_PX = 34;
const COMPARE_COLORS = ["#ff00ff", "#00a6ff"];

function ramp(f) {
  f = Math.max(0, Math.min(1, f));
  for (let k = 1; k < ALT_RAMP.length; k++) {
    const [f1, c1] = ALT_RAMP[k], [f0, c0] = ALT_RAMP[k - 1];
    if (f <= f1) {
      const t = (f - f0) / (f1 - f0);
      return `rgb(${c0.map((v, i) => Math.round(v + t * (c1[i] - v))).join(",")})`;
    }
  }
  return "rgb(230,60,20)";
}

export class SiteMap {
  constructor(canvas, hoverEl) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.hoverEl = hoverEl;
    this.raster = null;
    this.base = null;           // an offscreen canvas of the raster
    this.target = null;         // {footprint, seed}
    this.refused = null;        // {seed, error}: the last click that gave no target
    this.home = null;           // [x, y, z]
    this.plan = null;           // {waypoints, zones}
    this.compared = null;       // [planA, planB] while two plans are compared
    this.vehicle = null;        // {enu, heading}
    this.track = [];
    this.altLabels = [];        // what draw() labelled: {x, y, z, under, clearance}
    this.altRange = null;       // [lo, hi] m of the drawn paths' colours
    this.k = 1;                 // canvas pixels per CSS pixel (line widths, text)
    canvas.addEventListener("mousemove", (e) => this.onHover(e));
    // The canvas fills its box (a square as large as fits), at the screen's resolution.
    new ResizeObserver(() => this.fit()).observe(canvas.parentElement);
  }

  fit() {
    const box = this.canvas.parentElement.getBoundingClientRect();
    const side = Math.max(120, Math.floor(Math.min(box.width, box.height)));
    const dpr = window.devicePixelRatio || 1, px = Math.round(side * dpr);
    this.canvas.style.width = this.canvas.style.height = `${side}px`;
    this.k = dpr;
    if (this.canvas.width === px) return;
    this.canvas.width = this.canvas.height = px;
    if (this.raster) this.scale = px / (Math.max(this.raster.nx, this.raster.ny) * this.raster.cell_m);
    this.draw();
  }

  setRaster(r) {
    this.raster = r;
    const w = r.nx, h = r.ny;
    const off = document.createElement("canvas");
    off.width = w; off.height = h;
    const c = off.getContext("2d");
    const img = c.createImageData(w, h);
    for (let j = 0; j < h; j++) {
      for (let i = 0; i < w; i++) {
        const lab = r.labels[j * w + i];
        const k = ((h - 1 - j) * w + i) * 4;     // north up
        const rgb = lab < 0 ? [235, 235, 235] : (r.colors[String(lab)] || [160, 160, 160]);
        const z = r.heights[j * w + i];
        const shade = z === null ? 1 : Math.min(1.15, 0.85 + 0.02 * z);   // taller is lighter
        img.data[k] = Math.min(255, rgb[0] * shade);
        img.data[k + 1] = Math.min(255, rgb[1] * shade);
        img.data[k + 2] = Math.min(255, rgb[2] * shade);
        img.data[k + 3] = 255;
      }
    }
    c.putImageData(img, 0, 0);
    this.base = off;
    const size = Math.max(w, h);
    this.scale = this.canvas.width / (size * r.cell_m);  // px per metre
    this.draw();
  }

  // world (m) -> canvas (px) and back
  px(x, y) {
    const r = this.raster;
    return [(x - r.x0) * this.scale, this.canvas.height - (y - r.y0) * this.scale];
  }
  world(cx, cy) {
    const r = this.raster;
    return [r.x0 + cx / this.scale, r.y0 + (this.canvas.height - cy) / this.scale];
  }
  eventWorld(e) {
    const b = this.canvas.getBoundingClientRect();
    return this.world((e.clientX - b.left) * this.canvas.width / b.width,
                      (e.clientY - b.top) * this.canvas.height / b.height);
  }

  cellAt(x, y) {
    const r = this.raster;
    const i = Math.floor((x - r.x0) / r.cell_m), j = Math.floor((y - r.y0) / r.cell_m);
    if (i < 0 || j < 0 || i >= r.nx || j >= r.ny) return null;
    return { label: r.labels[j * r.nx + i], height: r.heights[j * r.nx + i] };
  }

  onHover(e) {
    if (!this.raster) return;
    const [x, y] = this.eventWorld(e);
    const c = this.cellAt(x, y);
    const where = `x ${x.toFixed(1)} m, y ${y.toFixed(1)} m`;
    if (!c || c.label < 0) { this.hoverEl.textContent = `${where}: not mapped`; return; }
    this.hoverEl.textContent =
      `${where}: ${this.raster.names[String(c.label)]}, height ${c.height.toFixed(1)} m`;
  }

  poly(pts, stroke, fill, width = 2, dash = null) {
    if (!pts || pts.length < 2) return;
    const g = this.ctx;
    g.beginPath();
    pts.forEach((p, k) => { const [u, v] = this.px(p[0], p[1]); k ? g.lineTo(u, v) : g.moveTo(u, v); });
    if (fill) { g.closePath(); g.fillStyle = fill; g.fill(); }
    g.setLineDash((dash || []).map((d) => d * this.k));
    g.strokeStyle = stroke; g.lineWidth = width * this.k; g.stroke();
    g.setLineDash([]);
  }

  dot(x, y, r, fill, stroke) {
    const g = this.ctx, [u, v] = this.px(x, y);
    g.beginPath(); g.arc(u, v, r * this.k, 0, 2 * Math.PI);
    g.fillStyle = fill; g.fill();
    if (stroke) { g.strokeStyle = stroke; g.lineWidth = 1.5 * this.k; g.stroke(); }
  }

  // A path in the colour of its altitude (on a white casing, so it reads as above the map),
  // or in one colour (dashed) for the second plan of a comparison.
  path(plan, color, dash) {
    const wps = plan.waypoints.map((w) => w.enu_m);
    this.poly(wps, "rgba(255,255,255,0.9)", null, 5, dash);
    const [lo, hi] = this.altRange;
    const g = this.ctx;
    for (let k = 1; k < wps.length; k++) {
      const a = wps[k - 1], b = wps[k];
      const [u0, v0] = this.px(a[0], a[1]), [u1, v1] = this.px(b[0], b[1]);
      g.beginPath(); g.moveTo(u0, v0); g.lineTo(u1, v1);
      g.setLineDash((dash || []).map((d) => d * this.k));
      g.strokeStyle = color || ramp((0.5 * (a[2] + b[2]) - lo) / Math.max(1e-6, hi - lo));
      g.lineWidth = 3 * this.k; g.stroke();
    }
    g.setLineDash([]);
    for (const w of plan.waypoints) if (w.capture) this.dot(w.enu_m[0], w.enu_m[1], 2.3, "#fff", color || "#333");
  }

  // "+6 m" beside waypoints over roofs, trees and cars: the height above what is under them.
  labelHeights(plan) {
    const g = this.ctx, placed = [], k = this.k;
    g.font = `bold ${11 * k}px system-ui, sans-serif`;
    for (const w of plan.waypoints) {
      const [x, y, z] = w.enu_m;
      const c = this.cellAt(x, y);
      if (!c || !OVER.has(c.label) || c.height == null) continue;
      const [u, v] = this.px(x, y);
      if (placed.some(([a, b]) => Math.hypot(a - u, b - v) < LABEL_SPACING_PX * k)) continue;
      placed.push([u, v]);
      const clearance = z - c.height;
      const text = `${clearance >= 0 ? "+" : ""}${clearance.toFixed(0)} m`;
      g.lineWidth = 3 * k; g.strokeStyle = "#fff"; g.strokeText(text, u + 4 * k, v - 4 * k);
      g.fillStyle = clearance > 0 ? "#003a70" : "#b00020"; g.fillText(text, u + 4 * k, v - 4 * k);
      this.altLabels.push({ x, y, z, under: this.raster.names[String(c.label)], ground: c.height, clearance });
    }
  }

  legend(items) {
    const g = this.ctx, [lo, hi] = this.altRange, k = this.k;
    const x = 8 * k, y = 8 * k, w = 150 * k, h = 9 * k, line = 14 * k;
    const texts = [`path colour: altitude ${lo.toFixed(0)}–${hi.toFixed(0)} m`,
                   "+N m: height above the roof below"];
    g.font = `${11 * k}px system-ui, sans-serif`;
    const wide = Math.max(w, ...texts.map((t) => g.measureText(t).width),
                          ...items.map(([t]) => g.measureText(t).width + 24 * k));
    g.fillStyle = "rgba(255,255,255,0.85)";
    g.fillRect(x - 4 * k, y - 4 * k, wide + 8 * k, h + 2.4 * line + line * items.length);
    for (let i = 0; i < w; i++) { g.fillStyle = ramp(i / (w - 1)); g.fillRect(x + i, y, 1, h); }
    g.fillStyle = "#222";
    g.fillText(texts[0], x, y + h + 0.9 * line);
    g.fillText(texts[1], x, y + h + 1.9 * line);
    items.forEach(([text, color, dash], j) => {
      const yy = y + h + (2.9 + j) * line;
      g.beginPath(); g.setLineDash((dash || []).map((d) => d * k));
      g.moveTo(x, yy - 4 * k); g.lineTo(x + 18 * k, yy - 4 * k);
      g.strokeStyle = color; g.lineWidth = 3 * k; g.stroke(); g.setLineDash([]);
      g.fillStyle = "#222"; g.fillText(text, x + 24 * k, yy);
    });
  }

  draw() {
    if (!this.base) return;
    const g = this.ctx, r = this.raster;
    g.imageSmoothingEnabled = false;
    g.clearRect(0, 0, this.canvas.width, this.canvas.height);
    g.drawImage(this.base, 0, this.canvas.height - r.ny * r.cell_m * this.scale,
                r.nx * r.cell_m * this.scale, r.ny * r.cell_m * this.scale);
    const plans = this.compared || (this.plan ? [this.plan] : []);
    const z = plans[0] && plans[0].zones || {};
    for (const p of z.prohibited || []) this.poly(p.polygon_enu, "#e00000", "rgba(230,0,0,0.25)");
    for (const p of z.restricted || []) this.poly(p.polygon_enu, "#ff8c00", "rgba(255,140,0,0.25)");
    if (this.target && this.target.footprint) {
      for (const ring of this.target.footprint) this.poly(ring, "#ff00c8", "rgba(255,0,200,0.35)", 3);
    }
    if (this.target && this.target.seed) this.cross(this.target.seed, "#000");
    if (this.refused && this.refused.seed) this.cross(this.refused.seed, "#b00020", true);
    this.altLabels = [];
    if (plans.length) {
      const zs = plans.flatMap((p) => p.waypoints.map((w) => w.enu_m[2]));
      this.altRange = [Math.min(...zs), Math.max(...zs)];
      if (this.compared) {
        this.path(plans[1], COMPARE_COLORS[1], [7, 5]);
        this.path(plans[0], null, null);
      } else this.path(plans[0], null, null);
      this.labelHeights(plans[0]);
    }
    if (this.home) this.dot(this.home[0], this.home[1], 6, "#00c8ff", "#004060");
    if (this.track.length > 1) this.poly(this.track, "#ffd000", null, 2.5);
    if (this.vehicle && this.vehicle.enu) {
      const [u, v] = this.px(this.vehicle.enu[0], this.vehicle.enu[1]);
      const a = (this.vehicle.heading || 0) * Math.PI / 180;   // clockwise from north
      g.save(); g.translate(u, v); g.rotate(a); g.scale(this.k, this.k);
      g.beginPath(); g.moveTo(0, -11); g.lineTo(7, 8); g.lineTo(0, 4); g.lineTo(-7, 8); g.closePath();
      g.fillStyle = "#ffea00"; g.fill(); g.strokeStyle = "#000"; g.lineWidth = 1.5; g.stroke();
      g.restore();
    }
    if (plans.length) {
      const items = this.compared
        ? [[`${this.compared[0].title || this.compared[0].name}`, "#555", null],
           [`${this.compared[1].title || this.compared[1].name}`, COMPARE_COLORS[1], [7, 5]]]
        : [];
      if (this.track.length > 1) items.push(["flown track", "#ffd000", null]);
      this.legend(items);
    }
  }

  cross(seed, color, x = false) {
    const g = this.ctx, [u, v] = this.px(seed[0], seed[1]), k = this.k;
    g.strokeStyle = color; g.lineWidth = 2 * k;
    g.beginPath();
    if (x) { g.moveTo(u - 6 * k, v - 6 * k); g.lineTo(u + 6 * k, v + 6 * k); g.moveTo(u + 6 * k, v - 6 * k); g.lineTo(u - 6 * k, v + 6 * k); }
    else { g.moveTo(u - 7 * k, v); g.lineTo(u + 7 * k, v); g.moveTo(u, v - 7 * k); g.lineTo(u, v + 7 * k); }
    g.stroke();
  }
}
