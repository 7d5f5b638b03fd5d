// Top-down site map on a canvas: the proxy raster coloured by label (from /api/map), the
// target's footprint, home, the selected plan's path and zones, the live vehicle and its track.
// World coordinates are local ENU metres (x east, y north); north is up.

export class SiteMap {
  constructor(canvas, hoverEl) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.hoverEl = hoverEl;
    this.raster = null;
    this.base = null;           // an offscreen canvas of the raster
    this.target = null;         // {footprint, seed} or {error, seed}
    this.home = null;           // [x, y, z]
    this.plan = null;           // {waypoints, zones}
    this.vehicle = null;        // {enu, heading}
    this.track = [];
    canvas.addEventListener("mousemove", (e) => this.onHover(e));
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

  poly(pts, stroke, fill, width = 2) {
    if (!pts || pts.length < 2) return;
    const g = this.ctx;
    g.beginPath();
    pts.forEach((p, k) => { const [u, v] = this.px(p[0], p[1]); k ? g.lineTo(u, v) : g.moveTo(u, v); });
    if (fill) { g.closePath(); g.fillStyle = fill; g.fill(); }
    g.strokeStyle = stroke; g.lineWidth = width; g.stroke();
  }

  dot(x, y, r, fill, stroke) {
    const g = this.ctx, [u, v] = this.px(x, y);
    g.beginPath(); g.arc(u, v, r, 0, 2 * Math.PI);
    g.fillStyle = fill; g.fill();
    if (stroke) { g.strokeStyle = stroke; g.lineWidth = 1.5; g.stroke(); }
  }

  draw() {
    if (!this.base) return;
    const g = this.ctx, r = this.raster;
    g.imageSmoothingEnabled = false;
    g.clearRect(0, 0, this.canvas.width, this.canvas.height);
    g.drawImage(this.base, 0, this.canvas.height - r.ny * r.cell_m * this.scale,
                r.nx * r.cell_m * this.scale, r.ny * r.cell_m * this.scale);
    const z = this.plan && this.plan.zones || {};
    for (const p of z.prohibited || []) this.poly(p.polygon_enu, "#e00000", "rgba(230,0,0,0.25)");
    for (const p of z.restricted || []) this.poly(p.polygon_enu, "#ff8c00", "rgba(255,140,0,0.25)");
    if (this.target && this.target.footprint) {
      for (const ring of this.target.footprint) this.poly(ring, "#ff00c8", "rgba(255,0,200,0.35)", 3);
    }
    if (this.target && this.target.seed) {
      const [u, v] = this.px(this.target.seed[0], this.target.seed[1]);
      g.strokeStyle = this.target.error ? "#b00020" : "#000"; g.lineWidth = 2;
      g.beginPath(); g.moveTo(u - 7, v); g.lineTo(u + 7, v); g.moveTo(u, v - 7); g.lineTo(u, v + 7); g.stroke();
    }
    if (this.plan) {
      const wps = this.plan.waypoints.map((w) => w.enu_m);
      this.poly(wps, "#ff00ff", null, 2);
      for (const w of this.plan.waypoints) if (w.capture) this.dot(w.enu_m[0], w.enu_m[1], 2.5, "#fff", "#ff00ff");
    }
    if (this.home) this.dot(this.home[0], this.home[1], 6, "#00c8ff", "#004060");
    if (this.track.length > 1) this.poly(this.track, "#ffd000", null, 2);
    if (this.vehicle && this.vehicle.enu) {
      const [u, v] = this.px(this.vehicle.enu[0], this.vehicle.enu[1]);
      const a = (this.vehicle.heading || 0) * Math.PI / 180;   // clockwise from north
      g.save(); g.translate(u, v); g.rotate(a);
      g.beginPath(); g.moveTo(0, -11); g.lineTo(7, 8); g.lineTo(0, 4); g.lineTo(-7, 8); g.closePath();
      g.fillStyle = "#ffea00"; g.fill(); g.strokeStyle = "#000"; g.lineWidth = 1.5; g.stroke();
      g.restore();
    }
  }
}
