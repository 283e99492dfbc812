// rescuemap map viewer: loads the maps served by rescuemap.viewer.server and draws them with three.js.
// World frame REP 103: x forward, y left, z up; metres. The filter rules mirror rescuemap.viewer.view_state.
import * as THREE from './three.min.js';
import { filterIndices, makeMaterial, rgb } from './points.js';
import { buildGrid, robotAt, unionBounds } from './scene.js';
import { FACES, WindowBox } from './windowbox.js';
import { fetchBinary, parseLayer } from './wire.js';
import { isVisible, loadOverlays, setPxPerUnit, setVisible } from './overlays.js';

const $ = (id) => document.getElementById(id);
const T0 = performance.now();

const state = {
  scheme: 'four', accessible: false, pmin: 0, pmax: 1, boxOn: false, boxMode: 'inside',
  box: [0, 0, 0, 0, 0, 0], view: 'iso', layout: 'overlay', robots: true, grid: true,
};
const layers = [];   // {meta, pos, prob, geom, points, group, shown, shownMean, shownStd}
let meta = null;
let overlays = null;  // the analysis (overlays.js), when the server has one
const OVERLAY_KINDS = ['map2d', 'traversability', 'voids'];
let renderer, scene, camera, controls, gridGroup, windowBox, pickMarker;
let picked = null;
let renderQueued = false;
let filterQueued = false;
const api = { ready: false, error: null, timing: {}, frames: 0, pending: 0, liveUpdates: 0, live: false };
window.rescuemap = api;

// ---------- loading ----------
function setLoading(text, error = false) {
  const el = $('loading');
  el.textContent = text;
  el.classList.toggle('error', error);
  el.hidden = text === '';
}

// A progress callback for fetchBinary that shows "label: got / total MB".
const showProgress = (label) => (got, total) =>
  setLoading(`${label}: ${(got / 1e6).toFixed(1)} / ${(total / 1e6).toFixed(1)} MB`);

// ---------- layers ----------
// Layer `index`'s meta entry and wire form as one consistent pair: a map replaced between the two fetches (a live
// run) shows as counts that disagree, and both are fetched again.
async function fetchLayer(index, label) {
  for (let attempt = 0; ; attempt++) {
    const res = await fetch('/api/meta.json');
    if (!res.ok) throw new Error(`/api/meta.json: HTTP ${res.status}`);
    const fresh = await res.json();
    const m = fresh.layers[index];
    const data = parseLayer(await fetchBinary(`/api/layer/${index}.bin`, showProgress(label)));
    if (data.prob.length === m.sent && data.total === m.total) return { fresh, m, data };
    if (attempt >= 5) {
      throw new Error(`map ${index + 1}: ${data.prob.length} of ${data.total} points, expected ${m.sent} of ${m.total}`);
    }
  }
}

function robotsOf(m) {
  const robots = new THREE.Group();
  m.positions.forEach((p, k) => robots.add(robotAt(p, p.name, k === m.positions.length - 1)));
  return robots;
}

function setBounds(geom, m) {
  const lo = m.bounds_min;
  const hi = m.bounds_max;
  geom.boundingBox = new THREE.Box3(new THREE.Vector3(...lo), new THREE.Vector3(...hi));
  geom.boundingSphere = geom.boundingBox.getBoundingSphere(new THREE.Sphere());
  geom.boundingSphere.radius += m.resolution_m;
}

function dispose(group) {
  group.traverse((o) => {
    if (o.geometry) o.geometry.dispose();
    if (o.material) [o.material].flat().forEach((mat) => { if (mat.map) mat.map.dispose(); mat.dispose(); });
  });
}

function setupLayer(m, data) {
  const geom = new THREE.BufferGeometry();
  geom.setAttribute('position', new THREE.BufferAttribute(data.pos, 3));
  geom.setAttribute('prob', new THREE.BufferAttribute(data.prob, 1));
  const index = new THREE.BufferAttribute(new Uint32Array(Math.max(1, m.sent)), 1);
  index.setUsage(THREE.DynamicDrawUsage);
  geom.setIndex(index);
  setBounds(geom, m);
  const points = new THREE.Points(geom, makeMaterial(m, meta.colours));
  points.frustumCulled = false;
  const group = new THREE.Group();
  group.add(points);
  const robots = robotsOf(m);
  group.add(robots);
  scene.add(group);
  const L = { meta: m, pos: data.pos, prob: data.prob, geom, points, group, robots, visible: true,
    shown: 0, shownMean: NaN, shownStd: NaN,
    base: data, represented: m.total, windowKey: null, seq: 0, version: 0, updating: Promise.resolve() };
  layers.push(L);
  return L;
}

// ---------- filters (mirror of rescuemap.viewer.view_state.visible_mask) ----------
function refilter(L) {
  const r = filterIndices(L.pos, L.prob, L.geom.index.array, state);
  L.shown = r.count;
  L.shownMean = r.mean;
  L.shownStd = r.std;
  const attr = L.geom.index;
  attr.clearUpdateRanges();
  attr.addUpdateRange(0, Math.max(1, r.count));
  attr.needsUpdate = true;
  L.geom.setDrawRange(0, r.count);
}

