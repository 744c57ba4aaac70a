/*
 * linkwright studio: the page's main module (docs/studio-api.md is its server contract).
 *
 * Modules: api.js (HTTP, jobs over server-sent events), geom.js (poses, polygons, splines,
 * field paths), model.js (the design object), view.js (canvas, grid, pan/zoom), draw.js
 * (drawing), sketch.js (motion-mode canvas and tools), path.js (path-mode canvas).
 *
 * data-testid of the controls and results (tests find elements by these):
 *   header      mode-motion, mode-path, open-design (file input), open-xml (file input),
 *               example (select), save, session-info,
 *               path-open-svg (file input), path-open-curve (file input), path-example,
 *               help-open (the keyboard help; also the ? key), help (its dialog),
 *               help-close
 *   tool row    tool-select, tool-pan, tool-rect, tool-polygon,
 *               kind-fixed, kind-moving, kind-region, kind-avoid, snap (select),
 *               fit, delete, undo, redo, path-delete, path-clear
 *   canvas      canvas (motion), path-canvas (path), cursor, status,
 *               error (the error box), error-title, error-message, error-field,
 *               error-close, notice
 *   design      design-name, check-status, items (list; rows item-<field path>, e.g.
 *               item-moving_bodies[0], item-moving_bodies[0].linkage_region),
 *               selection, selection-body, sel-name, sel-delete, add-pose, draw-region,
 *               edit-poses (hides the shown candidate, to edit the poses on the canvas),
 *               pose-<i>-x, pose-<i>-y, pose-<i>-theta, pose-<i>-up, pose-<i>-down,
 *               pose-<i>-delete, pose-row-<i>
 *               (inputs also carry data-field="<design field path>"; the one an error
 *               names gets class "invalid", as do item-* rows and pose rows)
 *   synthesize  mechanism, weights, weight-<name> (number), weight-<name>-slider,
 *               preset-accuracy, preset-smooth, preset-size, preset-defaults,
 *               samples, iterations, seed, candidate-count (how many candidates),
 *               min-transmission (the design's search.min_transmission_deg),
 *               params-error, synthesize, cancel,
 *               live (checkbox), live-budget,
 *               progress, progress-bar, progress-stage, progress-elapsed,
 *               progress-stats, progress-samples, progress-iteration, progress-cost,
 *               progress-removed,
 *               job-status (the last job's outcome; class ok | no | bad | cancelled)
 *   results     results (data-stale "true" | "false"), run-name, quick-note (a live
 *               run's), synth-summary,
 *               stale (the out-of-date note), synth-stale, build-stale,
 *               candidate-sort (select: cost | size | transmission), candidates,
 *               candidate-<i> (card; i its place as synthesized, whatever the sort),
 *               candidate-<i>-outside (its region warning),
 *               play, scrub, scrub-poses, scrub-pose-<i> (key pose i's instant: a
 *               button under the slider), crank-angle, show-result, show-traces,
 *               pose-errors (table), off (list)
 *   joint edit  joint-edit (card, shown while a dragged linkage is not yet saved),
 *               edit-source, edit-state (its verdict; data-pending "true" while a
 *               re-simulation is on its way), edit-checks (edit-check-<constraint>, each
 *               with data-state ok | failed | unchecked), edit-save, edit-revert;
 *               a saved one's card has candidate-<i>-edited and, without a depth
 *               ordering, candidate-<i>-layering
 *   dimensions  dimensions (card), dim-label, dim-crank, dim-transmission, dim-grashof
 *               (list; dim-loop-<i> per loop), dim-links, dim-joints (tables)
 *   locks       locks (card), lock-pivots (table of the shown candidate's fixed pivots),
 *               lock-here-<joint>, lock-line-<joint>, lock-direction, lock-length,
 *               locks-list (the design's pivot_locks; rows lock-<joint>),
 *               lock-remove-<joint>
 *   build       build, verify, fabricate, report, verify-result, verdict, failures,
 *               verify-figures, torque-png, clearance-png, animation-gif,
 *               fabricate-result, parts, part-<i>, part-stl-<i>, fabricate-files,
 *               assembly-3mf, report-result, report-link
 *   path        path-name, path-count, path-samples, path-time, path-method, path-coupler, path-seed,
 *               path-run, path-cancel, path-progress, path-progress-bar,
 *               path-progress-stage, path-progress-elapsed, path-progress-q, path-status,
 *               path-result, path-run-name, path-q, path-bound, path-play, path-scrub,
 *               path-angle, path-fourbar (rows path-grashof, path-transmission),
 *               path-files
 *
 * window.studio (read-only, for tests and the console; getters return live objects):
 *   design      the design object being edited (a design.json)
 *   candidate   the selected candidate (CANDIDATE of the contract) or null
 *   candidateIndex, frame (the animation's crank step index), playing
 *   synth       the last SYNTH result (with the fingerprint of the design it was made
 *               from), or null
 *   stale       whether the design drawn differs from that one (the results are out of
 *               date: marked, faded, Verify and Fabricate off)
 *   outputs     {verify, fabricate, report} of the selected candidate
 *   job         {id, kind, live, state, progress (its progress fields so far)} of the
 *               last job, or null
 *   edit        the joint edit in progress: {source (the candidate dragged), linkage
 *               (its joints as moved, at the first pose), answer (POST
 *               /api/linkage/evaluate's evaluation of it, or null), error,
 *               pending (an evaluation is due or on its way)} | null
 *   jointHandle(name)   page coordinates of the shown linkage's joint ``name`` (or
 *                       "guide": the end of a slider's guide), where a drag takes it
 *   live        {on, budget: {samples, iterations, candidates}, released, shown, run}:
 *               whether Live is on, its quick budget, and the performance.now() [ms] of
 *               the last live drag's release and of its candidate's arrival on screen
 *   mode        "motion" | "path"
 *   selection   {item: field path | null, pose}
 *   error       {message, field, origin, where: {item, pose, key}} | null
 *   check       {state: idle | pending | incomplete | ok | bad, summary}
 *   session     GET /api/session's answer
 *   params      the synthesis panel's {mechanism, weights, samples, iterations, seed,
 *               candidates}
 *   candidateSort   the list's order: "cost" | "size" | "transmission"
 *   listed      the candidates' indices in the order listed
 *   path        {points (control points), curve (the curve.json sent), result (PATH),
 *               frame, playing}
 *   toClient(x, y), pathToClient(x, y)   page coordinates of a world point (mm)
 *   poseHandles(k, i)   {position, rotation}: page coordinates of pose i's handles of
 *                       moving body k (shown while it is selected and no result animates)
 *   scale, pathScale    the views' px per mm
 */

import { ApiError, download, followJob, get, post, readText } from "./api.js";
import { bodyColor } from "./draw.js";
import { fieldFromMessage, locateField, num, poseOk, resampleClosed, round } from "./geom.js";
import { deleteItem, designPoints, editable, emptyDesign, exists, forEditor, getPolygon, incomplete, itemKind, items, setPolygon } from "./model.js";
import { describeLock, lockAt, lockOf, lockOnLine, lockOnSegment, removeLock, setLock } from "./locks.js";
import { PathEditor } from "./path.js";
import { Sketch } from "./sketch.js";
import { isTyping } from "./view.js";

const $ = (id) => document.querySelector(`[data-testid="${CSS.escape(id)}"]`);
const WEIGHTS = ["accuracy", "smoothness", "location", "size"];
const PAPER_WEIGHTS = { accuracy: 1, smoothness: 1, location: 10, size: 1 };
// The paper's Fig. 11 trade-offs: a) accuracy only, b) smoother at the cost of accuracy and
// size, c) smaller at the cost of accuracy and smoothness.
const PRESETS = {
  accuracy: { accuracy: 1, smoothness: 0, location: 0, size: 0 },
  smooth: { accuracy: 1, smoothness: 5, location: 0, size: 0 },
  size: { accuracy: 1, smoothness: 0, location: 0, size: 5 },
};
const MOTION_KINDS = new Set(["synth", "verify", "fabricate", "report"]);
const STEPS_PER_S = 30;
// The live loop: a quick run this long after the mouse last moved in a drag of a pose or a
// region, and at once on its release; each cancels the one before (docs/studio-api.md).
const LIVE_DEBOUNCE_MS = 150;
// A joint drag asks for its linkage's evaluation this long after the mouse last moved (and
// at once on release); each request withdraws the one before.
const EDIT_DEBOUNCE_MS = 40;
// The hard constraints of synthesis (synth/sweep.py CONSTRAINTS), as the edit card names them.
const CONSTRAINT_LABELS = {
  degenerate: "joints apart",
  order: "order",
  circuit: "circuit",
  branch: "branch",
  assembly: "assembly",
  reach: "reach",
  transmission: "transmission",
  collision: "collisions",
  layering: "layering",
};

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") node.className = v;
    else if (k === "text") node.textContent = v;
    else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else if (k === "testid") node.dataset.testid = v;
    else if (k === "field") node.dataset.field = v;
    else node.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) {
    if (c === null || c === undefined || c === false) continue;
    node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return node;
}

/** A value to show as a number; NaN for a missing one (null or undefined), which
 * Number() would read as 0. */
function shown(v) {
  return v === null || v === undefined ? NaN : Number(v);
}

function fmt(v, digits = 2) {
  const n = shown(v);
  if (!Number.isFinite(n)) return "–";
  return n.toFixed(digits);
}

function fmtCount(v) {
  const n = shown(v);
  return Number.isFinite(n) ? n.toLocaleString("en-US") : "–";
}

function fmtCost(v) {
  const n = shown(v);
  if (!Number.isFinite(n)) return "–";
  if (n !== 0 && (Math.abs(n) < 1e-3 || Math.abs(n) >= 1e5)) return n.toExponential(2);
  return n.toPrecision(4);
}

/** A pose input's text as the design value: a number when it reads as one. */
function parseValue(text) {
  const t = text.trim();
  const v = Number(t);
  return t !== "" && Number.isFinite(v) ? v : t;
}

// The application state ---------------------------------------------------------------

const app = {
  session: null,
  mode: "motion",
  design: emptyDesign(),
  selection: { item: null, pose: 0 },
  tool: "select",
  lockLine: null, // the pivot whose line the lock-line tool draws
  kind: "fixed",
  snap: 1,
  undo: [],
  redo: [],
  error: null,
  paramProblems: [], // why a search field (samples, iterations, seed) does not read
  paramInvalid: [], // those fields' testids
  check: { state: "idle", summary: "" },
  synth: null,
  candidateIndex: null,
  candidate: null,
  candidateSort: "cost",
  frame: 0,
  phase: 0,
  direction: 1,
  playing: false,
  showResult: true,
  showTraces: true,
  outputs: new Map(), // candidate folder -> {verify, fabricate, report}
  job: null,
  params: { mechanism: "auto", weights: { ...PAPER_WEIGHTS }, samples: 2000, iterations: 5, seed: 0, candidates: 4 },
  path: { result: null, frame: 0, phase: 0, playing: false, task: null },
  // Live: null follows the design (on for one moving body), true or false as toggled.
  live: null,
  liveSent: null, // the fingerprint of the design the last live run was asked for
  livePosting: false, // a live job's POST is on its way: the next one waits for it
  liveAgain: false, // and is sent when it has answered
  liveDeferred: false, // a job that is not live runs: the live run waits for its end
  liveTimes: { released: null, shown: null, run: null }, // performance.now() ms
  edit: null, // the joint edit in progress (window.studio.edit)
  savedEdits: [], // {problem, candidate}: each saved edit, listed again with every result for its problem

  // Used by the sketch --------------------------------------------------------------
  snapshot() {
    return JSON.stringify(this.design);
  },
  commit(edit) {
    const before = this.snapshot();
    edit(this.design);
    this.commitFrom(before);
  },
  commitFrom(before) {
    if (before === this.snapshot()) {
      refresh();
      return;
    }
    this.undo.push(before);
    if (this.undo.length > 300) this.undo.shift();
    this.redo = [];
    designChanged();
  },
  dragging(reshapes) {
    sketch.render();
    renderSelection();
    if (reshapes) scheduleLive(LIVE_DEBOUNCE_MS);
  },
  released(reshapes) {
    if (!reshapes || !liveOn()) return;
    app.liveTimes = { released: performance.now(), shown: null, run: null };
    scheduleLive(0);
  },
  handlesShown() {
    // Pose handles stay on a candidate in live mode: dragging them is what it is for.
    return !this.animating() || liveOn();
  },
  liveCatchingUp() {
    return liveOn() && (app.liveSent === fingerprint() || !!liveTimer) && stale();
  },
  /** The shown linkage's joints where a drag takes hold of them (world mm), and a slider
   * guide's end: only on a result of the design as drawn. */
  jointHandles() {
    return jointHandles();
  },
  beginJointEdit() {
    return beginJointEdit();
  },
  moveJoint(name, xy) {
    moveJoint(name, xy);
  },
  turnGuide(w) {
    turnGuide(w);
  },
  releaseJoint() {
    scheduleEvaluate(0);
  },
  /** The line drawn with the lock-line tool: `joint` locked on the segment a-b [mm]. */
  lockSegment(joint, a, b) {
    setTool("select");
    this.commit((d) => setLock(d, lockOnSegment(joint, a, b)));
  },
  select(item, pose = 0) {
    this.selection = { item, pose };
    refresh();
  },
  animating() {
    return !!(this.candidate && this.showResult);
  },
  stale() {
    return stale();
  },
  regionTarget() {
    const k = this.selection.item ? itemKind(this.selection.item) : null;
    if (k && k.body !== null && k.body !== undefined) return k.body;
    return this.design.moving_bodies.length === 1 ? 0 : null;
  },
  errorWhere() {
    return this.error ? this.error.where : null;
  },
  cursor(w) {
    $("cursor").textContent = w ? `x ${fmt(w[0], 1)}  y ${fmt(w[1], 1)} mm` : "";
  },
  notify(message) {
    notify(message);
  },
  pathChanged(shape) {
    renderPathPanel();
    pathEditor.render();
    if (shape) $("path-status").hidden = true;
  },
};

