// The page's compositor: the ground's ``predictive`` mode (teleview.ground.compositor) per pixel in
// WebGL2, at the canvas's size. The PTZ picture is moved by its homography to the display attitude and
// feathered along the edges that show; where it has not seen, each pixel's ray goes through the full
// dual-fisheye model into the omni picture (no undistortion, no crop), gain-matched to the PTZ. ``P``'s
// delayed view is the PTZ picture as it is. The geometry of each view comes from the ground (the
// attitudes, intrinsics and gains); this module does the per-pixel work only.

import { inverse, multiply, ptzHomography, transpose, visibleEdges } from "./geometry.js";

/** @typedef {import("./geometry.js").Mat3} Mat3 */
/** @typedef {import("./geometry.js").Vec3} Vec3 */

/**
 * One fisheye lens of the omni camera (teleview.common.cameras.KannalaBrandt), in the picture's pixels.
 * @typedef {{fx: number, fy: number, cx: number, cy: number, k: number[], width: number, height: number,
 *            maxThetaDeg: number}} Lens
 */
/**
 * The omni camera: one lens, or two back to back (``back`` and the back lens's frame in the omni's).
 * @typedef {{front: Lens, back: Lens | null, rBack: Mat3 | null}} OmniModel
 */
/**
 * What one view is made of.
 * @typedef {{mode: "predictive" | "delayed", kOut: Mat3, kCap: Mat3, rDisplay: Mat3, rCapture: Mat3,
 *            featherPx: number, omni: null | {model: OmniModel, rWo: Mat3, centreO: Vec3,
 *            plane: null | {normal: Vec3, distanceM: number}, gainBgr: Vec3}}} View
 */

/** The page has no WebGL2 (or it was lost): it falls back to the ground's composite. */
export class CompositorUnavailable extends Error {}

const VERTEX = `#version 300 es
const vec2 corners[3] = vec2[3](vec2(-1.0, -1.0), vec2(3.0, -1.0), vec2(-1.0, 3.0));
void main() { gl_Position = vec4(corners[gl_VertexID], 0.0, 1.0); }`;

// Pixel (x, y) of the output, y down, centres at integers: gl_FragCoord has y up and centres at .5.
const PIXEL = `
uniform vec2 outSize;
vec2 outputPixel() { return vec2(gl_FragCoord.x - 0.5, outSize.y - gl_FragCoord.y - 0.5); }`;

// A bilinear sample at pixel (u, v) of an image whose outside is black (cv2's BORDER_CONSTANT).
const SAMPLE = `
vec3 sampleBlackBorder(sampler2D image, vec2 size, vec2 uv) {
  vec2 inside = clamp(uv + 1.0, 0.0, 1.0) * clamp(size - uv, 0.0, 1.0);
  return texture(image, (uv + 0.5) / size).rgb * inside.x * inside.y;
}`;