function applyFilters() {
  filterQueued = false;
  layers.forEach(refilter);
  if (picked && !isShown(picked.layer, picked.index)) clearPick();
  updateBoxHelper();
  updateStatePanel();
  requestRender();
  queueWindowDetail();
}

// ---------- window detail: a decimated map, cut by the window, gets the voxels inside at full density ----------
let detailTimer = null;

function windowKey() {
  return state.boxOn ? `${state.box.join(',')}|${state.boxMode}` : null;
}

const DETAIL_DEBOUNCE_MS = 250;

let detailGen = 0;  // the latest queueing: a timer or frame of an earlier one does nothing

function queueWindowDetail() {
  if (!layers.some((L) => L.meta.decimated && L.windowKey !== windowKey())) return;
  clearTimeout(detailTimer);
  const gen = ++detailGen;
  detailTimer = setTimeout(() => detailDue(gen), DETAIL_DEBOUNCE_MS);
}

// The debounce is over: fetch, unless a handle of the box is still being moved. A frame of a million points
// takes longer than the debounce in software WebGL, so the timer alone would fire between the moves of one
// drag; the check runs in an animation frame, after the pointer moves queued behind a slow frame are handled.
function detailDue(gen) {
  requestAnimationFrame(() => {
    if (gen !== detailGen) return;
    const still = windowBox.stillFor();
    if (still < DETAIL_DEBOUNCE_MS) {
      detailTimer = setTimeout(() => detailDue(gen), DETAIL_DEBOUNCE_MS - still);
      return;
    }
    detailTimer = null;
    windowDetail();
  });
}

function useArrays(L, data, represented, key) {
  L.pos = data.pos;
  L.prob = data.prob;
  L.represented = represented;
  L.windowKey = key;
  const geom = L.geom;
  geom.setAttribute('position', new THREE.BufferAttribute(data.pos, 3));
  geom.setAttribute('prob', new THREE.BufferAttribute(data.prob, 1));
  const index = new THREE.BufferAttribute(new Uint32Array(Math.max(1, data.prob.length)), 1);
  index.setUsage(THREE.DynamicDrawUsage);
  geom.setIndex(index);
  if (picked && picked.layer === L) clearPick();
}

async function windowDetail() {
  const key = windowKey();
  const jobs = layers.filter((L) => L.meta.decimated && L.windowKey !== key).map(async (L) => {
    const seq = ++L.seq;
    if (key === null) {
      useArrays(L, L.base, L.meta.total, null);
      return;
    }
    api.pending += 1;
    try {
      const q = new URLSearchParams({ box: state.box.join(','), mode: state.boxMode });
      const url = `/api/layer/${L.meta.index}/window.bin?${q}`;
      const buf = await fetchBinary(url, showProgress(`window detail of ${L.meta.name}`));
      if (seq !== L.seq) return;  // a newer window was asked for meanwhile
      const data = parseLayer(buf);
      useArrays(L, data, data.total, key);
      setLoading('');
    } catch (err) {
      setLoading(`Window detail failed: ${err.message}`, true);
    } finally {
      api.pending -= 1;
    }
  });
  await Promise.all(jobs);
  applyStyle();
  layers.forEach(refilter);
  updateStatePanel();
  requestRender();
}

function queueFilters() {
  if (!filterQueued) {
    filterQueued = true;
    requestAnimationFrame(applyFilters);
  }
}

function isShown(L, i) {
  const idx = L.geom.index.array;
  let a = 0;
  let b = L.shown - 1;
  while (a <= b) {  // indices are written in increasing order
    const m = (a + b) >> 1;
    if (idx[m] === i) return true;
    if (idx[m] < i) a = m + 1; else b = m - 1;
  }
  return false;
}

function updateBoxHelper() {
  windowBox.sync();
}

// A drag of face k of the window box to v metres: the same state, fields and filter run as typing v.
function dragFace(k, v) {
  state.box[k] = v;
  $(`box-${FACES[k]}`).value = v;
  windowBox.sync();
  queueFilters();
}

// ---------- styling ----------
function applyStyle() {
  const col = meta.colours;
  const table = state.accessible ? col.four_accessible : col.four_standard;
  for (const L of layers) {
    const u = L.points.material.uniforms;
    u.scheme.value = state.scheme === 'grey' ? 1 : 0;
    u.accessible.value = state.accessible ? 1 : 0;
    ['c0', 'c1', 'c2', 'c3'].forEach((k, i) => u[k].value.copy(rgb(table[i])));
    const dec = Math.cbrt(Math.max(1, L.represented / Math.max(1, L.prob.length)));
    u.sizeM.value = L.meta.resolution_m * dec * (state.accessible ? col.accessible_size_factor : 1);
    u.minPx.value = state.accessible ? 4 : 2;
    L.robots.visible = state.robots;
  }
  gridGroup.visible = state.grid;
  updateLegend();
  requestRender();
}