const sketch = new Sketch(app, $("canvas"));
const pathEditor = new PathEditor(app, $("path-canvas"));

// History and checking ------------------------------------------------------------------

function designChanged() {
  fixSelection();
  refresh();
  scheduleCheck("design");
}

function fixSelection() {
  const sel = app.selection;
  if (sel.item && !exists(app.design, sel.item)) app.selection = { item: null, pose: 0 };
  const k = app.selection.item ? itemKind(app.selection.item) : null;
  if (k && k.type === "moving") {
    const n = (app.design.moving_bodies[k.body].poses || []).length;
    app.selection.pose = Math.max(0, Math.min(app.selection.pose, n - 1));
  }
}

function undo() {
  if (!app.undo.length) return;
  app.redo.push(app.snapshot());
  app.design = JSON.parse(app.undo.pop());
  designChanged();
}

function redo() {
  if (!app.redo.length) return;
  app.undo.push(app.snapshot());
  app.design = JSON.parse(app.redo.pop());
  designChanged();
}

/** JSON with every object's keys sorted: one text for one value, whatever the key order. */
function canonical(value) {
  if (Array.isArray(value)) return `[${value.map(canonical).join(",")}]`;
  if (value && typeof value === "object") {
    const keys = Object.keys(value).filter((k) => value[k] !== undefined).sort();
    return `{${keys.map((k) => `${JSON.stringify(k)}:${canonical(value[k])}`).join(",")}}`;
  }
  return JSON.stringify(value);
}

/**
 * The design as synthesis takes it (the panel's mechanism, weights and search settings
 * written in), as one text: a result made from another text no longer matches the design.
 * The name is left out: it names the run, it changes no answer.
 */
function fingerprint(design = app.design) {
  const d = withParams(design, true);
  delete d.name;
  return canonical(d);
}

/**
 * The problem a linkage answers, as one text: a synthesis result's design without its name
 * and the search's own settings (its samples, iterations, particles, spread and seed). A
 * saved edit answers the same problem whichever search made the candidates beside it.
 */
function problemOf(design) {
  const d = structuredClone(design);
  delete d.name;
  if (d.search) for (const k of ["samples", "iterations", "particles", "sigma", "seed"]) delete d.search[k];
  return canonical(d);
}

/** Whether the shown synthesis (and so its candidates' verify and fabricate results) was
 * made from another design than the one drawn. */
function stale() {
  return !!(app.synth && app.synth.fingerprint !== fingerprint());
}

/** The design as synthesis (or a saved file) gets it: the panel's settings written in. */
function withParams(design, forSynth) {
  const d = structuredClone(design);
  d.mechanism = app.params.mechanism;
  d.weights = { ...app.params.weights };
  if (forSynth) {
    d.search = { ...(d.search || {}), samples: app.params.samples, iterations: app.params.iterations, seed: app.params.seed };
  }
  return d;
}

let checkTimer = null;
let checkSeq = 0;

function scheduleCheck(origin, delay = 300) {
  clearTimeout(checkTimer);
  app.check = { state: "pending", summary: "checking…" };
  renderCheck();
  checkTimer = setTimeout(() => runCheck(origin), delay);
}

/** Ask the server whether the design reads; `raw` (an opened file as written) in its place. */
async function runCheck(origin = "design", raw = undefined) {
  clearTimeout(checkTimer);
  const seq = ++checkSeq;
  const why = incomplete(app.design);
  if (why && origin === "design") {
    app.check = { state: "incomplete", summary: `Sketch in progress: ${why}.` };
    clearError("design");
    clearError("open");
    renderCheck();
    return;
  }
  app.check = { state: "pending", summary: "checking…" };
  renderCheck();
  try {
    const design = raw !== undefined ? raw : withParams(app.design, false);
    const answer = await post("/api/design/check", { design });
    if (seq !== checkSeq) return;
    app.check = { state: "ok", summary: answer && answer.summary ? answer.summary : "valid" };
    clearError("design");
    clearError("open");
  } catch (exc) {
    if (seq !== checkSeq) return;
    if (exc instanceof ApiError && exc.status === 422) {
      app.check = { state: "bad", summary: exc.message };
      showError(exc, origin === "open" ? "open" : "design");
    } else {
      app.check = { state: "idle", summary: "" };
      showError(exc, "server");
    }
  }
  renderCheck();
}

// Errors and notices ------------------------------------------------------------------

const ERROR_TITLES = {
  design: "The design does not check",
  open: "Could not open the file",
  job: "The job could not run",
  server: "Server",
  path: "Path",
};

function showError(exc, origin) {
  const message = exc && exc.message ? exc.message : String(exc);
  const field = (exc && exc.field) || fieldFromMessage(message);
  const where = field ? locateField(field) : null;
  app.error = { message, field: field || null, source: exc && exc.source ? exc.source : null, origin, where };
  if (where && where.item && exists(app.design, where.item) && origin === "open") {
    app.selection = { item: where.item, pose: where.pose ?? 0 };
  } else if (where && where.item && origin === "design" && where.pose !== null) {
    const k = itemKind(where.item);
    const sel = app.selection.item ? itemKind(app.selection.item) : null;
    if (k && sel && k.type === "moving" && sel.type === "moving" && k.body === sel.body) app.selection.pose = where.pose;
  }
  refresh();
}

function clearError(origin) {
  if (!app.error || (origin && app.error.origin !== origin)) return;
  app.error = null;
  refresh();
}

function describeWhere(where) {
  if (!where || !where.field) return "";
  const d = app.design;
  const parts = [];
  const k = where.item ? itemKind(where.item) : null;
  if (!k && !["name", "mechanism", "weights", "search", "format", "units"].includes(where.key)) return `at ${where.field}`;
  if (k) {
    if (k.type === "fixed") parts.push(`fixed body ${JSON.stringify(d.fixed_bodies[k.index]?.name ?? k.index)}`);
    else if (k.type === "avoid") parts.push(`avoid region ${k.index + 1}`);
    else {
      const name = d.moving_bodies[k.body]?.name ?? k.body;
      if (k.type === "moving") parts.push(`moving body ${JSON.stringify(name)}`);
      else if (k.type === "region") parts.push(`the linkage region of ${JSON.stringify(name)}`);
      else parts.push(`avoid region ${k.index + 1} of ${JSON.stringify(name)}`);
    }
  }
  if (where.pose !== null && where.pose !== undefined) parts.push(`key pose ${where.pose + 1}`);
  if (where.key && !(where.key === "polygon" || where.key === where.item)) parts.push(where.key);
  return `at ${where.field}${parts.length ? ` (${parts.join(", ")})` : ""}`;
}

function renderError() {
  const box = $("error");
  const e = app.error;
  box.hidden = !e;
  if (!e) return;
  // A file that opened but has a field wrong is not a file that could not be opened.
  const title = e.origin === "open" && e.field ? `The file opened, but ${e.field} is not valid` : ERROR_TITLES[e.origin] || "Error";
  $("error-title").textContent = title;
  $("error-message").textContent = e.message;
  $("error-field").textContent = describeWhere(e.where);
}

function markInvalid() {
  document.querySelectorAll(".invalid").forEach((n) => n.classList.remove("invalid"));
  for (const id of app.paramInvalid) $(id).classList.add("invalid");
  const e = app.error;
  if (!e || !e.field) return;
  document.querySelectorAll("[data-field]").forEach((n) => {
    if (n.dataset.field === e.field) n.classList.add("invalid");
  });
  const where = e.where;
  if (where && where.item) {
    const row = document.querySelector(`[data-testid="${CSS.escape(`item-${where.item}`)}"]`);
    if (row) row.classList.add("invalid");
    if (where.pose !== null && app.selection.item === where.item) {
      const tr = $(`pose-row-${where.pose}`);
      if (tr) tr.classList.add("invalid");
    }
  }
}

let noticeTimer = null;
function notify(message) {
  const n = $("notice");
  n.textContent = message;
  n.hidden = false;
  clearTimeout(noticeTimer);
  noticeTimer = setTimeout(() => {
    n.hidden = true;
  }, 3500);
}

const statusByMode = { motion: "", path: "" };

/** The status bar's text for a mode (the current one by default). */
function status(text, mode = app.mode) {
  statusByMode[mode] = text || "";
  if (mode === app.mode) $("status").textContent = statusByMode[mode];
}

// Panels ---------------------------------------------------------------------------------

function refresh() {
  renderLive();
  renderLocks();
  renderDesignPanel();
  renderItems();
  renderSelection();
  renderError();
  renderCheck();
  renderButtons();
  renderEdit();
  markInvalid();
  sketch.render();
}

function renderDesignPanel() {
  const name = $("design-name");
  if (document.activeElement !== name) name.value = app.design.name ?? "";
  const mu = $("min-transmission");
  if (document.activeElement !== mu) mu.value = String(minTransmission());
}

/** The design's least transmission angle [deg]: its own, or synth's default. */
function minTransmission() {
  const own = app.design.search && app.design.search.min_transmission_deg;
  if (own !== undefined && own !== null) return own;
  const defaults = app.session && app.session.defaults && app.session.defaults.search;
  return defaults ? defaults.min_transmission_deg : 10;
}

/**
 * The typed least transmission angle goes into the design (an edit: undone, saved, and the
 * results made from the old value out of date); a blank field takes synth's default. The
 * design check judges the value, so an angle out of range is marked as any bad field is.
 */
function setMinTransmission(text) {
  const v = Number(text.trim());
  app.commit((d) => {
    const search = { ...(d.search || {}) };
    if (text.trim() === "") delete search.min_transmission_deg;
    else search.min_transmission_deg = Number.isFinite(v) ? v : text.trim();
    if (Object.keys(search).length) d.search = search;
    else delete d.search;
  });
}

function renderCheck() {
  const box = $("check-status");
  const c = app.check;
  box.className = `check ${c.state === "ok" ? "ok" : c.state === "bad" ? "bad" : c.state === "pending" ? "pending" : ""}`;
  box.dataset.state = c.state;
  const label = { ok: "✓ Valid design. ", bad: "✗ ", pending: "", incomplete: "", idle: "" }[c.state] ?? "";
  box.textContent = c.state === "idle" ? "Draw a fixed body, a moving body, its linkage region and key poses." : `${label}${c.summary}`;
}

function renderItems() {
  const list = $("items");
  list.replaceChildren();
  const all = items(app.design);
  if (!all.length) {
    list.append(el("li", { class: "empty", text: "No items yet." }));
    return;
  }
  const typeLabel = { fixed: "fixed", moving: "moving", region: "linkage region", avoid: "avoid", bodyavoid: "avoid (own)" };
  for (const it of all) {
    const swatch = el("i", { class: `sw sw-${it.type === "bodyavoid" ? "avoid" : it.type}` });
    if (it.type === "moving" || it.type === "region") {
      swatch.style.borderColor = bodyColor(it.body);
      if (it.type === "moving") swatch.style.background = `${bodyColor(it.body)}40`;
    }
    let label = it.name;
    if (it.type === "moving") {
      const n = (app.design.moving_bodies[it.body].poses || []).length;
      label = `${it.name} · ${n} pose${n === 1 ? "" : "s"}`;
    }
    const li = el(
      "li",
      {
        class: `${app.selection.item === it.path ? "selected" : ""} ${it.type === "region" || it.type === "bodyavoid" ? "child" : ""}`,
        testid: `item-${it.path}`,
        onclick: () => app.select(it.path, 0),
      },
      swatch,
      el("span", { text: it.type === "region" ? "linkage region" : label }),
      el("span", { class: "type", text: typeLabel[it.type] }),
    );
    list.append(li);
  }
}

let selectionKey = "";

/** The selection panel's make-up: what is selected, and whether a candidate hides the pose
 * handles (its "Edit poses" note). A change of it rebuilds the panel; values alone are
 * updated in place. */
function panelKey(item, poseCount, pose) {
  return `${item}|${poseCount}|${pose}|${app.handlesShown()}`;
}

function renderSelection() {
  const host = $("selection-body");
  const sel = app.selection;
  const d = app.design;
  const kind = sel.item && exists(d, sel.item) ? itemKind(sel.item) : null;
  const poses = kind && kind.type === "moving" ? d.moving_bodies[kind.body].poses || [] : [];
  const key = kind ? panelKey(sel.item, poses.length, sel.pose) : "none";
  if (key === selectionKey && host.childElementCount) {
    updateSelectionValues(kind, poses);
    return;
  }
  selectionKey = key;
  // A rebuild (the pose handles hidden under a shown candidate, or shown again) must not
  // take a field from under the user's caret. The old field commits what was typed into it
  // as it goes, as on leaving it; its new twin, found by what it edits, takes the focus
  // with that text and the caret where they were.
  const focused = host.contains(document.activeElement) ? document.activeElement : null;
  const kept = focused && focused.dataset.field ? { field: focused.dataset.field, value: focused.value, start: focused.selectionStart, end: focused.selectionEnd } : null;
  host.replaceChildren();
  fillSelection(host, kind, poses);
  if (!kept) return;
  const again = [...host.querySelectorAll("input[data-field]")].find((n) => n.dataset.field === kept.field);
  if (!again) return;
  again.value = kept.value;
  again.focus();
  if (kept.start !== null) again.setSelectionRange(kept.start, kept.end);
}

