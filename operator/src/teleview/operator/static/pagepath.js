// The page path: the page composes the view itself at each refresh (requestAnimationFrame), from the
// vehicle's video decoded here (video.js) and the ground's page/* messages, with the attitude read at
// the moment it draws (predict.js). The server path (the ground's JPEG composites) is the fallback.

import { CompositorUnavailable, PageCompositor } from "./compose.js";
import { opticalRotation, quatToMatrix, scaleIntrinsics } from "./geometry.js";
import { displayRotation, shapeInput } from "./predict.js";
import { CameraStream, readUnit } from "./video.js";

/** @typedef {import("./predict.js").Pose} Pose */
/** @typedef {import("./predict.js").Command} Command */
/** @typedef {{camera: string, frame_seq: number, capture_ns: number, rotation: number[], width: number,
 *             height: number, k: number[] | null, focal_mm: number | null, centre: number[],
 *             gain?: number[], position?: number[] | null}} Picture */

const CAMERAS = ["ptz", "omni"];
const STALE_AFTER_S = 2.0;

/** Why this page cannot compose (null: it can). */
export function cannotCompose() {
  if (typeof VideoDecoder === "undefined") return "this browser has no WebCodecs";
  const probe = document.createElement("canvas").getContext("webgl2");
  if (!probe) return "this browser has no WebGL2";
  probe.getExtension("WEBGL_lose_context")?.loseContext();
  return null;
}

/** ``a`` from ``b``. @param {number[]} a @param {number[]} b */
function from(a, b) { return vec3(a.map((x, i) => x - b[i])); }

/** @param {number[]} x */
function vec3(x) { return /** @type {[number, number, number]} */ ([x[0], x[1], x[2]]); }

export class PagePath {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {{send: (msg: object) => void, fallback: (reason: string) => void,
   *          stick: () => Command | null, painted: (record: object) => void}} to
   */
  constructor(canvas, to) {
    this.canvas = canvas;
    this.to = to;
    this.compositor = new PageCompositor(canvas);  // CompositorUnavailable: the caller falls back
    canvas.addEventListener("webglcontextlost", () => this.stop("the WebGL context was lost"));
    /** @type {Pose | null} */
    this.pose = null;
    /** @type {any} */
    this.cameras = null;
    /** @type {Record<string, Map<number, Picture>>} */
    this.infos = { ptz: new Map(), omni: new Map() };
    /** @type {Record<string, Picture | null>} */
    this.shown = { ptz: null, omni: null };
    /** @type {Record<string, CameraStream>} */
    this.streams = {};
    for (const camera of CAMERAS)
      this.streams[camera] = new CameraStream(camera, {
        picture: (frame, seq) => this.picture(camera, frame, seq),
        askKeyframe: () => to.send({ type: "keyframe", camera }),
        unsupported: (reason) => this.stop(reason),
      });
    this.predicting = true;
    this.running = true;
    this.malformed = 0;
    this.bytes = 0;
    this.lastDrawMs = 0;
    this.refreshMs = 1000 / 60;
    /** @type {number[]} */
    this.drawTimes = [];
    this.frames = 0;
    this.ticks = 0;
    this.uploadMs = { ptz: 0, omni: 0 };
    /** @type {Record<string, {frame: VideoFrame, info: Picture} | null>} */
    this.decoded = { ptz: null, omni: null };
    /** Decoded pictures replaced by a newer one before a refresh drew them. */
    this.skipped = { ptz: 0, omni: 0 };
    /** The numbers of the newest pictures decoded, for the tests. @type {Record<string, number[]>} */
    this.decodedSeqs = { ptz: [], omni: [] };
    /** @type {Record<string, boolean>} */
    this.copying = { ptz: false, omni: false };
    /** @type {Record<string, Uint8Array>} */
    this.planes = { ptz: new Uint8Array(0), omni: new Uint8Array(0) };
    this.copyErrors = 0;
    /** While true, the pictures on screen stay (newer ones wait): a test compares a picture it holds. */
    this.holding = false;
    /** While true, nothing is drawn (the ceiling is being measured beside it). */
    this.paused = false;
    requestAnimationFrame((t) => this.frame(t));
  }

  /** A binary message: one access unit. @param {ArrayBuffer} message */
  message(message) {
    this.bytes += message.byteLength;
    const unit = readUnit(message);
    if (!unit || !(unit.header.camera in this.streams)) { this.malformed += 1; return; }
    this.streams[unit.header.camera].unit(unit.header, unit.data);
  }