function updateLegend() {
  const col = meta.colours;
  const el = $('legend');
  el.replaceChildren();
  const add = (tag, cls, text) => {
    const e = document.createElement(tag);
    if (cls) e.className = cls;
    if (text) e.textContent = text;
    el.appendChild(e);
    return e;
  };
  add('span', '', 'P(occupied):');
  if (state.scheme === 'grey') {
    const lo = col.grey_offset;
    const hi = col.grey_offset + col.grey_span;
    add('span', '', ' 0');
    const r = add('span', 'ramp', '');
    r.style.background = `linear-gradient(to right, rgb(${lo},${lo},${lo}), rgb(${hi},${hi},${hi}))`;
    add('span', '', '1');
  } else {
    const table = state.accessible ? col.four_accessible : col.four_standard;
    const e = col.band_edges;
    const ranges = [`[0, ${e[0]})`, `[${e[0]}, ${e[1]})`, `[${e[1]}, ${e[2]})`, `[${e[2]}, 1]`];
    table.forEach((c, i) => {
      const sw = add('span', state.accessible && i < 2 ? 'swatch round' : 'swatch', '');
      sw.style.background = `rgb(${c[0]},${c[1]},${c[2]})`;
      add('span', '', ranges[i]);
    });
  }
  add('span', 'dim', '   grid 1 m, axes x red y green z blue');
}

// ---------- camera ----------
function fitView(name) {
  const vis = layers.filter((L) => L.visible);
  const { lo, hi } = unionBounds(vis.length ? vis : layers);
  const c = new THREE.Vector3((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (lo[2] + hi[2]) / 2);
  const r = Math.max(0.5, 0.5 * Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]));
  // the bounding sphere fits the narrower of the vertical and horizontal fields of view of one viewport
  const vp = viewports()[0];
  const half = THREE.MathUtils.degToRad(camera.fov / 2);
  const halfH = Math.atan(Math.tan(half) * (vp.w / vp.h));
  const d = (1.05 * r) / Math.sin(Math.min(half, halfH));
  const dirs = {
    iso: new THREE.Vector3(1, 1, 0.9),
    top: new THREE.Vector3(-1e-3, 0, 1),
    front: new THREE.Vector3(-1, 0, 0.15),
    side: new THREE.Vector3(0, 1, 0.15),
  };
  const dir = (dirs[name] || dirs.iso).clone().normalize();
  camera.position.copy(c).addScaledVector(dir, d);
  camera.near = d / 1000;
  camera.far = d * 20;
  camera.updateProjectionMatrix();
  controls.target.copy(c);
  controls.update();
  state.view = name;
  $('view').value = name;
  requestRender();
}

// ---------- rendering ----------
function viewports() {
  const w = renderer.domElement.clientWidth;
  const h = renderer.domElement.clientHeight;
  if (state.layout === 'beside' && layers.length === 2) {
    const half = Math.floor(w / 2);
    const only = (L) => (L.visible ? [L] : []);
    return [{ x: 0, w: half, h, layers: only(layers[0]) }, { x: half, w: w - half, h, layers: only(layers[1]) }];
  }
  return [{ x: 0, w, h, layers: layers.filter((L) => L.visible) }];
}

function render() {
  renderQueued = false;
  const h = renderer.domElement.clientHeight;
  const pxPerUnit = h / (2 * Math.tan(THREE.MathUtils.degToRad(camera.fov / 2)));
  renderer.setScissorTest(true);
  for (const vp of viewports()) {
    camera.aspect = vp.w / vp.h;
    camera.updateProjectionMatrix();
    for (const L of layers) {
      L.group.visible = vp.layers.includes(L);
      L.points.material.uniforms.pxPerUnit.value = pxPerUnit;
    }
    windowBox.beforeRender(vp.h);
    if (overlays) setPxPerUnit(overlays, pxPerUnit);
    renderer.setViewport(vp.x, 0, vp.w, vp.h);
    renderer.setScissor(vp.x, 0, vp.w, vp.h);
    renderer.render(scene, camera);
  }
  api.frames += 1;
}

function requestRender() {
  if (!renderQueued) {
    renderQueued = true;
    requestAnimationFrame(render);
  }
}

function layoutChanged() {
  const beside = state.layout === 'beside' && layers.length === 2;
  fitView(state.view);  // a viewport of another shape: fit the map again
  $('divider').hidden = !beside;
  const titles = $('titles');
  titles.replaceChildren();
  if (beside) {
    layers.forEach((L, i) => {
      const d = document.createElement('div');
      d.textContent = `${L.meta.name} (${L.meta.method})`;
      d.style.left = `${25 + 50 * i}%`;
      titles.appendChild(d);
    });
  }
  requestRender();
}

// ---------- picking ----------
// The viewport under client x (the left one, or the only one, off the canvas).
function viewportAt(clientX) {
  const x = clientX - renderer.domElement.getBoundingClientRect().left;
  const vps = viewports();
  return vps.find((v) => x >= v.x && x < v.x + v.w) || vps[0];
}

