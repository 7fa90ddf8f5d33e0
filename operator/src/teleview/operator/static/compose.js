// The page's compositor: the ground's ``predictive`` mode (teleview.ground.compositor) per pixel in
// WebGL2, at the canvas's size. The PTZ picture is moved by its homography to the display attitude and
// feathered along the edges that show; where it has not seen, each pixel's ray goes through the full
// dual-fisheye model into the omni picture (no undistortion, no crop), gain-matched to the PTZ. ``P``'s
// delayed view is the PTZ picture as it is. The geometry of each view comes from the ground (the
// attitudes, intrinsics and gains); this module does the per-pixel work only.

import { apply, inverse, multiply, ptzHomography, transpose, visibleEdges } from "./geometry.js";
import { PLAIN, PREDICTIVE, VERTEX, WARP } from "./shaders.js";

/** @typedef {import("./shaders.js").PictureKind} PictureKind */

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
 *            plane: null | {normal: Vec3, distanceM: number}, gainBgr: Vec3},
 *            moved?: null | {capture: Vec3, normal: Vec3, distanceM: number}}} View
 */

/** The page has no WebGL2 (or it was lost): it falls back to the ground's composite. */
export class CompositorUnavailable extends Error {}

/** Output pixels per side of a cell for which the omni is drawn or not. */
const CELL_PX = 32;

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

/**
 * The canvas in cells of CELL_PX: those where the PTZ has full weight at every pixel (its four corner
 * pixels do: the set of such pixels is convex, the PTZ's frame inset by the feather and moved by a
 * homography), and the rest, where the omni is drawn. Each is a list of boxes (x0, y0, x1, y1), rows of
 * neighbouring cells merged.
 * @param {Mat3} toPtz output pixels to captured ones
 * @param {[number, number]} ptzSize
 * @param {boolean[]} shown the PTZ edges that show (left, right, top, bottom)
 * @param {number} featherScale
 * @param {[number, number]} size
 * @returns {[number[], number[]]}
 */
