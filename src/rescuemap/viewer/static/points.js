// Drawing the voxels: the shader (colour schemes of rescuemap.viewer.colours) and the filter rule
// (rescuemap.viewer.view_state.visible_mask), which writes the indices of the points to draw.
import * as THREE from './three.min.js';

export const VERT = `
attribute float prob;
uniform float sizeM;
uniform float pxPerUnit;
uniform float minPx;
varying float vProb;
void main() {
  vProb = prob;
  vec4 mv = modelViewMatrix * vec4(position, 1.0);
  gl_Position = projectionMatrix * mv;
  gl_PointSize = clamp(sizeM * pxPerUnit / max(-mv.z, 1e-6), minPx, 96.0);
}`;
export const FRAG = `
uniform int scheme;
uniform int accessible;
uniform vec3 edges;
uniform vec3 c0;
uniform vec3 c1;
uniform vec3 c2;
uniform vec3 c3;
uniform float greyOffset;
uniform float greySpan;
varying float vProb;
void main() {
  if (accessible == 1 && vProb < 0.5) {
    vec2 d = gl_PointCoord - vec2(0.5);
    if (dot(d, d) > 0.25) discard;
  }
  vec3 c;
  if (scheme == 1) {
    c = vec3((greyOffset + greySpan * vProb) / 255.0);
  } else if (vProb < edges.x) { c = c0; } else if (vProb < edges.y) { c = c1; }
  else if (vProb < edges.z) { c = c2; } else { c = c3; }
  gl_FragColor = vec4(c, 1.0);
}`;

export function rgb(c) { return new THREE.Vector3(c[0] / 255, c[1] / 255, c[2] / 255); }

// The material of a layer of resolution m.resolution_m, with the colour tables col (meta.json "colours").
export function makeMaterial(m, col) {
  return new THREE.ShaderMaterial({
    vertexShader: VERT,
    fragmentShader: FRAG,
    uniforms: {
      sizeM: { value: m.resolution_m }, pxPerUnit: { value: 500 }, minPx: { value: 2 },
      scheme: { value: 0 }, accessible: { value: 0 },
      edges: { value: new THREE.Vector3(...col.band_edges) },
      c0: { value: rgb(col.four_standard[0]) }, c1: { value: rgb(col.four_standard[1]) },
      c2: { value: rgb(col.four_standard[2]) }, c3: { value: rgb(col.four_standard[3]) },
      greyOffset: { value: col.grey_offset }, greySpan: { value: col.grey_span },
    },
  });
}

// Write into idx the indices i, increasing, of the points that pass: pmin <= P <= pmax, and, with the window
// on, lying inside the box (keepInside) or outside it. All bounds inclusive, float32 values compared in
// double precision, as in Python. Returns the count and the mean and std of P over those points.
export function filterIndices(pos, prob, idx, f) {
  const lo = f.pmin;
  const hi = f.pmax;
  const [x0, x1, y0, y1, z0, z1] = f.box;
  const boxOn = f.boxOn;
  const keepInside = f.boxMode === 'inside';
  const n = prob.length;
  let k = 0;
  let s = 0;
  let ss = 0;
  for (let i = 0; i < n; i++) {
    const p = prob[i];
    if (!(p >= lo && p <= hi)) continue;
    if (boxOn) {
      const x = pos[3 * i];
      const y = pos[3 * i + 1];
      const z = pos[3 * i + 2];
      const inside = x >= x0 && x <= x1 && y >= y0 && y <= y1 && z >= z0 && z <= z1;
      if (inside !== keepInside) continue;
    }
    idx[k++] = i;
    s += p;
    ss += p * p;
  }
  const mean = k ? s / k : NaN;
  return { count: k, mean, std: k ? Math.sqrt(Math.max(0, ss / k - mean * mean)) : NaN };
}
