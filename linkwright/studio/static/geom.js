// Plane geometry for the studio: poses, polygons, hit tests, field paths and the
// centripetal Catmull-Rom spline of path mode. Points are [x, y] arrays in mm, y up.

export const DEG = Math.PI / 180;

/** A finite number from a JSON value, or NaN (strings, null, booleans are not numbers). */
export function num(value) {
  return typeof value === "number" && Number.isFinite(value) ? value : NaN;
}

export function finitePoint(p) {
  return Array.isArray(p) && Number.isFinite(num(p[0])) && Number.isFinite(num(p[1]));
}

/** The points of a polygon that are drawable ([x, y] with finite numbers). */
export function cleanPolygon(poly) {
  return Array.isArray(poly) ? poly.filter(finitePoint) : [];
}

export function poseOk(pose) {
  return (
    pose !== null &&
    typeof pose === "object" &&
    Number.isFinite(num(pose.x)) &&
    Number.isFinite(num(pose.y)) &&
    Number.isFinite(num(pose.theta_deg))
  );
}

/** world = R(theta) p + (x, y) */
export function toWorld(pose, p) {
  const t = num(pose.theta_deg) * DEG;
  const c = Math.cos(t);
  const s = Math.sin(t);
  return [c * p[0] - s * p[1] + num(pose.x), s * p[0] + c * p[1] + num(pose.y)];
}

/** The inverse of toWorld: a world point in the body's own frame. */
export function toLocal(pose, w) {
  const t = num(pose.theta_deg) * DEG;
  const c = Math.cos(t);
  const s = Math.sin(t);
  const dx = w[0] - num(pose.x);
  const dy = w[1] - num(pose.y);
  return [c * dx + s * dy, -s * dx + c * dy];
}

export function placed(polygon, pose) {
  return cleanPolygon(polygon).map((p) => toWorld(pose, p));
}

export function dist(a, b) {
  return Math.hypot(a[0] - b[0], a[1] - b[1]);
}

export function pointInPolygon(p, poly) {
  let inside = false;
  for (let i = 0, j = poly.length - 1; i < poly.length; j = i++) {
    const [xi, yi] = poly[i];
    const [xj, yj] = poly[j];
    if (yi > p[1] !== yj > p[1] && p[0] < ((xj - xi) * (p[1] - yi)) / (yj - yi) + xi) {
      inside = !inside;
    }
  }
  return inside;
}

/** Distance from p to the segment a-b, and the segment parameter of the nearest point. */
export function segmentDistance(p, a, b) {
  const dx = b[0] - a[0];
  const dy = b[1] - a[1];
  const len2 = dx * dx + dy * dy;
  let t = len2 > 0 ? ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2 : 0;
  t = Math.max(0, Math.min(1, t));
  return { d: Math.hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy), t };
}

export function polygonEdgeDistance(p, poly, closed = true) {
  let best = Infinity;
  const n = poly.length;
  for (let i = 0; i < (closed ? n : n - 1); i++) {
    best = Math.min(best, segmentDistance(p, poly[i], poly[(i + 1) % n]).d);
  }
  return best;
}

export function centroid(points) {
  let x = 0;
  let y = 0;
  for (const p of points) {
    x += p[0];
    y += p[1];
  }
  return points.length ? [x / points.length, y / points.length] : [0, 0];
}

/** The area centroid of a simple polygon (the vertex mean when it has no area). */
export function areaCentroid(poly) {
  let a = 0;
  let cx = 0;
  let cy = 0;
  for (let i = 0; i < poly.length; i++) {
    const p = poly[i];
    const q = poly[(i + 1) % poly.length];
    const c = p[0] * q[1] - q[0] * p[1];
    a += c;
    cx += (p[0] + q[0]) * c;
    cy += (p[1] + q[1]) * c;
  }
  if (Math.abs(a) < 1e-12) return centroid(poly);
  return [cx / (3 * a), cy / (3 * a)];
}

export function signedArea(poly) {
  let a = 0;
  for (let i = 0; i < poly.length; i++) {
    const p = poly[i];
    const q = poly[(i + 1) % poly.length];
    a += p[0] * q[1] - q[0] * p[1];
  }
  return a / 2;
}

/** Counter-clockwise copy (the reader's convention). */
export function ccw(poly) {
  return signedArea(poly) < 0 ? poly.slice().reverse() : poly.slice();
}

export function bounds(points) {
  let x0 = Infinity;
  let y0 = Infinity;
  let x1 = -Infinity;
  let y1 = -Infinity;
  for (const p of points) {
    if (!finitePoint(p)) continue;
    x0 = Math.min(x0, p[0]);
    y0 = Math.min(y0, p[1]);
    x1 = Math.max(x1, p[0]);
    y1 = Math.max(y1, p[1]);
  }
  return x0 <= x1 ? { x0, y0, x1, y1 } : null;
}

export function round(v, digits = 3) {
  const f = 10 ** digits;
  return Math.round(v * f) / f;
}

export function snap(v, step) {
  return step > 0 ? round(Math.round(v / step) * step, 6) : round(v, 3);
}

/** Normalise an angle in degrees to (-180, 180]. */
export function wrapDeg(a) {
  let r = ((((a + 180) % 360) + 360) % 360) - 180;
  if (r === -180) r = 180;
  return r;
}

// Field paths ---------------------------------------------------------------------------

