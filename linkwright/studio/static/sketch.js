// Motion mode's canvas: the sketch (fixed bodies, moving bodies and their key poses,
// linkage and avoid regions), its tools, and the selected candidate animated over it.

import { bodyColor, alpha, body, circle, drawLinkage, drawTraces, ERROR_COLOR, hatch, polygon, polyline, tag, wrapLines } from "./draw.js";
import {
  DEG,
  areaCentroid,
  ccw,
  centroid,
  cleanPolygon,
  dist,
  num,
  placed,
  pointInPolygon,
  polygonEdgeDistance,
  poseOk,
  round,
  snap,
  toLocal,
  wrapDeg,
} from "./geom.js";
import { drawLocks, LOCK_COLOR } from "./locks.js";
import { exists, freshName, getPolygon, itemKind, items, setPolygon } from "./model.js";
import { View } from "./view.js";

const SELECT = "#1971c2";
const HIT_PX = 8;

export class Sketch {
  constructor(app, canvas) {
    this.app = app;
    this.draft = null; // the rectangle, polygon or pivot lock's line being drawn
    this.drag = null;
    this.hover = null;
    this.view = new View(canvas, (ctx, view) => this.draw(ctx, view), this);
  }

  render() {
    this.view.render();
  }

  // Geometry of the selected moving body's handles ------------------------------------

  bodyReach(b) {
    const poly = cleanPolygon(b.polygon);
    let r = 0;
    for (const p of poly) r = Math.max(r, Math.hypot(p[0], p[1]));
    return r;
  }

  rotationHandle(b, pose) {
    const arm = this.bodyReach(b) * 0.6 + this.view.mm(34);
    const t = num(pose.theta_deg) * DEG;
    return [num(pose.x) + arm * Math.cos(t), num(pose.y) + arm * Math.sin(t)];
  }

  selectedBodyIndex() {
    const sel = this.app.selection.item;
    const k = sel ? itemKind(sel) : null;
    return k && k.type === "moving" ? k.body : null;
  }

  // Hit tests ---------------------------------------------------------------------------

  hitTest(w) {
    const d = this.app.design;
    const tol = this.view.mm(HIT_PX);
    const sel = this.app.selection;
    const k = this.selectedBodyIndex();

    if (k !== null && this.app.handlesShown()) {
      const b = d.moving_bodies[k];
      const poses = b.poses || [];
      for (let i = poses.length - 1; i >= 0; i--) {
        if (!poseOk(poses[i])) continue;
        if (dist(w, this.rotationHandle(b, poses[i])) <= tol) return { kind: "rotate", body: k, pose: i };
      }
      for (let i = poses.length - 1; i >= 0; i--) {
        if (!poseOk(poses[i])) continue;
        if (dist(w, [num(poses[i].x), num(poses[i].y)]) <= tol * 1.3) return { kind: "pose", body: k, pose: i };
      }
    }
    // The shown linkage's joints (and a slider's guide end): the nearest within reach.
    let joint = null;
    for (const h of this.app.jointHandles()) {
      const gap = dist(w, h.at);
      if (gap <= tol && (!joint || gap < joint.gap)) joint = { kind: h.kind, joint: h.name, gap };
    }
    if (joint) return joint;
    if (sel.item && exists(d, sel.item)) {
      const verts = this.worldVertices(sel.item, sel.pose);
      for (let i = 0; i < verts.length; i++) {
        if (dist(w, verts[i]) <= tol) return { kind: "vertex", item: sel.item, vertex: i, pose: sel.pose };
      }
    }
    // Moving bodies: the selected one's key poses, then every body at its first pose.
    if (k !== null) {
      const b = d.moving_bodies[k];
      const poses = b.poses || [];
      for (let i = poses.length - 1; i >= 0; i--) {
        if (poseOk(poses[i]) && pointInPolygon(w, placed(b.polygon, poses[i]))) {
          return { kind: "item", item: `moving_bodies[${k}]`, pose: i };
        }
      }
    }
    const moving = d.moving_bodies || [];
    for (let j = moving.length - 1; j >= 0; j--) {
      const b = moving[j];
      const pose = (b.poses || [])[0];
      if (pose && poseOk(pose) && pointInPolygon(w, placed(b.polygon, pose))) {
        return { kind: "item", item: `moving_bodies[${j}]`, pose: 0 };
      }
    }
    const order = ["fixed", "bodyavoid", "avoid", "region"];
    const all = items(d);
    for (const type of order) {
      for (const it of all.filter((x) => x.type === type).reverse()) {
        const poly = cleanPolygon(getPolygon(d, it.path));
        if (poly.length < 3) continue;
        const inside = pointInPolygon(w, poly);
        // Regions are picked by their inside too, but a click near their edge wins.
        if (inside || polygonEdgeDistance(w, poly) <= tol) return { kind: "item", item: it.path, pose: 0 };
      }
    }
    return null;
  }

