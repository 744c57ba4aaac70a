// A canvas showing the plane in mm, y up: the view transform, a labelled mm grid, pan
// (middle button, the pan tool, or space + drag), zoom around the cursor (wheel), fit.
// Pointer events that are not a pan go to the controller with their world point.

import { bounds } from "./geom.js";

const NICE = [1, 2, 5];

function niceStep(minimum) {
  const exp = Math.floor(Math.log10(minimum));
  for (let e = exp; e <= exp + 1; e++) {
    for (const m of NICE) {
      const step = m * 10 ** e;
      if (step >= minimum) return step;
    }
  }
  return 10 ** (exp + 1);
}

function label(v, step) {
  const digits = step >= 1 ? 0 : Math.min(6, Math.ceil(-Math.log10(step)));
  return (Math.abs(v) < step / 1e6 ? 0 : v).toFixed(digits);
}

let spaceDown = false;
window.addEventListener("keydown", (e) => {
  if (e.code === "Space" && !isTyping(e.target)) {
    spaceDown = true;
    // Space still presses a focused button; elsewhere it must not scroll the page.
    if (!e.target || !["BUTTON", "A", "INPUT"].includes(e.target.tagName)) e.preventDefault();
  }
});
window.addEventListener("keyup", (e) => {
  if (e.code === "Space") spaceDown = false;
});
window.addEventListener("blur", () => {
  spaceDown = false;
});

export function isTyping(target) {
  if (!target || !target.tagName) return false;
  const tag = target.tagName;
  if (tag === "TEXTAREA" || tag === "SELECT" || target.isContentEditable) return true;
  if (tag !== "INPUT") return false;
  return !["button", "checkbox", "radio", "range", "file", "submit"].includes(target.type);
}

export class View {
  /**
   * canvas: the <canvas>; draw(ctx, view): paints the scene over the grid; controller:
   * {down, move, up, dblclick, contextmenu, hover}(event, world) and panTool() -> bool.
   */
  constructor(canvas, draw, controller) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.drawScene = draw;
    this.controller = controller;
    this.scale = 3; // px per mm
    this.ox = 80;
    this.oy = 400;
    this.width = 0;
    this.height = 0;
    this.dpr = 1;
    this.pan = null;
    this.pending = false;
    this.fitted = false;
    this.cursorWorld = null;