/** The selection panel's fields and actions for ``kind`` (null: nothing selected). */
function fillSelection(host, kind, poses) {
  const sel = app.selection;
  const d = app.design;
  if (!kind) {
    host.append(el("p", { class: "hint", text: "Nothing selected. Pick a tool and what it draws above, then draw on the canvas; click an item to select it." }));
    return;
  }
  const nameField = (obj, field) =>
    el(
      "label",
      { class: "field" },
      el("span", { text: "Name" }),
      el("input", {
        type: "text",
        testid: "sel-name",
        field,
        value: obj.name ?? "",
        spellcheck: "false",
        onchange: (e) => {
          const value = e.target.value;
          app.commit(() => {
            obj.name = value;
          });
        },
      }),
    );
  if (kind.type === "fixed") {
    const b = d.fixed_bodies[kind.index];
    host.append(
      nameField(b, `${sel.item}.name`),
      el("div", { class: "kv" }, el("span", { text: "Fixed body" }), el("b", { text: `${(b.polygon || []).length} vertices` })),
      el("p", { class: "hint", text: "Drag it to move it, or drag a vertex." }),
      el("div", { class: "row-actions" }, el("button", { type: "button", testid: "sel-delete", onclick: deleteSelection, text: "Delete body" })),
    );
    return;
  }
  if (kind.type === "avoid" || kind.type === "region" || kind.type === "bodyavoid") {
    const owner = kind.body !== null ? d.moving_bodies[kind.body] : null;
    const what = kind.type === "region" ? `Linkage region of ${owner.name}` : owner ? `Avoid region of ${owner.name}` : "Avoid region";
    const poly = kind.type === "region" ? owner.linkage_region : kind.type === "avoid" ? d.avoid_regions[kind.index] : owner.avoid_regions[kind.index];
    host.append(
      el("div", { class: "kv" }, el("span", { text: what }), el("b", { text: `${(poly || []).length} vertices` })),
      el("p", {
        class: "hint",
        text:
          kind.type === "region"
            ? "The linkage's joints are sampled in this polygon (enlarged 2x, then 3x, when it holds no answer), and the location cost keeps them near it; a linkage may still leave it: each candidate says by how much."
            : "No link may pass through this region.",
      }),
      el(
        "div",
        { class: "row-actions" },
        owner ? el("button", { type: "button", onclick: () => app.select(`moving_bodies[${kind.body}]`, 0), text: `Select ${owner.name}` }) : null,
        el("button", { type: "button", testid: "sel-delete", onclick: deleteSelection, text: "Delete region" }),
      ),
    );
    return;
  }
  // A moving body and its key poses.
  const k = kind.body;
  const b = d.moving_bodies[k];
  if (!app.handlesShown()) {
    host.append(
      el(
        "div",
        { class: "note" },
        "A candidate is shown over the sketch; its pose handles are hidden. ",
        el("button", {
          type: "button",
          testid: "edit-poses",
          onclick: () => {
            app.showResult = false;
            $("show-result").checked = false;
            refresh();
          },
          text: "Edit poses",
        }),
      ),
    );
  }
  const table = el(
    "table",
    { class: "poses", testid: "poses" },
    el("thead", {}, el("tr", {}, el("th", {}), el("th", { text: "x mm" }), el("th", { text: "y mm" }), el("th", { text: "θ deg" }), el("th", {}))),
  );
  const tbody = el("tbody");
  poses.forEach((pose, i) => {
    const input = (key, label) =>
      el("input", {
        type: "text",
        inputmode: "decimal",
        spellcheck: "false",
        testid: `pose-${i}-${key === "theta_deg" ? "theta" : key}`,
        field: `moving_bodies[${k}].poses[${i}].${key}`,
        "aria-label": `pose ${i + 1} ${label}`,
        value: pose && pose[key] !== undefined ? String(pose[key]) : "",
        onfocus: () => {
          if (app.selection.pose !== i) {
            app.selection.pose = i;
            selectionKey = panelKey(sel.item, poses.length, i);
            document.querySelectorAll(".poses tr.current").forEach((n) => n.classList.remove("current"));
            document.querySelector(`[data-testid="pose-row-${i}"]`)?.classList.add("current");
            sketch.render();
          }
        },
        onchange: (e) => {
          const value = parseValue(e.target.value);
          app.commit((dd) => {
            dd.moving_bodies[k].poses[i][key] = value;
          });
        },
      });
    const op = (label, title, testid, disabled, action) =>
      el("button", { type: "button", title, testid, disabled, onclick: action, text: label });
    const swatch = el("span", { text: `${i + 1}` });
    swatch.style.background = bodyColor(k);
    tbody.append(
      el(
        "tr",
        { class: i === sel.pose ? "current" : "", testid: `pose-row-${i}`, onclick: (e) => {
          if (e.target.tagName !== "INPUT" && e.target.tagName !== "BUTTON") app.select(sel.item, i);
        } },
        el("td", { class: "n" }, swatch),
        el("td", {}, input("x", "x")),
        el("td", {}, input("y", "y")),
        el("td", {}, input("theta_deg", "theta")),
        el(
          "td",
          { class: "ops" },
          op("↑", "Move up", `pose-${i}-up`, i === 0, () => movePose(k, i, -1)),
          op("↓", "Move down", `pose-${i}-down`, i === poses.length - 1, () => movePose(k, i, 1)),
          op("✕", "Delete this pose", `pose-${i}-delete`, poses.length <= 1, () => deletePose(k, i)),
        ),
      ),
    );
  });
  table.append(tbody);
  const regionMissing = !Array.isArray(b.linkage_region) || b.linkage_region.length < 3;
  host.append(
    nameField(b, `${sel.item}.name`),
    el("div", { class: "kv" }, el("span", { text: "Moving body" }), el("b", { text: `${(b.polygon || []).length} vertices` })),
    el("h3", { text: "Key poses" }),
    table,
    el(
      "div",
      { class: "row-actions" },
      el("button", { type: "button", testid: "add-pose", onclick: () => addPose(k), text: "+ Add pose" }),
      el("button", {
        type: "button",
        testid: "draw-region",
        class: regionMissing ? "primary" : "",
        onclick: () => {
          setKind("region");
          setTool("rect");
          notify(`Drag a rectangle for ${b.name}'s linkage region`);
        },
        text: regionMissing ? "Draw linkage region" : "Redraw region",
      }),
      el("button", { type: "button", testid: "sel-delete", onclick: deleteSelection, text: "Delete body" }),
    ),
    el("p", { class: "hint", text: "Drag a numbered handle to move a pose, its round end to turn it (Shift: 15° steps). Each body's polygon is in its own frame; pose i places it." }),
  );
  markInvalid();
}

function updateSelectionValues(kind, poses) {
  const active = document.activeElement;
  if (kind && kind.type === "moving") {
    poses.forEach((pose, i) => {
      for (const [key, id] of [["x", "x"], ["y", "y"], ["theta_deg", "theta"]]) {
        const input = $(`pose-${i}-${id}`);
        if (input && input !== active) input.value = pose && pose[key] !== undefined ? String(pose[key]) : "";
      }
    });
  }
  const name = $("sel-name");
  if (name && name !== active && kind) {
    const obj = kind.type === "fixed" ? app.design.fixed_bodies[kind.index] : kind.type === "moving" ? app.design.moving_bodies[kind.body] : null;
    if (obj) name.value = obj.name ?? "";
  }
}

function addPose(k) {
  const b = app.design.moving_bodies[k];
  const poses = b.poses || [];
  const last = poses[poses.length - 1] || { x: 0, y: 0, theta_deg: 0 };
  let reach = 10;
  for (const p of Array.isArray(b.polygon) ? b.polygon : []) reach = Math.max(reach, Math.hypot(num(p[0]) || 0, num(p[1]) || 0));
  const offset = Math.max(5, Math.round(reach * 0.6));
  const next = poseOk(last)
    ? { x: round(num(last.x) + offset, 3), y: round(num(last.y) + offset, 3), theta_deg: num(last.theta_deg) }
    : { x: 0, y: 0, theta_deg: 0 };
  app.commit((d) => {
    d.moving_bodies[k].poses.push(next);
  });
  app.select(`moving_bodies[${k}]`, app.design.moving_bodies[k].poses.length - 1);
}

function movePose(k, i, delta) {
  const j = i + delta;
  app.commit((d) => {
    const poses = d.moving_bodies[k].poses;
    if (j < 0 || j >= poses.length) return;
    [poses[i], poses[j]] = [poses[j], poses[i]];
  });
  app.select(`moving_bodies[${k}]`, j);
}

function deletePose(k, i) {
  app.commit((d) => {
    d.moving_bodies[k].poses.splice(i, 1);
  });
  app.select(`moving_bodies[${k}]`, Math.max(0, i - 1));
}

function deleteSelection() {
  const item = app.selection.item;
  if (!item) return;
  app.commit((d) => {
    deleteItem(d, item);
  });
  app.select(null, 0);
}

function renderButtons() {
  $("undo").disabled = !app.undo.length;
  $("redo").disabled = !app.redo.length;
  $("delete").disabled = !app.selection.item;
  const running = !!(app.job && app.job.state === "running");
  const motionJob = running && MOTION_KINDS.has(app.job.kind);
  // A live run gives way to a full one: Synthesize cancels it.
  $("synthesize").disabled = running && !app.job.live;
  $("cancel").disabled = !motionJob;
  const old = stale();
  const unsaved = !!(app.candidate && app.candidate.unsaved);
  for (const id of ["verify", "fabricate", "report"]) $(id).disabled = running || !app.candidate || unsaved || (old && id !== "report");
  renderStale(old);
  $("path-run").disabled = running;
  $("path-cancel").disabled = !(running && app.job.kind === "path");
  $("path-delete").disabled = pathEditor.selected === null;
}

/**
 * Results made from another design than the one drawn are marked out of date: the
 * candidates, their pose errors and their verify and fabricate results (whose buttons are
 * off until a synthesis of this design). Undo back to that design and they are fresh.
 */
function renderStale(old = stale()) {
  for (const id of ["results", "build"]) {
    $(id).classList.toggle("stale", old);
    $(id).dataset.stale = String(old);
  }
  for (const id of ["stale", "build-stale", "synth-stale"]) $(id).hidden = !old;
  if (old) {
    const run = app.synth.run || "this run";
    $("synth-stale").textContent = `The design has changed since ${run}: its results below are out of date.`;
    $("stale").textContent = `Out of date: the design has changed since ${run} was synthesized, so these candidates and their pose errors are for the design as it was. Synthesize again (or undo back to it).`;
    const shown = Object.keys(outputsOf(app.candidate)).length > 0;
    $("build-stale").textContent = `Verify and fabricate are off: the candidate is for an earlier design.${shown ? " Its results below are out of date too." : ""}`;
  }
}

// Tools --------------------------------------------------------------------------------

function setTool(tool) {
  const lockLine = app.lockLine;
  app.tool = tool;
  if (tool !== "lock-line") app.lockLine = null;
  if (lockLine !== null && app.lockLine === null) {
    renderLocks(); // its button's state
    $("notice").hidden = true; // and the hint on drawing the line
  }
  document.body.classList.toggle("drawing", tool === "rect" || tool === "polygon");
  if (tool !== "polygon" && tool !== "rect" && tool !== "lock-line") sketch.cancelDraft();
  document.querySelectorAll("[data-tool]").forEach((b) => b.classList.toggle("active", b.dataset.tool === tool));
  const cursor = tool === "pan" ? "grab" : tool === "select" ? "default" : "crosshair";
  $("canvas").style.cursor = cursor;
}

function setKind(kind) {
  app.kind = kind;
  document.querySelectorAll("[data-kind]").forEach((b) => b.classList.toggle("active", b.dataset.kind === kind));
}

function fit() {
  if (app.mode === "path") {
    const pts = pathEditor.allPoints();
    if (!pathEditor.view.fit(pts)) defaultView(pathEditor.view);
    return;
  }
  const pts = designPoints(app.design);
  const c = app.candidate;
  if (c && c.motion && c.motion.joints) {
    for (const track of Object.values(c.motion.joints)) if (Array.isArray(track)) pts.push(...track);
  }
  if (!sketch.view.fit(pts)) defaultView(sketch.view);
}

function defaultView(view) {
  view.fit([
    [-20, -20],
    [260, 180],
  ]);
}

// Opening and saving -------------------------------------------------------------------

/** Load a design into the sketch (undoable); clears results that belonged to another. */
function loadDesign(raw, { keepResults = false } = {}) {
  const before = app.snapshot();
  app.design = forEditor(raw);
  app.selection = { item: null, pose: 0 };
  app.live = null; // Live follows the new design's bodies until toggled
  app.liveSent = null;
  if (!keepResults) clearResults();
  app.params.mechanism = ["auto", "multibar", "slider_crank"].includes(raw.mechanism) ? raw.mechanism : "auto";
  const weights = raw.weights && typeof raw.weights === "object" ? raw.weights : {};
  for (const key of WEIGHTS) {
    const v = num(weights[key]);
    app.params.weights[key] = Number.isFinite(v) ? v : defaultWeights()[key];
  }
  const seed = num(raw.search && raw.search.seed);
  app.params.seed = Number.isInteger(seed) ? seed : 0;
  renderParams();
  if (before !== app.snapshot()) {
    app.undo.push(before);
    app.redo = [];
  }
  fixSelection();
  refresh();
  fit();
}

