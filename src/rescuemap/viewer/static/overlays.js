// The analysis drawn over the maps (rescuemap.viewer.overlays): squares for the cells of the 2D map and of the
// costmap, coloured from the palettes Python sends, and the voids as boxes with their rank, volume, centroid
// and the free voxel to look from. World frame REP 103, metres. Every layer starts hidden.
import * as THREE from './three.min.js';
import { textSprite } from './scene.js';
import { fetchBinary, parseLayer } from './wire.js';

export const KINDS = ['map2d', 'traversability'];

const VERT = `
attribute vec3 colour;
uniform float sizeM;
uniform float pxPerUnit;
uniform float fixedPx;
varying vec3 vColour;
void main() {
  vColour = colour;
  vec4 mv = modelViewMatrix * vec4(position, 1.0);
  gl_Position = projectionMatrix * mv;
  gl_PointSize = fixedPx > 0.0 ? fixedPx : clamp(sizeM * pxPerUnit / max(-mv.z, 1e-6), 2.0, 96.0);
}`;
// The colour as sent (sRGB), written as is: the maps' shader does the same, so the tests read back the table.
const FRAG = `
varying vec3 vColour;
void main() { gl_FragColor = vec4(vColour, 1.0); }`;

function material(sizeM, fixedPx = 0) {
  return new THREE.ShaderMaterial({
    vertexShader: VERT,
    fragmentShader: FRAG,
    uniforms: { sizeM: { value: sizeM }, pxPerUnit: { value: 500 }, fixedPx: { value: fixedPx } },
  });
}

function points(pos, colours, mat) {
  const geom = new THREE.BufferGeometry();
  geom.setAttribute('position', new THREE.BufferAttribute(pos, 3));
  geom.setAttribute('colour', new THREE.BufferAttribute(colours, 3));
  const p = new THREE.Points(geom, mat);
  p.frustumCulled = false;
  return p;
}

const rgb01 = (c) => [c[0] / 255, c[1] / 255, c[2] / 255];
const hex = (c) => (c[0] << 16) | (c[1] << 8) | c[2];

// The voids: box edges, a label of rank and volume, a centroid marker, and a dashed line to look_from.
function voidGroup(voids, pal) {
  const g = new THREE.Group();
  const lines = new THREE.LineBasicMaterial({ color: hex(pal.void), depthTest: false });
  const dashed = new THREE.LineDashedMaterial({ color: hex(pal.look_from), dashSize: 0.05, gapSize: 0.04, depthTest: false });
  const centres = new Float32Array(3 * voids.length);
  const looks = [];
  voids.forEach((v, k) => {
    const lo = v.bbox_min_m;
    const hi = v.bbox_max_m;
    const box = new THREE.BoxGeometry(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
    const edges = new THREE.LineSegments(new THREE.EdgesGeometry(box), lines);
    edges.position.set((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2);
    edges.renderOrder = 8;
    g.add(edges);
    centres.set(v.centroid_m, 3 * k);
    const s = textSprite(`${v.rank}: ${v.volume_m3.toFixed(3)} m³`);
    s.position.set(hi[0], hi[1], hi[2]);
    g.add(s);
    if (v.look_from_m) {
      const geom = new THREE.BufferGeometry().setFromPoints([
        new THREE.Vector3(...v.look_from_m), new THREE.Vector3(...v.centroid_m)]);
      const line = new THREE.Line(geom, dashed);
      line.computeLineDistances();
      line.renderOrder = 8;
      g.add(line);
      looks.push(...v.look_from_m);
    }
  });
  const mark = (pos, c) => {
    const n = pos.length / 3;
    const col = new Float32Array(3 * n);
    for (let i = 0; i < n; i++) col.set(rgb01(c), 3 * i);
    const m = material(0, 12);
    m.depthTest = false;
    const p = points(pos, col, m);
    p.renderOrder = 9;
    return p;
  };
  if (voids.length) g.add(mark(centres, pal.void));
  if (looks.length) g.add(mark(new Float32Array(looks), pal.look_from));
  g.visible = false;
  return { group: g, centres };
}

// Load /api/analysis.json and the layers of cells into scene; returns what the page and the hooks need.
export async function loadOverlays(scene) {
  const res = await fetch('/api/analysis.json');
  if (!res.ok) throw new Error(`/api/analysis.json: HTTP ${res.status}`);
  const info = await res.json();
  const out = { info, layers: {}, voids: null };
  for (const kind of KINDS) {
    const data = parseLayer(await fetchBinary(`/api/analysis/${kind}.bin`));
    const n = data.prob.length;
    if (n !== info.layers[kind].count) throw new Error(`analysis ${kind}: ${n} cells, expected ${info.layers[kind].count}`);
    const table = info.palettes[kind];
    const colours = new Float32Array(3 * n);
    for (let i = 0; i < n; i++) {
      const v = Math.min(100, Math.max(0, Math.round(data.prob[i] * 100)));
      colours.set(rgb01(table[v]), 3 * i);
    }
    const p = points(data.pos, colours, material(info.layers[kind].cell_m));
    p.visible = false;
    scene.add(p);
    out.layers[kind] = { points: p, pos: data.pos, value: data.prob, count: n };
  }
  out.voids = voidGroup(info.voids, info.palettes);
  scene.add(out.voids.group);
  return out;
}

// Each frame: the size of a metre at unit distance in pixels, as the maps get it.
export function setPxPerUnit(ov, px) {
  for (const kind of KINDS) ov.layers[kind].points.material.uniforms.pxPerUnit.value = px;
}

export function setVisible(ov, kind, on) {
  if (kind === 'voids') ov.voids.group.visible = on;
  else ov.layers[kind].points.visible = on;
}

export function isVisible(ov, kind) {
  return kind === 'voids' ? ov.voids.group.visible : ov.layers[kind].points.visible;
}
