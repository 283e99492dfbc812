// The window box in the scene: its wireframe and six drag handles, one at the centre of each face.
// Dragging a handle moves that face along its normal axis, in world metres. three.js's TransformControls is
// not vendored and moves whole objects; a face handle needs only a screen-space hit test and one plane, below.
import * as THREE from './three.min.js';

// Face k of the box [x0, x1, y0, y1, z0, z1] is box[k]: axis k >> 1, min face if k is even, max face if odd.
export const FACES = ['xmin', 'xmax', 'ymin', 'ymax', 'zmin', 'zmax'];
const DIAMETER_PX = 16;
const TOUCH_SLACK_PX = 10;  // a finger covers more than the handle: touches hit from further away
const HANDLE_COLOUR = 0xffffff;
const HOVER_COLOUR = 0x00e5ff;  // cyan: none of the map's colours, the robot's orange or the pick marker's magenta
// Below this sine of the angle between an axis and the line of sight (about 11.5 degrees) a pixel of drag
// moves the face by more than five times as much as across the screen, and the handles of that axis crowd
// the others at the box's centre (front and side views look 8.5 degrees off their axis): they are hidden.
const MIN_AXIS_SINE = 0.2;

function discTexture() {
  // white disc in a dark ring: the ring keeps the handle visible over white voxels (grey scheme), the
  // white centre takes the hover tint (SpriteMaterial multiplies the texture by its colour)
  const c = document.createElement('canvas');
  c.width = 64; c.height = 64;
  const ctx = c.getContext('2d');
  ctx.beginPath();
  ctx.arc(32, 32, 30, 0, 2 * Math.PI);
  ctx.fillStyle = 'rgb(12, 16, 26)';
  ctx.fill();
  ctx.beginPath();
  ctx.arc(32, 32, 23, 0, 2 * Math.PI);
  ctx.fillStyle = '#ffffff';
  ctx.fill();
  const tex = new THREE.CanvasTexture(c);
  tex.colorSpace = THREE.SRGBColorSpace;
  return tex;
}

// A CSS resize cursor along the screen direction (dx, dy) (y down) of a handle's axis.
function resizeCursor(dx, dy) {
  const a = ((Math.atan2(-dy, dx) * 180) / Math.PI + 180) % 180;  // 0 = horizontal, 90 = vertical
  if (a < 22.5 || a >= 157.5) return 'ew-resize';
  if (a < 67.5) return 'nesw-resize';
  if (a < 112.5) return 'ns-resize';
  return 'nwse-resize';
}

export class WindowBox {
  // opts: camera, canvas (the renderer's element), controls (OrbitControls), getBox() and isOn() (the page
  // state), limits() ({lo: [x, y, z], hi: [x, y, z], gap}: the map's box and the least max - min),
  // viewportAt(clientX, clientY) ({x, w, h} in canvas pixels), onDrag(face, value), requestRender().
  constructor(scene, opts) {
    this.o = opts;
    this.group = new THREE.Group();
    this.wire = new THREE.Box3Helper(new THREE.Box3(), 0xffffff);
    this.group.add(this.wire);
    const tex = discTexture();
    this.handles = FACES.map(() => {
      const s = new THREE.Sprite(new THREE.SpriteMaterial({
        map: tex, color: HANDLE_COLOUR, depthTest: false, depthWrite: false, sizeAttenuation: false }));
      s.renderOrder = 15;  // over the map and the axes: a handle is never hidden behind voxels
      this.group.add(s);
      return s;
    });
    this.hovered = -1;
    this.drag = null;
    this.group.visible = false;
    scene.add(this.group);
    this.listen();
  }

  // Place the wireframe and the handles on the page's box; call after each change of the box or its switch.
  sync() {
    const b = this.o.getBox();
    this.group.visible = this.o.isOn();
    this.wire.box.min.set(b[0], b[2], b[4]);
    this.wire.box.max.set(b[1], b[3], b[5]);
    const c = [(b[0] + b[1]) / 2, (b[2] + b[3]) / 2, (b[4] + b[5]) / 2];
    this.handles.forEach((s, k) => {
      const p = c.slice();
      p[k >> 1] = b[k];
      s.position.set(p[0], p[1], p[2]);
    });
    if (!this.group.visible) this.setHover(-1);
  }