function pickAt(clientX, clientY) {
  const rect = renderer.domElement.getBoundingClientRect();
  const x = clientX - rect.left;
  const y = clientY - rect.top;
  const vp = viewportAt(clientX);
  camera.aspect = vp.w / vp.h;
  camera.updateProjectionMatrix();
  const ndc = new THREE.Vector2(((x - vp.x) / vp.w) * 2 - 1, -(y / vp.h) * 2 + 1);
  const ray = new THREE.Raycaster();
  ray.setFromCamera(ndc, camera);
  let best = null;
  for (const L of vp.layers) {
    if (L.shown === 0) continue;
    // a voxel is hit when the ray passes within its drawn half-size (at least 3 px at its distance)
    const dist = camera.position.distanceTo(controls.target);
    const pxM = (2 * dist * Math.tan(THREE.MathUtils.degToRad(camera.fov / 2))) / vp.h;
    ray.params.Points.threshold = Math.max(L.points.material.uniforms.sizeM.value / 2, 3 * pxM);
    const hits = ray.intersectObject(L.points, false);
    if (hits.length && (!best || hits[0].distance < best.distance)) best = { ...hits[0], layer: L };
  }
  if (best) setPick(best.layer, best.index); else clearPick();
  requestRender();
  return picked ? { layer: layers.indexOf(picked.layer), index: picked.index } : null;
}

function setPick(L, i) {
  picked = { layer: L, index: i };
  const s = L.meta.resolution_m;
  pickMarker.scale.set(s * 1.6, s * 1.6, s * 1.6);
  pickMarker.position.set(L.pos[3 * i], L.pos[3 * i + 1], L.pos[3 * i + 2]);
  pickMarker.visible = true;
  updateStatePanel();
}

function clearPick() {
  picked = null;
  pickMarker.visible = false;
  updateStatePanel();
}

// ---------- panels ----------
const fmtInt = (v) => v.toLocaleString('en-US');
const fmtP = (v) => (v === null || Number.isNaN(v) ? '-' : v.toFixed(4));

function sentNote(L) {
  if (L.windowKey !== null) {
    return L.represented > L.prob.length ? ` (window: ${fmtInt(L.represented)}, decimated)` : ' (window, all)';
  }
  return L.meta.decimated ? ' (decimated)' : '';
}

function updateStatePanel() {
  const box = $('state-layers');
  box.replaceChildren();
  layers.forEach((L, i) => {
    const m = L.meta;
    const t = document.createElement('table');
    t.className = 'layer';
    t.id = `layer-${i}-state`;
    const cap = t.createCaption();
    cap.textContent = `${i + 1}. ${m.name}`;
    const rows = [
      ['voxels shown', `<span id="shown-${i}">${fmtInt(L.shown)}</span> / <span id="total-${i}">${fmtInt(m.total)}</span>`],
      ['sent to page', `<span id="sent-${i}">${fmtInt(L.prob.length)}</span>${sentNote(L)}`],
      ['resolution', `<span id="res-${i}">${(m.resolution_m * 100).toFixed(1)}</span> cm`],
      ['method', `<span id="method-${i}">${m.method}</span>`],
      ['P min / max', `<span id="pmin-${i}">${fmtP(m.p.min)}</span> / <span id="pmax-${i}">${fmtP(m.p.max)}</span>`],
      ['P mean ± std', `<span id="pmean-${i}">${fmtP(m.p.mean)}</span> ± <span id="pstd-${i}">${fmtP(m.p.std)}</span>`],
      ['shown P mean ± std', `<span id="spmean-${i}">${fmtP(L.shownMean)}</span> ± <span id="spstd-${i}">${fmtP(L.shownStd)}</span>`],
      // The map's preset's threshold, as rescuemap export exports it (0.7 for the default preset's maps).
      [`P > ${m.occupied_threshold} (occupied)`, `<span id="occ-${i}">${fmtInt(m.occupied)}</span>`],
      ['scan positions', `${m.positions.length}`],
    ];
    for (const [k, v] of rows) {
      const tr = t.insertRow();
      const th = document.createElement('th');
      th.textContent = k;
      tr.appendChild(th);
      tr.insertCell().innerHTML = v;  // only numbers and the escaped method name go here
    }
    box.appendChild(t);
  });
  const p = $('picked');
  if (picked) {
    const L = picked.layer;
    const i = picked.index;
    const xyz = [0, 1, 2].map((a) => L.pos[3 * i + a].toFixed(3));
    p.innerHTML = '';
    p.append(`x, y, z = `);
    const s = document.createElement('span');
    s.id = 'picked-xyz';
    s.textContent = xyz.join(', ');
    p.append(s, ' m, P = ');
    const q = document.createElement('span');
    q.id = 'picked-p';
    q.textContent = L.prob[i].toFixed(4);
    p.append(q, ` (${L.meta.name})`);
  } else {
    p.textContent = 'none (click a point)';
  }
}

