// The page compositor's shaders (GLSL ES 3.00), for compose.js: the PTZ alone (WARP), the PTZ with the
// omni fill (PREDICTIVE) and one picture as it is (PLAIN), each for the kinds of pictures it samples.

// Triangles in the output's pixel-edge coordinates (0..width, 0..height, y down).
export const VERTEX = `#version 300 es
in vec2 corner;
uniform vec2 outSize;
void main() { gl_Position = vec4(corner.x / outSize.x * 2.0 - 1.0, 1.0 - corner.y / outSize.y * 2.0, 0.0, 1.0); }`;

// Pixel (x, y) of the output, y down, centres at integers: gl_FragCoord has y up and centres at .5.
export const PIXEL = `
uniform vec2 outSize;
vec2 outputPixel() { return vec2(gl_FragCoord.x - 0.5, outSize.y - gl_FragCoord.y - 0.5); }`;

/**
 * How a picture is held: RGBA (an image), or a decoded video frame's planes, NV12's way (Y, and U and V
 * side by side), converted to RGB where they are sampled: BT.601, limited range, as the ground's decoder
 * converts them (libswscale's default).
 * @typedef {"rgba" | "nv12"} PictureKind
 */
export const YUV = `
vec3 fromYuv(float y, float u, float v) {
  float l = 1.164383 * (y * 255.0 - 16.0);
  u = u * 255.0 - 128.0; v = v * 255.0 - 128.0;
  return clamp(vec3(l + 1.596027 * v, l - 0.391762 * u - 0.812968 * v, l + 2.017232 * u) / 255.0, 0.0, 1.0);
}`;

/**
 * GLSL for sampling ``name``'s picture of ``kind``: its samplers and ``vec3 {name}Colour(vec2 t)``.
 * @param {string} name
 * @param {PictureKind} kind
 */
export function sampler(name, kind) {
  if (kind === "rgba") return `uniform sampler2D ${name}0;
vec3 ${name}Colour(vec2 t) { return texture(${name}0, t).rgb; }`;
  return `uniform sampler2D ${name}0, ${name}1;
vec3 ${name}Colour(vec2 t) { vec2 c = texture(${name}1, t).rg; return fromYuv(texture(${name}0, t).r, c.x, c.y); }`;
}

// A bilinear sample at pixel (u, v) of the PTZ picture, whose outside is black (cv2's BORDER_CONSTANT).
export const SAMPLE = `
vec3 ptzBlackBorder(vec2 size, vec2 uv) {
  vec2 inside = clamp(uv + 1.0, 0.0, 1.0) * clamp(size - uv, 0.0, 1.0);
  return ptzColour((uv + 0.5) / size) * inside.x * inside.y;
}`;

/** @param {PictureKind} ptz @param {PictureKind} omni */
export const PREDICTIVE_SHARED = (ptz, omni) => `
${PIXEL}
${YUV}
${sampler("ptz", ptz)}
${sampler("omni", omni)}
${SAMPLE}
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
  bool back = twoLenses && o.z < 0.0;  // one lens evaluated, with the other's parameters where it sees
  vec3 uv = lens(back ? backFromOmni * o : o, back ? backK : frontK, back ? backD : frontD,
                 back ? backField : frontField);
  return back ? vec3(uv.x + frontField.x, uv.y, uv.z) : uv;
}

// The PTZ's part: its picture moved to the display attitude, and its weight against the omni.
vec3 ptzPart(vec2 p, out float weight) {
  vec3 h = outToPtz * vec3(p, 1.0);
  vec2 src = h.xy / h.z;
  vec4 edges = vec4(src.x + 0.5, ptzSize.x - 0.5 - src.x, src.y + 0.5, ptzSize.y - 0.5 - src.y);
  bool ptzIn = h.z > 1e-12 && min(min(edges.x, edges.y), min(edges.z, edges.w)) > 0.0;
  weight = 0.0;  // where the omni sees too: feathered along the edges that show
  if (ptzIn) {
    vec4 far = mix(vec4(1e9), edges, edgesShown);
    float nearest = min(min(far.x, far.y), min(far.z, far.w));
    weight = any(greaterThan(edgesShown, vec4(0.5))) ? clamp(nearest * featherScale, 0.0, 1.0) : 1.0;
  }
  return h.z > 1e-12 ? ptzBlackBorder(ptzSize, src) : vec3(0.0);
}`;

// SwiftShader runs every instruction of a shader for every pixel, branches or not: the PTZ alone is its
// own program, drawn where the PTZ covers a cell at full weight; the omni's is drawn only on the rest.
/** @param {PictureKind} ptz @param {PictureKind} omni */
export const WARP = (ptz, omni) => `#version 300 es
precision highp float;
${PREDICTIVE_SHARED(ptz, omni)}
void main() {
  float weight;
  colour = vec4(ptzPart(outputPixel(), weight), 1.0);
}`;

/** @param {PictureKind} ptz @param {PictureKind} omni */
export const PREDICTIVE = (ptz, omni) => `#version 300 es
precision highp float;
${PREDICTIVE_SHARED(ptz, omni)}
void main() {
  vec2 p = outputPixel();
  float weight;
  vec3 warped = ptzPart(p, weight);
  vec3 o = omniPixel(outToWorld * vec3(p, 1.0));
  if (o.z < 0.5) { colour = vec4(warped, 1.0); return; }  // the PTZ right up to its edge, black beyond
  vec3 omni = min(omniColour((o.xy + 0.5) / omniSize) * gain, 1.0);
  colour = vec4(mix(omni, warped, weight), 1.0);
}`;

// The PTZ picture as it is, scaled to the output (the delayed view), or any one picture (the ceiling).
/** @param {PictureKind} kind */
export const PLAIN = (kind) => `#version 300 es
precision highp float;
${PIXEL}
${YUV}
${sampler("image", kind)}
out vec4 colour;
void main() { colour = vec4(imageColour((outputPixel() + 0.5) / outSize), 1.0); }`;