  // Before drawing a viewport of height h px: handles DIAMETER_PX across, edge-on ones hidden.
  beforeRender(h) {
    const cam = this.o.camera;
    // a sprite without size attenuation spans scale / tan(fov / 2) of the half height
    const scale = (2 * DIAMETER_PX * Math.tan(THREE.MathUtils.degToRad(cam.fov / 2))) / h;
    this.handles.forEach((s, k) => {
      const f = k === this.hovered || (this.drag && this.drag.face === k) ? 1.35 : 1;
      s.scale.set(scale * f, scale * f, 1);
      s.visible = this.axisSine(k) >= MIN_AXIS_SINE;
    });
  }

  axisSine(k) {
    const v = this.handles[k].position.clone().sub(this.o.camera.position).normalize();
    const a = v.getComponent(k >> 1);
    return Math.sqrt(Math.max(0, 1 - a * a));
  }

  // The viewport under the pointer, with the camera's aspect set to it; null off the canvas.
  viewport(e) {
    const rect = this.o.canvas.getBoundingClientRect();
    const vp = this.o.viewportAt(e.clientX, e.clientY);
    const cam = this.o.camera;
    cam.aspect = vp.w / vp.h;
    cam.updateProjectionMatrix();
    return { ...vp, left: rect.left + vp.x, top: rect.top };
  }

  // Client pixel position of handle k in viewport vp, or null when it is behind the camera.
  screenOf(k, vp) {
    const v = this.handles[k].position.clone().project(this.o.camera);
    if (v.z > 1 || v.z < -1) return null;
    return [vp.left + ((v.x + 1) / 2) * vp.w, vp.top + ((1 - v.y) / 2) * vp.h, v.z];
  }

  // The handle under the pointer: the nearest on screen within its radius, the nearer to the eye on a tie.
  hit(e) {
    if (!this.group.visible) return -1;
    const vp = this.viewport(e);
    const reach = DIAMETER_PX / 2 + 2 + (e.pointerType === 'touch' ? TOUCH_SLACK_PX : 0);
    let best = -1;
    let bestD = Infinity;
    let bestZ = Infinity;
    for (let k = 0; k < 6; k++) {
      if (this.axisSine(k) < MIN_AXIS_SINE) continue;
      const p = this.screenOf(k, vp);
      if (!p) continue;
      const d = Math.hypot(p[0] - e.clientX, p[1] - e.clientY);
      if (d > reach) continue;
      if (d < bestD - 0.5 || (Math.abs(d - bestD) <= 0.5 && p[2] < bestZ)) { best = k; bestD = d; bestZ = p[2]; }
    }
    return best;
  }

  ray(e, vp) {
    const ndc = new THREE.Vector2(((e.clientX - vp.left) / vp.w) * 2 - 1, -((e.clientY - vp.top) / vp.h) * 2 + 1);
    const r = new THREE.Raycaster();
    r.setFromCamera(ndc, this.o.camera);
    return r.ray;
  }

  // Where the pointer's ray meets the drag plane, as a coordinate along the dragged axis (metres).
  axisCoordinate(e) {
    const d = this.drag;
    const hit = this.ray(e, d.vp).intersectPlane(d.plane, new THREE.Vector3());
    return hit ? hit.getComponent(d.face >> 1) : null;
  }

  // Highlight handle k (-1: none) and show a resize cursor along its axis on screen; e: the pointer event.
  setHover(k, e = null) {
    if (k === this.hovered) return;
    if (this.hovered >= 0) this.handles[this.hovered].material.color.setHex(HANDLE_COLOUR);
    this.hovered = k;
    if (k >= 0) this.handles[k].material.color.setHex(HOVER_COLOUR);
    this.o.canvas.style.cursor = k >= 0 && e ? this.cursorFor(k, e) : '';
    this.o.requestRender();
  }