function setBoxInputs() {
  ['xmin', 'xmax', 'ymin', 'ymax', 'zmin', 'zmax'].forEach((k, i) => { $(`box-${k}`).value = state.box[i]; });
}

// The box around all voxels and scan positions of the maps, to the millimetre.
function mapBox() {
  const { lo, hi } = unionBounds(layers);
  const r = Math.max(...layers.map((L) => L.meta.resolution_m)) / 2;
  const round = (v) => Math.round(v * 1000) / 1000;
  return [round(lo[0] - r), round(hi[0] + r), round(lo[1] - r), round(hi[1] + r), round(lo[2] - r), round(hi[2] + r)];
}

// Where a dragged face may go: inside the map's box, and at least one voxel (the finest map's) from its
// opposite face, so a drag never empties the box by turning it inside out.
function boxLimits() {
  const b = mapBox();
  return { lo: [b[0], b[2], b[4]], hi: [b[1], b[3], b[5]], gap: Math.min(...layers.map((L) => L.meta.resolution_m)) };
}

function boxWholeMap() {
  state.box = mapBox();
  setBoxInputs();
}

function syncControls() {
  $('scheme').value = state.scheme;
  $('accessible').checked = state.accessible;
  $('pmin').value = state.pmin;
  $('pmax').value = state.pmax;
  $('pmin-out').textContent = state.pmin.toFixed(2);
  $('pmax-out').textContent = state.pmax.toFixed(2);
  $('box-on').checked = state.boxOn;
  $('box-mode').value = state.boxMode;
  $('layout').value = state.layout;
  $('robots').checked = state.robots;
  $('grid').checked = state.grid;
  $('view').value = state.view;
  setBoxInputs();
}

function toggleHelp(show) {
  const h = $('help');
  h.hidden = show === undefined ? !h.hidden : !show;
}

function screenshot() {
  render();
  const url = renderer.domElement.toDataURL('image/png');
  const a = document.createElement('a');
  a.href = url;
  a.download = `rescuemap-${layers.map((L) => L.meta.name).join('-')}.png`;
  document.body.appendChild(a);
  a.click();
  a.remove();
  return url.length;
}

function wireControls() {
  $('scheme').addEventListener('change', (e) => { state.scheme = e.target.value; applyStyle(); });
  $('accessible').addEventListener('change', (e) => { state.accessible = e.target.checked; applyStyle(); });
  const prange = (e) => {
    let lo = parseFloat($('pmin').value);
    let hi = parseFloat($('pmax').value);
    if (lo > hi) {  // the moved thumb pushes the other one
      if (e.target.id === 'pmin') hi = lo; else lo = hi;
      $('pmin').value = lo;
      $('pmax').value = hi;
    }
    state.pmin = lo;
    state.pmax = hi;
    $('pmin-out').textContent = lo.toFixed(2);
    $('pmax-out').textContent = hi.toFixed(2);
    queueFilters();
  };
  $('pmin').addEventListener('input', prange);
  $('pmax').addEventListener('input', prange);
  $('box-on').addEventListener('change', (e) => { state.boxOn = e.target.checked; queueFilters(); });
  $('box-mode').addEventListener('change', (e) => { state.boxMode = e.target.value; queueFilters(); });
  ['xmin', 'xmax', 'ymin', 'ymax', 'zmin', 'zmax'].forEach((k, i) => {
    $(`box-${k}`).addEventListener('input', (e) => {
      const v = parseFloat(e.target.value);
      if (Number.isFinite(v)) { state.box[i] = v; queueFilters(); }
    });
  });
  $('box-reset').addEventListener('click', () => { boxWholeMap(); queueFilters(); });
  $('layout').addEventListener('change', (e) => { state.layout = e.target.value; layoutChanged(); });
  $('robots').addEventListener('change', (e) => { state.robots = e.target.checked; applyStyle(); });
  $('grid').addEventListener('change', (e) => { state.grid = e.target.checked; applyStyle(); });
  $('view').addEventListener('change', (e) => fitView(e.target.value));
  $('reset-view').addEventListener('click', () => fitView(state.view));
  $('screenshot').addEventListener('click', screenshot);
  $('help-btn').addEventListener('click', () => toggleHelp());
  $('help-close').addEventListener('click', () => toggleHelp(false));
  $('help').addEventListener('click', (e) => { if (e.target.id === 'help') toggleHelp(false); });

  window.addEventListener('keydown', (e) => {
    const t = e.target;
    if (t && (t.tagName === 'SELECT' || (t.tagName === 'INPUT' && t.type === 'number'))) return;
    if (e.ctrlKey || e.metaKey || e.altKey) return;
    const k = e.key;
    const views = { 1: 'iso', 2: 'top', 3: 'front', 4: 'side' };
    if (k === 'h' || k === '?') toggleHelp();
    else if (k === 'Escape') toggleHelp(false);
    else if (k === 'c') { state.scheme = state.scheme === 'four' ? 'grey' : 'four'; syncControls(); applyStyle(); }
    else if (k === 'a') { state.accessible = !state.accessible; syncControls(); applyStyle(); }
    else if (k === 'w') { state.boxOn = !state.boxOn; syncControls(); queueFilters(); }
    else if (k === 'i') { state.boxMode = state.boxMode === 'inside' ? 'outside' : 'inside'; syncControls(); queueFilters(); }
    else if (k === 's') { $('state').hidden = !$('state').hidden; }
    else if (k === 'r') fitView(state.view);
    else if (views[k]) fitView(views[k]);
    else if (k === 'l') { state.layout = state.layout === 'overlay' ? 'beside' : 'overlay'; syncControls(); layoutChanged(); }
    else if (k === 'b') { state.robots = !state.robots; syncControls(); applyStyle(); }
    else if (k === 'g') { state.grid = !state.grid; syncControls(); applyStyle(); }
    else if (k === 'p') screenshot();
    else if (overlays && (k === 'm' || k === 't' || k === 'v')) {
      const kind = { m: 'map2d', t: 'traversability', v: 'voids' }[k];
      setOverlay(kind, !isVisible(overlays, kind));
    } else return;
    e.preventDefault();
  });

  // a select keeps the keyboard (letters pick options): hand it back to the shortcuts once a choice is made
  document.querySelectorAll('select').forEach((el) => el.addEventListener('change', () => el.blur()));
  document.querySelectorAll('input[type=number]').forEach((el) => el.addEventListener('keydown', (e) => {
    if (e.key === 'Enter' || e.key === 'Escape') el.blur();  // done typing: keys are shortcuts again
  }));

  let down = null;
  renderer.domElement.addEventListener('pointerdown', (e) => { down = { x: e.clientX, y: e.clientY, b: e.button }; });
  renderer.domElement.addEventListener('pointerup', (e) => {
    if (down && down.b === 0 && Math.hypot(e.clientX - down.x, e.clientY - down.y) < 4) pickAt(e.clientX, e.clientY);
    down = null;
  });
  window.addEventListener('resize', () => {
    renderer.setSize(window.innerWidth, window.innerHeight, false);
    requestRender();
  });
}

