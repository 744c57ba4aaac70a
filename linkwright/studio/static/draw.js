// Canvas drawing primitives shared by the two modes: polygons, hatching, joints, ground
// marks, and a linkage drawn from one crank step of its motion.json.

import { finitePoint, placed, pointInPolygon, poseOk, segmentDistance } from "./geom.js";

export const BODY_COLORS = ["#2563eb", "#d9480f", "#0f9d58", "#7c3aed", "#c2255c", "#0b7285", "#a16207", "#475569"];
// Links that carry no body: colours apart from the bodies' (a body's link is its colour).
export const LINK_COLORS = ["#2f9e44", "#ae3ec9", "#1098ad", "#5c940d", "#862e9c", "#495057"];
export const CRANK_COLOR = "#f59f00";
export const ERROR_COLOR = "#e03131";

export function bodyColor(i) {
  return BODY_COLORS[i % BODY_COLORS.length];
}

export function alpha(hex, a) {
  const v = parseInt(hex.slice(1), 16);
  return `rgba(${(v >> 16) & 255}, ${(v >> 8) & 255}, ${v & 255}, ${a})`;
}

const patterns = new Map();

/** A diagonal hatch pattern in `color` over `background`. */
export function hatch(ctx, color, background = "transparent", spacing = 7) {
  const key = `${color}|${background}|${spacing}`;
  if (patterns.has(key)) return patterns.get(key);
  const size = spacing * 2;
  const tile = document.createElement("canvas");
  tile.width = size;
  tile.height = size;
  const t = tile.getContext("2d");
  if (background !== "transparent") {
    t.fillStyle = background;
    t.fillRect(0, 0, size, size);
  }
  t.strokeStyle = color;
  t.lineWidth = 1;
  t.beginPath();
  for (let k = -1; k <= 2; k++) {
    t.moveTo(k * spacing - 1, size + 1);
    t.lineTo(k * spacing + size + 1, -1);
  }
  t.stroke();
  const pattern = ctx.createPattern(tile, "repeat");
  patterns.set(key, pattern);
  return pattern;
}

export function tracePolygon(ctx, view, pts, closed = true) {
  ctx.beginPath();
  pts.forEach((p, i) => {
    const [x, y] = view.toScreen(p);
    if (i === 0) ctx.moveTo(x, y);
    else ctx.lineTo(x, y);
  });
  if (closed) ctx.closePath();
}

/** Fill and stroke a world polygon. style: {fill, stroke, width, dash, closed} */
export function polygon(ctx, view, pts, style) {
  if (pts.length < 2) return;
  tracePolygon(ctx, view, pts, style.closed !== false);
  if (style.fill && style.closed !== false) {
    ctx.fillStyle = style.fill;
    ctx.fill();
  }
  if (style.stroke) {
    ctx.setLineDash(style.dash || []);
    ctx.lineWidth = style.width || 1.5;
    ctx.strokeStyle = style.stroke;
    ctx.lineJoin = "round";
    ctx.stroke();
    ctx.setLineDash([]);
  }
}

export function polyline(ctx, view, pts, style) {
  polygon(ctx, view, pts, { ...style, closed: false });
}

/** ``text`` broken at spaces into lines no wider than ``width`` px in the context's font. */
export function wrapLines(ctx, text, width) {
  const lines = [];
  let line = "";
  for (const word of text.split(" ")) {
    const next = line ? `${line} ${word}` : word;
    if (line && ctx.measureText(next).width > width) {
      lines.push(line);
      line = word;
    } else line = next;
  }
  if (line) lines.push(line);
  return lines;
}

/** A label with a light background at a screen point. */
export function tag(ctx, text, sx, sy, color = "#1f2937", opts = {}) {
  ctx.font = opts.font || "600 11px system-ui, sans-serif";
  const w = ctx.measureText(text).width + 8;
  const h = 16;
  ctx.fillStyle = opts.background || "rgba(255,255,255,0.85)";
  ctx.strokeStyle = color;
  ctx.lineWidth = 1;
  ctx.beginPath();
  ctx.roundRect(sx - w / 2, sy - h / 2, w, h, 4);
  ctx.fill();
  if (opts.border !== false) ctx.stroke();
  ctx.fillStyle = color;
  ctx.textAlign = "center";
  ctx.textBaseline = "middle";
  ctx.fillText(text, sx, sy + 0.5);
}