const PREDICTIVE = `#version 300 es
precision highp float;
${PIXEL}
${SAMPLE}
uniform sampler2D ptzImage, omniImage;
uniform vec2 ptzSize, omniSize;
uniform mat3 outToPtz, outToWorld, worldToOmni, backFromOmni;
uniform vec4 edgesShown;         // left, right, top, bottom: 1 where the edge shows in the output
uniform float featherScale;      // output pixels per captured pixel, over the feather width
uniform bool omniOn, twoLenses, planeAtInfinity;
uniform vec4 plane;              // normal, distance (m), in the world
uniform vec3 centreO;            // the omni camera's centre, in the world (from the PTZ's)
uniform vec4 frontK, frontD, backK, backD;   // fx fy cx cy; k1..k4
uniform vec3 frontField, backField;          // width, height, the half field of view (rad)
uniform vec3 gain;               // the omni's exposure brought to the PTZ's, per channel (r, g, b)
out vec4 colour;

vec3 lens(vec3 ray, vec4 k, vec4 d, vec3 field) {  // pixel (u, v) and whether the lens sees it
  float r = length(ray.xy);
  float theta = atan(r, ray.z);
  float t2 = theta * theta;
  float td = theta * (1.0 + t2 * (d.x + t2 * (d.y + t2 * (d.z + t2 * d.w))));
  float s = r > 1e-12 ? td / r : 0.0;
  vec2 uv = vec2(k.x * ray.x * s + k.z, k.y * ray.y * s + k.w);
  bool ok = theta <= field.z && uv.x > -0.5 && uv.x < field.x - 0.5 && uv.y > -0.5 && uv.y < field.y - 0.5;
  return vec3(uv, ok ? 1.0 : 0.0);
}

vec3 omniPixel(vec3 rayWorld) {  // the omni's pixel of a world ray from the PTZ, and whether it sees it
  vec3 ray = rayWorld;
  if (!planeAtInfinity) {
    float denom = dot(rayWorld, plane.xyz);
    float s = plane.w / denom;
    if (denom != 0.0 && s > 0.0) ray = rayWorld * s - centreO;
  }
  vec3 o = worldToOmni * ray;
  if (twoLenses && o.z < 0.0) {
    vec3 b = lens(backFromOmni * o, backK, backD, backField);
    return vec3(b.x + frontField.x, b.y, b.z);
  }
  return lens(o, frontK, frontD, frontField);
}

void main() {
  vec2 p = outputPixel();
  vec3 h = outToPtz * vec3(p, 1.0);
  vec2 src = h.xy / h.z;
  vec4 edges = vec4(src.x + 0.5, ptzSize.x - 0.5 - src.x, src.y + 0.5, ptzSize.y - 0.5 - src.y);
  bool ptzIn = h.z > 1e-12 && min(min(edges.x, edges.y), min(edges.z, edges.w)) > 0.0;
  vec3 warped = h.z > 1e-12 ? sampleBlackBorder(ptzImage, ptzSize, src) : vec3(0.0);
  vec3 omni = vec3(0.0);
  bool omniOk = false;
  if (omniOn) {
    vec3 o = omniPixel(outToWorld * vec3(p, 1.0));
    omniOk = o.z > 0.5;
    if (omniOk) omni = min(texture(omniImage, (o.xy + 0.5) / omniSize).rgb * gain, 1.0);
  }
  if (!omniOk) { colour = vec4(warped, 1.0); return; }  // the PTZ right up to its edge, black beyond
  float weight = 0.0;
  if (ptzIn) {
    vec4 far = mix(vec4(1e9), edges, edgesShown);
    float nearest = min(min(far.x, far.y), min(far.z, far.w));
    weight = any(greaterThan(edgesShown, vec4(0.5))) ? clamp(nearest * featherScale, 0.0, 1.0) : 1.0;
  }
  colour = vec4(mix(omni, warped, weight), 1.0);
}`;

// The PTZ picture as it is, scaled to the output (the delayed view), or any one picture (the ceiling).
const PLAIN = `#version 300 es
precision highp float;
${PIXEL}
uniform sampler2D image;
out vec4 colour;
void main() { colour = vec4(texture(image, (outputPixel() + 0.5) / outSize).rgb, 1.0); }`;

/**
 * @param {WebGL2RenderingContext} gl
 * @param {string} fragment
 */
function program(gl, fragment) {
  const made = gl.createProgram();
  for (const [kind, source] of /** @type {[number, string][]} */ ([[gl.VERTEX_SHADER, VERTEX], [gl.FRAGMENT_SHADER, fragment]])) {
    const shader = /** @type {WebGLShader} */ (gl.createShader(kind));
    gl.shaderSource(shader, source);
    gl.compileShader(shader);
    if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS))
      throw new CompositorUnavailable(`a shader did not compile: ${gl.getShaderInfoLog(shader)}`);
    gl.attachShader(made, shader);
  }
  gl.linkProgram(made);
  if (!gl.getProgramParameter(made, gl.LINK_STATUS))
    throw new CompositorUnavailable(`the shaders did not link: ${gl.getProgramInfoLog(made)}`);
  return made;
}