function layerToggles() {
  const box = $('layer-toggles');
  layers.forEach((L, i) => {
    const lab = document.createElement('label');
    const cb = document.createElement('input');
    cb.type = 'checkbox';
    cb.checked = true;
    cb.id = `layer-${i}-on`;
    cb.addEventListener('change', () => { L.visible = cb.checked; requestRender(); });
    lab.append(cb, ` ${i + 1}. ${L.meta.name} (${L.meta.method})`);
    box.appendChild(lab);
  });
  $('layout').disabled = layers.length < 2;
}

// ---------- the analysis (rescuemap.viewer.overlays) ----------
function setOverlay(kind, on) {
  if (!overlays) return;
  setVisible(overlays, kind, on);
  $(`ov-${kind}`).checked = on;
  requestRender();
}

function analysisPanel() {
  const a = overlays.info;
  $('analysis-set').hidden = false;
  $('analysis-name').textContent = a.name;
  const css = (c) => `rgb(${c[0]},${c[1]},${c[2]})`;
  const pal = a.palettes;
  $('sw-map2d-free').style.background = css(pal.map2d[0]);
  $('sw-map2d-occ').style.background = css(pal.map2d[100]);
  $('sw-cost-easy').style.background = css(pal.traversability[0]);
  $('sw-cost-inscribed').style.background = css(pal.traversability[99]);
  $('sw-cost-lethal').style.background = css(pal.traversability[100]);
  const cols = a.summary.columns || {};
  $('ov-map2d-n').textContent = `(${fmtInt(a.layers.map2d.count)} cells)`;
  $('ov-traversability-n').textContent = `(${fmtInt(cols.traversable || 0)} of ${fmtInt(a.layers.traversability.count)} cells)`;
  $('ov-voids-n').textContent = `(${a.voids.length})`;
  const list = $('void-list');
  list.replaceChildren();
  a.voids.slice(0, 10).forEach((v) => {
    const li = document.createElement('li');
    const far = v.robot_distance_m === null ? '' : `, ${v.robot_distance_m.toFixed(2)} m away`;
    li.textContent = `${v.volume_m3.toFixed(3)} m³ at (${v.centroid_m.map((c) => c.toFixed(2)).join(', ')})${far}`;
    list.appendChild(li);
  });
  OVERLAY_KINDS.forEach((k) => {
    $(`ov-${k}`).checked = isVisible(overlays, k);
    $(`ov-${k}`).addEventListener('change', (e) => setOverlay(k, e.target.checked));
  });
}

