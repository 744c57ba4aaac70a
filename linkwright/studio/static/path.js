// Path mode's canvas: the control points of a closed centripetal Catmull-Rom curve (the
// target of path synthesis), and the four-bar found for it animated over its frames.

import { alpha, circle, CRANK_COLOR, groundMark, joint, linkShape, polygon, polyline, tag, wrapLines } from "./draw.js";
import { catmullRomClosed, dist, finitePoint, round, snap } from "./geom.js";
import { View } from "./view.js";

const POINT = "#1971c2";
const HIT_PX = 9;
export const CURVE_SAMPLES = 120;

export class PathEditor {
  constructor(app, canvas) {
    this.app = app;
    this.points = []; // control points [x, y] mm
    this.selected = null;
    this.reference = null; // a loaded curve's own points, drawn faintly
    this.drag = null;
    this.view = new View(canvas, (ctx, view) => this.draw(ctx, view), this);
  }

  render() {
    this.view.render();
  }

  /** The closed spline through the control points, ~120 samples. */
  samples() {
    return catmullRomClosed(this.points, CURVE_SAMPLES);
  }

  panTool() {
    return this.app.tool === "pan";
  }

  hit(w) {
    const tol = this.view.mm(HIT_PX);
    for (let i = this.points.length - 1; i >= 0; i--) {
      if (dist(w, this.points[i]) <= tol) return i;
    }
    return null;
  }

  down(e, w) {
    if (e.button !== 0) return;
    const i = this.hit(w);
    if (i !== null) {
      this.selected = i;
      this.drag = { index: i, moved: false, start: w };
      this.app.pathChanged(false);
      return;
    }
    const step = e.altKey ? 0 : this.app.snap;
    const p = [snap(w[0], step), snap(w[1], step)];
    this.insert(p);
    this.drag = { index: this.selected, moved: false, start: w };
  }

  /** Add a point, into the spline segment nearest to it. */
  insert(p) {
    let at = this.points.length;
    if (this.points.length >= 3) {
      const { points, segmentOf } = this.samples();
      let best = Infinity;
      for (let k = 0; k < points.length; k++) {
        const d = dist(p, points[k]);
        if (d < best) {
          best = d;
          at = segmentOf[k] + 1;
        }
      }
    }
    this.points.splice(at, 0, p);
    this.selected = at;
    this.app.pathChanged(true);
  }

  remove(i) {
    if (i === null || i < 0 || i >= this.points.length) return false;
    this.points.splice(i, 1);
    this.selected = null;
    this.app.pathChanged(true);
    return true;
  }

  move(e, w) {
    this.app.cursor(w);
    if (!this.drag) {
      this.view.canvas.style.cursor = this.hit(w) !== null ? "move" : this.app.tool === "pan" ? "grab" : "crosshair";
      return;
    }
    if (!this.drag.moved && dist(this.view.toScreen(w), this.view.toScreen(this.drag.start)) < 2) return;
    this.drag.moved = true;
    const step = e.altKey ? 0 : this.app.snap;
    this.points[this.drag.index] = [snap(w[0], step), snap(w[1], step)];
    this.app.pathChanged(true);
  }

  up() {
    this.drag = null;
  }

  contextmenu(e, w) {
    const i = this.hit(w);
    if (i !== null) this.remove(i);
  }

  leave() {
    this.app.cursor(null);
  }

  setPoints(points, reference = null) {
    this.points = points.map((p) => [round(p[0], 3), round(p[1], 3)]);
    this.selected = null;
    this.reference = reference;
  }

  allPoints() {
    const pts = [...this.points];
    if (this.reference) pts.push(...this.reference);
    const task = this.app.path.task;
    if (task) {
      if (Array.isArray(task.anchor_region)) pts.push(...task.anchor_region.filter(finitePoint));
      for (const t of task.targets || []) if (finitePoint(t.point)) pts.push(t.point);
    }
    const r = this.app.path.result;
    if (r) {
      if (Array.isArray(r.coupler)) pts.push(...r.coupler.filter(finitePoint));
      if (r.frames) {
        for (const key of ["A", "B"]) if (finitePoint(r.frames[key])) pts.push(r.frames[key]);
        for (const key of ["C", "D", "E"]) if (Array.isArray(r.frames[key])) pts.push(...r.frames[key].filter(finitePoint));
      }
    }
    return pts;
  }