async function openDesignFile(file) {
  let raw;
  try {
    raw = JSON.parse(await readText(file));
  } catch (exc) {
    showError({ message: `${file.name}: not a JSON file (${exc.message})` }, "open");
    return;
  }
  await openDesignObject(raw, file.name);
}

async function openDesignObject(raw, label) {
  if (!editable(raw)) {
    // Not drawable: the server says what is wrong with it.
    try {
      const answer = await post("/api/design/check", { design: raw });
      loadDesign(answer.design);
      await runCheck("open");
    } catch (exc) {
      showError(exc, "open");
    }
    return;
  }
  loadDesign(raw);
  status(`opened ${label}`);
  await runCheck("open", raw);
}

async function importXml(file) {
  try {
    const text = await readText(file);
    // The file's name goes along: the design is named after its stem, as the CLI names it.
    const answer = await post("/api/import/xml", { xml: text, mm_per_unit: 10, name: file.name });
    loadDesign(answer.design);
    status(`imported ${file.name}`);
    await runCheck("open");
  } catch (exc) {
    showError(exc, "open");
  }
}

async function openExample(name) {
  try {
    const answer = await get(`/api/examples/${encodeURIComponent(name)}`);
    loadDesign(answer.design);
    const note = app.session && app.session.example_notes ? app.session.example_notes[name] : undefined;
    status(note ? `example ${name}: ${note}` : `example ${name}`);
    if (note) notify(`${name}: ${note}`);
    await runCheck("open");
  } catch (exc) {
    showError(exc, "open");
  }
}

function saveDesign() {
  const d = withParams(app.design, false);
  const name = (typeof d.name === "string" && d.name.trim() ? d.name.trim() : "design").replace(/[^\w.-]+/g, "_");
  download(`${name}.json`, `${JSON.stringify(d, null, 2)}\n`);
  status(`saved ${name}.json`);
}

// Synthesis parameters -------------------------------------------------------------------

function defaultWeights() {
  const w = app.session && app.session.defaults && app.session.defaults.weights;
  return { ...PAPER_WEIGHTS, ...(w || {}) };
}

function buildWeights() {
  const host = $("weights");
  host.replaceChildren();
  for (const key of WEIGHTS) {
    const slider = el("input", { type: "range", min: "0", max: "20", step: "0.1", testid: `weight-${key}-slider`, "aria-label": `${key} weight` });
    const box = el("input", { type: "number", min: "0", step: "any", testid: `weight-${key}`, field: `weights.${key}`, "aria-label": `${key} weight value` });
    slider.addEventListener("input", () => {
      app.params.weights[key] = Number(slider.value);
      box.value = slider.value;
      markPreset();
      renderButtons();
    });
    box.addEventListener("change", () => {
      const v = Number(box.value);
      if (box.value.trim() !== "" && Number.isFinite(v) && v >= 0) app.params.weights[key] = v;
      renderParams();
      scheduleCheck("design");
    });
    host.append(el("label", { for: undefined, text: key }), slider, box);
  }
}

function renderParams() {
  const p = app.params;
  $("mechanism").value = p.mechanism;
  for (const key of WEIGHTS) {
    const v = p.weights[key];
    $(`weight-${key}-slider`).value = String(Math.min(20, v));
    $(`weight-${key}`).value = String(v);
  }
  $("samples").value = String(p.samples);
  $("iterations").value = String(p.iterations);
  $("seed").value = String(p.seed);
  $("candidate-count").value = String(p.candidates);
  markPreset();
  renderButtons();
}

function markPreset() {
  const same = (w) => WEIGHTS.every((k) => Number(app.params.weights[k]) === Number(w[k]));
  $("preset-accuracy").classList.toggle("active", same(PRESETS.accuracy));
  $("preset-smooth").classList.toggle("active", same(PRESETS.smooth));
  $("preset-size").classList.toggle("active", same(PRESETS.size));
  $("preset-defaults").classList.toggle("active", same(defaultWeights()));
}

// The server takes 1 to MAX_CANDIDATES (linkwright/studio/server.py) candidates.
const MAX_CANDIDATES = 8;
// [testid, key of app.params, label, least value, largest value].
const INTEGER_FIELDS = [
  ["samples", "samples", "Samples", 1, Infinity],
  ["iterations", "iterations", "Iterations", 0, Infinity],
  ["seed", "seed", "Seed", 0, Infinity],
  ["candidate-count", "candidates", "Candidates", 1, MAX_CANDIDATES],
];

/**
 * The search fields as typed: a whole number at or above its least value goes into the
 * settings; anything else stays in its field, marked, with the reason under the fields
 * (and Synthesize refuses until it is fixed). Whether all of them read.
 */
function readIntegers() {
  const problems = [];
  app.paramInvalid = [];
  for (const [id, key, label, min, max] of INTEGER_FIELDS) {
    const text = $(id).value.trim();
    const v = Number(text);
    const ok = text !== "" && Number.isInteger(v) && v >= min && v <= max;
    if (ok) app.params[key] = v;
    else {
      const range = max === Infinity ? `of at least ${min}` : `from ${min} to ${max}`;
      problems.push(`${label} must be a whole number ${range}, got ${text === "" ? "nothing" : JSON.stringify(text)}`);
      app.paramInvalid.push(id);
    }
    $(id).classList.toggle("invalid", !ok);
  }
  app.paramProblems = problems;
  const box = $("params-error");
  box.hidden = !problems.length;
  box.textContent = problems.join("; ");
  if (!problems.length) renderParams();
  else renderButtons();
  return !problems.length;
}

// The live loop --------------------------------------------------------------------------

/** Whether Live is on: as toggled, or for a design of one moving body. */
function liveOn() {
  return app.live ?? app.design.moving_bodies.length === 1;
}

function liveBudget() {
  const b = (app.session && app.session.live) || {};
  return { samples: b.samples ?? 2000, iterations: b.iterations ?? 5, candidates: b.candidates ?? 4 };
}

let liveTimer = null;

function scheduleLive(delay) {
  if (!liveOn() || app.mode !== "motion") return;
  clearTimeout(liveTimer);
  liveTimer = setTimeout(() => {
    liveTimer = null;
    sendLive();
  }, delay);
}

/**
 * Ask for a quick run of the design as drawn, unless one was asked for it already. It
 * replaces a live job that runs (the server cancels that one); a full Synthesize, a
 * verify or a path run is left to finish, and the live run follows it.
 */
async function sendLive() {
  if (!liveOn() || incomplete(app.design) || app.paramProblems.length || app.check.state === "bad") return;
  const fp = fingerprint();
  if (app.liveSent === fp) return;
  if (app.livePosting) {
    app.liveAgain = true;
    return;
  }
  if (app.job && app.job.state === "running" && !app.job.live) {
    app.liveDeferred = true;
    return;
  }
  app.liveSent = fp;
  app.livePosting = true;
  const budget = liveBudget();
  const body = { kind: "synth", live: true, design: withParams(app.design, true), ...budget, seed: app.params.seed };
  try {
    await startJob(body, { fingerprint: fp, live: true, budget }, { replace: true, quiet: true });
  } finally {
    app.livePosting = false;
  }
  if (app.liveAgain) {
    app.liveAgain = false;
    sendLive();
  }
}

function renderLive() {
  const b = liveBudget();
  $("live").checked = liveOn();
  $("live-budget").textContent = `a quick run (${fmtCount(b.samples)} samples, ${b.iterations} iterations) while a pose or a region is dragged`;
}

// Jobs ---------------------------------------------------------------------------------

/**
 * Start a job and follow it. ``replace``: a live job may run (the server cancels it for
 * this one); ``quiet``: a refusal is not shown (the live loop's: the design check says
 * what is wrong with the design, and a job that is not live will be followed by it).
 */
async function startJob(body, extra = {}, { replace = false, quiet = false } = {}) {
  const before = app.job;
  if (before && before.state === "running" && !(replace && before.live)) {
    notify(`job ${before.id} (${before.kind}) is still running`);
    return;
  }
  const kind = body.kind;
  const isPath = kind === "path";
  const statusBox = $(isPath ? "path-status" : "job-status");
  if (!quiet) {
    statusBox.hidden = true;
    clearError("job");
  }
  let answer;
  try {
    answer = await post("/api/jobs", body);
  } catch (exc) {
    if (quiet) {
      app.liveSent = null;
      if (exc instanceof ApiError && exc.status === 409) app.liveDeferred = true;
      return;
    }
    showError(exc, "job");
    statusBox.hidden = false;
    statusBox.className = "job-status bad";
    statusBox.textContent = exc.message;
    return;
  }
  if (before && before.state === "running" && before.live) {
    // The server cancelled it for this one: its stream will say so, to nobody.
    before.state = "cancelled";
    before.follower?.close();
  }
  const job = { id: answer.job, kind, state: "running", started: performance.now(), progress: null, ...extra };
  app.job = job;
  showProgress(kind, { stage: "starting", fraction: 0, elapsed_s: 0 });
  renderButtons();
  watchWorker(); // a worker restarted by a cancel, or still warming: say what it does
  job.follower = followJob(job.id, {
    progress: (p) => {
      // Each stage reports its own fields: keep the last known value of every one.
      job.progress = { ...(job.progress || {}), ...p };
      if (job === app.job) showProgress(kind, job.progress);
    },
    done: (result) => finishJob(job, "done", result),
    failed: (f) => finishJob(job, "failed", f),
    cancelled: () => finishJob(job, "cancelled"),
  });
}

/**
 * Until the worker is warm, ask it how it stands once a second: the status bar, and a job
 * that waits for it, say what it does (a compile of the kernels, once after an install
 * that did not compile them, takes a minute and a half), with the job's clock running.
 */
async function watchWorker() {
  if (app.watchingWorker) return;
  app.watchingWorker = true;
  try {
    await followWorker();
  } finally {
    app.watchingWorker = false;
  }
}

async function followWorker() {
  for (;;) {
    let worker;
    try {
      worker = await get("/api/worker");
    } catch {
      return;
    }
    app.worker = worker;
    const job = app.job;
    const waiting = job && job.state === "running" && !job.progress;
    if (worker.ready) {
      if (statusByMode.motion.startsWith("worker:")) status("", "motion");
      return;
    }
    const doing = worker.compiling ? `${worker.compiling}` : "loading the synthesis kernels";
    status(`worker: ${doing}`, "motion");
    if (waiting) {
      showProgress(job.kind, {
        stage: worker.compiling ? "compiling the kernels (once)" : "loading the kernels",
        elapsed_s: (performance.now() - job.started) / 1000,
      });
      $(job.kind === "path" ? "path-progress-stage" : "progress-stage").title = doing;
    }
    await new Promise((resolve) => setTimeout(resolve, 1000));
  }
}

function showProgress(kind, p) {
  const isPath = kind === "path";
  const prefix = isPath ? "path-progress" : "progress";
  $(prefix).hidden = false;
  const fraction = Number(p.fraction);
  const bar = $(`${prefix}-bar`);
  bar.parentElement.classList.toggle("indeterminate", !Number.isFinite(fraction));
  if (Number.isFinite(fraction)) bar.style.width = `${Math.round(Math.max(0, Math.min(1, fraction)) * 100)}%`;
  $(`${prefix}-stage`).textContent = `${kind}${p.stage ? ` · ${p.stage}` : ""}`;
  $(`${prefix}-elapsed`).textContent = Number.isFinite(Number(p.elapsed_s)) ? `${fmt(p.elapsed_s, 1)} s` : "";
  if (isPath) {
    $("path-progress-q").textContent = p.best_q !== undefined && p.best_q !== null ? `${fmt(p.best_q, 3)} %` : "–";
    return;
  }
  const synth = kind === "synth";
  $("progress-stats").hidden = !synth;
  $("progress-removed").hidden = !synth;
  if (!synth) return;
  $("progress-samples").textContent =
    p.samples !== undefined ? `${fmtCount(p.samples)}${p.valid !== undefined ? ` · ${fmtCount(p.valid)} ok` : ""}` : "–";
  const budget = (app.job && app.job.budget) || app.params; // a live run's is its own
  $("progress-samples").title = `${fmtCount(p.samples)} of ${fmtCount(budget.samples)} drawn; ${fmtCount(p.valid)} valid`;
  $("progress-iteration").textContent = p.iteration !== undefined ? `${p.iteration} / ${budget.iterations}` : "–";
  $("progress-cost").textContent = p.best_cost !== undefined && p.best_cost !== null ? fmtCost(p.best_cost) : "–";
  const removed = $("progress-removed");
  removed.replaceChildren();
  if (p.removed && typeof p.removed === "object") {
    for (const [name, count] of Object.entries(p.removed)) {
      removed.append(el("span", { title: `samples rejected by the ${name} constraint` }, `${name.replace(/_/g, " ")} `, el("b", { text: fmtCount(count) })));
    }
  }
}

