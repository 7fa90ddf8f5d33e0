// The operator page: the view, the HUD, the pilot's input, the study's controls. The view is composed
// here (pagepath.js: WebGL2 from the vehicle's H.264) where the browser can, else it is the ground's
// JPEG composite (the server path).

import { PagePath, cannotCompose, shapeInput } from "./pagepath.js";

/**
 * The element ``id`` of the page, which must be a ``type``.
 * @template {HTMLElement} T
 * @param {string} id
 * @param {new (...args: any[]) => T} type
 * @returns {T}
 */
function byId(id, type) {
  const element = document.getElementById(id);
  if (!(element instanceof type)) throw new Error(`the page has no ${type.name} #${id}`);
  return element;
}
// The page's state, exposed for tests.
/** @type {Record<string, any>} */
const stats = { vehicle: null, vehicles: [], calibration: null, framesPainted: 0, lastContentAgeMs: null, predicting: true, controlHeld: false,
                         yawDeg: null, stale: false, fps: 0, lastView: null, role: null, lastError: null,
                         socketUrl: null, socketClosed: null,
                         // Who composes what is on screen: "page" or "server", and why the page does not.
                         path: null, pathReason: null, video: null,
                         // What the socket brought, text and binary (bytes), for the benchmarks.
                         bytesReceived: 0,
                         // Per painted frame (the last 600): the content's age on screen, and the time from
                         // the composite's publication to the operator's send and from there to the paint
                         // (this machine's clock against the ground's: meaningful when they agree), and
                         // when it was painted (paintNs: Date.now(), ms resolution).
                         paints: [] };
/** @type {any} */ (window).televiewStats = stats;
const canvas = byId("view", HTMLCanvasElement);
const glCanvas = byId("gl", HTMLCanvasElement);
const ctx = /** @type {CanvasRenderingContext2D} */ (canvas.getContext("2d"));
const hud = byId("hud", HTMLElement);
const control = byId("control", HTMLElement);
const pick = byId("pick", HTMLElement);
const picker = byId("vehicle", HTMLSelectElement);
const calibration = byId("calibration", HTMLElement);
let meta = null, controller = null, zoom = null, lastSeq = -1, fullStickDegS = 60, stickSinceNs = 0;
/** @type {PagePath | null} */
let pagePath = null;
let stickWas = "0,0";
const paintTimes = [];
const keys = new Set();

