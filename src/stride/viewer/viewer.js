// stride view: the page's application (an ES module). Data: the JSON in #stride-data (lengths in
// mm as integers, canonical frame: Y up, at D.fps). three.js comes from window.STRIDE_THREE (its
// minified module build, base64), imported as a data: URL: nothing is fetched from the network.
const state = { frame: 0, playing: false, speed: 1, ready: false, errors: [], renders: 0 };
window.strideViewer = state;
window.addEventListener("error", (e) => state.errors.push(String(e.message || e)));
window.addEventListener("unhandledrejection", (e) => state.errors.push(String(e.reason)));

const D = JSON.parse(document.getElementById("stride-data").textContent);
const F = D.frames, J = D.joint_names.length, M = 0.001;  // mm -> m
const $ = (id) => document.getElementById(id);

function fail(message) {
  const box = $("message");
  box.style.display = "flex";
  box.textContent = message;
}

let THREE;
try {
  THREE = await import("data:text/javascript;base64," + window.STRIDE_THREE);
} catch (e) {
  fail("three.js could not be loaded: " + e);
  throw e;
}

// ------------------------------------------------------------------ data helpers
const joints = Int32Array.from(D.joints);            // F * J * 3 mm
const refCM = Int32Array.from(D.cm);                 // F * 3
const preds = D.predictions.map((p) => ({ ...p, pelvis: Int32Array.from(p.pelvis), cm: Int32Array.from(p.cm) }));
const bones = [];
D.parents.forEach((p, j) => { if (p >= 0) bones.push([p, j]); });
const floorY = D.floor_mm * M;

function joint(f, j, out, shift) {  // world position (m) of canonical joint j at frame f, moved by shift (mm)
  const i = (f * J + j) * 3;
  out[0] = (joints[i] + shift[0]) * M; out[1] = (joints[i + 1] + shift[1]) * M; out[2] = (joints[i + 2] + shift[2]) * M;
  return out;
}
function shiftFor(pred, f) {  // a prediction's skeleton: the pose on its own pelvis
  if (!pred) return [0, 0, 0];
  const i = f * 3, k = f * J * 3;
  return [pred.pelvis[i] - joints[k], pred.pelvis[i + 1] - joints[k + 1], pred.pelvis[i + 2] - joints[k + 2]];
}

// ------------------------------------------------------------------ 3D scene
const canvas = $("gl");
let renderer;
try {
  renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
} catch (e) {
  fail("WebGL is not available in this browser: " + e.message);
  throw e;
}
renderer.setPixelRatio(window.devicePixelRatio || 1);
renderer.setClearColor(0x15171c);
const scene = new THREE.Scene();
scene.fog = new THREE.Fog(0x15171c, 12 * D.leg_cm / 85, 45 * D.leg_cm / 85);
const camera = new THREE.PerspectiveCamera(45, 1, 0.05, 500);
scene.add(new THREE.HemisphereLight(0xffffff, 0x303040, 2.2));
const grid = new THREE.GridHelper(200, 200, 0x4a5160, 0x30353f);
grid.position.y = floorY;
scene.add(grid);