export function ptzCells(toPtz, ptzSize, shown, featherScale, size) {
  const [w, h] = size, [pw, ph] = ptzSize;
  const anyShown = shown.some(Boolean);
  const full = (/** @type {number} */ x, /** @type {number} */ y) => {
    const [u, v, z] = apply(toPtz, [x, y, 1]);
    if (!(z > 1e-12)) return false;
    const sx = u / z, sy = v / z, edges = [sx + 0.5, pw - 0.5 - sx, sy + 0.5, ph - 0.5 - sy];
    if (Math.min(...edges) <= 0) return false;
    return !anyShown || Math.min(...edges.map((e, i) => (shown[i] ? e : 1e9))) * featherScale >= 1;
  };
  /** @type {number[]} */
  const ptz = [], omni = [];
  for (let y0 = 0; y0 < h; y0 += CELL_PX) {
    const y1 = Math.min(h, y0 + CELL_PX);
    let runStart = 0, runFull = null;
    for (let x0 = 0; x0 <= w; x0 += CELL_PX) {
      const x1 = Math.min(w, x0 + CELL_PX);
      const isFull = x0 < w ? full(x0, y0) && full(x1 - 1, y0) && full(x0, y1 - 1) && full(x1 - 1, y1 - 1) : null;
      if (isFull !== runFull) {
        if (runFull !== null && x0 > runStart) (runFull ? ptz : omni).push(runStart, y0, x0, y1);
        runStart = x0;
        runFull = isFull;
      }
    }
  }
  return [ptz, omni];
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
      premultipliedAlpha: false, preserveDrawingBuffer: false });
    if (!gl) throw new CompositorUnavailable("this browser has no WebGL2");
    this.gl = gl;
    this.canvas = canvas;
    /** @type {Map<string, WebGLProgram>} each shader for the kinds of pictures it samples */
    this.programs = new Map();
    this.corners = gl.createBuffer();
    /** How much of the last view the omni was drawn on (its cells' share of the canvas). */
    this.omniShare = 0;
    /** @type {Record<string, {kind: PictureKind, textures: WebGLTexture[], width: number, height: number} | undefined>} */
    this.pictures = {};
    /** @type {Map<string, Uint8Array>} each camera's chroma, interleaved */
    this.chroma = new Map();
    /** @type {Map<WebGLProgram, Map<string, WebGLUniformLocation | null>>} */
    this.locations = new Map();
    gl.bindVertexArray(gl.createVertexArray());
  }

  /**
   * ``camera``'s picture of ``kind`` and size, its textures made (again) if it had none of these.
   * @param {string} camera @param {PictureKind} kind @param {number} width @param {number} height
   */
  picture(camera, kind, width, height) {
    const gl = this.gl;
    let picture = this.pictures[camera];
    const planes = kind === "rgba" ? 1 : 2;
    if (!picture || picture.kind !== kind) {
      for (const texture of picture ? picture.textures : []) gl.deleteTexture(texture);
      const textures = Array.from({ length: planes }, () => {
        const texture = /** @type {WebGLTexture} */ (gl.createTexture());
        gl.bindTexture(gl.TEXTURE_2D, texture);
        for (const [name, value] of [[gl.TEXTURE_MIN_FILTER, gl.LINEAR], [gl.TEXTURE_MAG_FILTER, gl.LINEAR],
          [gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE], [gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE]])
          gl.texParameteri(gl.TEXTURE_2D, name, value);
        return texture;
      });
      picture = this.pictures[camera] = { kind, textures, width, height };
    }
    picture.width = width;
    picture.height = height;
    return picture;
  }

  /**
   * A camera's newest picture as an image (an ImageBitmap, a VideoFrame: the caller closes it).
   * @param {string} camera
   * @param {TexImageSource} source
   * @param {number} width
   * @param {number} height
   */
  upload(camera, source, width, height) {
    const gl = this.gl, picture = this.picture(camera, "rgba", width, height);
    gl.bindTexture(gl.TEXTURE_2D, picture.textures[0]);
    gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, false);
    gl.pixelStorei(gl.UNPACK_PREMULTIPLY_ALPHA_WEBGL, false);
    gl.pixelStorei(gl.UNPACK_COLORSPACE_CONVERSION_WEBGL, gl.NONE);
    gl.pixelStorei(gl.UNPACK_ROW_LENGTH, 0);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA8, gl.RGBA, gl.UNSIGNED_BYTE, source);
  }

  /**
   * A camera's newest picture as a decoded frame's planes (VideoFrame.copyTo's bytes and layout): its luma
   * in one texture and its chroma in another, U and V side by side (I420's two chroma planes are
   * interleaved here first: each pixel drawn then samples two textures, not three, which SwiftShader
   * draws about 15 % faster), converted to RGB where the shaders sample them.
   * @param {string} camera
   * @param {"i420" | "nv12"} kind
   * @param {Uint8Array} bytes
   * @param {PlaneLayout[]} layout
   * @param {number} width
   * @param {number} height
   */
  uploadPlanes(camera, kind, bytes, layout, width, height) {
    const gl = this.gl, picture = this.picture(camera, "nv12", width, height);
    const cw = Math.ceil(width / 2), ch = Math.ceil(height / 2);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 1);
    gl.bindTexture(gl.TEXTURE_2D, picture.textures[0]);
    gl.pixelStorei(gl.UNPACK_ROW_LENGTH, layout[0].stride);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.R8, width, height, 0, gl.RED, gl.UNSIGNED_BYTE, bytes, layout[0].offset);
    gl.bindTexture(gl.TEXTURE_2D, picture.textures[1]);
    if (kind === "i420") {
      gl.pixelStorei(gl.UNPACK_ROW_LENGTH, 0);
      gl.texImage2D(gl.TEXTURE_2D, 0, gl.RG8, cw, ch, 0, gl.RG, gl.UNSIGNED_BYTE, this.interleaved(camera, bytes, layout, cw, ch));
    } else {
      gl.pixelStorei(gl.UNPACK_ROW_LENGTH, layout[1].stride / 2);
      gl.texImage2D(gl.TEXTURE_2D, 0, gl.RG8, cw, ch, 0, gl.RG, gl.UNSIGNED_BYTE, bytes, layout[1].offset);
    }
    gl.pixelStorei(gl.UNPACK_ROW_LENGTH, 0);
    gl.pixelStorei(gl.UNPACK_ALIGNMENT, 4);
  }

  /**
   * I420's U and V planes as one, U and V side by side (kept per camera, reused).
   * @param {string} camera @param {Uint8Array} bytes @param {PlaneLayout[]} layout
   * @param {number} cw @param {number} ch
   */
  interleaved(camera, bytes, layout, cw, ch) {
    let uv = this.chroma.get(camera);
    if (!uv || uv.length !== 2 * cw * ch) this.chroma.set(camera, (uv = new Uint8Array(2 * cw * ch)));
    const [u, v] = [layout[1], layout[2]];
    for (let y = 0; y < ch; y++) {
      const ru = u.offset + y * u.stride, rv = v.offset + y * v.stride, row = 2 * cw * y;
      for (let x = 0; x < cw; x++) {
        uv[row + 2 * x] = bytes[ru + x];
        uv[row + 2 * x + 1] = bytes[rv + x];
      }
    }
    return uv;
  }

  /**
   * The program ``kind`` for the pictures it would sample now (made on first use).
   * @param {"predictive" | "warp" | "plain"} kind
   * @param {string} camera for ``plain``: the picture it shows
   */
  program(kind, camera = "ptz") {
    const of = (/** @type {string} */ c) => this.pictures[c]?.kind ?? "rgba";
    const key = kind === "plain" ? `plain ${of(camera)}` : `${kind} ${of("ptz")} ${of("omni")}`;
    let made = this.programs.get(key);
    if (!made) {
      const source = kind === "plain" ? PLAIN(of(camera)) : (kind === "warp" ? WARP : PREDICTIVE)(of("ptz"), of("omni"));
      made = program(this.gl, source);
      this.programs.set(key, made);
    }
    return made;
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
    picture.textures.forEach((texture, i) => {
      gl.activeTexture(gl.TEXTURE0 + unit + i);
      gl.bindTexture(gl.TEXTURE_2D, texture);
      gl.uniform1i(this.where(prog, `${sampler}${i}`), unit + i);
    });
    return picture;
  }

  /** Draw ``view`` over the whole canvas. @param {View} view */
  draw(view) {
    const gl = this.gl, size = /** @type {[number, number]} */ ([this.canvas.width, this.canvas.height]);
    gl.viewport(0, 0, size[0], size[1]);
    if (view.mode === "delayed") {
      this.drawPlain("ptz");
      return;
    }
    const ptz = this.pictures.ptz;
    if (!ptz) throw new RangeError("no ptz picture to draw");
    const g = ptzHomography(view.kOut, view.rDisplay, view.rCapture, view.kCap, view.moved ?? null);
    const toPtz = inverse(g);
    const shown = visibleEdges(g, [ptz.width, ptz.height], size);
    const featherScale = view.kOut[0] / view.kCap[0] / view.featherPx;
    const omni = view.omni !== null && this.has("omni") ? view.omni : null;
    const [full, rest] = omni ? ptzCells(toPtz, [ptz.width, ptz.height], shown, featherScale, size)
      : [[0, 0, size[0], size[1]], []];
    let area = 0;
    for (let i = 0; i < rest.length; i += 4) area += (rest[i + 2] - rest[i]) * (rest[i + 3] - rest[i + 1]);
    this.omniShare = area / (size[0] * size[1]);
    for (const [kind, cells] of /** @type {["warp" | "predictive", number[]][]} */ ([["warp", full], ["predictive", rest]])) {
      if (!cells.length) continue;
      const prog = this.program(kind);
      gl.useProgram(prog);
      const at = (/** @type {string} */ name) => this.where(prog, name);
      gl.uniform2f(at("outSize"), size[0], size[1]);
      this.bindPicture(prog, "ptz", "ptz", 0);
      gl.uniform2f(at("ptzSize"), ptz.width, ptz.height);
      gl.uniformMatrix3fv(at("outToPtz"), false, columns(toPtz));
      gl.uniform4fv(at("edgesShown"), shown.map((s) => (s ? 1 : 0)));
      gl.uniform1f(at("featherScale"), featherScale);
      if (kind === "predictive" && omni) this.omniUniforms(prog, view, omni);
      this.drawCells(prog, cells);
    }
  }

  /** Boxes (x0, y0, x1, y1 in pixel edges, one after another) as two triangles each.
   * @param {WebGLProgram} prog @param {number[]} boxes */
  drawCells(prog, boxes) {
    const gl = this.gl, corners = new Float32Array((boxes.length / 4) * 12);
    for (let i = 0, j = 0; i < boxes.length; i += 4, j += 12) {
      const [x0, y0, x1, y1] = boxes.slice(i, i + 4);
      corners.set([x0, y0, x1, y0, x0, y1, x0, y1, x1, y0, x1, y1], j);
    }
    gl.bindBuffer(gl.ARRAY_BUFFER, this.corners);
    gl.bufferData(gl.ARRAY_BUFFER, corners, gl.STREAM_DRAW);
    const where = gl.getAttribLocation(prog, "corner");
    gl.enableVertexAttribArray(where);
    gl.vertexAttribPointer(where, 2, gl.FLOAT, false, 0, 0);
    gl.drawArrays(gl.TRIANGLES, 0, corners.length / 2);
  }

  /**
   * @param {WebGLProgram} prog
   * @param {View} view
   * @param {NonNullable<View["omni"]>} omni
   */
  omniUniforms(prog, view, omni) {
    const gl = this.gl, at = (/** @type {string} */ name) => this.where(prog, name);
    const picture = this.bindPicture(prog, "omni", "omni", 3);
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
    const gl = this.gl, prog = this.program("plain", camera);
    gl.viewport(0, 0, this.canvas.width, this.canvas.height);
    gl.useProgram(prog);
    gl.uniform2f(this.where(prog, "outSize"), this.canvas.width, this.canvas.height);
    this.bindPicture(prog, camera, "image", 0);
    this.drawCells(prog, [0, 0, this.canvas.width, this.canvas.height]);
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