  draw(ctx, view) {
    const app = this.app;
    const result = app.path.result;
    if (this.reference && this.reference.length > 1) {
      polygon(ctx, view, this.reference, { stroke: "rgba(73,80,87,0.35)", width: 1, dash: [2, 3] });
    }
    if (result && Array.isArray(result.target)) {
      polygon(ctx, view, result.target.filter(finitePoint), { stroke: "rgba(25,113,194,0.35)", width: 6 });
    }
    if (this.points.length >= 3) {
      const { points } = this.samples();
      polygon(ctx, view, points, { fill: "rgba(25,113,194,0.05)", stroke: POINT, width: 2 });
    } else if (this.points.length === 2) {
      polyline(ctx, view, this.points, { stroke: POINT, width: 1.5, dash: [4, 3] });
    }
    if (result && Array.isArray(result.coupler)) {
      polygon(ctx, view, result.coupler.filter(finitePoint), { stroke: "#e8590c", width: 2, dash: [] });
    }
    if (result && result.frames) this.drawFourbar(ctx, view, result.frames, app.path.frame);
    if (app.path.task) this.drawTask(ctx, view, app.path.task, result && result.task);

    this.points.forEach((p, i) => {
      const [sx, sy] = view.toScreen(p);
      const hot = i === this.selected;
      circle(ctx, sx, sy, hot ? 6.5 : 5, hot ? POINT : "#ffffff", POINT, 2);
    });
    if (!this.points.length && !result) {
      ctx.font = "13px system-ui, sans-serif";
      ctx.fillStyle = "#868e96";
      ctx.textAlign = "center";
      ctx.textBaseline = "middle";
      const hint = "Click to place control points of a closed curve, or open an SVG / curve.json";
      wrapLines(ctx, hint, view.width - 32).forEach((line, i) => ctx.fillText(line, view.width / 2, 28 + 20 * i));
    }
  }

  drawTask(ctx, view, task, record) {
    // The anchor region (grey) and each target with its tolerance circle; red once the
    // answer misses it.
    if (Array.isArray(task.anchor_region) && task.anchor_region.length >= 3) {
      polygon(ctx, view, task.anchor_region, { fill: "rgba(134,142,150,0.15)", stroke: "#868e96", width: 1, dash: [4, 3] });
    }
    const missed = new Set(((record && record.constraints) || []).filter((r) => !r.met).map((r) => r.constraint));
    (task.targets || []).forEach((t, i) => {
      if (!finitePoint(t.point)) return;
      const colour = missed.has(`targets[${i}]`) ? "#e03131" : "#0c8599";
      const [sx, sy] = view.toScreen(t.point);
      const [ex] = view.toScreen([t.point[0] + (Number(t.tolerance_mm) || 0), t.point[1]]);
      circle(ctx, sx, sy, Math.max(3, Math.abs(ex - sx)), null, colour, 1.5);
      tag(ctx, `${i}: ${t.name ?? "target"}`, sx + 8, sy - 10, colour);
    });
  }

  drawFourbar(ctx, view, frames, step) {
    const at = (key) => {
      const v = frames[key];
      if (finitePoint(v)) return view.toScreen(v);
      if (Array.isArray(v) && v.length) {
        const p = v[Math.min(step, v.length - 1)];
        return finitePoint(p) ? view.toScreen(p) : null;
      }
      return null;
    };
    const A = at("A");
    const B = at("B");
    const C = at("C");
    const D = at("D");
    const E = at("E");
    if (!A || !B || !C || !D || !E) return;
    const width = Math.max(6, Math.min(12, 4 * view.scale));
    linkShape(ctx, [B, D], "#2f9e44", width);
    linkShape(ctx, [C, D, E], "#4263eb", width, { alpha: 0.4 });
    linkShape(ctx, [A, C], CRANK_COLOR, width + 2, { alpha: 0.9, outline: "rgba(120,70,0,0.35)" });
    groundMark(ctx, A[0], A[1]);
    groundMark(ctx, B[0], B[1]);
    for (const p of [A, B, C, D]) joint(ctx, p[0], p[1]);
    circle(ctx, E[0], E[1], 5.5, "#e8590c", "#ffffff", 2);
    const label = (p, t, dx = 12, dy = -12) => tag(ctx, t, p[0] + dx, p[1] + dy, "#343a40", { border: false, background: alpha("#ffffff", 0.7) });
    label(A, "A", -12, -12);
    label(B, "B");
    label(C, "C");
    label(D, "D");
    label(E, "E");
  }
}