function skeleton(color, opacity) {
  const pos = new Float32Array(bones.length * 6);
  const geo = new THREE.BufferGeometry();
  geo.setAttribute("position", new THREE.BufferAttribute(pos, 3));
  const lines = new THREE.LineSegments(geo, new THREE.LineBasicMaterial({ color, transparent: opacity < 1, opacity }));
  const dots = new THREE.Points(geo, new THREE.PointsMaterial({ color, size: 5, sizeAttenuation: false,
    transparent: opacity < 1, opacity }));
  scene.add(lines, dots);
  return { pos, geo };
}
const sphere = new THREE.SphereGeometry(0.035, 12, 8);
function footMarkers() {
  return [0, 1].map(() => { const m = new THREE.Mesh(sphere, new THREE.MeshBasicMaterial({ color: 0x59606e })); scene.add(m); return m; });
}
function path(cm, color) {
  const pts = new Float32Array(F * 3);
  for (let f = 0; f < F; f++) { pts[f * 3] = cm[f * 3] * M; pts[f * 3 + 1] = floorY + 0.003; pts[f * 3 + 2] = cm[f * 3 + 2] * M; }
  const geo = new THREE.BufferGeometry();
  geo.setAttribute("position", new THREE.BufferAttribute(pts, 3));
  scene.add(new THREE.Line(geo, new THREE.LineBasicMaterial({ color })));
  const marker = new THREE.Mesh(new THREE.RingGeometry(0.06, 0.09, 24), new THREE.MeshBasicMaterial({ color, side: THREE.DoubleSide }));
  marker.rotation.x = -Math.PI / 2;
  scene.add(marker);
  return marker;
}
const ref = { sk: skeleton(0xf0f0f0, 1), feet: footMarkers(), marker: path(refCM, 0xf0f0f0) };
preds.forEach((p) => {
  p.sk = skeleton(new THREE.Color(p.color), 0.85);
  p.feet = footMarkers();
  p.marker = path(p.cm, new THREE.Color(p.color));
});

const tmp = [0, 0, 0];
function updateSkeleton(sk, f, shift) {
  bones.forEach(([a, b], k) => {
    joint(f, a, tmp, shift); sk.pos.set(tmp, k * 6);
    joint(f, b, tmp, shift); sk.pos.set(tmp, k * 6 + 3);
  });
  sk.geo.attributes.position.needsUpdate = true;
  sk.geo.computeBoundingSphere();
}
const footJoint = [D.feet[0], D.feet[2]];  // left, right ankle
function updateFeet(markers, f, shift, down) {
  markers.forEach((m, side) => {
    joint(f, footJoint[side], tmp, shift);
    m.position.set(tmp[0], tmp[1], tmp[2]);
    m.material.color.set(down[side] ? 0x5cd65c : 0x59606e);
    m.scale.setScalar(down[side] ? 1.4 : 0.8);
  });
}

// camera: orbit about a target that follows the reference pelvis
const body = D.leg_cm / 85;  // camera distances scale with the body (1 for an adult)
const orbit = { theta: 0.9, phi: 1.25, radius: 3.0 * body, target: new THREE.Vector3() };
let drag = null;
canvas.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
canvas.addEventListener("pointerup", () => { drag = null; });
canvas.addEventListener("pointermove", (e) => {
  if (!drag) return;
  orbit.theta -= (e.clientX - drag[0]) * 0.008;
  orbit.phi = Math.min(Math.PI / 2 - 0.03, Math.max(0.1, orbit.phi - (e.clientY - drag[1]) * 0.008));
  drag = [e.clientX, e.clientY];
  render();
});
canvas.addEventListener("wheel", (e) => { e.preventDefault(); orbit.radius = Math.min(60, Math.max(0.8, orbit.radius * Math.exp(e.deltaY * 0.001))); render(); }, { passive: false });

