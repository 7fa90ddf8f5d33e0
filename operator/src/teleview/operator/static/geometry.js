// The page's geometry: 3x3 matrices (row-major arrays of 9), quaternions (w, x, y, z), and the parts of
// the ground's prediction geometry (teleview.ground.predict, teleview.common.geometry) that the page
// needs at each refresh: the camera rotations, the homography, which PTZ edges show. Pixel centres are
// at integer coordinates, as in the ground's compositor.

/** @typedef {number[]} Mat3 nine numbers, row by row */
/** @typedef {[number, number, number, number]} Quat w, x, y, z */
/** @typedef {[number, number, number]} Vec3 */

/** Optical axes (x right, y down, z forward) in the body that carries the camera (x forward). */
export const R_BODY_OPTICAL = [0, 0, 1, 1, 0, 0, 0, 1, 0];

/**
 * @param {Mat3} a
 * @param {Mat3} b
 * @returns {Mat3}
 */
export function multiply(a, b) {
  const out = new Array(9).fill(0);
  for (let r = 0; r < 3; r++)
    for (let c = 0; c < 3; c++)
      out[3 * r + c] = a[3 * r] * b[c] + a[3 * r + 1] * b[3 + c] + a[3 * r + 2] * b[6 + c];
  return out;
}

/** @param {Mat3} m @returns {Mat3} */
export function transpose(m) {
  return [m[0], m[3], m[6], m[1], m[4], m[7], m[2], m[5], m[8]];
}

/** @param {Mat3} m @returns {Mat3} */
export function inverse(m) {
  const [a, b, c, d, e, f, g, h, i] = m;
  const A = e * i - f * h, B = -(d * i - f * g), C = d * h - e * g;
  const det = a * A + b * B + c * C;
  if (!Number.isFinite(det) || Math.abs(det) < 1e-300) throw new RangeError("a singular matrix");
  return [A, -(b * i - c * h), b * f - c * e, B, a * i - c * g, -(a * f - c * d), C, -(a * h - b * g), a * e - b * d]
    .map((v) => v / det);
}

/** @param {Mat3} m @param {Vec3} v @returns {Vec3} */
export function apply(m, v) {
  return [m[0] * v[0] + m[1] * v[1] + m[2] * v[2], m[3] * v[0] + m[4] * v[1] + m[5] * v[2],
    m[6] * v[0] + m[7] * v[1] + m[8] * v[2]];
}

/** The rotation matrix of a unit quaternion. @param {Quat} q @returns {Mat3} */
export function quatToMatrix(q) {
  const [w, x, y, z] = q;
  return [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
    2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
    2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)];
}

/** A camera's optical frame in the world, for attitude ``q`` of the body it looks along. @param {Quat} q */
export function opticalRotation(q) {
  return multiply(quatToMatrix(q), R_BODY_OPTICAL);
}

/** The rotation of a rotation vector (rad), by Rodrigues' formula. @param {Vec3} v @returns {Mat3} */
export function rotationFromVector(v) {
  const angle = Math.hypot(v[0], v[1], v[2]);
  if (angle < 1e-15) return [1, 0, 0, 0, 1, 0, 0, 0, 1];
  const [x, y, z] = v.map((c) => c / angle);
  const s = Math.sin(angle), c1 = 1 - Math.cos(angle);
  return [1 + c1 * (-z * z - y * y), -s * z + c1 * x * y, s * y + c1 * x * z,
    s * z + c1 * x * y, 1 + c1 * (-z * z - x * x), -s * x + c1 * y * z,
    -s * y + c1 * x * z, s * x + c1 * y * z, 1 + c1 * (-y * y - x * x)];
}

/**
 * The intrinsics ``k`` of an image seen at another resolution (pixel centres kept consistent).
 * @param {Mat3} k
 * @param {number} sx
 * @param {number} sy
 * @returns {Mat3}
 */
export function scaleIntrinsics(k, sx, sy) {
  return [k[0] * sx, k[1] * sx, (k[2] + 0.5) * sx - 0.5, 0, k[4] * sy, (k[5] + 0.5) * sy - 0.5, 0, 0, 1];
}

/**
 * Captured PTZ pixels to their place at display time: K_out R_display^T R_capture K_cap^-1, or through the
 * inspection plane when the vehicle moved, K_out R_display^T (I - t n^T / d) R_capture K_cap^-1 for the
 * PTZ's centre's motion ``t`` from capture to display and the plane's distance ``d`` from the capture
 * centre (teleview.ground.predict.ptz_homography). ``moved.capture`` is the capture centre from the
 * display centre (m, world); ``moved.distanceM`` the plane's distance from the display centre.
 * @param {Mat3} kOut @param {Mat3} rDisplay @param {Mat3} rCapture @param {Mat3} kCap
 * @param {null | {capture: Vec3, normal: Vec3, distanceM: number}} moved
 */
export function ptzHomography(kOut, rDisplay, rCapture, kCap, moved = null) {
  let middle = rCapture;
  if (moved) {
    const [n, c] = [moved.normal, moved.capture];
    const depth = moved.distanceM - (n[0] * c[0] + n[1] * c[1] + n[2] * c[2]);
    if (depth > 0) {  // t = display - capture = -c: I - t n^T / d = I + c n^T / d
      const m = [0, 1, 2].flatMap((i) => [0, 1, 2].map((j) => (i === j ? 1 : 0) + (c[i] * n[j]) / depth));
      middle = multiply(/** @type {Mat3} */ (m), rCapture);
    }
  }
  return multiply(multiply(kOut, transpose(rDisplay)), multiply(middle, inverse(kCap)));
}

/**
 * Which edges (left, right, top, bottom) of a ``capture``-sized frame, moved by ``g``, show inside an
 * ``output``-sized view: the seam is feathered only along those (teleview.ground.predict.visible_edges).
 * @param {Mat3} g
 * @param {[number, number]} capture
 * @param {[number, number]} output
 * @returns {boolean[]}
 */
export function visibleEdges(g, capture, output, samples = 33) {
  const [cw, ch] = capture, [ow, oh] = output;
  /** @param {number} t @returns {number} */
  const along = (t) => -0.5 + t;
  const edges = [
    (/** @type {number} */ i) => [-0.5, along((ch * i) / (samples - 1))],
    (/** @type {number} */ i) => [cw - 0.5, along((ch * i) / (samples - 1))],
    (/** @type {number} */ i) => [along((cw * i) / (samples - 1)), -0.5],
    (/** @type {number} */ i) => [along((cw * i) / (samples - 1)), ch - 0.5],
  ];
  return edges.map((at) => {
    for (let i = 0; i < samples; i++) {
      const [x, y] = at(i);
      const [u, v, w] = apply(g, [x, y, 1]);
      if (!(w > 1e-12)) continue;
      const px = u / w, py = v / w;
      const inside = Math.min(px + 0.5, ow - 0.5 - px, py + 0.5, oh - 0.5 - py);
      if (inside > 1.0) return true;
    }
    return false;
  });
}