export function circle(ctx, sx, sy, r, fill, stroke, width = 1.5) {
  ctx.beginPath();
  ctx.arc(sx, sy, r, 0, 2 * Math.PI);
  if (fill) {
    ctx.fillStyle = fill;
    ctx.fill();
  }
  if (stroke) {
    ctx.lineWidth = width;
    ctx.strokeStyle = stroke;
    ctx.stroke();
  }
}

/** The ground mark under a pivot at a screen point: a small triangle on a hatched base. */
export function groundMark(ctx, sx, sy, size = 9) {
  const top = sy + 3;
  ctx.beginPath();
  ctx.moveTo(sx, top - 3);
  ctx.lineTo(sx - size, top + size * 1.3);
  ctx.lineTo(sx + size, top + size * 1.3);
  ctx.closePath();
  ctx.fillStyle = "rgba(255,255,255,0.9)";
  ctx.fill();
  ctx.lineWidth = 1.5;
  ctx.strokeStyle = "#343a40";
  ctx.stroke();
  const base = top + size * 1.3;
  ctx.beginPath();
  ctx.moveTo(sx - size - 4, base);
  ctx.lineTo(sx + size + 4, base);
  for (let x = -size - 2; x <= size + 4; x += 4) {
    ctx.moveTo(sx + x, base);
    ctx.lineTo(sx + x - 4, base + 4);
  }
  ctx.stroke();
}

export function joint(ctx, sx, sy, r = 4.5, color = "#212529") {
  circle(ctx, sx, sy, r, "#ffffff", color, 2);
}