// ------------------------------------------------------------------ 2D panels
function fitCanvas(c) {
  const r = window.devicePixelRatio || 1, w = c.clientWidth, h = c.clientHeight;
  if (c.width !== Math.round(w * r) || c.height !== Math.round(h * r)) { c.width = Math.round(w * r); c.height = Math.round(h * r); }
  const g = c.getContext("2d"); g.setTransform(r, 0, 0, r, 0, 0);
  return [g, w, h];
}
const allPaths = [{ cm: refCM, color: "#f0f0f0" }, ...preds];
let box = [Infinity, Infinity, -Infinity, -Infinity];
allPaths.forEach((p) => { for (let f = 0; f < F; f++) {
  const x = p.cm[f * 3], z = p.cm[f * 3 + 2];
  box = [Math.min(box[0], x), Math.min(box[1], z), Math.max(box[2], x), Math.max(box[3], z)];
} });
function drawTop(f) {
  const [g, w, h] = fitCanvas($("top"));
  g.clearRect(0, 0, w, h);
  const span = Math.max(box[2] - box[0], box[3] - box[1], 500), s = (Math.min(w, h) - 24) / span;
  const cx = (box[0] + box[2]) / 2, cz = (box[1] + box[3]) / 2;
  const X = (x) => w / 2 + (x - cx) * s, Y = (z) => h / 2 + (z - cz) * s;
  g.strokeStyle = "#262a33"; g.lineWidth = 1;   // 1 m grid
  for (let m = Math.floor((cx - w / 2 / s) / 1000) * 1000; m < cx + w / 2 / s; m += 1000) { g.beginPath(); g.moveTo(X(m), 0); g.lineTo(X(m), h); g.stroke(); }
  for (let m = Math.floor((cz - h / 2 / s) / 1000) * 1000; m < cz + h / 2 / s; m += 1000) { g.beginPath(); g.moveTo(0, Y(m)); g.lineTo(w, Y(m)); g.stroke(); }
  allPaths.forEach((p) => {
    g.strokeStyle = p.color; g.lineWidth = 1.5; g.beginPath();
    for (let k = 0; k < F; k++) { const x = X(p.cm[k * 3]), y = Y(p.cm[k * 3 + 2]); k ? g.lineTo(x, y) : g.moveTo(x, y); }
    g.stroke();
    g.fillStyle = p.color; g.beginPath(); g.arc(X(p.cm[f * 3]), Y(p.cm[f * 3 + 2]), 4.5, 0, 2 * Math.PI); g.fill();
  });
  g.fillStyle = "#8a93a3"; g.fillText("grid: 1 m", 6, h - 6);
}
const maxErr = Math.max(1, ...preds.map((p) => Math.max(...p.error_cm)));
function drawErrors(f) {
  const [g, w, h] = fitCanvas($("errplot"));
  g.clearRect(0, 0, w, h);
  preds.forEach((p) => {
    g.strokeStyle = p.color; g.lineWidth = 1.2; g.beginPath();
    p.error_cm.forEach((e, k) => { const x = (k / Math.max(F - 1, 1)) * w, y = h - 4 - (e / maxErr) * (h - 16); k ? g.lineTo(x, y) : g.moveTo(x, y); });
    g.stroke();
  });
  const x = (f / Math.max(F - 1, 1)) * w;
  g.strokeStyle = "#dde1e8"; g.beginPath(); g.moveTo(x, 0); g.lineTo(x, h); g.stroke();
  g.fillStyle = "#8a93a3"; g.fillText(`max ${maxErr.toFixed(0)} cm`, 6, 11);
}
const fmt = (v, d = 1) => (v === null || v === undefined ? "–" : Number(v).toFixed(d));
const dot = (on) => `<span class="${on ? "on" : "off"}">●</span>`;
function info(f) {
  const rc = [D.contact[f * 2], D.contact[f * 2 + 1]];
  let html = `<table><tr><th></th><th>err cm</th><th>σ f/l/h</th><th>contact L R</th></tr>`;
  html += `<tr><td><span class="sw" style="background:#f0f0f0"></span>reference</td><td>0</td><td>–</td><td>${dot(rc[0])} ${dot(rc[1])}</td></tr>`;
  preds.forEach((p) => {
    const u = p.uncertainty ? p.uncertainty.slice(f * 3, f * 3 + 3).map((v, i) => fmt(v, i < 2 ? 2 : 1)).join(" / ") : "–";
    const c = p.contact ? `${fmt(p.contact[f * 2], 2)} ${fmt(p.contact[f * 2 + 1], 2)}` : "–";
    html += `<tr><td title="${p.label}"><span class="sw" style="background:${p.color}"></span>${p.label}</td><td>${fmt(p.error_cm[f])}</td><td>${u}</td><td>${c}</td></tr>`;
  });
  $("info").innerHTML = html + "</table>";
}
$("title").textContent = D.title;
$("legend").innerHTML = `<table><tr><th></th><th>mean err cm</th><th>final err cm</th></tr>` + preds.map((p) =>
  `<tr><td><span class="sw" style="background:${p.color}"></span>${p.label}</td><td>${fmt(p.mean_error_cm)}</td><td>${fmt(p.final_error_cm)}</td></tr>`).join("") +
  `</table><p>${F} frames at ${D.fps} Hz · leg ${D.leg_cm} cm · file units ${D.units}. Reference (white): the file's own root.
   Coloured skeletons: the same pose on each predicted trajectory. Green feet: in contact (reference: detected from
   its feet; predictions with a contact head: probability &gt; 0.5).</p>`;