function finishJob(job, outcome, data) {
  job.state = outcome === "done" ? "done" : outcome;
  if (job !== app.job) return; // replaced by the live job after it
  const isPath = job.kind === "path";
  const statusBox = $(isPath ? "path-status" : "job-status");
  const elapsed = (performance.now() - job.started) / 1000;
  const prefix = isPath ? "path-progress" : "progress";
  $(`${prefix}-bar`).parentElement.classList.remove("indeterminate");
  statusBox.hidden = false;
  statusBox.dataset.outcome = outcome;
  if (outcome === "done") {
    $(`${prefix}-bar`).style.width = "100%";
    $(`${prefix}-stage`).textContent = `${job.kind} · done`;
    statusBox.className = "job-status ok";
    statusBox.textContent = job.live
      ? `Live: quick run done in ${fmt(elapsed, 1)} s; Synthesize runs the full budget`
      : `${job.kind} done in ${fmt(elapsed, 1)} s`;
    onResult(job, data);
  } else if (outcome === "failed") {
    const f = data || {};
    $(`${prefix}-stage`).textContent = `${job.kind} · ${f.status === 1 ? "no answer" : "failed"}`;
    if (f.status === 1) {
      // The work ran and its answer is no: an answer, not a crash.
      statusBox.className = "job-status no";
      statusBox.textContent = job.kind === "synth" ? `No linkage found: ${f.message}` : f.message;
      if (job.kind === "verify") setOutputs(job.candidate, { verify: { passed: false, failures: [f.message], files: {} } });
    } else {
      statusBox.className = "job-status bad";
      statusBox.textContent = f.message || "the job failed";
      showError({ message: f.message || "the job failed" }, "job");
    }
  } else {
    $(`${prefix}-stage`).textContent = `${job.kind} · cancelled`;
    statusBox.className = "job-status cancelled";
    statusBox.textContent = `${job.kind} cancelled after ${fmt(elapsed, 1)} s`;
  }
  renderButtons();
  if (job.live && outcome !== "done") app.liveSent = null; // no answer for that design yet
  if (app.liveDeferred && !job.live) {
    app.liveDeferred = false;
    scheduleLive(0);
  }
}

function onResult(job, result) {
  if (!result) return;
  if (job.kind === "synth") result = withSavedEdits(result);
  if (job.kind === "synth" && job.live) {
    // The candidate follows the drag: the view and the animation's place stay as they are.
    showSynth({ ...result, fingerprint: job.fingerprint, live: true }, { keepView: true });
    app.liveTimes = { ...app.liveTimes, shown: performance.now(), run: result.run };
  } else if (job.kind === "synth") {
    showSynth({ ...result, fingerprint: job.fingerprint });
    revealResults();
  } else if (job.kind === "path") {
    showPathResult(result);
  } else {
    setOutputs(job.candidate, { [job.kind]: result });
  }
}

/** A synthesis result with the edits saved for its problem listed after its own candidates
 * (a new search, live or full, does not drop them from the page). */
function withSavedEdits(result) {
  const own = Array.isArray(result.candidates) ? result.candidates : [];
  const problem = result.design ? problemOf(result.design) : null;
  const saved = app.savedEdits.filter((s) => s.problem === problem).map((s) => s.candidate);
  return saved.length ? { ...result, candidates: [...own, ...saved] } : result;
}

/** Scroll the right panel down until the first candidate's card is whole on screen, but
 * never so far that Synthesize's buttons leave the top: the answer and the button that
 * asks again stay in view together. */
function revealResults() {
  const actions = $("synthesize").parentElement;
  const panel = actions.closest(".panel");
  const first = $("candidates").firstElementChild;
  if (!first) return;
  const frame = panel.getBoundingClientRect();
  const needed = first.getBoundingClientRect().bottom - frame.bottom + 8;
  const room = actions.getBoundingClientRect().top - frame.top - 8;
  if (needed > 0 && room > 0) panel.scrollTop += Math.min(needed, room);
}

async function cancelJob() {
  const job = app.job;
  if (!job || job.state !== "running") return;
  try {
    const answer = await post(`/api/jobs/${encodeURIComponent(job.id)}/cancel`);
    if (answer && answer.state === "cancelled" && job.follower) job.follower.settle({ state: "cancelled" });
  } catch (exc) {
    showError(exc, "job");
  }
}

async function synthesize() {
  clearTimeout(liveTimer);
  liveTimer = null;
  if (app.job && app.job.state === "running" && app.job.live) await cancelJob();
  if (!readIntegers()) {
    notify(`Not synthesized: ${app.paramProblems.join("; ")}`);
    return;
  }
  const why = incomplete(app.design);
  if (why) {
    notify(`Not a design yet: ${why}`);
    return;
  }
  const design = withParams(app.design, true);
  app.liveSent = fingerprint(); // this run answers for the design as it is
  startJob(
    {
      kind: "synth",
      design,
      samples: app.params.samples,
      iterations: app.params.iterations,
      seed: app.params.seed,
      candidates: app.params.candidates,
    },
    { fingerprint: fingerprint() },
  );
}

function candidateJob(kind) {
  const c = app.candidate;
  if (!c || !app.synth) return;
  if (kind !== "report" && stale()) {
    notify("The design has changed since this candidate was synthesized: synthesize again first");
    return;
  }
  if (c.unsaved) {
    notify("Save the edited linkage as a candidate first");
    return;
  }
  // The candidate's own run: a saved edit is candidate 0 of its edit-N.
  startJob({ kind, run: c.folder.split("/")[0], candidate: c.index }, { candidate: c });
}

// Results ------------------------------------------------------------------------------

function clearResults() {
  endEdit();
  app.synth = null;
  app.candidate = null;
  app.candidateIndex = null;
  app.playing = false;
  app.frame = 0;
  $("results").hidden = true;
  $("build").hidden = true;
  $("dimensions").hidden = true;
}

function worstError(c) {
  let mm = 0;
  let deg = 0;
  for (const list of Object.values(c.pose_errors || {})) {
    for (const e of Array.isArray(list) ? list : []) {
      mm = Math.max(mm, Math.abs(num(e.position_mm)) || 0);
      deg = Math.max(deg, Math.abs(num(e.angle_deg)) || 0);
    }
  }
  return { mm, deg };
}

/**
 * What the candidate's record says of its joints and the linkage regions, one line each:
 * the farthest joint outside its region (the location cost prices the distance, it does not
 * forbid it), and the enlargement the search needed to find any candidate.
 */
function regionWarnings(c) {
  const lines = [];
  const out = c.outside_regions;
  if (out && out.joint) {
    const kind = out.ground ? "fixed pivot" : "moving joint";
    const total = out.distance_mm ? Object.keys(out.distance_mm).length : 0;
    const others = out.joints_outside > 1 ? ` (${out.joints_outside} of ${total} joints are outside their regions)` : "";
    lines.push(`${kind} ${out.joint} is ${fmt(out.largest_mm, out.largest_mm >= 10 ? 0 : 1)} mm outside ${out.region}'s region${others}`);
  }
  const scale = c.region_enlargement && Number(c.region_enlargement.scale);
  if (Number.isFinite(scale) && scale > 1) lines.push(`found only with the linkage regions enlarged ${scale}x about their centres`);
  return lines;
}

// The list's orders: each a key to sort by, smallest first, and its words on the card.
const SORTS = {
  cost: (c) => num(c.cost && c.cost.total),
  size: (c) => num(c.mean_link_mm),
  transmission: (c) => -num(c.min_transmission_deg),
};

/** The candidates' indices in the order the list shows them (equal keys: as synthesized). */
function listed() {
  const cands = (app.synth && app.synth.candidates) || [];
  const key = SORTS[app.candidateSort] || SORTS.cost;
  const value = (c) => (Number.isFinite(key(c)) ? key(c) : Infinity);
  return cands.map((c, i) => i).sort((a, b) => value(cands[a]) - value(cands[b]) || a - b);
}

/** The candidates' cards, in the sort's order, the selected one marked. */
function listCandidates() {
  const list = $("candidates");
  list.replaceChildren();
  const cands = (app.synth && app.synth.candidates) || [];
  $("candidate-sort").value = app.candidateSort;
  for (const i of listed()) list.append(candidateCard(cands[i], i));
  if (!cands.length) list.append(el("p", { class: "hint", text: "No candidates." }));
  document.querySelectorAll(".cand").forEach((n) => n.classList.toggle("selected", n.dataset.testid === `candidate-${app.candidateIndex}`));
}

/** Candidate ``i``'s card: its place as synthesized, topology, cost, link length, whether
 * it layers, its worst pose error, its least transmission angle, its region warnings. */
function candidateCard(c, i) {
  const w = worstError(c);
  const warnings = regionWarnings(c);
  const cost = c.cost || {};
  return el(
    "div",
    { class: "cand", testid: `candidate-${i}`, role: "button", tabindex: "0", onclick: () => selectCandidate(i), onkeydown: (e) => e.key === "Enter" && selectCandidate(i) },
    el("div", { class: "rank", text: `${i + 1}` }),
    el("div", { class: "title" }, `${c.label || c.topology || "?"} `, el("small", { text: c.mechanism || "" })),
    el("div", { class: "cost", testid: `candidate-${i}-cost`, title: `accuracy ${fmtCost(cost.accuracy)}, smoothness ${fmtCost(cost.smoothness)}, location ${fmtCost(cost.location)}, size ${fmtCost(cost.size)}`, text: fmtCost(cost.total) }),
    el(
      "div",
      { class: "meta" },
      el("span", { testid: `candidate-${i}-size`, title: "the mean link length", text: `links ${fmt(c.mean_link_mm, 1)} mm` }),
      el("span", { class: c.layerable ? "yes" : "no", text: c.layerable ? "layerable" : "not layerable" }),
      el("span", { text: `worst ${fmt(w.mm, 2)} mm / ${fmt(w.deg, 2)}°` }),
      c.min_transmission_deg !== undefined
        ? el("span", { testid: `candidate-${i}-transmission`, title: "the least transmission angle between the first and the last pose", text: `μ ≥ ${fmt(c.min_transmission_deg, 1)}°` })
        : null,
      c.edited ? el("span", { class: "edited", testid: `candidate-${i}-edited`, title: `joints moved by hand from ${c.edited.from || "a candidate"}`, text: "edited" }) : null,
    ),
    c.no_layering ? el("div", { class: "warn", testid: `candidate-${i}-layering`, text: `⚠ no collision-free depth ordering: ${c.no_layering}` }) : null,
    warnings.length
      ? el(
          "div",
          { class: "warn", testid: `candidate-${i}-outside`, title: "The joints are sampled in the linkage regions and the location cost keeps them near; a linkage may still leave them" },
          warnings.map((line) => el("div", { text: `⚠ ${line}` })),
        )
      : null,
  );
}

function showSynth(synth, { select = 0, keepView = false } = {}) {
  app.synth = synth;
  const cands = Array.isArray(synth.candidates) ? synth.candidates : [];
  $("results").hidden = false;
  $("run-name").textContent = synth.run || "";
  const quick = $("quick-note");
  quick.hidden = !synth.live;
  if (synth.live) {
    const b = liveBudget();
    const full = `${fmtCount(app.params.samples)} samples, ${app.params.iterations} iterations`;
    quick.textContent = `Live: a quick run (${fmtCount(b.samples)} samples, ${b.iterations} iterations). Synthesize runs the full budget (${full}).`;
  }
  const rec = synth.record || {};
  const counts = rec.counts || {};
  const times = rec.times_s || {};
  const bits = [];
  if (counts.valid !== undefined && counts.samples !== undefined) bits.push(`${fmtCount(counts.valid)} of ${fmtCount(counts.samples)} samples valid`);
  if (times.total !== undefined) bits.push(`${fmt(times.total, 1)} s`);
  $("synth-summary").textContent = bits.length ? bits.join(" · ") : synth.summary || "";
  $("synth-summary").title = synth.summary || "";
  listCandidates();
  $("build").hidden = !cands.length;
  if (cands.length && keepView) {
    const frame = app.frame;
    const playing = app.candidate ? app.playing : true;
    selectCandidate(Math.min(select, cands.length - 1), playing, false);
    app.frame = Math.min(frame, Number($("scrub").max));
    app.phase = app.frame;
    renderFrameControls();
  } else if (cands.length) selectCandidate(Math.min(select, cands.length - 1), true, true);
  else {
    app.candidate = null;
    app.candidateIndex = null;
  }
  refresh();
}

function selectCandidate(i, play = true, refit = false) {
  const c = app.synth && app.synth.candidates ? app.synth.candidates[i] : null;
  if (!c) return;
  endEdit();
  app.candidate = c;
  app.candidateIndex = i;
  app.frame = 0;
  app.phase = 0;
  app.direction = 1;
  app.playing = play;
  app.showResult = true;
  $("show-result").checked = true;
  document.querySelectorAll(".cand").forEach((n) => n.classList.toggle("selected", n.dataset.testid === `candidate-${i}`));
  const steps = c.motion && Array.isArray(c.motion.crank_deg) ? c.motion.crank_deg.length : 1;
  $("scrub").max = String(Math.max(0, steps - 1));
  renderFrameControls();
  renderScrubPoses(c);
  renderPoseErrors(c);
  renderDimensions(c);
  renderOutputs();
  refresh();
  if (refit) fit();
  sketch.render();
}

function renderPoseErrors(c) {
  const tbody = $("pose-errors").querySelector("tbody");
  tbody.replaceChildren();
  for (const [name, list] of Object.entries(c.pose_errors || {})) {
    (Array.isArray(list) ? list : []).forEach((e, i) => {
      const bad = num(e.position_mm) > 1 || num(e.angle_deg) > 1;
      tbody.append(el("tr", { class: bad ? "bad" : "" }, el("td", { text: name }), el("td", { text: `${i + 1}` }), el("td", { text: fmt(e.position_mm, 3) }), el("td", { text: fmt(e.angle_deg, 3) })));
    });
  }
  const off = $("off");
  off.replaceChildren();
  for (const reason of Array.isArray(c.off) ? c.off : []) off.append(el("li", { text: reason }));
}