/** A matrix for uniformMatrix3fv (column by column). @param {Mat3} m */
function columns(m) { return new Float32Array(transpose(m)); }

/** @param {Lens} lens @returns {[number[], number[], number[]]} */
function lensUniforms(lens) {
  return [[lens.fx, lens.fy, lens.cx, lens.cy], [...lens.k, 0, 0, 0, 0].slice(0, 4),
    [lens.width, lens.height, (lens.maxThetaDeg * Math.PI) / 180]];
}

export class PageCompositor {
  /** @param {HTMLCanvasElement} canvas */
  constructor(canvas) {
    const gl = canvas.getContext("webgl2", { alpha: false, antialias: false, depth: false, stencil: false,
      premultipliedAlpha: false, preserveDrawingBuffer: false, desynchronized: true });
    if (!gl) throw new CompositorUnavailable("this browser has no WebGL2");
    this.gl = gl;
    this.canvas = canvas;
    this.predictive = program(gl, PREDICTIVE);
    this.plain = program(gl, PLAIN);
    /** @type {Record<string, {texture: WebGLTexture, width: number, height: number} | undefined>} */
    this.pictures = {};
    /** @type {Map<WebGLProgram, Map<string, WebGLUniformLocation | null>>} */
    this.locations = new Map();
    gl.bindVertexArray(gl.createVertexArray());
  }