  /** The item's vertices in the world (a moving body's at pose `pose`). */
  worldVertices(path, pose = 0) {
    const d = this.app.design;
    const k = itemKind(path);
    if (!k) return [];
    const poly = cleanPolygon(getPolygon(d, path));
    if (k.type !== "moving") return poly;
    const p = (d.moving_bodies[k.body].poses || [])[pose];
    return p && poseOk(p) ? placed(poly, p) : [];
  }

  // Pointer events (from the View) ------------------------------------------------------

  panTool() {
    return this.app.tool === "pan";
  }

  snapPoint(w, e) {
    const step = e && e.altKey ? 0 : this.app.snap;
    return [snap(w[0], step), snap(w[1], step)];
  }

  down(e, w) {
    if (e.button === 2) return;
    if (e.button !== 0) return;
    const app = this.app;
    const tool = app.tool;
    if (tool === "rect") {
      const p = this.snapPoint(w, e);
      this.draft = { type: "rect", a: p, b: p };
      this.render();
      return;
    }
    if (tool === "lock-line") {
      const p = this.snapPoint(w, e);
      this.draft = { type: "line", joint: app.lockLine, a: p, b: p };
      this.render();
      return;
    }
    if (tool === "polygon") {
      const p = this.snapPoint(w, e);
      if (!this.draft || this.draft.type !== "polygon") this.draft = { type: "polygon", points: [], cursor: p };
      const pts = this.draft.points;
      if (pts.length >= 3 && dist(this.view.toScreen(p), this.view.toScreen(pts[0])) <= HIT_PX) {
        this.finishPolygon();
        return;
      }
      const last = pts[pts.length - 1];
      if (!last || last[0] !== p[0] || last[1] !== p[1]) pts.push(p);
      this.render();
      return;
    }
    if (tool !== "select") return;

    const hit = this.hitTest(w);
    if (!hit) {
      app.select(null, 0);
      return;
    }
    if (hit.kind === "joint" || hit.kind === "guide") {
      // The edit starts when the mouse moves (a click on a joint changes nothing).
      this.drag = { hit, start: w, moved: false, joint: true, from: null };
      return;
    }
    const item = hit.kind === "item" || hit.kind === "vertex" ? hit.item : `moving_bodies[${hit.body}]`;
    app.select(item, hit.pose ?? 0);
    if (!app.handlesShown() && hit.kind === "item" && itemKind(item).type === "moving") {
      // While a candidate animates (and Live is off), a click on a body selects it;
      // editing its poses waits until the sketch is shown again.
      return;
    }
    const d = app.design;
    this.drag = {
      hit,
      start: w,
      before: app.snapshot(),
      moved: false,
      item,
    };
    const kind = itemKind(item);
    if (kind.type === "moving") {
      const pose = d.moving_bodies[kind.body].poses[hit.pose ?? 0];
      if (!pose || !poseOk(pose)) {
        this.drag = null;
        return;
      }
      this.drag.pose = { ...pose };
      if (hit.kind === "rotate") {
        this.drag.lastAngle = Math.atan2(w[1] - num(pose.y), w[0] - num(pose.x)) / DEG;
        this.drag.theta = num(pose.theta_deg);
      }
    }
    this.drag.poly = structuredClone(getPolygon(d, item));
  }