  cursorFor(k, e) {
    const vp = this.viewport(e);
    const p = this.screenOf(k, vp);
    const q = this.handles[k].position.clone();
    q.setComponent(k >> 1, q.getComponent(k >> 1) + 0.1);
    const v = q.project(this.o.camera);
    if (!p) return 'move';
    return resizeCursor(vp.left + ((v.x + 1) / 2) * vp.w - p[0], vp.top + ((1 - v.y) / 2) * vp.h - p[1]);
  }

  start(e, k) {
    const vp = this.viewport(e);
    const cam = this.o.camera;
    const axis = new THREE.Vector3();
    axis.setComponent(k >> 1, 1);
    const p = this.handles[k].position.clone();
    // the plane through the handle that contains the axis and faces the eye the most: the pointer's ray
    // meets it at a shallow angle only when the axis points at the eye, and those handles are hidden
    const view = p.clone().sub(cam.position);
    const normal = view.sub(axis.clone().multiplyScalar(view.dot(axis))).normalize();
    this.drag = { face: k, pointerId: e.pointerId, vp, plane: new THREE.Plane().setFromNormalAndCoplanarPoint(normal, p),
      value0: this.o.getBox()[k], t0: 0, lastMove: performance.now() };
    const t0 = this.axisCoordinate(e);
    if (t0 === null) { this.drag = null; return false; }
    this.drag.t0 = t0;
    this.o.controls.enabled = false;  // no orbit, pan, zoom or arrow keys until the handle is let go
    this.o.canvas.setPointerCapture(e.pointerId);
    this.setHover(k, e);
    return true;
  }

  // Milliseconds since the dragged handle last moved (Infinity without a drag): how long the drag has paused.
  stillFor() {
    return this.drag ? performance.now() - this.drag.lastMove : Infinity;
  }

  move(e) {
    const d = this.drag;
    d.lastMove = performance.now();
    const t = this.axisCoordinate(e);
    if (t === null) return;
    const k = d.face;
    const a = k >> 1;
    const { lo, hi, gap } = this.o.limits();
    const b = this.o.getBox();
    let v = Math.min(hi[a], Math.max(lo[a], d.value0 + (t - d.t0)));
    // min < max wins over the map's bounds: a box typed outside the map keeps a positive size
    if (k & 1) v = Math.max(v, b[k - 1] + gap); else v = Math.min(v, b[k + 1] - gap);
    v = Math.round(v * 1000) / 1000;  // millimetres, as the fields show it
    if (v !== b[k]) this.o.onDrag(k, v);
  }

  end(e) {
    const canvas = this.o.canvas;
    if (canvas.hasPointerCapture(e.pointerId)) canvas.releasePointerCapture(e.pointerId);
    this.drag = null;
    this.o.controls.enabled = true;
    // a finger has no hover: the highlight goes with it
    const still = e.type === 'pointercancel' || e.pointerType === 'touch' ? -1 : this.hit(e);
    this.setHover(still, e);
    this.o.requestRender();
  }

  // Capture-phase listeners on the window run before OrbitControls' and the page's own listeners on the
  // canvas: a press on a handle stops there, so the camera never sees it and no point is picked.
  listen() {
    const canvas = this.o.canvas;
    const mine = (e) => { e.stopPropagation(); e.preventDefault(); };
    window.addEventListener('pointerdown', (e) => {
      if (e.target !== canvas || this.drag || !e.isPrimary || e.button !== 0) return;
      const k = this.hit(e);
      if (k >= 0 && this.start(e, k)) {
        mine(e);
        canvas.focus({ preventScroll: true });  // as a click on the map would: the shortcuts are live
      }
    }, true);
    window.addEventListener('pointermove', (e) => {
      if (this.drag) {
        if (e.pointerId === this.drag.pointerId) { mine(e); this.move(e); }
        return;
      }
      if (e.buttons === 0 && e.target === canvas) this.setHover(this.hit(e), e);
      else if (e.target !== canvas) this.setHover(-1);
    }, true);
    const up = (e) => {
      if (this.drag && e.pointerId === this.drag.pointerId) { mine(e); this.end(e); }
    };
    window.addEventListener('pointerup', up, true);
    window.addEventListener('pointercancel', up, true);
    canvas.addEventListener('pointerleave', () => { if (!this.drag) this.setHover(-1); });
  }
}