/** The crank step of each key pose: the motion passes exactly through its pose angles. */
function poseFrames(c) {
  const angles = (c.linkage && c.linkage.pose_angles_deg) || [];
  const crank = (c.motion && c.motion.crank_deg) || [];
  return angles.map((a) => {
    let best = 0;
    crank.forEach((v, i) => {
      if (Math.abs(v - a) < Math.abs(crank[best] - a)) best = i;
    });
    return best;
  });
}

/** The key poses' instants marked under the scrub slider; a click goes to one. */
function renderScrubPoses(c) {
  const host = $("scrub-poses");
  host.replaceChildren();
  const steps = c.motion && Array.isArray(c.motion.crank_deg) ? c.motion.crank_deg.length : 0;
  if (steps < 2) return;
  const body = Object.keys(c.pose_errors || {})[0];
  const k = Math.max(0, app.design.moving_bodies.findIndex((b) => b.name === body));
  poseFrames(c).forEach((frame, i) => {
    const button = el("button", {
      type: "button",
      testid: `scrub-pose-${i}`,
      title: `key pose ${i + 1}: crank at ${fmt(c.motion.crank_deg[frame], 1)}°`,
      text: `${i + 1}`,
      onclick: () => showFrame(frame),
    });
    button.style.left = `${(100 * frame) / (steps - 1)}%`;
    button.style.background = bodyColor(k);
    host.append(button);
  });
}

/** Stop the animation at crank step ``frame``. */
function showFrame(frame) {
  app.playing = false;
  app.frame = frame;
  app.phase = frame;
  renderFrameControls();
  sketch.render();
}

const LOOP_FRAME = (loop) => (loop.frame === "ground" ? "on the ground" : `on ${loop.frame}`);

/** The dimensions panel: the crank, the transmission angle's range, each loop's Grashof
 * type, every link's lengths and the joints at the first pose (work.dimensions). */
function renderDimensions(c) {
  const d = c && c.dimensions;
  $("dimensions").hidden = !d;
  if (!d) return;
  $("dim-label").textContent = c.label || "";
  const crank = d.crank;
  const sweep = crank.to_deg - crank.from_deg;
  $("dim-crank").textContent =
    `Crank (driven by the servo at ${crank.ground}): ${crank.ground}–${crank.tip}, ${fmt(crank.length_mm, 2)} mm; ` +
    `turns ${sweep >= 0 ? "counter-clockwise" : "clockwise"} ${fmt(Math.abs(sweep), 1)}°, from ${fmt(crank.from_deg, 1)}° at the first pose to ${fmt(crank.to_deg, 1)}° at the last.`;
  $("dim-transmission").textContent = `Transmission angle ${fmt(d.transmission_deg.min, 1)}° – ${fmt(d.transmission_deg.max, 1)}° over the motion (the worst loop's, from a dead centre: 90° is ideal).`;
  const loops = $("dim-grashof");
  loops.replaceChildren();
  (d.loops || []).forEach((loop, i) => {
    const turns = ["crank-rocker", "double-crank", "crank-slider"].includes(loop.type);
    loops.append(
      el(
        "li",
        { class: turns ? "turns" : "rocks", testid: `dim-loop-${i}`, title: Object.entries(loop.lengths_mm).map(([k, v]) => `${k} ${fmt(v, 2)} mm`).join(", ") },
        `Loop ${i + 1} (${loop.joints.filter((j, n, a) => a.indexOf(j) === n).join("–")}, ${LOOP_FRAME(loop)}, input ${loop.input}): ${loop.text}`,
      ),
    );
  });
  const links = $("dim-links").querySelector("tbody");
  links.replaceChildren();
  for (const link of d.links) {
    link.lengths_mm.forEach(([a, b, mm], i) => {
      const name = i === 0 ? `${link.name}${link.name === crank.link && link.name !== "crank" ? " (crank)" : ""}` : "";
      links.append(el("tr", {}, el("td", { text: name }), el("td", { text: `${a}–${b}` }), el("td", { class: "mm", text: fmt(mm, 2) })));
    });
  }
  const joints = $("dim-joints").querySelector("tbody");
  joints.replaceChildren();
  for (const j of d.joints) {
    const kind = j.ground ? "fixed" : d.slider && d.slider.joint === j.name ? "slides" : "";
    joints.append(el("tr", {}, el("td", { text: j.name }), el("td", { class: "mm", text: fmt(j.x_mm, 2) }), el("td", { class: "mm", text: fmt(j.y_mm, 2) }), el("td", { text: kind })));
  }
}

/** The pivot locks card: the shown candidate's fixed pivots, each with Lock here and Lock
 * to line (a line through it at the direction and length given), and the design's locks,
 * each removable. Every change is an edit of the design (undoable, saved with it). */
function renderLocks() {
  const c = app.candidate;
  const joints = c && c.linkage && c.linkage.joints ? Object.entries(c.linkage.joints) : [];
  const ground = joints.filter(([, j]) => j && j.ground && Array.isArray(j.xy));
  const locks = Array.isArray(app.design.pivot_locks) ? app.design.pivot_locks.filter(Boolean) : [];
  $("locks").hidden = app.mode !== "motion" || (!ground.length && !locks.length);
  const rows = $("lock-pivots").querySelector("tbody");
  rows.replaceChildren();
  $("lock-pivots").hidden = !ground.length;
  for (const [name, j] of ground) {
    const held = lockOf(app.design, name);
    rows.append(
      el(
        "tr",
        { class: held ? "locked" : "" },
        el("td", { text: name }),
        el("td", { class: "mm", text: fmt(j.xy[0], 2) }),
        el("td", { class: "mm", text: fmt(j.xy[1], 2) }),
        el(
          "td",
          { class: "lock-actions" },
          el("button", { type: "button", class: "small", testid: `lock-here-${name}`, title: `Lock ${name} at this point`, onclick: () => app.commit((d) => setLock(d, lockAt(name, j.xy))) }, "Lock here"),
          " ",
          el("button", { type: "button", class: "small", testid: `lock-line-${name}`, title: `Keep ${name} on a line through this point`, onclick: () => lockToLine(name, j.xy) }, "Lock to line"),
          " ",
          el("button", { type: "button", class: `small${app.lockLine === name ? " active" : ""}`, testid: `lock-draw-${name}`, title: `Drag on the canvas from one end of ${name}'s line to the other (Esc cancels)`, onclick: () => drawLockLine(name) }, "Draw line"),
        ),
      ),
    );
  }
  const list = $("locks-list");
  list.replaceChildren();
  if (!locks.length) list.append(el("li", { class: "empty", text: "No pivot locked: synthesis places every fixed pivot." }));
  for (const lock of locks) {
    list.append(
      el(
        "li",
        { testid: `lock-${lock.joint}` },
        el("span", { text: describeLock(lock) }),
        el("button", { type: "button", class: "small", testid: `lock-remove-${lock.joint}`, onclick: () => app.commit((d) => removeLock(d, lock.joint)) }, "Remove"),
      ),
    );
  }
}

function lockToLine(name, xy) {
  const deg = Number($("lock-direction").value);
  const length = Number($("lock-length").value);
  if (!Number.isFinite(deg) || !(length > 0)) {
    notify("Give the line a direction in degrees and a length above 0 mm.");
    return;
  }
  app.commit((d) => setLock(d, lockOnLine(name, xy, deg, length)));
}

/** The lock-line tool for `name`: the next drag on the canvas is its line. */
function drawLockLine(name) {
  setTool("lock-line");
  app.lockLine = name;
  renderLocks();
  notify(`Drag on the canvas from one end of ${name}'s line to the other; Esc cancels.`);
}

function renderFrameControls() {
  const c = app.candidate;
  $("play").textContent = app.playing ? "Pause" : "Play";
  if (!c || !c.motion) return;
  const scrub = $("scrub");
  if (document.activeElement !== scrub || app.playing) scrub.value = String(app.frame);
  const angles = c.motion.crank_deg || [];
  const a = angles[Math.min(app.frame, angles.length - 1)];
  $("crank-angle").textContent = a !== undefined ? `${fmt(a, 1)}°` : "";
}

// Joint edits ------------------------------------------------------------------------------

/** Whether the shown candidate's joints may be dragged: a result of the design as drawn. */
function jointsEditable() {
  return !!(app.mode === "motion" && app.candidate && app.showResult && app.synth && app.synth.design && !stale() && app.tool === "select");
}

/** The guide's end on screen: its rail drawn past the stroke (draw.js drawLinkage). */
function guideEnd(slider) {
  const [s0, s1] = Array.isArray(slider.stroke_mm) ? slider.stroke_mm : [0, 0];
  const reach = s1 + Math.max(5, 0.15 * Math.abs(s1 - s0));
  return [slider.origin[0] + reach * slider.direction[0], slider.origin[1] + reach * slider.direction[1]];
}

function jointHandles() {
  if (!jointsEditable()) return [];
  const c = app.candidate;
  const out = [];
  for (const [name, track] of Object.entries((c.motion && c.motion.joints) || {})) {
    const at = app.edit && app.edit.dragging === name ? app.edit.linkage.joints[name].xy : track[Math.min(app.frame, track.length - 1)];
    if (Array.isArray(at) && at.every(Number.isFinite)) out.push({ kind: "joint", name, at });
  }
  const slider = (app.edit ? app.edit.linkage : c.linkage).slider;
  if (slider) out.push({ kind: "guide", name: "guide", at: guideEnd(slider) });
  return out;
}

/** Start (or go on with) an edit of the shown candidate: the animation stops at the first
 * key pose, where linkage.json's joints stand. The linkage being edited: its pose angles
 * and achieved poses left out, for the evaluation to find for the joints as moved. */
function beginJointEdit() {
  if (!app.edit) {
    const linkage = structuredClone(app.candidate.linkage);
    delete linkage.pose_angles_deg;
    delete linkage.achieved_poses;
    app.edit = { source: app.candidate, linkage, answer: null, error: null, pending: false, seq: 0, dragging: null };
  }
  app.playing = false;
  app.frame = poseFrames(app.candidate)[0] || 0;
  app.phase = app.frame;
  renderFrameControls();
  renderEdit();
  return app.edit.linkage;
}

function moveJoint(name, xy) {
  const linkage = app.edit.linkage;
  linkage.joints[name].xy = [round(xy[0], 4), round(xy[1], 4)];
  // A slider's joint carries its guide's line: the line passes through it at the first pose.
  if (linkage.slider && linkage.slider.joint === name) linkage.slider.origin = linkage.joints[name].xy.slice();
  app.edit.dragging = name;
  scheduleEvaluate(EDIT_DEBOUNCE_MS);
  sketch.render();
}

function turnGuide(w) {
  const slider = app.edit.linkage.slider;
  const dx = w[0] - slider.origin[0];
  const dy = w[1] - slider.origin[1];
  const n = Math.hypot(dx, dy);
  if (n < 1e-6) return;
  slider.direction = [round(dx / n, 6), round(dy / n, 6)];
  app.edit.dragging = "guide";
  scheduleEvaluate(EDIT_DEBOUNCE_MS);
  sketch.render();
}

let editTimer = null;
let editAbort = null;

function scheduleEvaluate(delay) {
  clearTimeout(editTimer);
  editTimer = setTimeout(evaluateEdit, delay);
  // Pending from here, not from the request: an answer shown before the timer fires is for
  // the joints as they were (Save waits for the one of the joints as they are).
  if (app.edit) app.edit.pending = true;
}

/** Ask the server for the edited linkage's evaluation; a newer request withdraws this
 * one, and only the newest answer is shown. */
async function evaluateEdit() {
  editTimer = null;
  const edit = app.edit;
  if (!edit) return;
  if (editAbort) editAbort.abort();
  const abort = new AbortController();
  editAbort = abort;
  const seq = ++edit.seq;
  edit.pending = true;
  renderEdit();
  try {
    const answer = await post("/api/linkage/evaluate", { design: app.synth.design, linkage: edit.linkage }, abort.signal);
    if (app.edit !== edit || seq !== edit.seq) return;
    edit.answer = answer.evaluation;
    edit.error = null;
    showEdited(edit);
  } catch (exc) {
    if (abort.signal.aborted || app.edit !== edit || seq !== edit.seq) return;
    edit.error = exc.message;
  } finally {
    if (app.edit === edit && seq === edit.seq) {
      edit.pending = false;
      edit.dragging = null;
      renderEdit();
      sketch.render();
    }
  }
}

/** The edited linkage shown as the candidate: its motion, pose errors and dimensions;
 * Verify and Fabricate wait until it is saved. */
function showEdited(edit) {
  const e = edit.answer;
  const c = { ...edit.source, ...e, layerable: null, folder: null, index: null, files: {}, edited: { from: edit.source.folder }, unsaved: true };
  app.candidate = c;
  const steps = c.motion && Array.isArray(c.motion.crank_deg) ? c.motion.crank_deg.length : 1;
  $("scrub").max = String(Math.max(0, steps - 1));
  app.frame = Math.min(poseFrames(c)[0] || 0, steps - 1);
  app.phase = app.frame;
  app.playing = false;
  renderFrameControls();
  renderScrubPoses(c);
  renderPoseErrors(c);
  renderDimensions(c);
  renderOutputs();
  refresh();
}