  move(e, w) {
    const app = this.app;
    app.cursor(w);
    if (this.draft) {
      if (this.draft.type === "rect" || this.draft.type === "line") this.draft.b = this.snapPoint(w, e);
      else this.draft.cursor = this.snapPoint(w, e);
      this.render();
      return;
    }
    if (!this.drag) {
      this.hoverAt(w);
      return;
    }
    const drag = this.drag;
    if (!drag.moved && dist(this.view.toScreen(w), this.view.toScreen(drag.start)) < 3) return;
    if (drag.joint) {
      if (!drag.moved) {
        // A drag moves the joint where it stands at the first key pose, by the mouse's
        // travel (not snapped: the grid is the sketch's, not the linkage's).
        const linkage = app.beginJointEdit();
        drag.from = drag.hit.kind === "joint" ? linkage.joints[drag.hit.joint].xy.slice() : null;
      }
      drag.moved = true;
      if (drag.hit.kind === "guide") app.turnGuide(w);
      else app.moveJoint(drag.hit.joint, [drag.from[0] + w[0] - drag.start[0], drag.from[1] + w[1] - drag.start[1]]);
      return;
    }
    const d = app.design;
    const kind = itemKind(drag.item);
    drag.moved = true;
    const step = e.altKey ? 0 : app.snap;
    const dx = w[0] - drag.start[0];
    const dy = w[1] - drag.start[1];

    if (drag.hit.kind === "rotate") {
      const pose = d.moving_bodies[drag.hit.body].poses[drag.hit.pose];
      const angle = Math.atan2(w[1] - num(pose.y), w[0] - num(pose.x)) / DEG;
      drag.theta += wrapDeg(angle - drag.lastAngle);
      drag.lastAngle = angle;
      const q = e.shiftKey ? 15 : 1;
      pose.theta_deg = round(Math.round(drag.theta / q) * q, 3);
    } else if (drag.hit.kind === "vertex") {
      const p = this.snapPoint(w, e);
      const poly = getPolygon(d, drag.item);
      if (kind.type === "moving") {
        const pose = d.moving_bodies[kind.body].poses[drag.hit.pose];
        const local = toLocal(pose, p);
        poly[drag.hit.vertex] = [round(local[0]), round(local[1])];
      } else {
        poly[drag.hit.vertex] = p;
      }
    } else if (kind.type === "moving") {
      const pose = d.moving_bodies[kind.body].poses[drag.hit.pose ?? 0];
      pose.x = snap(num(drag.pose.x) + dx, step);
      pose.y = snap(num(drag.pose.y) + dy, step);
    } else {
      const sx = snap(dx, step);
      const sy = snap(dy, step);
      setPolygon(
        d,
        drag.item,
        drag.poly.map((p) => [round(num(p[0]) + sx, 6), round(num(p[1]) + sy, 6)]),
      );
    }
    app.dragging(this.reshapesMotion(drag));
  }

  /** Whether a drag moves what the live loop re-synthesizes for: a key pose (its handles,
   * or the body dragged at a pose) or a linkage region (a corner, or the whole region). */
  reshapesMotion(drag) {
    const type = itemKind(drag.item).type;
    return type === "region" || (type === "moving" && drag.hit.kind !== "vertex");
  }

  up() {
    if (this.draft && this.draft.type === "line") {
      const { joint, a, b } = this.draft;
      this.draft = null;
      // A click without a drag (under 4 px) draws no line: the tool waits for one.
      if (this.view.scale * dist(a, b) >= 4) this.app.lockSegment(joint, a, b);
      else this.render();
      return;
    }
    if (this.draft && this.draft.type === "rect") {
      const { a, b } = this.draft;
      this.draft = null;
      const w = Math.abs(b[0] - a[0]);
      const h = Math.abs(b[1] - a[1]);
      if (this.view.scale * Math.min(w, h) >= 4 && Math.min(w, h) > 0) {
        const x0 = Math.min(a[0], b[0]);
        const y0 = Math.min(a[1], b[1]);
        this.create([
          [x0, y0],
          [x0 + w, y0],
          [x0 + w, y0 + h],
          [x0, y0 + h],
        ]);
      } else {
        this.render();
      }
      return;
    }
    if (this.drag) {
      const drag = this.drag;
      this.drag = null;
      if (drag.joint) {
        if (drag.moved) this.app.releaseJoint();
        return;
      }
      if (drag.moved) {
        this.app.commitFrom(drag.before);
        this.app.released(this.reshapesMotion(drag));
      }
    }
  }