/** "moving_bodies[0].poses[2].x" -> ["moving_bodies", 0, "poses", 2, "x"] */
export function parseFieldPath(path) {
  if (typeof path !== "string" || !path) return [];
  const out = [];
  const re = /([A-Za-z_][A-Za-z0-9_]*)|\[(\d+)\]/g;
  let m;
  while ((m = re.exec(path)) !== null) {
    out.push(m[1] !== undefined ? m[1] : Number(m[2]));
  }
  return out;
}

/** The field path a message names when the error has no `field` ("design: a.b[0]: ..."). */
export function fieldFromMessage(message) {
  if (typeof message !== "string") return null;
  const parts = message.split(": ");
  for (const part of parts.slice(0, -1)) {
    if (/^(fixed_bodies|moving_bodies|avoid_regions|weights|search|mechanism|name|format|units|points|closed)\b/.test(part)) {
      return part;
    }
  }
  return null;
}

/**
 * Where an error points in a design: the item (its path, as the sketch addresses items),
 * the pose index, and the field itself.
 */
export function locateField(field) {
  const t = parseFieldPath(field);
  const where = { field, item: null, pose: null, key: null };
  if (t[0] === "fixed_bodies" && typeof t[1] === "number") {
    where.item = `fixed_bodies[${t[1]}]`;
  } else if (t[0] === "avoid_regions" && typeof t[1] === "number") {
    where.item = `avoid_regions[${t[1]}]`;
  } else if (t[0] === "moving_bodies" && typeof t[1] === "number") {
    const body = `moving_bodies[${t[1]}]`;
    where.item = body;
    if (t[2] === "linkage_region") where.item = `${body}.linkage_region`;
    else if (t[2] === "avoid_regions" && typeof t[3] === "number") {
      where.item = `${body}.avoid_regions[${t[3]}]`;
    } else if (t[2] === "poses") {
      if (typeof t[3] === "number") where.pose = t[3];
      where.key = t[4] ?? null;
    }
  } else if (t.length) {
    where.key = t[0];
  }
  return where;
}

// Centripetal Catmull-Rom ------------------------------------------------------------------

function lerp(a, b, ta, tb, t) {
  const d = tb - ta;
  const u = d === 0 ? 0 : (t - ta) / d;
  return [a[0] + (b[0] - a[0]) * u, a[1] + (b[1] - a[1]) * u];
}

function crPoint(p0, p1, p2, p3, u) {
  const knot = (a, b) => Math.max(Math.sqrt(dist(a, b)), 1e-6);
  const t0 = 0;
  const t1 = t0 + knot(p0, p1);
  const t2 = t1 + knot(p1, p2);
  const t3 = t2 + knot(p2, p3);
  const t = t1 + (t2 - t1) * u;
  const a1 = lerp(p0, p1, t0, t1, t);
  const a2 = lerp(p1, p2, t1, t2, t);
  const a3 = lerp(p2, p3, t2, t3, t);
  const b1 = lerp(a1, a2, t0, t2, t);
  const b2 = lerp(a2, a3, t1, t3, t);
  return lerp(b1, b2, t1, t2, t);
}

/**
 * The closed centripetal Catmull-Rom spline through `ctrl`, sampled at `total` points
 * (spread over the segments by chord length); `segmentOf[i]` is the control segment of
 * sample i (segment k runs from ctrl[k] to ctrl[k+1]).
 */
export function catmullRomClosed(ctrl, total = 120) {
  const n = ctrl.length;
  if (n < 3) return { points: ctrl.map((p) => p.slice()), segmentOf: ctrl.map((_, i) => i) };
  const lengths = ctrl.map((p, i) => Math.max(dist(p, ctrl[(i + 1) % n]), 1e-9));
  const sum = lengths.reduce((a, b) => a + b, 0);
  // Largest-remainder split of `total` samples, at least one per segment.
  const raw = lengths.map((l) => (l / sum) * total);
  const counts = raw.map((r) => Math.max(1, Math.floor(r)));
  let left = total - counts.reduce((a, b) => a + b, 0);
  const order = raw.map((r, i) => [r - Math.floor(r), i]).sort((a, b) => b[0] - a[0]);
  for (let k = 0; left > 0 && k < order.length; k++, left--) counts[order[k][1]] += 1;
  const points = [];
  const segmentOf = [];
  for (let i = 0; i < n; i++) {
    const p0 = ctrl[(i - 1 + n) % n];
    const p1 = ctrl[i];
    const p2 = ctrl[(i + 1) % n];
    const p3 = ctrl[(i + 2) % n];
    for (let k = 0; k < counts[i]; k++) {
      points.push(crPoint(p0, p1, p2, p3, k / counts[i]));
      segmentOf.push(i);
    }
  }
  return { points, segmentOf };
}

/** `count` points spread evenly by arc length along the closed polyline `points`. */
export function resampleClosed(points, count) {
  const n = points.length;
  if (n < 3) return points.map((p) => p.slice());
  const cum = [0];
  for (let i = 0; i < n; i++) cum.push(cum[i] + dist(points[i], points[(i + 1) % n]));
  const total = cum[n];
  const out = [];
  let j = 0;
  for (let k = 0; k < count; k++) {
    const s = (k / count) * total;
    while (j < n - 1 && cum[j + 1] < s) j++;
    const seg = cum[j + 1] - cum[j];
    const u = seg > 0 ? (s - cum[j]) / seg : 0;
    const a = points[j];
    const b = points[(j + 1) % n];
    out.push([round(a[0] + (b[0] - a[0]) * u, 3), round(a[1] + (b[1] - a[1]) * u, 3)]);
  }
  return out;
}