// The socket's scheme follows the page's: wss:// behind HTTPS (a reverse proxy, or the page's own TLS).
const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
ws.binaryType = "arraybuffer";
stats.socketUrl = ws.url;
/** @type {any} */ (window).televiewSocket = ws;  // what a test sends as the page would (a viewer's put)
ws.onclose = (event) => {  // refused (a limit, a restart of the server): said, not a frozen picture
  stats.socketClosed = event.code;
  hud.textContent = `disconnected from the operator (${event.code}${event.reason ? ": " + event.reason : ""}); reload the page`;
};
ws.onmessage = async (event) => {
  stats.bytesReceived += typeof event.data === "string" ? event.data.length : event.data.byteLength;
  if (typeof event.data === "string") {
    const msg = JSON.parse(event.data);
    if (msg.type === "hello") {
      controller = msg.controller; stats.vehicle = msg.vehicle; stats.vehicles = msg.vehicles;
      stats.role = msg.role;  // "viewer": this page watches only (its token does not steer)
      picker.replaceChildren(...msg.vehicles.map((v) => new Option(v, v, v === msg.vehicle, v === msg.vehicle)));
      pick.hidden = msg.vehicles.length < 2;  // one vehicle: nothing to pick
      fullStickDegS = msg.fullStickDegS ?? fullStickDegS;
      choosePath(msg.compose);
    }
    else if (msg.type === "vehicle") {  // the server switched this page to another vehicle
      stats.vehicle = msg.vehicle; controller = msg.controller; stats.controlHeld = false; lastSeq = -1;
      if (pagePath) pagePath.restart();
      picker.value = msg.vehicle;
      stats.calibration = null; calibration.hidden = true;  // the vehicle left's capture is not this one's
    }
    else if (msg.type === "frame") { meta = msg; controller = msg.controller; if (msg.study) studyState(msg.study); }
    else if (msg.type === "control") { controller = msg.controller; stats.controlHeld = Boolean(msg.held); }
    else if (msg.type === "calibration" && msg.vehicle === stats.vehicle) { showCalibration(msg); }
    else if (msg.type === "study") { showStudy(msg); }
    else if (msg.type === "study-state") { studyState(msg); }
    else if (msg.type === "study-saved") { studySaved(msg); }
    else if (msg.type === "pose" || msg.type === "picture" || msg.type === "cameras") {
      // The pose says no vehicle: the server sends each page its own vehicle's only.
      if (pagePath && (msg.type === "pose" || msg.vehicle === stats.vehicle)) pagePath.text(msg);
    }
    else if (msg.type === "error") { stats.lastError = msg.error; console.warn(`teleview operator: ${msg.error}`); }
    return;
  }
  const data = /** @type {ArrayBuffer} */ (event.data);
  if (new Uint8Array(data, 0, 1)[0] !== 0xff) {  // not a JPEG: an access unit, for the page path
    if (pagePath) pagePath.message(data);
    return;
  }
  const frameMeta = meta;
  meta = null;
  if (pagePath) {  // a composite still on its way from before the page composed: not shown
    if (frameMeta) ws.send(JSON.stringify({ type: "painted", seq: frameMeta.seq }));
    return;
  }
  const bitmap = await createImageBitmap(new Blob([data]));  // painted as soon as it is decoded: no buffering
  // Decoded after a newer one (two may be in flight): skip it. A far older number is a restarted ground.
  if (frameMeta && frameMeta.seq < lastSeq && lastSeq - frameMeta.seq < 100) {
    bitmap.close();
    ws.send(JSON.stringify({ type: "painted", seq: frameMeta.seq }));
    return;
  }
  if (frameMeta && frameMeta.vehicle !== stats.vehicle) {  // still in flight from the vehicle left
    bitmap.close();
    ws.send(JSON.stringify({ type: "painted", seq: frameMeta.seq }));
    return;
  }
  if (frameMeta) lastSeq = frameMeta.seq;
  if (canvas.width !== bitmap.width) { canvas.width = bitmap.width; canvas.height = bitmap.height; }
  ctx.drawImage(bitmap, 0, 0);
  bitmap.close();
  drawCoverage();
  // The centre red dot (the seed's cursor).
  ctx.fillStyle = "#f00";
  ctx.beginPath(); ctx.arc(canvas.width / 2, canvas.height / 2, Math.max(4, canvas.width / 200), 0, 2 * Math.PI); ctx.fill();
  const now = performance.now();
  paintTimes.push(now);
  while (paintTimes.length && now - paintTimes[0] > 1000) paintTimes.shift();
  stats.framesPainted += 1;
  stats.fps = paintTimes.length;
  if (frameMeta) {
    ws.send(JSON.stringify({ type: "painted", seq: frameMeta.seq }));  // ready for the next frame
    const paintNs = Date.now() * 1e6;
    stats.paints.push({ seq: frameMeta.seq, view: frameMeta.view, paintNs,
                        ageMs: frameMeta.contentAgeMs + (paintNs - frameMeta.displayNs) / 1e6,
                        relayMs: (frameMeta.sentNs - frameMeta.publishNs) / 1e6,
                        pageMs: (paintNs - frameMeta.sentNs) / 1e6 });
    if (stats.paints.length > 600) stats.paints.shift();
    stats.lastContentAgeMs = frameMeta.contentAgeMs;
    stats.lastView = frameMeta.view;  // what is on screen; stats.predicting is what the operator asked for
    stats.lastVehicle = frameMeta.vehicle;
    stats.controlHeld = frameMeta.controlHeld;
    stats.yawDeg = frameMeta.yawDeg;
    stats.stale = frameMeta.stale;
    const rtt = ((Date.now() * 1e6 - frameMeta.sentNs) / 1e6).toFixed(0);
    if (frameMeta.contentAgeMs === undefined)  // a study session: nothing on screen tells the delay or the view
      hud.textContent = `${frameMeta.vehicle}   study session   ${stats.fps} fps`;
    else hud.innerHTML = `${frameMeta.vehicle}   ${frameMeta.predicting ? "PREDICTION ON" : "prediction off (delayed)"}\n` +
      `content age ${frameMeta.contentAgeMs.toFixed(0)} ms   link ${rtt} ms   ${stats.fps} fps` +
      (stats.pathReason ? `   composed on the ground (${stats.pathReason})\n` : "\n") +
      `yaw ${frameMeta.yawDeg.toFixed(1)}°  pitch ${frameMeta.pitchDeg.toFixed(1)}°  omni ${(frameMeta.omniFraction * 100).toFixed(0)}%\n` +
      motionLine(frameMeta) + streamQuality(frameMeta.quality) +
      (frameMeta.stale ? `\n<span class="stale">STALE</span>` : "");
  }
  showControl();
};