  dblclick() {
    if (this.draft && this.draft.type === "polygon") this.finishPolygon();
  }

  contextmenu() {
    if (this.draft && this.draft.type === "polygon") this.cancelDraft();
  }

  leave() {
    this.hover = null;
    this.app.cursor(null);
  }

  hoverAt(w) {
    const tool = this.app.tool;
    let cursor = "default";
    if (tool === "rect" || tool === "polygon" || tool === "lock-line") cursor = "crosshair";
    else if (tool === "pan") cursor = "grab";
    else {
      const hit = this.hitTest(w);
      if (hit) cursor = hit.kind === "rotate" ? "alias" : hit.kind === "vertex" ? "pointer" : hit.kind === "joint" || hit.kind === "guide" ? "grab" : "move";
    }
    this.view.canvas.style.cursor = cursor;
  }

  // Drawing tools -----------------------------------------------------------------------

  cancelDraft() {
    const had = !!this.draft;
    this.draft = null;
    this.render();
    return had;
  }

  finishPolygon() {
    if (!this.draft || this.draft.type !== "polygon") return false;
    const pts = [];
    for (const p of this.draft.points) {
      const last = pts[pts.length - 1];
      if (!last || dist(last, p) > 1e-9) pts.push(p);
    }
    if (pts.length > 1 && dist(pts[0], pts[pts.length - 1]) < 1e-9) pts.pop();
    this.draft = null;
    if (pts.length < 3) {
      this.app.notify("a polygon needs at least 3 vertices");
      this.render();
      return true;
    }
    this.create(pts);
    return true;
  }

  /** A new item of the current kind from a world polygon. */
  create(worldPoly) {
    const app = this.app;
    const poly = ccw(worldPoly);
    const kind = app.kind;
    if (kind === "region") {
      const k = app.regionTarget();
      if (k === null) {
        app.notify("select a moving body first: a linkage region belongs to one");
        this.render();
        return;
      }
      app.commit((d) => {
        d.moving_bodies[k].linkage_region = poly;
      });
      app.select(`moving_bodies[${k}].linkage_region`, 0);
      return;
    }
    if (kind === "avoid") {
      let index = 0;
      app.commit((d) => {
        d.avoid_regions.push(poly);
        index = d.avoid_regions.length - 1;
      });
      app.select(`avoid_regions[${index}]`, 0);
      return;
    }
    if (kind === "fixed") {
      let index = 0;
      app.commit((d) => {
        d.fixed_bodies.push({ name: freshName(d, "fixed"), polygon: poly });
        index = d.fixed_bodies.length - 1;
      });
      app.select(`fixed_bodies[${index}]`, 0);
      return;
    }
    // A moving body: its frame at the outline's centre (snapped), its first pose there.
    const c = centroid(poly);
    const step = app.snap > 0 ? app.snap : 0.001;
    const origin = [snap(c[0], step), snap(c[1], step)];
    let index = 0;
    app.commit((d) => {
      d.moving_bodies.push({
        name: freshName(d, "body"),
        polygon: poly.map((p) => [round(p[0] - origin[0], 6), round(p[1] - origin[1], 6)]),
        poses: [{ x: origin[0], y: origin[1], theta_deg: 0 }],
        linkage_region: [],
      });
      index = d.moving_bodies.length - 1;
    });
    app.select(`moving_bodies[${index}]`, 0);
  }

  // Painting ------------------------------------------------------------------------------

