// The design object the sketch edits: a design.json, addressed by the same field paths the
// reader's errors use ("fixed_bodies[1]", "moving_bodies[0].linkage_region", ...).

import { cleanPolygon, parseFieldPath, placed, poseOk } from "./geom.js";

export const DESIGN_FORMAT = "linkwright/design@1";

export function emptyDesign(name = "untitled") {
  return {
    format: DESIGN_FORMAT,
    name,
    units: "mm",
    fixed_bodies: [],
    moving_bodies: [],
    avoid_regions: [],
    mechanism: "auto",
  };
}

const isObject = (v) => v !== null && typeof v === "object" && !Array.isArray(v);

/**
 * Whether a decoded file can be drawn and edited at all (the server judges the rest):
 * an object whose body lists, where present, are lists of objects.
 */
export function editable(raw) {
  if (!isObject(raw)) return false;
  for (const key of ["fixed_bodies", "moving_bodies"]) {
    if (raw[key] === undefined) continue;
    if (!Array.isArray(raw[key]) || !raw[key].every(isObject)) return false;
  }
  if (raw.avoid_regions !== undefined && !Array.isArray(raw.avoid_regions)) return false;
  for (const b of raw.moving_bodies || []) {
    if (b.poses !== undefined && !Array.isArray(b.poses)) return false;
    if (Array.isArray(b.poses) && !b.poses.every(isObject)) return false;
  }
  return true;
}

/** A deep copy of `raw` with the lists the editor walks present (values left as they are). */
export function forEditor(raw) {
  const d = structuredClone(raw);
  d.fixed_bodies ??= [];
  d.moving_bodies ??= [];
  d.avoid_regions ??= [];
  for (const b of d.moving_bodies) {
    b.poses ??= [];
  }
  return d;
}

/** Every item of the sketch, drawn or listed: {path, type, name, body}. */
export function items(design) {
  const out = [];
  (design.fixed_bodies || []).forEach((b, i) => out.push({ path: `fixed_bodies[${i}]`, type: "fixed", name: b.name, body: null }));
  (design.moving_bodies || []).forEach((b, k) => {
    out.push({ path: `moving_bodies[${k}]`, type: "moving", name: b.name, body: k });
    if (Array.isArray(b.linkage_region) && b.linkage_region.length) {
      out.push({ path: `moving_bodies[${k}].linkage_region`, type: "region", name: `${b.name} region`, body: k });
    }
    (Array.isArray(b.avoid_regions) ? b.avoid_regions : []).forEach((_, j) =>
      out.push({ path: `moving_bodies[${k}].avoid_regions[${j}]`, type: "bodyavoid", name: `${b.name} avoid ${j + 1}`, body: k }),
    );
  });
  (design.avoid_regions || []).forEach((_, i) => out.push({ path: `avoid_regions[${i}]`, type: "avoid", name: `avoid ${i + 1}`, body: null }));
  return out;
}

/** {type, body, index} of an item path, or null. */
export function itemKind(path) {
  const t = parseFieldPath(path);
  if (t[0] === "fixed_bodies" && typeof t[1] === "number" && t.length === 2) return { type: "fixed", body: null, index: t[1] };
  if (t[0] === "avoid_regions" && typeof t[1] === "number" && t.length === 2) return { type: "avoid", body: null, index: t[1] };
  if (t[0] === "moving_bodies" && typeof t[1] === "number") {
    if (t.length === 2) return { type: "moving", body: t[1], index: t[1] };
    if (t[2] === "linkage_region") return { type: "region", body: t[1], index: t[1] };
    if (t[2] === "avoid_regions" && typeof t[3] === "number") return { type: "bodyavoid", body: t[1], index: t[3] };
  }
  return null;
}

export function exists(design, path) {
  const k = itemKind(path);
  if (!k) return false;
  if (k.type === "fixed") return isObject(design.fixed_bodies?.[k.index]);
  if (k.type === "avoid") return Array.isArray(design.avoid_regions?.[k.index]);
  const b = design.moving_bodies?.[k.body];
  if (!isObject(b)) return false;
  if (k.type === "moving") return true;
  if (k.type === "region") return Array.isArray(b.linkage_region) && b.linkage_region.length > 0;
  return Array.isArray(b.avoid_regions?.[k.index]);
}

/** The item's polygon as stored (world frame, or the body's own frame for a moving body). */
export function getPolygon(design, path) {
  const k = itemKind(path);
  if (!k || !exists(design, path)) return [];
  let poly;
  if (k.type === "fixed") poly = design.fixed_bodies[k.index].polygon;
  else if (k.type === "avoid") poly = design.avoid_regions[k.index];
  else if (k.type === "moving") poly = design.moving_bodies[k.body].polygon;
  else if (k.type === "region") poly = design.moving_bodies[k.body].linkage_region;
  else poly = design.moving_bodies[k.body].avoid_regions[k.index];
  return Array.isArray(poly) ? poly : [];
}

export function setPolygon(design, path, poly) {
  const k = itemKind(path);
  if (!k) return;
  if (k.type === "fixed") design.fixed_bodies[k.index].polygon = poly;
  else if (k.type === "avoid") design.avoid_regions[k.index] = poly;
  else if (k.type === "moving") design.moving_bodies[k.body].polygon = poly;
  else if (k.type === "region") design.moving_bodies[k.body].linkage_region = poly;
  else design.moving_bodies[k.body].avoid_regions[k.index] = poly;
}

export function deleteItem(design, path) {
  const k = itemKind(path);
  if (!k || !exists(design, path)) return false;
  if (k.type === "fixed") design.fixed_bodies.splice(k.index, 1);
  else if (k.type === "avoid") design.avoid_regions.splice(k.index, 1);
  else if (k.type === "moving") design.moving_bodies.splice(k.body, 1);
  else if (k.type === "region") design.moving_bodies[k.body].linkage_region = [];
  else {
    const b = design.moving_bodies[k.body];
    b.avoid_regions.splice(k.index, 1);
    if (!b.avoid_regions.length) delete b.avoid_regions;
  }
  return true;
}

/** A body name not used yet: prefix1, prefix2, ... */
export function freshName(design, prefix) {
  const used = new Set([...(design.fixed_bodies || []), ...(design.moving_bodies || [])].map((b) => b.name));
  for (let i = 1; ; i++) {
    if (!used.has(`${prefix}${i}`)) return `${prefix}${i}`;
  }
}

/** Every world point of the design (for Fit). */
export function designPoints(design) {
  const pts = [];
  for (const b of design.fixed_bodies || []) pts.push(...cleanPolygon(b.polygon));
  for (const r of design.avoid_regions || []) pts.push(...cleanPolygon(r));
  for (const b of design.moving_bodies || []) {
    pts.push(...cleanPolygon(b.linkage_region));
    for (const r of Array.isArray(b.avoid_regions) ? b.avoid_regions : []) pts.push(...cleanPolygon(r));
    for (const pose of b.poses || []) if (poseOk(pose)) pts.push(...placed(b.polygon, pose));
  }
  return pts;
}

/**
 * Why the sketch is not a design yet (nothing to ask the server), or null when it is
 * complete enough to be checked.
 */
export function incomplete(design) {
  const moving = design.moving_bodies || [];
  if (!moving.length) return "draw a moving body";
  for (const b of moving) {
    if (!Array.isArray(b.poses) || b.poses.length < 2) return `give ${b.name} a second key pose (Add pose)`;
    if (!Array.isArray(b.linkage_region) || b.linkage_region.length < 3) return `draw ${b.name}'s linkage region`;
  }
  return null;
}