// ---------- URL parameters (rescuemap.viewer.view_state.ViewState.to_query) ----------
function readParams() {
  const d = meta.defaults;
  const q = new URLSearchParams(window.location.search);
  const num = (k, v) => (q.has(k) && Number.isFinite(parseFloat(q.get(k))) ? parseFloat(q.get(k)) : v);
  const pick = (k, allowed, v) => (q.has(k) && allowed.includes(q.get(k)) ? q.get(k) : v);
  state.scheme = pick('scheme', ['four', 'grey'], d.scheme);
  state.accessible = q.has('accessible') ? q.get('accessible') === '1' : d.accessible;
  state.pmin = Math.min(1, Math.max(0, num('pmin', d.pmin)));
  state.pmax = Math.min(1, Math.max(state.pmin, num('pmax', d.pmax)));
  state.view = pick('view', ['iso', 'top', 'front', 'side'], d.view);
  state.layout = pick('layout', ['overlay', 'beside'], d.layout);
  state.boxMode = pick('boxmode', ['inside', 'outside'], d.boxmode);
  const box = q.has('box') ? q.get('box').split(',').map(parseFloat) : d.box;
  if (box && box.length === 6 && box.every(Number.isFinite)) { state.box = box; state.boxOn = true; }
  else boxWholeMap();
  if (q.get('panels') === '0') document.body.classList.add('no-panels');
  if (overlays && q.has('overlays')) {
    const on = q.get('overlays').split(',');
    OVERLAY_KINDS.forEach((k) => setVisible(overlays, k, on.includes(k)));
  }
  if (q.get('legend') === '0') $('legend').hidden = true;
}

// ---------- start ----------
async function main() {
  const canvas = $('canvas');
  renderer = new THREE.WebGLRenderer({ canvas, antialias: false, preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  renderer.setSize(window.innerWidth, window.innerHeight, false);
  scene = new THREE.Scene();
  camera = new THREE.PerspectiveCamera(50, window.innerWidth / window.innerHeight, 0.01, 1000);
  camera.up.set(0, 0, 1);
  controls = new THREE.OrbitControls(camera, canvas);
  controls.listenToKeyEvents(canvas);  // arrow keys pan when the map has the focus (a slider keeps its own)
  controls.addEventListener('change', requestRender);

  setLoading('Loading the map description…');
  const res = await fetch('/api/meta.json');
  if (!res.ok) throw new Error(`/api/meta.json: HTTP ${res.status}`);
  meta = await res.json();
  const bg = meta.colours.background;
  scene.background = new THREE.Color().setRGB(bg[0] / 255, bg[1] / 255, bg[2] / 255, THREE.SRGBColorSpace);
  api.timing.meta_ms = performance.now() - T0;
  for (const first of meta.layers) {
    const label = `map ${first.index + 1}/${meta.layers.length} (${first.name})`;
    setLoading(`${label}…`);
    const { fresh, m, data } = await fetchLayer(first.index, label);
    setupLayer(m, data).version = fresh.versions[first.index];
  }
  if (meta.analysis) {
    setLoading('the analysis…');
    overlays = await loadOverlays(scene);
  }
  api.timing.load_ms = performance.now() - T0;
  gridGroup = buildGrid(layers);
  scene.add(gridGroup);
  windowBox = new WindowBox(scene, {
    camera, canvas, controls, getBox: () => state.box, isOn: () => state.boxOn, limits: boxLimits,
    viewportAt, onDrag: dragFace, requestRender,
  });
  pickMarker = new THREE.LineSegments(new THREE.EdgesGeometry(new THREE.BoxGeometry(1, 1, 1)),
    new THREE.LineBasicMaterial({ color: 0xff00ff, depthTest: false }));
  pickMarker.visible = false;
  pickMarker.renderOrder = 20;
  scene.add(pickMarker);

  readParams();
  if (overlays) analysisPanel();
  layerToggles();
  syncControls();
  wireControls();
  $('budget-note').textContent = `Point budget ${fmtInt(meta.budget)} per map; above it: ${meta.decimation}.`;
  layers.forEach(refilter);
  updateBoxHelper();
  applyStyle();
  layoutChanged();  // also fits the view
  updateStatePanel();
  if (state.boxOn && layers.some((L) => L.meta.decimated)) await windowDetail();
  render();
  // wait until the frame is really drawn (readPixels blocks until the GPU, or SwiftShader, is done)
  const gl = renderer.getContext();
  gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
  api.timing.first_frame_ms = performance.now() - T0;
  setLoading('');
  api.ready = true;
  document.body.dataset.ready = '1';
  listenLive();
}

// ---------- live updates: the server says when a map changed (/api/live); the page redraws it in place ----------
// The camera, the filters and the window stay as they are; only the layer's points, statistics, robot positions
// and the grid under them change.
async function refreshLayer(i) {
  const L = layers[i];
  api.pending += 1;
  try {
    const { fresh, m, data } = await fetchLayer(i, `update of ${L.meta.name}`);
    if (fresh.versions[i] <= L.version) return;
    L.version = fresh.versions[i];
    L.meta = m;
    meta.layers[i] = m;
    L.base = data;
    L.seq += 1;  // a window detail still coming is of the old map
    useArrays(L, data, m.total, null);
    setBounds(L.geom, m);
    L.group.remove(L.robots);
    dispose(L.robots);
    L.robots = robotsOf(m);
    L.group.add(L.robots);
    scene.remove(gridGroup);
    dispose(gridGroup);
    gridGroup = buildGrid(layers);
    scene.add(gridGroup);
    applyStyle();
    refilter(L);
    updateStatePanel();
    if (state.boxOn && m.decimated) queueWindowDetail();
    setLoading('');
    api.liveUpdates += 1;
    requestRender();
  } catch (err) {
    setLoading(`Update of map ${i + 1} failed: ${err.message}`, true);
  } finally {
    api.pending -= 1;
  }
}

function updateLayer(i, version) {
  const L = layers[i];
  if (!L || version <= L.version) return;
  L.updating = L.updating.then(() => refreshLayer(i));  // one update of a layer at a time, in order
}

function listenLive(delayMs = 1000) {
  const ws = new WebSocket(`ws://${location.host}/api/live`);
  ws.onopen = () => { api.live = true; delayMs = 1000; };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === 'hello') msg.versions.forEach((v, i) => updateLayer(i, v));  // what changed while away
    else if (msg.type === 'layer') updateLayer(msg.index, msg.version);
  };
  ws.onclose = () => {
    api.live = false;
    setTimeout(() => listenLive(Math.min(2 * delayMs, 30000)), delayMs);  // the server may come back
  };
}