  draw(ctx, view) {
    const app = this.app;
    const d = app.design;
    const sel = app.selection;
    const err = app.errorWhere();
    const animating = app.animating();
    const isErr = (path) => err && err.item === path;

    // Linkage regions and avoid regions.
    (d.moving_bodies || []).forEach((b, k) => {
      const poly = cleanPolygon(b.linkage_region);
      if (poly.length < 2) return;
      const path = `moving_bodies[${k}].linkage_region`;
      const c = bodyColor(k);
      polygon(ctx, view, poly, { fill: alpha(c, 0.06), stroke: alpha(c, 0.75), width: 1.5, dash: [7, 5] });
      const top = poly.reduce((a, p) => (p[1] > a[1] || (p[1] === a[1] && p[0] < a[0]) ? p : a), poly[0]);
      const [sx, sy] = view.toScreen(top);
      ctx.font = "11px system-ui, sans-serif";
      ctx.fillStyle = alpha(c, 0.9);
      ctx.textAlign = "left";
      ctx.textBaseline = "bottom";
      ctx.fillText(`${b.name} · linkage region`, sx + 2, sy - 3);
      if (isErr(path)) polygon(ctx, view, poly, { stroke: ERROR_COLOR, width: 3, fill: alpha(ERROR_COLOR, 0.08) });
      (Array.isArray(b.avoid_regions) ? b.avoid_regions : []).forEach((r, j) => {
        const pr = cleanPolygon(r);
        polygon(ctx, view, pr, { fill: hatch(ctx, alpha(c, 0.45)), stroke: alpha(c, 0.8), width: 1.2, dash: [3, 3] });
        if (isErr(`moving_bodies[${k}].avoid_regions[${j}]`)) polygon(ctx, view, pr, { stroke: ERROR_COLOR, width: 3 });
      });
    });
    (d.avoid_regions || []).forEach((r, i) => {
      const poly = cleanPolygon(r);
      polygon(ctx, view, poly, { fill: hatch(ctx, "rgba(224,49,49,0.45)", "rgba(255,236,236,0.5)"), stroke: "#e03131", width: 1.2, dash: [4, 3] });
      if (isErr(`avoid_regions[${i}]`)) polygon(ctx, view, poly, { stroke: ERROR_COLOR, width: 3 });
    });

    // Fixed bodies.
    (d.fixed_bodies || []).forEach((b, i) => {
      const poly = cleanPolygon(b.polygon);
      const path = `fixed_bodies[${i}]`;
      polygon(ctx, view, poly, { fill: hatch(ctx, "#aab4c0", "#e7ebf0"), stroke: "#4b5563", width: 1.6 });
      if (isErr(path)) polygon(ctx, view, poly, { fill: alpha(ERROR_COLOR, 0.18), stroke: ERROR_COLOR, width: 3 });
      if (poly.length >= 3) {
        const [sx, sy] = view.toScreen(areaCentroid(poly));
        ctx.font = "600 11px system-ui, sans-serif";
        ctx.fillStyle = "#4b5563";
        ctx.textAlign = "center";
        ctx.textBaseline = "middle";
        ctx.fillText(b.name ?? "", sx, sy);
      }
    });

    // Moving bodies: key poses as ghosts; the body at its first pose, or animated.
    const candidate = animating ? app.candidate : null;
    const motion = candidate ? candidate.motion : null;
    const frame = app.frame;
    const selectedBody = this.selectedBodyIndex();
    (d.moving_bodies || []).forEach((b, k) => {
      const c = bodyColor(k);
      const poses = Array.isArray(b.poses) ? b.poses : [];
      const path = `moving_bodies[${k}]`;
      const chosen = selectedBody === k;
      const bodyErr = isErr(path);
      poses.forEach((pose, i) => {
        if (!poseOk(pose)) return;
        const poseErr = bodyErr && (err.pose === i || err.pose === null);
        if (animating || chosen || i > 0) {
          const strong = animating || chosen;
          body(ctx, view, b.polygon, pose, {
            fill: alpha(c, strong ? 0.07 : 0.04),
            stroke: alpha(c, strong ? 0.7 : 0.35),
            width: 1.3,
            dash: [5, 4],
          });
        }
        if (poseErr) {
          body(ctx, view, b.polygon, pose, { fill: alpha(ERROR_COLOR, 0.15), stroke: ERROR_COLOR, width: 3 });
        }
      });
      if (animating) {
        const track = motion && motion.bodies ? motion.bodies[b.name] : null;
        const pose = Array.isArray(track) ? track[Math.min(frame, track.length - 1)] : null;
        const old = app.stale(); // the result's body, faded with its linkage below
        if (pose) body(ctx, view, b.polygon, pose, { fill: alpha(c, old ? 0.14 : 0.32), stroke: old ? alpha(c, 0.5) : c, width: 2 });
      } else if (poses[0] && poseOk(poses[0])) {
        const red = bodyErr && (err.pose === null || err.pose === 0 || !poseOk(poses[err.pose]));
        body(ctx, view, b.polygon, poses[0], {
          fill: red ? alpha(ERROR_COLOR, 0.18) : alpha(c, chosen ? 0.3 : 0.24),
          stroke: red ? ERROR_COLOR : c,
          width: red ? 3 : 2,
        });
      }
    });

    if (candidate) {
      const bodies = {};
      (d.moving_bodies || []).forEach((b, k) => {
        bodies[b.name] = { polygon: b.polygon, color: bodyColor(k) };
      });
      // A linkage synthesized for an earlier design is drawn faded, and says so.
      const old = app.stale();
      ctx.save();
      if (old) ctx.globalAlpha = 0.4;
      if (app.showTraces) drawTraces(ctx, view, candidate.linkage, motion, bodies);
      drawLinkage(ctx, view, candidate.linkage, motion, frame, bodies);
      ctx.restore();
      // Where a drag takes hold of the linkage: a ring round each joint, the one being
      // dragged filled where the mouse has it.
      for (const h of app.jointHandles()) {
        const [sx, sy] = view.toScreen(h.at);
        const held = app.edit && app.edit.dragging === h.name;
        if (h.kind === "guide") {
          ctx.fillStyle = held ? SELECT : "#ffffff";
          ctx.strokeStyle = SELECT;
          ctx.lineWidth = 1.5;
          ctx.fillRect(sx - 4.5, sy - 4.5, 9, 9);
          ctx.strokeRect(sx - 4.5, sy - 4.5, 9, 9);
        } else if (held) circle(ctx, sx, sy, 6, alpha(SELECT, 0.85), SELECT, 2);
        else circle(ctx, sx, sy, 10, null, alpha(SELECT, 0.45), 1.2);
      }
      if (old && app.liveCatchingUp()) tag(ctx, "Live: a quick run for the design as it is now…", view.width / 2, 18, "#1971c2");
      else if (old) tag(ctx, "linkage out of date: the design has changed", view.width / 2, 18, "#b35c00");
    }

    drawLocks(ctx, view, d);

    // Selection: outline and vertex handles.
    if (sel.item && exists(d, sel.item)) {
      const verts = this.worldVertices(sel.item, sel.pose);
      if (verts.length >= 2) {
        polygon(ctx, view, verts, { stroke: SELECT, width: 2.2 });
        for (const v of verts) {
          const [sx, sy] = view.toScreen(v);
          ctx.fillStyle = "#ffffff";
          ctx.strokeStyle = SELECT;
          ctx.lineWidth = 1.5;
          ctx.fillRect(sx - 3.5, sy - 3.5, 7, 7);
          ctx.strokeRect(sx - 3.5, sy - 3.5, 7, 7);
        }
      }
    }

    // Pose numbers (every body while animating; the selected one's handles otherwise).
    (d.moving_bodies || []).forEach((b, k) => {
      const poses = Array.isArray(b.poses) ? b.poses : [];
      const c = bodyColor(k);
      const bodyErr = isErr(`moving_bodies[${k}]`);
      if (animating && !(app.handlesShown() && selectedBody === k)) {
        poses.forEach((pose, i) => {
          if (!poseOk(pose)) return;
          const [sx, sy] = view.toScreen([num(pose.x), num(pose.y)]);
          tag(ctx, `${i + 1}`, sx, sy, bodyErr && err.pose === i ? ERROR_COLOR : c);
        });
        return;
      }
      if (selectedBody !== k) return;
      poses.forEach((pose, i) => {
        if (!poseOk(pose)) return;
        const o = view.toScreen([num(pose.x), num(pose.y)]);
        const r = view.toScreen(this.rotationHandle(b, pose));
        const hot = sel.pose === i;
        const red = bodyErr && err.pose === i;
        const hc = red ? ERROR_COLOR : c;
        ctx.beginPath();
        ctx.moveTo(o[0], o[1]);
        ctx.lineTo(r[0], r[1]);
        ctx.strokeStyle = alpha(hc, hot ? 0.9 : 0.5);
        ctx.lineWidth = 1.2;
        ctx.stroke();
        circle(ctx, r[0], r[1], hot ? 5.5 : 4.5, "#ffffff", hc, 2);
        circle(ctx, o[0], o[1], hot ? 10 : 8.5, hot ? hc : "#ffffff", hc, 2);
        ctx.font = "700 11px system-ui, sans-serif";
        ctx.fillStyle = hot ? "#ffffff" : hc;
        ctx.textAlign = "center";
        ctx.textBaseline = "middle";
        ctx.fillText(`${i + 1}`, o[0], o[1] + 0.5);
      });
    });

    this.drawErrorLabel(ctx, view, err);

    if (!items(d).length && !this.draft) {
      ctx.font = "13px system-ui, sans-serif";
      ctx.fillStyle = "#868e96";
      ctx.textAlign = "center";
      ctx.textBaseline = "middle";
      const text =
        "Pick Rectangle or Polygon and what it draws, then drag on the grid: a fixed body, a moving body, its linkage region; then its key poses. Or open a design or an example.";
      // Wrapped to the canvas's width: at 1000 px the canvas is a third of the window.
      wrapLines(ctx, text, view.width - 32).forEach((line, i) => ctx.fillText(line, view.width / 2, 30 + 20 * i));
    }

    // The shape being drawn.
    const draft = this.draft;
    if (draft && draft.type === "rect") {
      const [a, b] = [draft.a, draft.b];
      polygon(ctx, view, [a, [b[0], a[1]], b, [a[0], b[1]]], { fill: "rgba(25,113,194,0.08)", stroke: SELECT, width: 1.5, dash: [4, 3] });
      const [sx, sy] = view.toScreen(b);
      tag(ctx, `${round(Math.abs(b[0] - a[0]), 2)} × ${round(Math.abs(b[1] - a[1]), 2)} mm`, sx + 44, sy - 12, SELECT);
    } else if (draft && draft.type === "line") {
      polyline(ctx, view, [draft.a, draft.b], { stroke: LOCK_COLOR, width: 2, dash: [8, 4] });
      const [sx, sy] = view.toScreen(draft.b);
      tag(ctx, `${draft.joint} on this line · ${round(dist(draft.a, draft.b), 1)} mm`, sx + 60, sy - 14, LOCK_COLOR);
    } else if (draft && draft.type === "polygon" && draft.points.length) {
      polyline(ctx, view, [...draft.points, draft.cursor], { stroke: SELECT, width: 1.5, dash: [4, 3] });
      for (const p of draft.points) {
        const [sx, sy] = view.toScreen(p);
        circle(ctx, sx, sy, 3.5, "#ffffff", SELECT, 1.5);
      }
    }
  }

