// Scene furniture: bounds of the layers, the robot at its scan positions, the metric grid and the axes.
// World frame REP 103 (x forward, y left, z up), metres.
import * as THREE from './three.min.js';

// Bounds {lo, hi} (metres) of the voxels and scan positions of the layers in which.
export function unionBounds(which) {
  const lo = [Infinity, Infinity, Infinity];
  const hi = [-Infinity, -Infinity, -Infinity];
  for (const L of which) {
    if (L.meta.total === 0) continue;
    for (let a = 0; a < 3; a++) {
      lo[a] = Math.min(lo[a], L.meta.bounds_min[a]);
      hi[a] = Math.max(hi[a], L.meta.bounds_max[a]);
    }
    for (const p of L.meta.positions) {
      lo[0] = Math.min(lo[0], p.x); hi[0] = Math.max(hi[0], p.x);
      lo[1] = Math.min(lo[1], p.y); hi[1] = Math.max(hi[1], p.y);
      lo[2] = Math.min(lo[2], p.z); hi[2] = Math.max(hi[2], p.z);
    }
  }
  if (!Number.isFinite(lo[0])) return { lo: [-1, -1, 0], hi: [1, 1, 1] };
  return { lo, hi };
}

export function textSprite(text) {
  const c = document.createElement('canvas');
  const ctx = c.getContext('2d');
  ctx.font = 'bold 28px sans-serif';
  const w = Math.ceil(ctx.measureText(text).width) + 16;
  c.width = w; c.height = 40;
  ctx.font = 'bold 28px sans-serif';
  ctx.fillStyle = 'rgba(12,16,26,0.75)';
  ctx.fillRect(0, 0, w, 40);
  ctx.fillStyle = '#ffb347';
  ctx.fillText(text, 8, 30);
  const tex = new THREE.CanvasTexture(c);
  tex.colorSpace = THREE.SRGBColorSpace;
  const s = new THREE.Sprite(new THREE.SpriteMaterial({ map: tex, depthTest: false, sizeAttenuation: false }));
  s.scale.set(0.035 * w / 40, 0.035, 1);
  s.renderOrder = 10;
  return s;
}

export function robotAt(p, label, current) {
  // The Mapper's body (about 0.44 x 0.38 x 0.18 m, SPEC 1) at a scan position, heading by yaw about +z;
  // the robot itself (its last position) is filled, earlier scan positions are outlines.
  const g = new THREE.Group();
  g.position.set(p.x, p.y, p.z);
  g.rotation.z = p.yaw;
  const box = new THREE.BoxGeometry(0.44, 0.38, 0.18);
  const body = new THREE.LineSegments(new THREE.EdgesGeometry(box), new THREE.LineBasicMaterial({ color: 0xffb347 }));
  g.add(body);
  if (current) {
    g.add(new THREE.Mesh(box, new THREE.MeshBasicMaterial({
      color: 0xffb347, transparent: true, opacity: 0.45, depthWrite: false })));
  }
  g.add(new THREE.ArrowHelper(new THREE.Vector3(1, 0, 0), new THREE.Vector3(0, 0, 0), 0.5, 0xffb347, 0.12, 0.08));
  const ptz = new THREE.Mesh(new THREE.BoxGeometry(0.06, 0.06, 0.06), new THREE.MeshBasicMaterial({ color: 0xffe0a0 }));
  ptz.position.set(0.30, 0, 0.145);
  g.add(ptz);
  const s = textSprite(label);
  s.position.set(0, 0, 0.35);
  g.add(s);
  return g;
}

// A 1 m grid on z = 0 covering the layers, and axes of 1 m at the origin drawn over the map.
export function buildGrid(layers) {
  const { lo, hi } = unionBounds(layers);
  const g = new THREE.Group();
  const half = Math.ceil(Math.max(hi[0] - lo[0], hi[1] - lo[1]) / 2) + 1;
  const cx = Math.round((lo[0] + hi[0]) / 2);
  const cy = Math.round((lo[1] + hi[1]) / 2);
  const grid = new THREE.GridHelper(2 * half, 2 * half, 0x56627e, 0x3a4560);
  grid.rotation.x = Math.PI / 2;  // GridHelper lies in x-z; ours lies in x-y (z up)
  grid.position.set(cx, cy, 0);
  g.add(grid);
  const axes = new THREE.AxesHelper(1.0);  // drawn over the map, so the frame is always visible
  axes.material.depthTest = false;
  axes.renderOrder = 5;
  g.add(axes);
  return g;
}