  /** A page/* message from the ground (as JSON). @param {any} msg */
  text(msg) {
    if (msg.type === "pose") this.pose = msg;
    else if (msg.type === "cameras") this.cameras = msg;
    else if (msg.type === "picture" && msg.camera in this.streams) {
      const infos = this.infos[msg.camera];
      infos.set(msg.frame_seq, msg);
      if (infos.size > 256) infos.delete(infos.keys().next().value ?? -1);
      const shown = this.shown[msg.camera];
      if (shown && shown.frame_seq === msg.frame_seq) this.shown[msg.camera] = msg;  // a repeat: new time
      this.streams[msg.camera].due(msg.frame_seq);
    }
  }

  /** A decoded picture: kept (the one it replaces closed unused) until the next refresh uploads it.
   * @param {string} camera @param {VideoFrame} frame @param {number} seq */
  picture(camera, frame, seq) {
    const seqs = this.decodedSeqs[camera];
    seqs.push(seq);
    if (seqs.length > 64) seqs.shift();
    const info = this.infos[camera].get(seq);
    if (!info || !this.running) { frame.close(); return; }
    const older = this.decoded[camera];
    if (older) { older.frame.close(); this.skipped[camera] += 1; }
    this.decoded[camera] = { frame, info };
    if (frame.format === "I420" || frame.format === "NV12") this.copyPlanes(camera);
  }

  /** The newest decoded picture's planes copied out and uploaded as they are (the GPU converts them),
   * one copy at a time per camera. @param {string} camera */
  copyPlanes(camera) {
    const decoded = this.decoded[camera];
    if (!decoded || this.copying[camera] || this.holding) return;
    this.decoded[camera] = null;
    const { frame, info } = decoded;
    const size = frame.allocationSize();
    if (this.planes[camera].byteLength < size) this.planes[camera] = new Uint8Array(size);
    const bytes = this.planes[camera], kind = frame.format === "I420" ? "i420" : "nv12";
    const width = frame.visibleRect?.width ?? frame.displayWidth, height = frame.visibleRect?.height ?? frame.displayHeight;
    this.copying[camera] = true;
    const started = performance.now();
    frame.copyTo(bytes).then((layout) => {
      if (this.running) {
        this.compositor.uploadPlanes(camera, kind, bytes, layout, width, height);
        this.shown[camera] = info;
        this.uploadMs[camera] = performance.now() - started;
      }
    }, () => { this.copyErrors += 1; }).finally(() => {
      frame.close();
      this.copying[camera] = false;
      this.copyPlanes(camera);
    });
  }

  /** The newest decoded picture of each camera into its texture (one upload per camera per refresh). */
  upload() {
    for (const camera of CAMERAS) {
      const decoded = this.decoded[camera];
      if (!decoded || this.copying[camera] || this.holding) continue;  // planes on their way: not here
      this.decoded[camera] = null;
      const started = performance.now();
      try {
        this.compositor.upload(camera, decoded.frame, decoded.frame.displayWidth, decoded.frame.displayHeight);
      } finally {
        decoded.frame.close();
      }
      this.uploadMs[camera] = performance.now() - started;
      this.shown[camera] = decoded.info;
    }
  }

  /**
   * This browser's ceiling at the canvas's size, with the page path paused: frames per second a one-texture
   * pass-through shader draws, a picture of ``width`` x ``height`` uploaded before each (the benchmark's).
   * @param {number} width @param {number} height @param {number} durationMs
   * @returns {Promise<number>}
   */
  async ceiling(width, height, durationMs) {
    const canvas = document.createElement("canvas");
    canvas.width = this.canvas.width;
    canvas.height = this.canvas.height;
    canvas.style.cssText = "position: fixed; left: 0; top: 0; width: 100vw; height: 100vh";
    document.body.append(canvas);
    const plain = new PageCompositor(canvas);
    const image = new ImageData(width, height);
    for (let i = 0; i < image.data.length; i++) image.data[i] = (i * 2654435761) >>> 24;
    this.paused = true;
    try {
      let frames = 0;
      const started = performance.now();
      await new Promise((done) => {
        const step = () => {
          plain.upload("ptz", image, width, height);
          plain.drawPlain("ptz");
          frames += 1;
          if (performance.now() - started < durationMs) requestAnimationFrame(step); else done(null);
        };
        requestAnimationFrame(step);
      });
      return frames / ((performance.now() - started) / 1000);
    } finally {
      this.paused = false;
      canvas.remove();
    }
  }

  /** Keep the pictures on screen (``true``), or take the newest again. @param {boolean} on */
  hold(on) {
    this.holding = on;
    if (!on) for (const camera of CAMERAS) this.copyPlanes(camera);
  }