    new ResizeObserver(() => this.resize()).observe(canvas);
    canvas.addEventListener("pointerdown", (e) => this.onDown(e));
    canvas.addEventListener("pointermove", (e) => this.onMove(e));
    canvas.addEventListener("pointerup", (e) => this.onUp(e));
    canvas.addEventListener("pointercancel", (e) => this.onUp(e));
    canvas.addEventListener("pointerleave", () => {
      this.cursorWorld = null;
      this.controller.leave?.();
      this.render();
    });
    canvas.addEventListener("dblclick", (e) => this.controller.dblclick?.(e, this.eventWorld(e)));
    canvas.addEventListener("contextmenu", (e) => {
      e.preventDefault();
      this.controller.contextmenu?.(e, this.eventWorld(e));
    });
    canvas.addEventListener("auxclick", (e) => e.preventDefault());
    canvas.addEventListener("wheel", (e) => this.onWheel(e), { passive: false });
    this.resize();
  }

  resize() {
    const rect = this.canvas.getBoundingClientRect();
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, Math.round(rect.width));
    const h = Math.max(1, Math.round(rect.height));
    if (w === this.width && h === this.height && dpr === this.dpr) return;
    // Keep the world point at the centre where it was.
    if (this.width && this.height) {
      this.ox += (w - this.width) / 2;
      this.oy += (h - this.height) / 2;
    }
    this.width = w;
    this.height = h;
    this.dpr = dpr;
    this.canvas.width = Math.round(w * dpr);
    this.canvas.height = Math.round(h * dpr);
    this.paint();
  }

  toScreen(p) {
    return [this.ox + p[0] * this.scale, this.oy - p[1] * this.scale];
  }

  toWorld(sx, sy) {
    return [(sx - this.ox) / this.scale, (this.oy - sy) / this.scale];
  }

  eventWorld(e) {
    const rect = this.canvas.getBoundingClientRect();
    return this.toWorld(e.clientX - rect.left, e.clientY - rect.top);
  }

  /** Client (page) coordinates of a world point: for tests and tooltips. */
  toClient(p) {
    const rect = this.canvas.getBoundingClientRect();
    const [sx, sy] = this.toScreen(p);
    return { x: rect.left + sx, y: rect.top + sy };
  }

  /** Pixels to mm at the current zoom. */
  mm(px) {
    return px / this.scale;
  }

  fit(points, margin = 48) {
    const b = bounds(points);
    if (!b || !this.width) return false;
    const bw = Math.max(b.x1 - b.x0, 10);
    const bh = Math.max(b.y1 - b.y0, 10);
    this.scale = Math.max(0.01, Math.min((this.width - 2 * margin) / bw, (this.height - 2 * margin) / bh));
    const cx = (b.x0 + b.x1) / 2;
    const cy = (b.y0 + b.y1) / 2;
    this.ox = this.width / 2 - cx * this.scale;
    this.oy = this.height / 2 + cy * this.scale;
    this.fitted = true;
    this.render();
    return true;
  }

  zoomAt(sx, sy, factor) {
    const next = Math.min(400, Math.max(0.02, this.scale * factor));
    const f = next / this.scale;
    this.ox = sx - (sx - this.ox) * f;
    this.oy = sy - (sy - this.oy) * f;
    this.scale = next;
    this.render();
  }

  onWheel(e) {
    e.preventDefault();
    const rect = this.canvas.getBoundingClientRect();
    const unit = e.deltaMode === 1 ? 16 : e.deltaMode === 2 ? 400 : 1;
    this.zoomAt(e.clientX - rect.left, e.clientY - rect.top, Math.exp(-e.deltaY * unit * 0.0015));
  }

  onDown(e) {
    this.canvas.focus({ preventScroll: true });
    const wantsPan = e.button === 1 || (e.button === 0 && (spaceDown || this.controller.panTool?.()));
    if (wantsPan) {
      e.preventDefault();
      this.pan = { x: e.clientX, y: e.clientY, ox: this.ox, oy: this.oy, id: e.pointerId };
      this.canvas.setPointerCapture(e.pointerId);
      this.canvas.classList.add("panning");
      return;
    }
    if (e.button === 0) this.canvas.setPointerCapture(e.pointerId);
    this.controller.down?.(e, this.eventWorld(e));
  }

  onMove(e) {
    this.cursorWorld = this.eventWorld(e);
    if (this.pan) {
      this.ox = this.pan.ox + (e.clientX - this.pan.x);
      this.oy = this.pan.oy + (e.clientY - this.pan.y);
      this.render();
      return;
    }
    this.controller.move?.(e, this.cursorWorld);
  }

  onUp(e) {
    if (this.pan) {
      this.pan = null;
      this.canvas.classList.remove("panning");
      if (this.canvas.hasPointerCapture(e.pointerId)) this.canvas.releasePointerCapture(e.pointerId);
      return;
    }
    if (this.canvas.hasPointerCapture(e.pointerId)) this.canvas.releasePointerCapture(e.pointerId);
    this.controller.up?.(e, this.eventWorld(e));
  }

  /** Ask for a repaint on the next animation frame. */
  render() {
    if (this.pending) return;
    this.pending = true;
    requestAnimationFrame(() => {
      this.pending = false;
      this.paint();
    });
  }

  paint() {
    const ctx = this.ctx;
    ctx.setTransform(this.dpr, 0, 0, this.dpr, 0, 0);
    ctx.clearRect(0, 0, this.width, this.height);
    this.drawGrid(ctx);
    this.drawScene(ctx, this);
  }

  drawGrid(ctx) {
    const w = this.width;
    const h = this.height;
    ctx.fillStyle = "#fbfcfd";
    ctx.fillRect(0, 0, w, h);
    const minor = niceStep(9 / this.scale);
    const mant = Math.round(minor / 10 ** Math.floor(Math.log10(minor) + 1e-9));
    const major = minor * (mant === 5 ? 4 : 5);
    const [x0, y1] = this.toWorld(0, 0);
    const [x1, y0] = this.toWorld(w, h);

    const lines = (step, color) => {
      ctx.beginPath();
      for (let x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
        const sx = Math.round(this.ox + x * this.scale) + 0.5;
        ctx.moveTo(sx, 0);
        ctx.lineTo(sx, h);
      }
      for (let y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
        const sy = Math.round(this.oy - y * this.scale) + 0.5;
        ctx.moveTo(0, sy);
        ctx.lineTo(w, sy);
      }
      ctx.strokeStyle = color;
      ctx.lineWidth = 1;
      ctx.stroke();
    };
    lines(minor, "#eef1f5");
    lines(major, "#dce2ea");

    // Axes.
    ctx.beginPath();
    const ax = Math.round(this.ox) + 0.5;
    const ay = Math.round(this.oy) + 0.5;
    ctx.moveTo(ax, 0);
    ctx.lineTo(ax, h);
    ctx.moveTo(0, ay);
    ctx.lineTo(w, ay);
    ctx.strokeStyle = "#b9c3cf";
    ctx.stroke();

    // Labels of the major lines, along the bottom and the left edge.
    ctx.font = "10px system-ui, sans-serif";
    ctx.fillStyle = "#8a96a6";
    ctx.textBaseline = "bottom";
    ctx.textAlign = "center";
    for (let x = Math.ceil(x0 / major) * major; x <= x1; x += major) {
      const sx = this.ox + x * this.scale;
      if (sx < 30) continue;
      ctx.fillText(label(x, major), sx, h - 3);
    }
    ctx.textAlign = "left";
    ctx.textBaseline = "middle";
    for (let y = Math.ceil(y0 / major) * major; y <= y1; y += major) {
      const sy = this.oy - y * this.scale;
      if (sy > h - 16) continue;
      ctx.fillText(label(y, major), 4, sy);
    }
    ctx.textAlign = "right";
    ctx.textBaseline = "bottom";
    ctx.fillText(`grid ${label(minor, minor)} / ${label(major, major)} mm`, w - 8, h - 16);
  }
}
