// The display attitude at the moment the page draws. The ground keeps the attitude history, the clock
// mapping and the feed-forward, and sends the attitude it predicts for a stated time with the angular
// rate there (page/pose); the page goes at most one refresh past it, following the same first-order
// response to a rate command the ground follows (teleview.ground.history.Commanded), and to the pilot's
// own stick as soon as it moves, before the ground has heard of it.

import { R_BODY_OPTICAL, multiply, quatToMatrix, rotationFromVector } from "./geometry.js";

/** @typedef {import("./geometry.js").Quat} Quat */
/** @typedef {import("./geometry.js").Vec3} Vec3 */
/**
 * What page/pose says (teleview.common.messages.PagePose).
 * A field that is zero, null or false may be left out.
 * @typedef {{t_ns: number, q: Quat, rate: Vec3, command?: [number, number] | null, command_ns?: number,
 *            delay_s?: number, clamped?: boolean, position?: Vec3 | null, velocity?: Vec3 | null,
 *            plane_m?: number | null, translation?: string}} Pose
 */
/** A rate set-point: deg/s, earth frame, and when it was given (ns, this clock). @typedef {{yaw: number,
 *  pitch: number, sinceNs: number}} Command */
/** The gimbal's response (page/cameras). @typedef {{feed_forward: boolean, lag_s: number,
 *  rate_limit_deg_s: number, hold_ns: number}} Response */

const NS = 1e9;

/**
 * A stick value in [-1, 1] with a deadzone and an exponential curve (teleview.operator.stick).
 * @param {number} value
 */
export function shapeInput(value, deadzone = 0.08, expo = 0.5) {
  if (!Number.isFinite(value)) return 0;
  const v = Math.max(-1, Math.min(1, value));
  if (Math.abs(v) < deadzone) return 0;
  const s = (Math.sign(v) * (Math.abs(v) - deadzone)) / (1 - deadzone);
  return (1 - expo) * s + expo * s ** 3;
}

/** Yaw (rad) of a unit quaternion, Z-Y-X. @param {Quat} q */
export function yawOf(q) {
  const [w, x, y, z] = q;
  return Math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z));
}

/**
 * The rotation vector from attitude ``q`` turning at ``rate`` at ``tNs`` until ``endNs``: the measured
 * rate until the command was given, then relaxing from it towards the commanded rate with time constant
 * ``lagS`` (teleview.ground.history.Commanded.rotation).
 * @param {Command} command
 * @param {number} lagS
 * @param {Quat} q
 * @param {Vec3} rate
 * @param {number} tNs
 * @param {number} endNs
 * @returns {Vec3}
 */
export function commandedRotation(command, lagS, q, rate, tNs, endNs) {
  const yaw = yawOf(q), rad = Math.PI / 180;
  const target = [-Math.sin(yaw) * command.pitch * rad, Math.cos(yaw) * command.pitch * rad, command.yaw * rad];
  const start = Math.max(tNs, command.sinceNs);
  const held = (start - tNs) / NS, d = (endNs - start) / NS;
  if (d <= 0) return /** @type {Vec3} */ (rate.map((r) => (r * (endNs - tNs)) / NS));
  const settled = lagS > 0 ? lagS * (1 - Math.exp(-d / lagS)) : 0;
  return /** @type {Vec3} */ (rate.map((r, i) => r * held + target[i] * d + (r - target[i]) * settled));
}

/** @param {[number, number] | null} a @param {Command | null} b */
function sameCommand(a, b) {
  const [ay, ap] = a ?? [0, 0], by = b ? b.yaw : 0, bp = b ? b.pitch : 0;
  return Math.abs(ay - by) < 1e-6 && Math.abs(ap - bp) < 1e-6;
}

/**
 * The PTZ's optical frame in the world when the page draws at ``nowNs``: ``pose`` carried at most
 * ``refreshNs`` further, along the ground's command, or the pilot's ``stick`` where the ground has not
 * heard it yet. Also how far past the pose it went, and whose command it followed.
 * @param {Pose} pose
 * @param {Response} response
 * @param {Command | null} stick
 * @param {number} nowNs
 * @param {number} refreshNs
 */
export function displayRotation(pose, response, stick, nowNs, refreshNs) {
  const dt = Math.max(0, Math.min(refreshNs, nowNs - pose.t_ns));
  const end = pose.t_ns + dt;
  const limit = response.rate_limit_deg_s;
  const clamp = (/** @type {number} */ v) => Math.max(-limit, Math.min(limit, v));
  /** @type {Command | null} */
  let command = pose.command ? { yaw: pose.command[0], pitch: pose.command[1], sinceNs: pose.command_ns ?? 0 } : null;
  let follows = command ? "ground" : "none";
  const own = stick ? { yaw: clamp(stick.yaw), pitch: clamp(stick.pitch), sinceNs: stick.sinceNs } : null;
  if (response.feed_forward && own && !sameCommand(pose.command ?? null, own)) {
    command = own;
    follows = "stick";
  }
  const turn = command && response.feed_forward
    ? commandedRotation(command, response.lag_s, pose.q, pose.rate, pose.t_ns, end)
    : /** @type {Vec3} */ (pose.rate.map((r) => (r * dt) / NS));
  const body = multiply(rotationFromVector(turn), quatToMatrix(pose.q));
  const rates = command && response.feed_forward ? [command.yaw, command.pitch] : null;
  return { rotation: multiply(body, R_BODY_OPTICAL), body, aheadNs: dt, follows, command: rates };
}