// Who composes: the page where it can (operator.page_compose "auto" or "on", and WebGL2 and WebCodecs
// here), unless "auto" and the URL asks ?compose=server; else the ground (the server path).
/** @param {string | undefined} compose */
function choosePath(compose) {
  const asked = new URLSearchParams(location.search).get("compose");
  let reason = compose === "off" ? "the operator composes on the ground (page_compose: off)" :
    compose !== "on" && asked === "server" ? "the URL asks for the ground's view (?compose=server)" : cannotCompose();
  if (!reason) {
    try {
      pagePath = new PagePath(glCanvas, { send: (msg) => ws.send(JSON.stringify(msg)), fallback: toServerPath,
        stick: ownStick, painted: pagePainted });
      pagePath.predicting = stats.predicting;
      /** @type {any} */ (window).televiewPagePath = pagePath;
    } catch (error) {
      reason = `the page cannot compose: ${error instanceof Error ? error.message : error}`;
    }
  }
  if (reason) { toServerPath(reason); return; }
  stats.path = "page"; stats.pathReason = null;
  glCanvas.hidden = false; canvas.hidden = true;
  ws.send(JSON.stringify({ type: "path", path: "page" }));
}
/** The server path from now on, and why. @param {string} reason */
function toServerPath(reason) {
  if (stats.path === "page") console.warn(`teleview: the ground composes from now on: ${reason}`);
  pagePath = null;
  stats.path = "server"; stats.pathReason = reason;
  glCanvas.hidden = true; canvas.hidden = false;
  if (ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ type: "path", path: "server" }));
}
// The pilot's own stick, as the rate command it becomes (deg/s) and when it last changed: the page turns
// the view with it at the next refresh, before the ground has heard of it. A viewer's page steers nothing.
function ownStick() {
  if (stats.role !== "pilot") return null;
  const { yaw, pitch } = stickNow();
  return { yaw: shapeInput(yaw) * fullStickDegS, pitch: shapeInput(pitch) * fullStickDegS, sinceNs: stickSinceNs };
}
/** What the page path drew. @param {any} drawn */
function pagePainted(drawn) {
  stats.framesPainted += 1;
  stats.fps = drawn.fps;
  stats.paints.push(drawn);
  if (stats.paints.length > 600) stats.paints.shift();
  stats.lastContentAgeMs = drawn.ageMs;
  stats.lastView = drawn.view;
  stats.lastVehicle = stats.vehicle;
  stats.yawDeg = drawn.yawDeg;
  stats.stale = drawn.stale;
  if (stats.framesPainted % 15 === 0 && pagePath) {  // the HUD a few times a second
    stats.video = pagePath.stats();
    hud.innerHTML = `${stats.vehicle}   ${drawn.view === "composite" ? "PREDICTION ON" : "prediction off (delayed)"}` +
      `   composed here (WebGL2)\ncontent age ${drawn.ageMs.toFixed(0)} ms   ${drawn.fps} fps   ` +
      `${(pagePath.refreshMs).toFixed(1)} ms refresh\nyaw ${drawn.yawDeg.toFixed(1)}°  pitch ${drawn.pitchDeg.toFixed(1)}°  ` +
      `omni ${(drawn.omniFraction * 100).toFixed(0)}%   following ${drawn.follows}\n` + motionLine(drawn) +
      streamQuality(pagePath.quality()) +
      (drawn.stale ? `\n<span class="stale">STALE</span>` : "");
    showControl();
  }
}
/**
 * The vehicle's speed and the plane the view is moved through (and where its distance came from), or
 * why the view is only turned. @param {{speedMS?: number|null, planeM?: number|null, translation?: string}} meta
 */
function motionLine(meta) {
  if (!meta.translation) return "";
  const speed = meta.speedMS === null || meta.speedMS === undefined ? "" : `vehicle ${meta.speedMS.toFixed(2)} m/s   `;
  if (meta.planeM !== null && meta.planeM !== undefined) return `${speed}plane ${meta.planeM.toFixed(1)} m (${meta.translation})\n`;
  return `${speed}<span class="rotation-only">rotation only: ${meta.translation}</span>\n`;
}
function showControl() {
  control.textContent = stats.controlHeld ? "you have control" : stats.role === "viewer" ?
    (controller ? `watching only; ${controller} has control` : "watching only") :
    (controller ? `${controller} has control` : "press an arrow key to take control");
}