/** Convex hull (monotone chain) of screen points, for links with three or more joints. */
function hull(points) {
  const p = points.slice().sort((a, b) => a[0] - b[0] || a[1] - b[1]);
  if (p.length < 3) return p;
  const cross = (o, a, b) => (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
  const lower = [];
  for (const q of p) {
    while (lower.length >= 2 && cross(lower[lower.length - 2], lower[lower.length - 1], q) <= 0) lower.pop();
    lower.push(q);
  }
  const upper = [];
  for (let i = p.length - 1; i >= 0; i--) {
    const q = p[i];
    while (upper.length >= 2 && cross(upper[upper.length - 2], upper[upper.length - 1], q) <= 0) upper.pop();
    upper.push(q);
  }
  upper.pop();
  lower.pop();
  return lower.concat(upper);
}

/**
 * The outline of a convex polygon (screen points, in hull order) grown by ``r`` px: its
 * edges pushed out, joined by arcs round its corners. Two points make a bar with round
 * ends. One path, so that one fill draws the whole part at one opacity.
 */
function roundedHull(ctx, shape, r) {
  const n = shape.length;
  // Screen y is down: the hull's turn sets which side of each edge is outside.
  let area = 0;
  for (let i = 0; i < n; i++) {
    const [x0, y0] = shape[i];
    const [x1, y1] = shape[(i + 1) % n];
    area += x0 * y1 - x1 * y0;
  }
  const turn = n > 2 && area < 0 ? -1 : 1;
  const normal = (a, b) => {
    const dx = b[0] - a[0];
    const dy = b[1] - a[1];
    const len = Math.hypot(dx, dy) || 1;
    return Math.atan2((-turn * dx) / len, (turn * dy) / len);
  };
  ctx.beginPath();
  if (n === 1) ctx.arc(shape[0][0], shape[0][1], r, 0, 2 * Math.PI);
  for (let i = 0; n > 1 && i < n; i++) {
    const p = shape[i];
    ctx.arc(p[0], p[1], r, normal(shape[(i + n - 1) % n], p), normal(p, shape[(i + 1) % n]), turn < 0);
  }
  ctx.closePath();
}

/**
 * A rigid link through screen points: a bar for two joints, and for more one filled plate
 * round all of them (their hull, grown by half the bar's width), filled once, so that a
 * ternary reads as one rigid part and not as three bars; ``opts.outline`` a halo under it,
 * ``opts.edge`` a thin line round it.
 */
export function linkShape(ctx, pts, color, width, opts = {}) {
  if (pts.length < 2) return;
  const shape = pts.length === 2 ? pts : hull(pts);
  if (opts.outline) {
    roundedHull(ctx, shape, width / 2 + 2);
    ctx.fillStyle = opts.outline;
    ctx.fill();
  }
  roundedHull(ctx, shape, width / 2);
  ctx.fillStyle = alpha(color, opts.alpha ?? 0.55);
  ctx.fill();
  ctx.lineWidth = 1;
  ctx.strokeStyle = alpha(color, 0.9);
  ctx.stroke();
}

/** The point of a polygon's outline nearest ``p`` (all in screen px). */
function nearestOnOutline(p, poly) {
  let best = null;
  let bestD = Infinity;
  for (let i = 0; i < poly.length; i++) {
    const a = poly[i];
    const b = poly[(i + 1) % poly.length];
    const { d, t } = segmentDistance(p, a, b);
    if (d < bestD) {
      bestD = d;
      best = [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
    }
  }
  return best;
}

/**
 * The crank: an arc about its ground pivot from the first pose's angle to the last, an
 * arrowhead at the end, in the crank's colour, and the word "crank" by it. Angles are
 * world degrees (y up), the pivot a screen point.
 */
function crankSweep(ctx, pivot, radius, fromDeg, toDeg) {
  const [gx, gy] = pivot;
  const a0 = (-fromDeg * Math.PI) / 180;
  const a1 = (-toDeg * Math.PI) / 180;
  const ccw = toDeg >= fromDeg; // counter-clockwise in the world: the other way on screen
  ctx.beginPath();
  ctx.arc(gx, gy, radius, a0, a1, ccw);
  ctx.strokeStyle = "#b35c00";
  ctx.lineWidth = 2;
  ctx.setLineDash([]);
  ctx.stroke();
  const tip = [gx + radius * Math.cos(a1), gy + radius * Math.sin(a1)];
  const tangent = ccw ? [Math.sin(a1), -Math.cos(a1)] : [-Math.sin(a1), Math.cos(a1)];
  const normal = [-tangent[1], tangent[0]];
  ctx.beginPath();
  ctx.moveTo(tip[0] + 7 * tangent[0], tip[1] + 7 * tangent[1]);
  ctx.lineTo(tip[0] + 4 * normal[0], tip[1] + 4 * normal[1]);
  ctx.lineTo(tip[0] - 4 * normal[0], tip[1] - 4 * normal[1]);
  ctx.closePath();
  ctx.fillStyle = "#b35c00";
  ctx.fill();
  const mid = (a0 + a1) / 2 + (Math.abs(a1 - a0) > Math.PI && !ccw ? Math.PI : 0);
  tag(ctx, "crank", gx + (radius + 16) * Math.cos(mid), gy + (radius + 16) * Math.sin(mid), "#b35c00");
}

/**
 * The linkage at crank step `step` of `motion`: every link through its joints, the crank
 * highlighted with its sweep, ground pivots marked, the slider's rail. A link that carries
 * a body is drawn in the body's colour and braced to its outline, so that the body and its
 * link read as one rigid part (a six-bar's ternary body too). Bodies are drawn by the
 * caller.
 */
export function drawLinkage(ctx, view, linkage, motion, step, bodies = {}) {
  if (!linkage || !motion || !motion.joints) return;
  const at = {};
  for (const [name, track] of Object.entries(motion.joints)) {
    const p = Array.isArray(track) ? track[Math.min(step, track.length - 1)] : null;
    if (finitePoint(p)) at[name] = view.toScreen(p);
  }
  const joints = linkage.joints || {};
  const crank = linkage.crank || {};
  const width = Math.max(6, Math.min(14, 5 * view.scale));

  const slider = linkage.slider;
  if (slider && finitePoint(slider.origin) && finitePoint(slider.direction)) {
    const [s0, s1] = Array.isArray(slider.stroke_mm) ? slider.stroke_mm : [0, 0];
    const pad = Math.max(5, 0.15 * Math.abs(s1 - s0));
    const a = [slider.origin[0] + (s0 - pad) * slider.direction[0], slider.origin[1] + (s0 - pad) * slider.direction[1]];
    const b = [slider.origin[0] + (s1 + pad) * slider.direction[0], slider.origin[1] + (s1 + pad) * slider.direction[1]];
    const [ax, ay] = view.toScreen(a);
    const [bx, by] = view.toScreen(b);
    ctx.lineCap = "round";
    ctx.strokeStyle = "#495057";
    ctx.lineWidth = 4;
    ctx.beginPath();
    ctx.moveTo(ax, ay);
    ctx.lineTo(bx, by);
    ctx.stroke();
    ctx.strokeStyle = "#ced4da";
    ctx.lineWidth = 1.5;
    ctx.stroke();
    ctx.lineCap = "butt";
  }

  const links = Array.isArray(linkage.links) ? linkage.links : [];
  let other = 0;
  links.forEach((link) => {
    const names = Array.isArray(link.joints) ? link.joints : [];
    const pts = names.map((n) => at[n]).filter(Boolean);
    const isCrank = names.includes(crank.ground) && names.includes(crank.tip) && names.length === 2;
    if (isCrank) return; // drawn last, on top
    const b = link.body ? bodies[link.body] : null;
    const track = link.body && motion.bodies ? motion.bodies[link.body] : null;
    const pose = Array.isArray(track) ? track[Math.min(step, track.length - 1)] : null;
    if (!b || !poseOk(pose)) {
      linkShape(ctx, pts, LINK_COLORS[other++ % LINK_COLORS.length], width);
      return;
    }
    // The body's link: one plate in the body's colour round its joints and, for each
    // joint outside the body, the nearest point of the body's outline, so that the body
    // and its joints read as one rigid part.
    const outline = placed(b.polygon, pose).map((p) => view.toScreen(p));
    const color = b.color || "#495057";
    const plate = pts.slice();
    for (const p of pts) {
      if (outline.length < 3 || pointInPolygon(p, outline)) continue;
      const q = nearestOnOutline(p, outline);
      if (q) plate.push(q);
    }
    linkShape(ctx, plate, color, width, { alpha: 0.7 });
  });
  if (at[crank.ground] && at[crank.tip]) {
    linkShape(ctx, [at[crank.ground], at[crank.tip]], CRANK_COLOR, width + 2, {
      alpha: 0.9,
      outline: "rgba(120, 70, 0, 0.35)",
    });
    const angles = Array.isArray(motion.crank_deg) ? motion.crank_deg : [];
    if (angles.length > 1) crankSweep(ctx, at[crank.ground], width + 18, angles[0], angles[angles.length - 1]);
  }

  for (const [name, j] of Object.entries(joints)) {
    if (j && j.ground && at[name]) groundMark(ctx, at[name][0], at[name][1]);
  }
  if (slider && at[slider.joint]) {
    const [x, y] = at[slider.joint];
    ctx.fillStyle = "#ffffff";
    ctx.strokeStyle = "#343a40";
    ctx.lineWidth = 2;
    ctx.beginPath();
    ctx.rect(x - 8, y - 6, 16, 12);
    ctx.fill();
    ctx.stroke();
  }
  for (const [name, p] of Object.entries(at)) {
    const ground = joints[name] && joints[name].ground;
    // The crank's two joints in its colour: the driven one (the servo's) the larger.
    const driven = name === crank.ground;
    const color = driven || name === crank.tip ? "#b35c00" : "#212529";
    if (driven) circle(ctx, p[0], p[1], 7, "#fff4e6", "#b35c00", 3);
    else joint(ctx, p[0], p[1], ground ? 5 : 4.5, color);
  }
}

/** The paths of the moving joints (thin, dashed) and of each body's frame origin (its
 * colour) over the whole motion, under the linkage. */
export function drawTraces(ctx, view, linkage, motion, bodies = {}) {
  if (!linkage || !motion) return;
  const joints = linkage.joints || {};
  for (const [name, track] of Object.entries(motion.joints || {})) {
    if ((joints[name] && joints[name].ground) || !Array.isArray(track)) continue;
    polyline(ctx, view, track.filter(finitePoint), { stroke: "rgba(73, 80, 87, 0.55)", width: 1.2, dash: [4, 3] });
  }
  for (const [name, track] of Object.entries(motion.bodies || {})) {
    if (!Array.isArray(track)) continue;
    const color = (bodies[name] && bodies[name].color) || "#495057";
    polyline(ctx, view, track.filter(poseOk).map((p) => [p.x, p.y]), { stroke: alpha(color, 0.8), width: 1.8 });
  }
}

/** A moving body's polygon placed at `pose`, with the given style. */
export function body(ctx, view, poly, pose, style) {
  if (!poseOk(pose)) return [];
  const pts = placed(poly, pose);
  polygon(ctx, view, pts, style);
  return pts;
}