// ------------------------------------------------------------------ frame, render, play
const scrub = $("scrub");
scrub.max = String(F - 1);
function setFrame(f) {
  f = Math.max(0, Math.min(F - 1, Math.floor(f)));
  state.frame = f;
  scrub.value = String(f);
  const zero = [0, 0, 0];
  updateSkeleton(ref.sk, f, zero);
  updateFeet(ref.feet, f, zero, [D.contact[f * 2], D.contact[f * 2 + 1]]);
  ref.marker.position.set(refCM[f * 3] * M, floorY + 0.004, refCM[f * 3 + 2] * M);
  preds.forEach((p) => {
    const s = shiftFor(p, f);
    updateSkeleton(p.sk, f, s);
    updateFeet(p.feet, f, s, p.contact ? [p.contact[f * 2] > 0.5, p.contact[f * 2 + 1] > 0.5] : [0, 0]);
    p.marker.position.set(p.cm[f * 3] * M, floorY + 0.004, p.cm[f * 3 + 2] * M);
  });
  $("clock").textContent = `${(f / D.fps).toFixed(2)} s · frame ${f + 1} / ${F}`;
  info(f); drawTop(f); drawErrors(f);
  render();
}
function render() {
  const view = $("view");
  const w = view.clientWidth, h = view.clientHeight;
  if (canvas.width !== Math.round(w * renderer.getPixelRatio()) || canvas.height !== Math.round(h * renderer.getPixelRatio())) {
    renderer.setSize(w, h, false);
    camera.aspect = w / Math.max(h, 1);
    camera.updateProjectionMatrix();
  }
  if ($("follow").checked) {
    const k = state.frame * J * 3;
    orbit.target.set(joints[k] * M, floorY + 0.75 * body, joints[k + 2] * M);
  }
  const t = orbit.target;
  camera.position.set(t.x + orbit.radius * Math.sin(orbit.phi) * Math.sin(orbit.theta), t.y + orbit.radius * Math.cos(orbit.phi),
    t.z + orbit.radius * Math.sin(orbit.phi) * Math.cos(orbit.theta));
  camera.lookAt(t);
  renderer.render(scene, camera);
  state.renders++;
}
function play(on) {
  state.playing = on;
  $("play").textContent = on ? "❚❚ Pause" : "▶ Play";
  if (on && state.frame >= F - 1) setFrame(0);
  clockStart = performance.now(); frameStart = state.frame;
}
let clockStart = 0, frameStart = 0;
state.play = () => play(true);
state.pause = () => play(false);
state.setFrame = setFrame;
$("play").addEventListener("click", () => play(!state.playing));
scrub.addEventListener("input", () => { setFrame(Number(scrub.value)); clockStart = performance.now(); frameStart = state.frame; });
$("speed").addEventListener("change", () => { state.speed = Number($("speed").value); clockStart = performance.now(); frameStart = state.frame; });
$("follow").addEventListener("change", render);
window.addEventListener("keydown", (e) => {
  if (e.code === "Space") { e.preventDefault(); play(!state.playing); }
  if (e.code === "ArrowRight") setFrame(state.frame + 1);
  if (e.code === "ArrowLeft") setFrame(state.frame - 1);
});
window.addEventListener("resize", () => setFrame(state.frame));
function tick(now) {
  if (state.playing) {
    const f = frameStart + ((now - clockStart) / 1000) * D.fps * state.speed;
    if (f >= F - 1) { setFrame(F - 1); play(false); } else if (Math.floor(f) !== state.frame) setFrame(f);
  }
  requestAnimationFrame(tick);
}
setFrame(0);
state.ready = true;
requestAnimationFrame(tick);