  /** Another vehicle: its streams start at their next keyframe. */
  restart() {
    for (const camera of CAMERAS) {
      this.streams[camera].close();
      this.streams[camera].resync("vehicle");
      this.infos[camera].clear();
      this.shown[camera] = null;
      this.decoded[camera]?.frame.close();
      this.decoded[camera] = null;
    }
    this.pose = null;
  }

  /** The canvas at the window's size in device pixels, with the PTZ picture's aspect. @param {Picture} ptz */
  fit(ptz) {
    const ratio = window.devicePixelRatio || 1;
    const w = Math.round(window.innerWidth * ratio), h = Math.round(window.innerHeight * ratio);
    const scale = Math.min(w / ptz.width, h / ptz.height);
    const cw = Math.max(16, Math.round(ptz.width * scale)), ch = Math.max(16, Math.round(ptz.height * scale));
    if (this.canvas.width !== cw || this.canvas.height !== ch) { this.canvas.width = cw; this.canvas.height = ch; }
  }

  /** @param {number} t */
  frame(t) {
    if (!this.running) return;
    requestAnimationFrame((next) => this.frame(next));
    if (this.paused) return;
    this.ticks += 1;
    const interval = t - this.lastDrawMs;
    if (this.lastDrawMs && interval > 0 && interval < 100) this.refreshMs = 0.9 * this.refreshMs + 0.1 * interval;
    this.lastDrawMs = t;
    this.draw(t);
  }

  /** The view now (at gimbal attitude ``q`` if given); whether there was one to draw.
   * @param {number} t @param {import("./geometry.js").Quat | null} q */
  draw(t, q = null) {
    this.upload();
    const ptz = this.shown.ptz, pose = this.pose, cameras = this.cameras;
    if (!ptz || !ptz.k || !pose || !cameras) return false;
    this.fit(ptz);
    const nowNs = (performance.timeOrigin + performance.now()) * 1e6;
    const stick = this.to.stick();
    const at = q ? { rotation: opticalRotation(q), body: quatToMatrix(q), aheadNs: 0, follows: "given", command: null }
      : displayRotation(pose, cameras, stick, nowNs, this.refreshMs * 1e6);
    const moving = this.moving(pose, at.aheadNs);
    const omni = this.shown.omni && cameras ? this.omniView(this.shown.omni, moving) : null;
    const kOut = scaleIntrinsics(ptz.k, this.canvas.width / ptz.width, this.canvas.height / ptz.height);
    const moved = moving && ptz.position ? { capture: from(ptz.position, moving.at), normal: moving.normal,
      distanceM: moving.distanceM } : null;
    this.compositor.draw({ mode: this.predicting ? "predictive" : "delayed", kOut, kCap: ptz.k,
      rDisplay: at.rotation, rCapture: ptz.rotation, featherPx: cameras.feather_px, omni, moved });
    const why = moved ? pose.translation ?? "" : pose.position ? "no position at the picture's capture" : pose.translation || "no pose";
    this.record(t, nowNs, ptz, pose, at, { translation: why, planeM: moved ? moved.distanceM : null });
    return true;
  }

  /** The view drawn now (at gimbal attitude ``q`` if given) and read back, for a test: the PTZ picture
   * it shows and the canvas, RGBA rows top first, in base64 (null: nothing to draw yet).
   * @param {import("./geometry.js").Quat | null} q */
  snapshot(q = null) {
    if (!this.draw(performance.now(), q) || !this.shown.ptz) return null;
    const pixels = this.compositor.read();
    let text = "";
    for (let i = 0; i < pixels.length; i += 0x8000) text += String.fromCharCode(...pixels.subarray(i, i + 0x8000));
    return { seq: this.shown.ptz.frame_seq, omniSeq: this.shown.omni?.frame_seq ?? null,
      width: this.canvas.width, height: this.canvas.height, rgba: btoa(text) };
  }

  /** Where the vehicle is when the page draws (the pose's position carried on by its velocity for as long
   * as the attitude is), and the plane the view moves through; null: the view only turns.
   * @param {Pose} pose @param {number} aheadNs */
  moving(pose, aheadNs) {
    const c = this.cameras;
    if (!pose.position || !pose.velocity || pose.plane_m === null || pose.plane_m === undefined || !c) return null;
    const v = pose.velocity, s = aheadNs / 1e9;
    return { at: vec3(pose.position.map((p, i) => p + v[i] * s)), normal: vec3(c.plane_normal),
      distanceM: pose.plane_m - (c.plane_normal[0] * v[0] + c.plane_normal[1] * v[1] + c.plane_normal[2] * v[2]) * s };
  }

