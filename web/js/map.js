// Floor-plan canvas: anchors, floor plan image, position dot, 1σ/2σ ellipses, trail.
// Site frame: metres, x right, y up (DESIGN.md); canvas rows grow downwards, so y is flipped.

/** Semi-axes (m) and angle (rad, from +x) of the 1σ ellipse of a 2×2 covariance. */
export function ellipse(cxx, cxy, cyy) {
  // Eigenvalues λ = (a+c)/2 ± √(((a−c)/2)² + b²); major-axis angle θ = ½·atan2(2b, a−c).
  const m = 0.5 * (cxx + cyy), d = Math.hypot(0.5 * (cxx - cyy), cxy);
  return { a: Math.sqrt(Math.max(m + d, 0)), b: Math.sqrt(Math.max(m - d, 0)), theta: 0.5 * Math.atan2(2 * cxy, cxx - cyy) };
}

export class MapView {
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext('2d');
    this.site = { anchors: [] };
    this.image = null;
    this.siteBox = null;
    this.box = { x0: -10, x1: 10, y0: -10, y1: 10 };
    /** The keyboard cursor, site metres {x, y}, or null (app.js moves it); drawn while
     * `showCursor`. */
    this.cursor = null;
    this.showCursor = false;
  }

  /** Sets the site (anchors, floor plan); `base` resolves the floor plan image path. */
  setSite(site, base) {
    this.site = site || { anchors: [] };
    const xs = [], ys = [];
    for (const a of this.site.anchors || []) { xs.push(a.x); ys.push(a.y); }
    const fp = this.site.floorplan;
    if (fp) {
      xs.push(fp.origin_x_m, fp.origin_x_m + fp.width_m); ys.push(fp.origin_y_m, fp.origin_y_m + fp.height_m);
      const img = new Image();
      img.onload = () => { this.image = img; };
      img.src = new URL(fp.image, base || location.href).href;
    }
    const pad = 2;
    this.siteBox = xs.length ? { x0: Math.min(...xs) - pad, x1: Math.max(...xs) + pad, y0: Math.min(...ys) - pad, y1: Math.max(...ys) + pad }
      : { x0: -10, x1: 10, y0: -10, y1: 10 };
    this.resetView();
  }

  /** The view back to the site's box (anchors and floor plan). */
  resetView() { this.box = { ...(this.siteBox || { x0: -10, x1: 10, y0: -10, y1: 10 }) }; }

  /** Fits the view to the site's box plus `points` ([[x, y], …]: the current and recent
   * positions), both ways: it grows when a point leaves the view and shrinks back when the
   * view is more than twice as wide or high as needed. With hysteresis: a new view gets a
   * margin of 15 % of the needed size, so that small moves change nothing. */
  fit(points) {
    const need = { ...(this.siteBox || this.box) };
    for (const [x, y] of points) {
      if (!Number.isFinite(x) || !Number.isFinite(y)) continue;
      need.x0 = Math.min(need.x0, x - 1); need.x1 = Math.max(need.x1, x + 1);
      need.y0 = Math.min(need.y0, y - 1); need.y1 = Math.max(need.y1, y + 1);
    }
    const b = this.box, w = need.x1 - need.x0, h = need.y1 - need.y0;
    const inside = b.x0 <= need.x0 && b.x1 >= need.x1 && b.y0 <= need.y0 && b.y1 >= need.y1;
    const tooBig = b.x1 - b.x0 > 2 * w + 1e-9 || b.y1 - b.y0 > 2 * h + 1e-9;
    if (inside && !tooBig) return;
    const site = this.siteBox;
    const mx = 0.15 * w, my = 0.15 * h;
    // The margin never goes past the site's own box on a side where that box is the limit.
    this.box = {
      x0: site && need.x0 >= site.x0 ? need.x0 : need.x0 - mx, x1: site && need.x1 <= site.x1 ? need.x1 : need.x1 + mx,
      y0: site && need.y0 >= site.y0 ? need.y0 : need.y0 - my, y1: site && need.y1 <= site.y1 ? need.y1 : need.y1 + my,
    };
  }

  /** Keeps the canvas bitmap at its CSS size × devicePixelRatio; returns the scale. */
  layout() {
    const c = this.canvas, r = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(c.clientWidth * r)), h = Math.max(1, Math.round(c.clientHeight * r));
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
    const b = this.box;
    this.scale = Math.min(w / (b.x1 - b.x0), h / (b.y1 - b.y0));
    this.ox = (w - this.scale * (b.x1 - b.x0)) / 2 - this.scale * b.x0;
    this.oy = (h + this.scale * (b.y1 - b.y0)) / 2 + this.scale * b.y0;
    this.px = r;
  }

  toCanvas(x, y) { return [this.ox + this.scale * x, this.oy - this.scale * y]; }

  /** Site coordinates (m) of a pointer event on the canvas. */
  toSite(ev) {
    const rect = this.canvas.getBoundingClientRect(), r = this.px || 1;
    const cx = (ev.clientX - rect.left) * r, cy = (ev.clientY - rect.top) * r;
    return { x: (cx - this.ox) / this.scale, y: (this.oy - cy) / this.scale };
  }

  /** Draws everything: `devices` = [{x, y, cov_xx, cov_xy, cov_yy, trail, label, color}], `truth` = {x, y}. */
  draw(devices, truth) {
    // The view is the caller's (fit()); the trail may reach past it.
    this.layout();
    const g = this.ctx, s = this.scale, px = this.px;
    g.fillStyle = '#fff'; g.fillRect(0, 0, this.canvas.width, this.canvas.height);
    const fp = this.site.floorplan;
    if (fp && this.image) {
      const [x, y] = this.toCanvas(fp.origin_x_m, fp.origin_y_m + fp.height_m);
      g.drawImage(this.image, x, y, fp.width_m * s, fp.height_m * s);
    }
    // Grid over the whole canvas (the site box is centred, the canvas may be wider): 1 m, or
    // the smallest of 2, 5, 10, 20, 50 m … whose lines stay 8 px apart, so that a view
    // zoomed out to a device kilometres away draws a few hundred lines, not one a metre
    // (which took a second a frame), in one path.
    const W = this.canvas.width, H = this.canvas.height;
    let step = 1;
    for (let i = 0; step * s < 8 * px && i < 30; i++) step *= [2, 2.5, 2][i % 3];
    const vx0 = -this.ox / s, vx1 = (W - this.ox) / s, vy0 = (this.oy - H) / s, vy1 = this.oy / s;
    g.strokeStyle = '#eef'; g.lineWidth = px; g.beginPath();
    for (let x = Math.ceil(vx0 / step) * step; x <= vx1; x += step) { const [cx] = this.toCanvas(x, 0); g.moveTo(cx, 0); g.lineTo(cx, H); }
    for (let y = Math.ceil(vy0 / step) * step; y <= vy1; y += step) { const [, cy] = this.toCanvas(0, y); g.moveTo(0, cy); g.lineTo(W, cy); }
    g.stroke();
    // Scale bar, bottom left: the largest of 1, 2, 5, 10, 20, 50 m that fits in a fifth of the width.
    const bar = [50, 20, 10, 5, 2, 1].find((m) => m * s <= W / 5) || 1;
    const bx = 10 * px, by = H - 10 * px;
    g.strokeStyle = '#334'; g.lineWidth = 2 * px; g.beginPath();
    g.moveTo(bx, by - 4 * px); g.lineTo(bx, by); g.lineTo(bx + bar * s, by); g.lineTo(bx + bar * s, by - 4 * px); g.stroke();
    g.fillStyle = '#334'; g.font = `${11 * px}px system-ui, sans-serif`; g.fillText(`${bar} m`, bx + 4 * px, by - 5 * px);
    // Anchors: triangles with their id.
    g.font = `${11 * px}px system-ui, sans-serif`;
    for (const a of this.site.anchors || []) {
      const [x, y] = this.toCanvas(a.x, a.y), r = 6 * px;
      g.fillStyle = '#1d5b79'; g.beginPath(); g.moveTo(x, y - r); g.lineTo(x + r, y + r); g.lineTo(x - r, y + r); g.closePath(); g.fill();
      g.fillText(a.id, x + r + 2 * px, y);
    }
    if (truth && Number.isFinite(truth.x)) {
      const [x, y] = this.toCanvas(truth.x, truth.y);
      g.strokeStyle = '#16a34a'; g.lineWidth = 2 * px; g.beginPath(); g.arc(x, y, 7 * px, 0, 2 * Math.PI); g.stroke();
    }
    for (const d of devices) {
      const color = d.color || '#dc2626';
      if (d.trail && d.trail.length > 1) {
        g.strokeStyle = color + '88'; g.lineWidth = 2 * px; g.beginPath();
        d.trail.forEach((p, i) => { const [x, y] = this.toCanvas(p[0], p[1]); if (i) g.lineTo(x, y); else g.moveTo(x, y); });
        g.stroke();
      }
      if (!Number.isFinite(d.x) || !Number.isFinite(d.y)) continue;
      const [x, y] = this.toCanvas(d.x, d.y);
      if ([d.cov_xx, d.cov_xy, d.cov_yy].every(Number.isFinite)) {
        const e = ellipse(d.cov_xx, d.cov_xy, d.cov_yy);
        for (const [k, alpha] of [[2, '22'], [1, '44']]) {
          g.fillStyle = color + alpha; g.beginPath();
          // Canvas y is flipped, so the angle changes sign.
          g.ellipse(x, y, Math.max(k * e.a * s, px), Math.max(k * e.b * s, px), -e.theta, 0, 2 * Math.PI); g.fill();
        }
      }
      g.fillStyle = color; g.beginPath(); g.arc(x, y, 5 * px, 0, 2 * Math.PI); g.fill();
      if (Number.isFinite(d.heading_rad)) {
        // Heading is a bearing (clockwise from +y): direction (sin ψ, cos ψ) in the site frame.
        g.strokeStyle = color; g.lineWidth = 2 * px; g.beginPath(); g.moveTo(x, y);
        g.lineTo(x + 16 * px * Math.sin(d.heading_rad), y - 16 * px * Math.cos(d.heading_rad)); g.stroke();
      }
      if (d.label) { g.fillStyle = '#111'; g.fillText(d.label, x + 7 * px, y - 7 * px); }
    }
    if (this.cursor && this.showCursor) {
      // A crosshair with a gap at its centre, so that the spot it marks stays visible.
      const [x, y] = this.toCanvas(this.cursor.x, this.cursor.y), r = 12 * px, gap = 3 * px;
      g.strokeStyle = '#111'; g.lineWidth = 2 * px; g.beginPath();
      g.moveTo(x - r, y); g.lineTo(x - gap, y); g.moveTo(x + gap, y); g.lineTo(x + r, y);
      g.moveTo(x, y - r); g.lineTo(x, y - gap); g.moveTo(x, y + gap); g.lineTo(x, y + r);
      g.stroke();
    }
  }
}