function renderEdit() {
  const edit = app.edit;
  $("joint-edit").hidden = !edit;
  if (!edit) return;
  $("edit-source").textContent = `from ${edit.source.folder || "the candidate"}`;
  const e = edit.answer;
  const state = $("edit-state");
  state.dataset.pending = String(!!edit.pending);
  if (edit.error) {
    state.className = "edit-state bad";
    state.textContent = `Could not evaluate it: ${edit.error}`;
  } else if (!e) {
    state.className = "edit-state";
    state.textContent = "Re-simulating…";
  } else if (e.failed) {
    state.className = "edit-state bad";
    state.textContent = `✗ ${e.failure}${e.moves ? "" : "; shown standing at the first pose"}.`;
  } else {
    state.className = "edit-state ok";
    state.textContent = "✓ It moves through every key pose and meets every hard constraint. Save it to verify or fabricate it.";
  }
  const list = $("edit-checks");
  list.replaceChildren();
  for (const [name, text] of Object.entries(CONSTRAINT_LABELS)) {
    const s = e && e.checks ? e.checks[name] : "unchecked";
    const mark = s === "ok" ? "✓" : s === "failed" ? "✗" : "–";
    list.append(el("li", { testid: `edit-check-${name}`, "data-state": s, title: s === "unchecked" ? "not reached: an earlier constraint failed" : s, text: `${mark} ${text}` }));
  }
  // An edit of a result for an earlier design is out of date with it.
  $("edit-save").disabled = !e || !e.moves || edit.pending || !!edit.saving || stale();
}

/** Drop an edit not saved (a candidate chosen, a new synthesis, Revert). */
function endEdit() {
  clearTimeout(editTimer);
  editTimer = null;
  if (editAbort) editAbort.abort();
  app.edit = null;
  renderEdit();
}

function revertEdit() {
  const edit = app.edit;
  if (!edit) return;
  const i = app.synth.candidates.indexOf(edit.source);
  endEdit();
  if (i >= 0) selectCandidate(i, false);
}

/** Write the edited linkage as a candidate of its own (edit-N/c0, its stack planned), added
 * to the list, where Verify and Fabricate take it. */
async function saveEdit() {
  const edit = app.edit;
  if (!edit || !edit.answer || !edit.answer.moves) return;
  edit.saving = true;
  renderEdit();
  try {
    const answer = await post("/api/linkage/save", { design: app.synth.design, linkage: edit.linkage, from: edit.source.folder });
    if (app.edit !== edit) return;
    const synth = app.synth;
    synth.candidates.push(answer.candidate);
    app.savedEdits.push({ problem: problemOf(synth.design), candidate: answer.candidate });
    endEdit();
    showSynth(synth, { select: synth.candidates.length - 1, keepView: true });
    notify(`Saved as ${answer.candidate.folder}: Verify and Fabricate take it`);
  } catch (exc) {
    if (app.edit !== edit) return;
    edit.saving = false;
    showError(exc, "server");
    renderEdit();
  }
}

// Verify / fabricate / report outputs ----------------------------------------------------

function outputsOf(c) {
  return c ? app.outputs.get(c.folder) || {} : {};
}

function setOutputs(c, patch) {
  const target = c || app.candidate;
  if (!target) return;
  app.outputs.set(target.folder, { ...outputsOf(target), ...patch });
  if (target === app.candidate) renderOutputs();
}

function figure(caption, url, testid) {
  return el("figure", {}, el("figcaption", { text: caption }), el("a", { href: url, target: "_blank", rel: "noopener" }, el("img", { src: url, alt: caption, testid, loading: "lazy" })));
}

function renderOutputs() {
  const out = outputsOf(app.candidate);
  const v = out.verify;
  $("verify-result").hidden = !v;
  if (v) {
    const verdict = $("verdict");
    verdict.className = `verdict ${v.passed ? "passed" : "failed"}`;
    verdict.textContent = v.passed ? "✓ Passed: the physics moves it through its poses" : "✗ Failed";
    const failures = $("failures");
    failures.replaceChildren(...(v.failures || []).map((f) => el("li", { text: f })));
    const figs = $("verify-figures");
    figs.replaceChildren();
    const files = v.files || {};
    if (files["torque.png"]) figs.append(figure("Crank torque", files["torque.png"], "torque-png"));
    if (files["clearance.png"]) figs.append(figure("Clearance", files["clearance.png"], "clearance-png"));
    if (files["animation.gif"]) figs.append(figure("Simulated motion", files["animation.gif"], "animation-gif"));
    if (files["model.xml"]) figs.append(el("a", { href: files["model.xml"], download: "model.xml", text: "model.xml (MJCF)" }));
  }
  const f = out.fabricate;
  $("fabricate-result").hidden = !f;
  if (f) {
    const parts = $("parts");
    parts.replaceChildren();
    (f.parts || []).forEach((p, i) => {
      parts.append(
        el(
          "li",
          { testid: `part-${i}` },
          p.png ? el("img", { src: p.png, alt: p.name, loading: "lazy" }) : null,
          el("span", { class: "name", title: p.file || p.name, text: `${p.name}${p.count > 1 ? ` ×${p.count}` : ""}` }),
          p.stl ? el("a", { href: p.stl, download: "", testid: `part-stl-${i}`, text: "STL" }) : null,
        ),
      );
    });
    const files = $("fabricate-files");
    files.replaceChildren();
    const fl = f.files || {};
    if (fl["assembly.3mf"]) files.append(el("a", { href: fl["assembly.3mf"], download: "", testid: "assembly-3mf", text: "assembly.3mf" }));
    if (fl["assembly.svg"]) files.append(el("a", { href: fl["assembly.svg"], target: "_blank", rel: "noopener", text: "assembly.svg" }));
    (Array.isArray(fl.plates) ? fl.plates : []).forEach((u, i) => files.append(el("a", { href: u, download: "", text: `plate ${i + 1} (3MF)` })));
  }
  const r = out.report;
  $("report-result").hidden = !r;
  if (r) $("report-link").href = r.url;
}

// Path mode ----------------------------------------------------------------------------

function pathCurve() {
  const name = $("path-name").value.trim() || "sketch";
  const points = pathEditor.points.length >= 3 ? pathEditor.samples().points.map((p) => [round(p[0], 3), round(p[1], 3)]) : [];
  const curve = { format: "linkwright/curve@1", name, units: "mm", closed: true, points };
  if (app.path.task) curve.task = app.path.task;
  return curve;
}

function renderPathPanel() {
  $("path-count").textContent = String(pathEditor.points.length);
  $("path-samples").textContent = String(pathEditor.points.length >= 3 ? pathEditor.samples().points.length : 0);
  renderButtons();
}

function loadCurve(curve) {
  const pts = Array.isArray(curve.points) ? curve.points.filter((p) => Array.isArray(p) && p.length >= 2) : [];
  const task = curve.task && typeof curve.task === "object" ? curve.task : null;
  if (pts.length < 3) {
    const message = task
      ? "a task of target points alone (no curve) runs from the command line: linkwright path CURVE.json -o OUT"
      : "the curve has fewer than 3 points";
    showError({ message }, "path");
    return;
  }
  if (typeof curve.name === "string") $("path-name").value = curve.name;
  // A task (targets, anchor region, bounds) rides along with the curve to the server.
  app.path.task = task;
  const targets = task && Array.isArray(task.targets) ? task.targets.length : 0;
  const tail = task ? `; with a task (${targets} target${targets === 1 ? "" : "s"})` : "";
  status(`curve ${curve.name ?? ""}: ${pts.length} points, fitted with 12 control points${tail}`, "path");
  pathEditor.setPoints(resampleClosed(pts, 12), pts);
  app.path.result = null;
  $("path-result").hidden = true;
  $("path-status").hidden = true;
  clearError("path");
  renderPathPanel();
  fit();
}

async function openSvg(file) {
  try {
    const answer = await post("/api/import/svg", { svg: await readText(file) });
    loadCurve(answer.curve);
  } catch (exc) {
    showError(exc, "path");
  }
}

async function openCurveFile(file) {
  let raw;
  try {
    raw = JSON.parse(await readText(file));
  } catch (exc) {
    showError({ message: `${file.name}: not a JSON file (${exc.message})` }, "path");
    return;
  }
  try {
    const answer = await post("/api/curve/check", { curve: raw });
    loadCurve(answer.curve);
  } catch (exc) {
    showError(exc, "path");
  }
}

async function openBundledCurve(name) {
  try {
    const answer = await get(`/api/curves/${encodeURIComponent(name)}`);
    loadCurve(answer.curve);
  } catch (exc) {
    showError(exc, "path");
  }
}

function runPath() {
  if (pathEditor.points.length < 3) {
    notify("place at least 3 control points first");
    return;
  }
  const t = Number($("path-time").value);
  const seed = Number($("path-seed").value);
  const body = { kind: "path", curve: pathCurve(), time_limit_s: Number.isFinite(t) && t > 0 ? t : 5, method: $("path-method").value, coupler: $("path-coupler").value };
  if (Number.isInteger(seed) && seed >= 0) body.seed = seed;
  startJob(body);
}

function showPathResult(result) {
  app.path.result = result;
  app.path.frame = 0;
  app.path.phase = 0;
  app.path.playing = true;
  $("path-result").hidden = false;
  $("path-run-name").textContent = result.run || "";
  $("path-q").textContent = fmt(result.Q, 3);
  $("path-bound").textContent = result.bound_text || "";
  renderPathTask(result.task);
  const n = result.frames && Array.isArray(result.frames.C) ? result.frames.C.length : 1;
  $("path-scrub").max = String(Math.max(0, n - 1));
  const tbody = $("path-fourbar").querySelector("tbody");
  tbody.replaceChildren();
  const fb = result.fourbar || {};
  const pt = (p) => (Array.isArray(p) ? `(${fmt(p[0], 2)}, ${fmt(p[1], 2)})` : "–");
  const rows = [
    ["A (ground)", pt(fb.A)],
    ["B (ground)", pt(fb.B)],
    ["AC crank", `${fmt(fb.AC, 2)} mm`],
    ["CD coupler", `${fmt(fb.CD, 2)} mm`],
    ["BD rocker", `${fmt(fb.BD, 2)} mm`],
    ["CE", `${fmt(fb.CE, 2)} mm`],
    ["branch", fb.branch ?? "–"],
    ["method", fb.method ?? "–"],
    ["time", `${fmt(fb.time_s, 2)} s`],
  ];
  const dims = result.dimensions;
  if (dims) {
    const loop = (dims.loops || [])[0];
    if (loop) rows.push(["Grashof", loop.text, "path-grashof"]);
    rows.push(["transmission", `${fmt(dims.transmission_deg.min, 1)}° – ${fmt(dims.transmission_deg.max, 1)}° over a turn`, "path-transmission"]);
  }
  for (const [k, v, testid] of rows) tbody.append(el("tr", { testid }, el("td", { text: k }), el("td", { text: String(v) })));
  const files = $("path-files");
  files.replaceChildren();
  for (const [name, url] of Object.entries(result.files || {})) {
    if (typeof url === "string") files.append(el("a", { href: url, target: "_blank", rel: "noopener", text: name }));
  }
  renderPathFrame();
  fit();
}

function renderPathTask(task) {
  // Each constraint of the task, met or missed, with its slack (mm).
  const box = $("path-task");
  box.replaceChildren();
  box.hidden = !task;
  if (!task) return;
  const ratio = Number.isFinite(task.worst_ratio) ? `, worst target at ${fmt(task.worst_ratio, 3)} of its tolerance` : "";
  box.append(el("div", { class: task.met ? "ok" : "bad", text: `${task.met ? "task met" : "task NOT met"}${ratio}` }));
  for (const row of task.constraints || []) {
    const slack = Number.isFinite(row.slack_mm) ? `: slack ${row.slack_mm >= 0 ? "+" : ""}${fmt(row.slack_mm, 3)} mm` : "";
    box.append(el("div", { class: row.met ? "ok" : "bad", text: `${row.met ? "ok" : "MISS"} ${row.what}${slack}` }));
  }
}

function renderPathFrame() {
  const r = app.path.result;
  $("path-play").textContent = app.path.playing ? "Pause" : "Play";
  if (!r) return;
  const scrub = $("path-scrub");
  if (document.activeElement !== scrub || app.path.playing) scrub.value = String(app.path.frame);
  const n = Number(scrub.max) + 1;
  $("path-angle").textContent = `${fmt((app.path.frame * 360) / n, 0)}°`;
}

// Modes and the animation clock ----------------------------------------------------------

function setMode(mode) {
  app.mode = mode;
  document.body.classList.toggle("mode-motion", mode === "motion");
  document.body.classList.toggle("mode-path", mode === "path");
  document.querySelectorAll("[data-mode]").forEach((b) => {
    b.classList.toggle("active", b.dataset.mode === mode);
    b.setAttribute("aria-selected", String(b.dataset.mode === mode));
  });
  $("status").textContent = statusByMode[mode];
  $("canvas").hidden = mode !== "motion";
  $("path-canvas").hidden = mode !== "path";
  if (mode === "path" && !["select", "pan"].includes(app.tool)) setTool("select");
  requestAnimationFrame(() => {
    const view = mode === "path" ? pathEditor.view : sketch.view;
    view.resize();
    if (!view.fitted) fit();
    view.render();
  });
}