  /**
   * A camera's newest picture, uploaded (a VideoFrame, an ImageBitmap: the caller closes it).
   * @param {"ptz" | "omni" | "test"} camera
   * @param {TexImageSource} source
   * @param {number} width
   * @param {number} height
   */
  upload(camera, source, width, height) {
    const gl = this.gl;
    let picture = this.pictures[camera];
    if (!picture) {
      const texture = /** @type {WebGLTexture} */ (gl.createTexture());
      gl.bindTexture(gl.TEXTURE_2D, texture);
      for (const [name, value] of [[gl.TEXTURE_MIN_FILTER, gl.LINEAR], [gl.TEXTURE_MAG_FILTER, gl.LINEAR],
        [gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE], [gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE]])
        gl.texParameteri(gl.TEXTURE_2D, name, value);
      picture = this.pictures[camera] = { texture, width: 0, height: 0 };
    }
    gl.bindTexture(gl.TEXTURE_2D, picture.texture);
    gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, false);
    gl.pixelStorei(gl.UNPACK_PREMULTIPLY_ALPHA_WEBGL, false);
    gl.pixelStorei(gl.UNPACK_COLORSPACE_CONVERSION_WEBGL, gl.NONE);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, gl.RGBA, gl.UNSIGNED_BYTE, source);
    picture.width = width;
    picture.height = height;
  }

  /** Whether ``camera`` has a picture to draw. @param {string} camera */
  has(camera) { return Boolean(this.pictures[camera]); }

  /**
   * @param {WebGLProgram} prog
   * @param {string} name
   */
  where(prog, name) {
    let names = this.locations.get(prog);
    if (!names) this.locations.set(prog, (names = new Map()));
    if (!names.has(name)) names.set(name, this.gl.getUniformLocation(prog, name));
    return names.get(name) ?? null;
  }

  /**
   * @param {WebGLProgram} prog
   * @param {string} camera
   * @param {string} sampler
   * @param {number} unit
   */
  bindPicture(prog, camera, sampler, unit) {
    const gl = this.gl, picture = this.pictures[camera];
    if (!picture) throw new RangeError(`no ${camera} picture to draw`);
    gl.activeTexture(gl.TEXTURE0 + unit);
    gl.bindTexture(gl.TEXTURE_2D, picture.texture);
    gl.uniform1i(this.where(prog, sampler), unit);
    return picture;
  }

  /** Draw ``view`` over the whole canvas. @param {View} view */
  draw(view) {
    const gl = this.gl, size = [this.canvas.width, this.canvas.height];
    gl.viewport(0, 0, size[0], size[1]);
    if (view.mode === "delayed") {
      this.drawPlain("ptz");
      return;
    }
    const prog = this.predictive;
    gl.useProgram(prog);
    const at = (/** @type {string} */ name) => this.where(prog, name);
    gl.uniform2f(at("outSize"), size[0], size[1]);
    const ptz = this.bindPicture(prog, "ptz", "ptzImage", 0);
    gl.uniform2f(at("ptzSize"), ptz.width, ptz.height);
    const g = ptzHomography(view.kOut, view.rDisplay, view.rCapture, view.kCap);
    gl.uniformMatrix3fv(at("outToPtz"), false, columns(inverse(g)));
    const shown = visibleEdges(g, [ptz.width, ptz.height], [size[0], size[1]]);
    gl.uniform4fv(at("edgesShown"), shown.map((s) => (s ? 1 : 0)));
    gl.uniform1f(at("featherScale"), view.kOut[0] / view.kCap[0] / view.featherPx);
    const omni = view.omni;
    const on = omni !== null && this.has("omni");
    gl.uniform1i(at("omniOn"), on ? 1 : 0);
    if (on && omni) this.omniUniforms(prog, view, omni);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
  }

  /**
   * @param {WebGLProgram} prog
   * @param {View} view
   * @param {NonNullable<View["omni"]>} omni
   */
  omniUniforms(prog, view, omni) {
    const gl = this.gl, at = (/** @type {string} */ name) => this.where(prog, name);
    const picture = this.bindPicture(prog, "omni", "omniImage", 1);
    gl.uniform2f(at("omniSize"), picture.width, picture.height);
    gl.uniformMatrix3fv(at("outToWorld"), false, columns(multiply(view.rDisplay, inverse(view.kOut))));
    gl.uniformMatrix3fv(at("worldToOmni"), false, columns(transpose(omni.rWo)));
    const { front, back, rBack } = omni.model;
    const [fk, fd, ff] = lensUniforms(front);
    gl.uniform4fv(at("frontK"), fk);
    gl.uniform4fv(at("frontD"), fd);
    gl.uniform3fv(at("frontField"), ff);
    gl.uniform1i(at("twoLenses"), back ? 1 : 0);
    if (back && rBack) {
      const [bk, bd, bf] = lensUniforms(back);
      gl.uniform4fv(at("backK"), bk);
      gl.uniform4fv(at("backD"), bd);
      gl.uniform3fv(at("backField"), bf);
      gl.uniformMatrix3fv(at("backFromOmni"), false, columns(transpose(rBack)));
    }
    const plane = omni.plane;
    gl.uniform1i(at("planeAtInfinity"), plane ? 0 : 1);
    if (plane) {
      gl.uniform4f(at("plane"), plane.normal[0], plane.normal[1], plane.normal[2], plane.distanceM);
      gl.uniform3fv(at("centreO"), omni.centreO);
    }
    const [b, g, r] = omni.gainBgr;
    gl.uniform3f(at("gain"), r, g, b);
  }

  /** ``camera``'s picture alone, scaled to the canvas. @param {string} camera */
  drawPlain(camera) {
    const gl = this.gl, prog = this.plain;
    gl.viewport(0, 0, this.canvas.width, this.canvas.height);
    gl.useProgram(prog);
    gl.uniform2f(this.where(prog, "outSize"), this.canvas.width, this.canvas.height);
    this.bindPicture(prog, camera, "image", 0);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
  }

  /** The canvas's pixels, top row first, RGBA (read in the same task as the draw). */
  read() {
    const gl = this.gl, w = this.canvas.width, h = this.canvas.height;
    const rows = new Uint8Array(w * h * 4);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, rows);
    const out = new Uint8Array(w * h * 4);
    for (let y = 0; y < h; y++) out.set(rows.subarray((h - 1 - y) * w * 4, (h - y) * w * 4), y * w * 4);
    return out;
  }
}