  /** A red label at the item an error names: the field, where it can be drawn. */
  drawErrorLabel(ctx, view, err) {
    if (!err || !err.item || !exists(this.app.design, err.item)) return;
    const k = itemKind(err.item);
    let at = null;
    if (k.type === "moving") {
      const b = this.app.design.moving_bodies[k.body];
      const poses = b.poses || [];
      const pose = err.pose !== null && poseOk(poses[err.pose]) ? poses[err.pose] : poses.find(poseOk);
      if (pose) {
        const pts = placed(b.polygon, pose);
        at = pts.length ? pts.reduce((a, p) => (p[1] > a[1] ? p : a), pts[0]) : [num(pose.x), num(pose.y)];
      }
    } else {
      const poly = cleanPolygon(getPolygon(this.app.design, err.item));
      if (poly.length) at = poly.reduce((a, p) => (p[1] > a[1] ? p : a), poly[0]);
    }
    if (!at) return;
    const [sx, sy] = view.toScreen(at);
    const field = err.field.startsWith(err.item) ? err.field.slice(err.item.length).replace(/^\./, "") : err.field;
    const text = `⚠ ${err.pose !== null && err.pose !== undefined ? `pose ${err.pose + 1}: ` : ""}${field.replace(/^poses\[\d+\]\.?/, "") || "here"}`;
    tag(ctx, text, sx, sy - 16, "#ffffff", { background: ERROR_COLOR, border: false });
  }

  /** Where pose `i` of body `k` sits on screen: for tests and tooltips. */
  poseClient(k, i) {
    const b = this.app.design.moving_bodies[k];
    const pose = b.poses[i];
    return { position: this.view.toClient([num(pose.x), num(pose.y)]), rotation: this.view.toClient(this.rotationHandle(b, pose)) };
  }
}