// automation hooks (tests, snapshots): read-only views of what is drawn, and the picking used by a click
api.shown = (i) => layers[i].shown;
api.drawNow = () => {
  // draw a frame now and wait until it is finished (reading a pixel back blocks until then); for timing
  render();
  const gl = renderer.getContext();
  gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));
};
api.busy = () => detailTimer !== null || api.pending > 0 || filterQueued || renderQueued;
api.project = (i, j) => {
  // client pixel coordinates of sent point j of layer i in the current view
  const L = layers[i];
  const vps = viewports();
  const vp = vps.length === 2 ? vps[i] : vps[0];
  camera.aspect = vp.w / vp.h;
  camera.updateProjectionMatrix();
  const v = new THREE.Vector3(L.pos[3 * j], L.pos[3 * j + 1], L.pos[3 * j + 2]).project(camera);
  const rect = renderer.domElement.getBoundingClientRect();
  return [rect.left + vp.x + ((v.x + 1) / 2) * vp.w, rect.top + ((1 - v.y) / 2) * vp.h];
};
api.pickAt = (x, y) => pickAt(x, y);
api.camera = () => ({
  position: camera.position.toArray(), target: controls.target.toArray(), up: camera.up.toArray(),
  quaternion: camera.quaternion.toArray(), fov: camera.fov, zoom: camera.zoom,
});
// the window box's handles: face name, client pixel position (null when hidden), and which one is hovered
api.windowHandles = () => {
  const rect = renderer.domElement.getBoundingClientRect();
  const vp = viewports()[0];
  camera.aspect = vp.w / vp.h;
  camera.updateProjectionMatrix();
  const where = { ...vp, left: rect.left + vp.x, top: rect.top };
  return {
    hovered: windowBox.hovered >= 0 ? FACES[windowBox.hovered] : null,
    dragging: windowBox.drag ? FACES[windowBox.drag.face] : null,
    handles: FACES.map((face, k) => {
      const p = windowBox.handles[k].visible && windowBox.group.visible ? windowBox.screenOf(k, where) : null;
      return { face, xy: p ? [p[0], p[1]] : null };
    }),
  };
};
api.state = () => JSON.parse(JSON.stringify(state));
// the analysis: per layer, how many cells (voids) it draws and whether it is on; null without an analysis
api.overlays = () => {
  if (!overlays) return null;
  const out = {};
  for (const k of OVERLAY_KINDS) {
    out[k] = { count: k === 'voids' ? overlays.info.voids.length : overlays.layers[k].count, visible: isVisible(overlays, k) };
  }
  return out;
};
// client pixel coordinates of world point xyz in the (first) view
function projectPoint(xyz) {
  const vp = viewports()[0];
  camera.aspect = vp.w / vp.h;
  camera.updateProjectionMatrix();
  const v = new THREE.Vector3(...xyz).project(camera);
  const rect = renderer.domElement.getBoundingClientRect();
  return [rect.left + vp.x + ((v.x + 1) / 2) * vp.w, rect.top + ((1 - v.y) / 2) * vp.h];
}
api.projectOverlay = (kind, j) => {
  const p = overlays.layers[kind].pos;
  return projectPoint([p[3 * j], p[3 * j + 1], p[3 * j + 2]]);
};
api.overlayValue = (kind, j) => overlays.layers[kind].value[j];
api.projectVoid = (k) => projectPoint(overlays.info.voids[k].centroid_m);

main().catch((err) => {
  api.error = String(err && err.message ? err.message : err);
  setLoading(`Could not open the map: ${api.error}`, true);
  document.body.dataset.ready = 'error';
});