// Each stream's coded quality as its encoder reported it (QP, its PSNR of the picture, bits per pixel):
// a starved stream shows here before it shows as blur.
function streamQuality(quality) {
  return Object.entries(quality || {}).map(([camera, q]) =>
    `${camera} ${q.qp === undefined ? "" : `QP ${q.qp.toFixed(0)} `}` +
    `${q.psnr_db === undefined ? "" : `${q.psnr_db.toFixed(1)} dB `}${q.bpp.toFixed(3)} bpp`).join("   ");
}

// A live calibration capture (teleview calibrate capture): what it has and lacks, beside the picture, and
// over it the image cells no saved view has reached yet (the composite is the PTZ's view).
function showCalibration(msg) {
  stats.calibration = msg;
  const grid = msg.reached.map((row, r) => row.map((done, c) => (msg.usable[r][c] ? (done ? "#" : ".") : " ")).join("")).join("\n");
  const head = `calibration ${msg.camera} ${msg.step}: ${msg.saved}/${msg.wanted} views`;
  calibration.classList.toggle("done", msg.done);
  calibration.textContent = (msg.done ? `${head}: done` : head) + "\n" + grid +
    (msg.done ? "" : `\nmissing: ${msg.missing.join(", ") || "more views"}`) + (msg.note ? `\n${msg.note}` : "");
  calibration.hidden = false;
}
function drawCoverage() {
  const msg = stats.calibration;
  if (!msg || msg.done || msg.camera !== "ptz") return;
  const w = canvas.width / msg.cols, h = canvas.height / msg.rows;
  ctx.fillStyle = "rgba(255, 60, 60, 0.18)";
  msg.reached.forEach((row, r) => row.forEach((done, c) => { if (!done) ctx.fillRect(c * w, r * h, w, h); }));
}

// Study mode (teleview operator --study): pick the task and the delay the ground is set to, start, and
// after the run answer the Cooper-Harper questions (Fig. 5 of the paper); the server logs and scores.
const studyBox = byId("study", HTMLElement), studyStatus = byId("study-status", HTMLElement);
const studyRuns = byId("study-runs", HTMLElement), studyTree = byId("study-tree", HTMLElement);
const question = byId("study-question", HTMLElement), answersBox = byId("study-answers", HTMLElement);
// In a session (teleview study run) the server gives the cases in order, each with its delay and view
// set and never shown: the page shows what comes next, and after an example its baseline rating.
const studyNext = byId("study-next", HTMLElement);
function showNext(label) {
  studyNext.textContent = label === null ? "session complete: thank you" : `next: ${label}`;
  byId("study-start", HTMLButtonElement).disabled = label === null;
  stats.studyNext = label;
}
function showStudy(msg) {
  byId("study-who", HTMLElement).textContent = msg.participant;
  studyRuns.textContent = msg.runs;
  stats.studySession = Boolean(msg.session);
  byId("study-pick", HTMLElement).hidden = stats.studySession;
  studyNext.hidden = !stats.studySession;
  if (stats.studySession) showNext(msg.next);
  else byId("study-delay", HTMLSelectElement).replaceChildren(...msg.delays.map((d) => new Option(`${d} s`, d)));
  studyBox.hidden = false;
  stats.study = { phase: "idle" };
}
function studySaved(msg) {
  stats.studySaved = msg.runs; studyRuns.textContent = msg.runs; studyTree.hidden = true;
  studyStatus.textContent = `saved: rating ${msg.rating}` +
    (msg.baseline ? `; the baseline rating for this case is ${msg.baseline}` : "") +
    (msg.calibration ? `; ${msg.calibration}` : "");
  stats.studyBaseline = msg.baseline || null;
  stats.studyCalibration = msg.calibration || null;
  if (stats.studySession) showNext(msg.next);
}
function studyState(state) {
  const was = stats.study ? stats.study.phase : null;
  stats.study = state;
  if (state.phase === "countdown") studyStatus.textContent = `get ready: ${state.countdown_s.toFixed(1)} s`;
  else if (state.phase === "running") studyStatus.textContent = `running ${state.time_s.toFixed(1)} s` +
    (state.error_px2 === null ? "" : `, error ${state.error_px2.toFixed(0)} px²`);
  else if (state.phase === "rating") {
    studyStatus.textContent = `done in ${state.time_s.toFixed(1)} s` + (state.error_px2 === null ? "" :
      `, error ${state.error_px2.toFixed(0)} px²`) + `; desired ${state.desired_met ? "met" : "not met"}, ` +
      `adequate ${state.adequate_met ? "met" : "not met"}`;
    if (was !== "rating") askCooperHarper();
  }
}
/** @type {[string, number[] | null, number[]][]} */
const TREE = [["Is it controllable?", null, [10]],
              ["Is adequate performance attainable with a tolerable pilot workload?", null, [7, 8, 9]],
              ["Is it satisfactory without improvement?", [1, 2, 3], [4, 5, 6]]];