  /** @param {Picture} omni @param {ReturnType<PagePath["moving"]>} moving */
  omniView(omni, moving = null) {
    const c = this.cameras, lens = (/** @type {any} */ l) => l && { fx: l.fx, fy: l.fy, cx: l.cx, cy: l.cy,
      k: l.k, width: l.width, height: l.height, maxThetaDeg: l.max_theta_deg };
    const scale = omni.width / (c.front.width + (c.back ? c.back.width : 0));
    const scaled = (/** @type {any} */ l) => l && { ...l, fx: l.fx * scale, fy: l.fy * scale,
      cx: (l.cx + 0.5) * scale - 0.5, cy: (l.cy + 0.5) * scale - 0.5, width: Math.round(l.width * scale),
      height: Math.round(l.height * scale) };
    const model = { front: scaled(lens(c.front)), back: scaled(lens(c.back)), rBack: c.r_back };
    const gainBgr = vec3(omni.gain ?? [1, 1, 1]);
    if (moving && omni.position) {  // the omni's centre where the vehicle was when it captured
      const moved = from(omni.position, moving.at);
      return { model, rWo: omni.rotation, centreO: vec3(omni.centre.map((x, i) => x + moved[i])),
        plane: { normal: moving.normal, distanceM: moving.distanceM }, gainBgr };
    }
    return { model, rWo: omni.rotation, centreO: vec3(omni.centre),
      plane: c.plane_distance_m === null ? null : { normal: vec3(c.plane_normal), distanceM: c.plane_distance_m },
      gainBgr };
  }

  /** What the page drew, for the HUD and the tests. @param {number} t @param {number} nowNs
   * @param {Picture} ptz @param {Pose} pose @param {ReturnType<typeof displayRotation>} at
   * @param {{translation: string, planeM: number | null}} moving how the view was moved through the plane
   *   (the plane's distance, and where it came from), or why it only turned */
  record(t, nowNs, ptz, pose, at, moving) {
    this.frames += 1;
    this.drawTimes.push(t);
    while (this.drawTimes.length && t - this.drawTimes[0] > 1000) this.drawTimes.shift();
    const m = at.body;  // the gimbal's attitude drawn: yaw of its body x axis
    const yaw = Math.atan2(m[3], m[0]) * 180 / Math.PI, pitch = Math.asin(Math.max(-1, Math.min(1, -m[6]))) * 180 / Math.PI;
    const ageMs = (nowNs - ptz.capture_ns) / 1e6;
    this.to.painted({ seq: ptz.frame_seq, view: this.predicting ? "composite" : "delayed", paintNs: nowNs,
      ageMs, yawDeg: this.predicting ? yaw : Math.atan2(ptz.rotation[5], ptz.rotation[2]) * 180 / Math.PI,
      pitchDeg: this.predicting ? pitch : Math.asin(Math.max(-1, Math.min(1, -ptz.rotation[8]))) * 180 / Math.PI,
      omniFraction: this.predicting ? this.compositor.omniShare : 0,
      follows: at.follows, command: at.command, ...moving,
      speedMS: pose.velocity ? Math.hypot(...pose.velocity) : null, stale: ageMs / 1000 > (pose.delay_s ?? 0) + STALE_AFTER_S || Boolean(pose.clamped),
      fps: this.drawTimes.length });
  }

  /** The page can compose no more (a codec it lacks, a lost context): the server path takes over.
   * @param {string} reason */
  stop(reason) {
    if (!this.running) return;
    this.running = false;
    for (const stream of Object.values(this.streams)) stream.close();
    for (const camera of CAMERAS) this.decoded[camera]?.frame.close();
    this.to.fallback(reason);
  }

  /** Each stream's coded quality for the HUD: QP and PSNR as its encoder said, and bits per pixel of its
   * newest unit. @returns {Record<string, {qp?: number, psnr_db?: number, bpp: number}>} */
  quality() {
    /** @type {Record<string, {qp?: number, psnr_db?: number, bpp: number}>} */
    const out = {};
    for (const camera of CAMERAS) {
      const q = this.streams[camera].quality, shown = this.shown[camera];
      if (q && shown) out[camera] = { qp: q.qp, psnr_db: q.psnr_db, bpp: q.bytes * 8 / (shown.width * shown.height) };
    }
    return out;
  }

  stats() {
    const counts = Object.fromEntries(Object.entries(this.streams).map(([c, s]) => [c, { ...s.counts,
      waitingKeyframe: s.waitingKeyframe, codec: s.codec, keyframes: s.keyframes.slice() }]));
    return { malformed: this.malformed, bytes: this.bytes, streams: counts, refreshMs: this.refreshMs,
      ticks: this.ticks, frames: this.frames, uploadMs: this.uploadMs, skipped: this.skipped,
      decodedSeqs: this.decodedSeqs };
  }
}

export { CompositorUnavailable, shapeInput };