let lastTick = performance.now();
function tick(now) {
  const dt = Math.min(0.1, (now - lastTick) / 1000);
  lastTick = now;
  const c = app.candidate;
  if (app.mode === "motion" && app.playing && c && c.motion && Array.isArray(c.motion.crank_deg)) {
    const n = c.motion.crank_deg.length;
    if (n > 1) {
      app.phase += app.direction * dt * STEPS_PER_S;
      if (app.phase >= n - 1) {
        app.phase = n - 1;
        app.direction = -1;
      } else if (app.phase <= 0) {
        app.phase = 0;
        app.direction = 1;
      }
      const f = Math.round(app.phase);
      if (f !== app.frame) {
        app.frame = f;
        renderFrameControls();
        sketch.render();
      }
    }
  }
  const r = app.path.result;
  if (app.mode === "path" && app.path.playing && r && r.frames && Array.isArray(r.frames.C)) {
    const n = r.frames.C.length;
    app.path.phase = (app.path.phase + dt * 24) % n;
    const f = Math.floor(app.path.phase);
    if (f !== app.path.frame) {
      app.path.frame = f;
      renderPathFrame();
      pathEditor.render();
    }
  }
  requestAnimationFrame(tick);
}

// Wiring ---------------------------------------------------------------------------------

function onFile(id, handler) {
  const input = $(id);
  input.addEventListener("change", async () => {
    const file = input.files && input.files[0];
    input.value = "";
    if (file) await handler(file);
  });
}

function wire() {
  document.querySelectorAll("[data-mode]").forEach((b) => b.addEventListener("click", () => setMode(b.dataset.mode)));
  document.querySelectorAll("[data-tool]").forEach((b) => b.addEventListener("click", () => setTool(b.dataset.tool)));
  document.querySelectorAll("[data-kind]").forEach((b) =>
    b.addEventListener("click", () => {
      setKind(b.dataset.kind);
      if (app.tool === "select" || app.tool === "pan") setTool("rect");
    }),
  );
  $("snap").addEventListener("change", (e) => {
    app.snap = Number(e.target.value) || 0;
  });
  $("fit").addEventListener("click", fit);
  $("delete").addEventListener("click", deleteSelection);
  $("undo").addEventListener("click", undo);
  $("redo").addEventListener("click", redo);
  $("save").addEventListener("click", saveDesign);
  onFile("open-design", openDesignFile);
  onFile("open-xml", importXml);
  $("example").addEventListener("change", (e) => {
    const name = e.target.value;
    e.target.value = "";
    if (name) openExample(name);
  });
  $("design-name").addEventListener("change", (e) => {
    const value = e.target.value;
    app.commit((d) => {
      d.name = value;
    });
  });
  $("error-close").addEventListener("click", () => {
    app.error = null;
    refresh();
  });

  // Synthesis.
  buildWeights();
  $("mechanism").addEventListener("change", (e) => {
    app.params.mechanism = e.target.value;
    renderButtons();
    scheduleCheck("design");
  });
  for (const [id, key] of [["preset-accuracy", "accuracy"], ["preset-smooth", "smooth"], ["preset-size", "size"]]) {
    $(id).addEventListener("click", () => {
      app.params.weights = { ...PRESETS[key] };
      renderParams();
    });
  }
  $("preset-defaults").addEventListener("click", () => {
    app.params.weights = defaultWeights();
    renderParams();
  });
  for (const id of ["samples", "iterations", "seed", "candidate-count"]) $(id).addEventListener("change", readIntegers);
  $("min-transmission").addEventListener("change", (e) => setMinTransmission(e.target.value));
  $("candidate-sort").addEventListener("change", (e) => {
    app.candidateSort = e.target.value;
    if (app.synth) listCandidates();
  });
  $("synthesize").addEventListener("click", synthesize);
  $("live").addEventListener("change", (e) => {
    app.live = e.target.checked;
    if (!app.live) clearTimeout(liveTimer);
    refresh();
  });
  $("cancel").addEventListener("click", cancelJob);
  $("path-cancel").addEventListener("click", cancelJob);
  for (const kind of ["verify", "fabricate", "report"]) $(kind).addEventListener("click", () => candidateJob(kind));

  // Animation.
  $("play").addEventListener("click", () => {
    app.playing = !app.playing;
    app.phase = app.frame;
    renderFrameControls();
  });
  $("scrub").addEventListener("input", (e) => showFrame(Number(e.target.value)));
  $("show-traces").addEventListener("change", (e) => {
    app.showTraces = e.target.checked;
    sketch.render();
  });
  $("edit-save").addEventListener("click", saveEdit);
  $("edit-revert").addEventListener("click", revertEdit);
  $("show-result").addEventListener("change", (e) => {
    app.showResult = e.target.checked;
    refresh();
  });

  // Path mode.
  onFile("path-open-svg", openSvg);
  onFile("path-open-curve", openCurveFile);
  $("path-example").addEventListener("change", (e) => {
    const name = e.target.value;
    e.target.value = "";
    if (name) openBundledCurve(name);
  });
  $("path-run").addEventListener("click", runPath);
  $("path-delete").addEventListener("click", () => pathEditor.remove(pathEditor.selected));
  $("path-clear").addEventListener("click", () => {
    pathEditor.setPoints([]);
    app.path.result = null;
    app.path.task = null;
    // Nothing of the last run or curve stays: its name, its outcome, its best Q.
    $("path-name").value = "sketch";
    $("path-result").hidden = true;
    $("path-status").hidden = true;
    if (!(app.job && app.job.state === "running" && app.job.kind === "path")) $("path-progress").hidden = true;
    $("path-progress-q").textContent = "–";
    status("", "path");
    app.pathChanged(true);
  });
  $("path-play").addEventListener("click", () => {
    app.path.playing = !app.path.playing;
    app.path.phase = app.path.frame;
    renderPathFrame();
  });
  $("path-scrub").addEventListener("input", (e) => {
    app.path.playing = false;
    app.path.frame = Number(e.target.value);
    app.path.phase = app.path.frame;
    renderPathFrame();
    pathEditor.render();
  });

  $("help-open").addEventListener("click", () => showHelp(!helpShown()));
  $("help-close").addEventListener("click", () => showHelp(false));
  $("help").addEventListener("click", (e) => {
    if (e.target === $("help")) showHelp(false); // a click beside the box
  });
  window.addEventListener("keydown", onKey);
}

const ARROWS = { ArrowLeft: [-1, 0], ArrowRight: [1, 0], ArrowUp: [0, 1], ArrowDown: [0, -1] };

function helpShown() {
  return !$("help").hidden;
}

function showHelp(shown) {
  $("help").hidden = !shown;
  if (shown) $("help-close").focus();
  else $("canvas").focus({ preventScroll: true });
}

/**
 * Move the selection by (dx, dy) mm: the selected key pose of a moving body, a polygon, or
 * path mode's selected point; one undoable edit each. A key pose or a linkage region
 * nudged is re-synthesized by Live as a drag is. Whether anything moved.
 */
function nudge(dx, dy) {
  if (app.mode === "path") {
    const i = pathEditor.selected;
    if (i === null || !pathEditor.points[i]) return false;
    const p = pathEditor.points[i];
    pathEditor.points[i] = [round(p[0] + dx, 6), round(p[1] + dy, 6)];
    app.pathChanged(true);
    return true;
  }
  const item = app.selection.item;
  const kind = item && exists(app.design, item) ? itemKind(item) : null;
  if (!kind) return false;
  if (kind.type === "moving") {
    const pose = app.design.moving_bodies[kind.body].poses[app.selection.pose];
    if (!poseOk(pose)) return false;
    app.commit(() => {
      pose.x = round(num(pose.x) + dx, 6);
      pose.y = round(num(pose.y) + dy, 6);
    });
  } else {
    app.commit((d) => setPolygon(d, item, getPolygon(d, item).map((q) => [round(num(q[0]) + dx, 6), round(num(q[1]) + dy, 6)])));
  }
  if (kind.type === "moving" || kind.type === "region") {
    app.liveTimes = { released: performance.now(), shown: null, run: null };
    scheduleLive(LIVE_DEBOUNCE_MS);
  }
  return true;
}

function onKey(e) {
  if (helpShown()) {
    if (e.key === "Escape" || e.key === "?") {
      e.preventDefault();
      showHelp(false);
    }
    return;
  }
  if (isTyping(e.target)) {
    if (e.key === "Escape") e.target.blur();
    return;
  }
  const mod = e.ctrlKey || e.metaKey;
  const key = e.key.toLowerCase();
  if (mod && key === "z") {
    e.preventDefault();
    if (app.mode === "motion") (e.shiftKey ? redo : undo)();
    return;
  }
  if (mod && key === "y") {
    e.preventDefault();
    if (app.mode === "motion") redo();
    return;
  }
  if (mod || e.altKey) return;
  if (e.key === "?") {
    e.preventDefault();
    showHelp(true);
    return;
  }
  if (ARROWS[e.key] && !(e.target && e.target.type === "range")) {
    const step = (app.snap > 0 ? app.snap : 1) * (e.shiftKey ? 10 : 1);
    const [sx, sy] = ARROWS[e.key];
    if (nudge(sx * step, sy * step)) e.preventDefault();
    return;
  }
  if (e.key === "Delete" || e.key === "Backspace") {
    e.preventDefault();
    if (app.mode === "path") pathEditor.remove(pathEditor.selected);
    else deleteSelection();
    return;
  }
  if (e.key === "Escape") {
    if (app.mode === "motion" && !sketch.cancelDraft()) {
      if (app.tool === "lock-line") setTool("select");
      else app.select(null, 0);
    }
    if (app.mode === "path") {
      pathEditor.selected = null;
      app.pathChanged(false);
    }
    return;
  }
  if (e.key === "Enter" && app.mode === "motion") {
    sketch.finishPolygon();
    return;
  }
  const tools = { v: "select", h: "pan", r: "rect", p: "polygon" };
  if (tools[key] && (app.mode === "motion" || ["select", "pan"].includes(tools[key]))) setTool(tools[key]);
  else if (key === "f") fit();
}

// The session ------------------------------------------------------------------------------

async function init() {
  wire();
  renderParams();
  refresh();
  requestAnimationFrame(tick);
  requestAnimationFrame(() => defaultView(sketch.view));
  let session;
  try {
    session = await get("/api/session");
  } catch (exc) {
    showError(exc, "server");
    return;
  }
  app.session = session;
  if (!session.worker_ready) watchWorker();
  // The version always shows; the workspace gives way in a narrow window (its tooltip keeps it).
  $("session-info").replaceChildren(el("span", { class: "version", text: `v${session.version ?? "?"}` }), el("span", { class: "where", text: `· workspace ${session.workspace ?? "?"}` }));
  $("session-info").title = `linkwright ${session.version ?? "?"}, workspace ${session.workspace ?? "?"}`;
  const examples = $("example");
  const notes = session.example_notes || {};
  for (const name of session.examples || []) {
    const note = notes[name];
    examples.append(el("option", { value: name, title: note, text: note ? `${name} (no layerable linkage known)` : name }));
  }
  const curves = $("path-example");
  for (const name of session.curves || []) curves.append(el("option", { value: name, text: name }));
  app.params.weights = defaultWeights();
  const first = session.first_answer || {};
  if (Number.isInteger(first.samples)) app.params.samples = first.samples;
  if (Number.isInteger(first.iterations)) app.params.iterations = first.iterations;
  renderParams();

  const opened = session.opened;
  if (opened && opened.design) {
    loadDesign(opened.design);
    app.undo = [];
    status(`opened ${opened.source ?? ""}`);
    if (opened.kind === "folder") {
      // The folder's candidate was made from the design it holds, as loaded just now.
      if (opened.synth) showSynth({ ...opened.synth, fingerprint: fingerprint() });
      const target = app.synth && app.synth.candidates && app.synth.candidates[0];
      if (target) {
        const patch = {};
        if (opened.verify) patch.verify = opened.verify;
        if (opened.fabricate) patch.fabricate = opened.fabricate;
        setOutputs(target, patch);
      }
    }
    await runCheck("open");
  }
  refresh();
}

window.studio = Object.freeze({
  get design() {
    return app.design;
  },
  get candidate() {
    return app.candidate;
  },
  get candidateIndex() {
    return app.candidateIndex;
  },
  get candidateSort() {
    return app.candidateSort;
  },
  get listed() {
    return listed();
  },
  get frame() {
    return app.frame;
  },
  get playing() {
    return app.playing;
  },
  get showTraces() {
    return app.showTraces;
  },
  get synth() {
    return app.synth;
  },
  get stale() {
    return stale();
  },
  get outputs() {
    return outputsOf(app.candidate);
  },
  get job() {
    return app.job ? { id: app.job.id, kind: app.job.kind, live: !!app.job.live, state: app.job.state, progress: app.job.progress } : null;
  },
  get live() {
    return { on: liveOn(), budget: liveBudget(), ...app.liveTimes };
  },
  get mode() {
    return app.mode;
  },
  get tool() {
    return app.tool;
  },
  get selection() {
    return { ...app.selection };
  },
  get error() {
    return app.error;
  },
  get check() {
    return { ...app.check };
  },
  get session() {
    return app.session;
  },
  get params() {
    return structuredClone(app.params);
  },
  get path() {
    return { points: pathEditor.points.map((p) => p.slice()), curve: pathCurve(), result: app.path.result, frame: app.path.frame, playing: app.path.playing, task: app.path.task };
  },
  get scale() {
    return sketch.view.scale;
  },
  get pathScale() {
    return pathEditor.view.scale;
  },
  get edit() {
    return app.edit;
  },
  jointHandle(name) {
    const h = jointHandles().find((x) => x.name === name);
    return h ? sketch.view.toClient(h.at) : null;
  },
  toClient(x, y) {
    return sketch.view.toClient([x, y]);
  },
  pathToClient(x, y) {
    return pathEditor.view.toClient([x, y]);
  },
  poseHandles(k, i) {
    return sketch.poseClient(k, i);
  },
});

init();