function askCooperHarper(level = 0, answers = []) {
  studyTree.hidden = false;
  const [text, yes, no] = TREE[level];
  question.textContent = text;
  const button = (label, id, act) => { const b = document.createElement("button"); b.textContent = label; b.id = id; b.onclick = act; return b; };
  const choose = (ratings, said) => {
    question.textContent = "Your rating (1 best, 10 worst):";
    answersBox.replaceChildren(...ratings.map((r) => button(String(r), `ch-${r}`, () =>
      ws.send(JSON.stringify({ type: "study-rate", rating: r, answers: said })))));
  };
  answersBox.replaceChildren(
    button("yes", "ch-yes", () => { const said = [...answers, `${text} yes`];
      if (yes) choose(yes, said); else askCooperHarper(level + 1, said); }),
    button("no", "ch-no", () => choose(no, [...answers, `${text} no`])));
}
byId("study-start", HTMLButtonElement).onclick = () => {
  const [task, start] = byId("study-task", HTMLSelectElement).value.split(":");
  ws.send(JSON.stringify({ type: "study-start", task, start: start || "", delay_s: Number(byId("study-delay", HTMLSelectElement).value) }));
  studyTree.hidden = true;
};
byId("study-stop", HTMLButtonElement).onclick = () => ws.send(JSON.stringify({ type: "study-stop" }));

function axis(neg, pos) { return (keys.has(pos) ? 1 : 0) - (keys.has(neg) ? 1 : 0); }
function readInput() {
  let yaw = axis("ArrowLeft", "ArrowRight") || axis("a", "d");
  let pitch = axis("ArrowDown", "ArrowUp") || axis("s", "w");
  for (const pad of navigator.getGamepads ? navigator.getGamepads() : []) {
    if (!pad) continue;
    if (Math.abs(pad.axes[0] || 0) > Math.abs(yaw)) yaw = pad.axes[0];
    if (Math.abs(pad.axes[1] || 0) > Math.abs(pitch)) pitch = -pad.axes[1];
  }
  return { yaw, pitch };
}
// The stick now, and when it last moved (this clock, ns: the page's feed-forward starts there).
function stickNow() {
  const input = readInput(), now = `${input.yaw},${input.pitch}`;
  if (now !== stickWas) { stickWas = now; stickSinceNs = (performance.timeOrigin + performance.now()) * 1e6; }
  return input;
}
let wasMoving = false;
function sendInput() {
  if (ws.readyState !== WebSocket.OPEN || stats.role === "viewer") return;  // the server refuses it anyway
  const { yaw, pitch } = stickNow();
  const moving = yaw !== 0 || pitch !== 0 || zoom !== null;
  if (moving || wasMoving) ws.send(JSON.stringify({ type: "input", yaw, pitch, zoom }));
  zoom = null;
  wasMoving = moving;
}
picker.addEventListener("change", () => {
  ws.send(JSON.stringify({ type: "vehicle", vehicle: picker.value }));
  picker.blur();  // the arrow keys steer again, instead of moving through the list
});
setInterval(sendInput, 50);  // 20 Hz while a stick or key is held (the onboard watchdog needs it), once more on release
document.addEventListener("keydown", (e) => {
  if ((e.key === "p" || e.key === "P") && !stats.studySession) {
    stats.predicting = !stats.predicting;
    if (pagePath) pagePath.predicting = stats.predicting;
    ws.send(JSON.stringify({ type: "mode", predicting: stats.predicting }));
    return;
  }
  if (e.key === "+" || e.key === "=") { zoom = 1; }
  if (e.key === "-") { zoom = -1; }
  const key = e.key.length === 1 ? e.key.toLowerCase() : e.key;
  const fresh = !keys.has(key);
  keys.add(key);
  e.preventDefault();
  if (fresh) { stats.lastKeyAtMs = Date.now(); sendInput(); }  // at once, not at the next input tick
});
document.addEventListener("keyup", (e) => { keys.delete(e.key.length === 1 ? e.key.toLowerCase() : e.key); sendInput(); });
