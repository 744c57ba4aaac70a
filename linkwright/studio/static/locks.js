// Pivot locks: design.json's pivot_locks, a fixed pivot held at a point ({joint, at}) or on
// a segment ({joint, segment}) by the next synthesis (docs/formats.md), and how the canvas
// shows them.

import { alpha, tag } from "./draw.js";

export const LOCK_COLOR = "#7048e8";

/** The design's lock of `joint`, or null. */
export function lockOf(design, joint) {
  return (Array.isArray(design.pivot_locks) ? design.pivot_locks : []).find((l) => l && l.joint === joint) || null;
}

/** Put `lock` in the design, in place of any lock of the same joint. */
export function setLock(design, lock) {
  const others = (Array.isArray(design.pivot_locks) ? design.pivot_locks : []).filter((l) => !l || l.joint !== lock.joint);
  design.pivot_locks = [...others, lock];
}

/** Take `joint`'s lock out of the design (and the key with the last one). */
export function removeLock(design, joint) {
  const left = (Array.isArray(design.pivot_locks) ? design.pivot_locks : []).filter((l) => !l || l.joint !== joint);
  if (left.length) design.pivot_locks = left;
  else delete design.pivot_locks;
}

/** A lock at the point `xy` [mm], rounded to a micrometre, as the file writes it. */
export function lockAt(joint, xy) {
  return { joint, at: xy.map(micro) };
}

/** A lock on the segment through `xy` at `deg` from the x axis, `lengthMm` long, centred on it. */
export function lockOnLine(joint, xy, deg, lengthMm) {
  const t = (deg * Math.PI) / 180;
  const h = lengthMm / 2;
  const u = [Math.cos(t) * h, Math.sin(t) * h];
  return lockOnSegment(joint, [xy[0] - u[0], xy[1] - u[1]], [xy[0] + u[0], xy[1] + u[1]]);
}

/** A lock on the segment from `a` to `b` [mm], as drawn on the canvas: the pivot need not
 * be on it now, the next synthesis puts it there. */
export function lockOnSegment(joint, a, b) {
  return { joint, segment: [a.map(micro), b.map(micro)] };
}

function micro(v) {
  return Math.round(v * 1e6) / 1e6;
}

const finitePoint = (p) => Array.isArray(p) && p.length === 2 && p.every((v) => typeof v === "number" && Number.isFinite(v));

/** One line for the list: "q0 locked at (12.00, 40.50)" or "r0 on the line (..)–(..)". */
export function describeLock(lock) {
  const pt = (p) => (finitePoint(p) ? `(${p[0].toFixed(2)}, ${p[1].toFixed(2)})` : "(?)");
  if (Array.isArray(lock.segment)) return `${lock.joint} on the line ${pt(lock.segment[0])}–${pt(lock.segment[1])}`;
  return `${lock.joint} locked at ${pt(lock.at)}`;
}

/** Every lock of the design on the canvas: a crossed ring at a point, a rail for a segment. */
export function drawLocks(ctx, view, design) {
  for (const lock of Array.isArray(design.pivot_locks) ? design.pivot_locks : []) {
    if (!lock) continue;
    const ends = Array.isArray(lock.segment) ? lock.segment.filter(finitePoint) : [];
    let label = null;
    ctx.save();
    ctx.strokeStyle = LOCK_COLOR;
    ctx.fillStyle = alpha(LOCK_COLOR, 0.15);
    ctx.lineWidth = 2;
    if (ends.length === 2) {
      const [a, b] = ends.map((p) => view.toScreen(p));
      ctx.setLineDash([8, 4]);
      ctx.beginPath();
      ctx.moveTo(a[0], a[1]);
      ctx.lineTo(b[0], b[1]);
      ctx.stroke();
      ctx.setLineDash([]);
      const n = Math.hypot(b[0] - a[0], b[1] - a[1]) || 1;
      const [nx, ny] = [(-(b[1] - a[1]) / n) * 6, ((b[0] - a[0]) / n) * 6];
      for (const p of [a, b]) {
        ctx.beginPath();
        ctx.moveTo(p[0] - nx, p[1] - ny);
        ctx.lineTo(p[0] + nx, p[1] + ny);
        ctx.stroke();
      }
      label = [(a[0] + b[0]) / 2, (a[1] + b[1]) / 2];
    } else if (finitePoint(lock.at)) {
      const [sx, sy] = view.toScreen(lock.at);
      ctx.beginPath();
      ctx.arc(sx, sy, 9, 0, 2 * Math.PI);
      ctx.fill();
      ctx.stroke();
      ctx.beginPath();
      ctx.moveTo(sx - 13, sy);
      ctx.lineTo(sx + 13, sy);
      ctx.moveTo(sx, sy - 13);
      ctx.lineTo(sx, sy + 13);
      ctx.stroke();
      label = [sx, sy];
    }
    ctx.restore();
    // Below the lock, clear of the linkage's own labels (the crank's sits above its pivot).
    if (label) tag(ctx, Array.isArray(lock.segment) ? `${lock.joint} on line` : `${lock.joint} locked`, label[0], label[1] + 24, LOCK_COLOR);
  }
}
