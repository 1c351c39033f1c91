// The shipment viewer: every container of the shipment side by side in 3D (three.js), stepping through the
// loading order. The page embeds the shipment as JSON (#shipment); each box keeps the colour the SVG gives it.
// Step k shows the first k placements and highlights placement k; the step comes from the slider, the
// buttons, the arrow keys or the URL's #step=k. window.packingView and #current[data-boxes] report the number
// of box meshes visible in the scene, which the browser tests compare with the placements, and
// packingView.containers the size each container's outline is drawn at.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const data = JSON.parse(document.getElementById('shipment').textContent);
const placements = data.placements;
const total = placements.length;
const { length: L, width: W, height: H } = data.container;
const containers = Math.max(1, data.containers_used);
const gap = Math.max(10, Math.round(W / 4)); // between containers, which stand side by side along y

const status = document.getElementById('current');
const slider = document.getElementById('step');
const stepLabel = document.getElementById('step-label');
const view = { count: 0, step: 0, total, error: null, readyMs: null, setStep };
window.packingView = view;
status.dataset.total = String(total);

let renderer;
try {
  // preserveDrawingBuffer: a screenshot taken between frames still sees the last one
  renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
} catch (err) {
  view.error = String(err);
  status.dataset.error = view.error;
  status.textContent = `This browser cannot draw WebGL: ${err}`;
  throw err;
}
const host = document.getElementById('scene');
host.appendChild(renderer.domElement);

const scene = new THREE.Scene();
scene.background = new THREE.Color(0xf4f5f7);
scene.add(new THREE.AmbientLight(0xffffff, 1.4));
const sun = new THREE.DirectionalLight(0xffffff, 1.8);
scene.add(sun);

const camera = new THREE.PerspectiveCamera(35, 1, 1, 1);
camera.up.set(0, 0, 1); // the engine's z is up
const controls = new OrbitControls(camera, renderer.domElement);
controls.addEventListener('change', render);

const unitBox = new THREE.BoxGeometry(1, 1, 1);
const unitEdges = new THREE.EdgesGeometry(unitBox);
const edgeMaterial = new THREE.LineBasicMaterial({ color: 0x333333 });

// each container at its own type's size where the shipment has several types (container_kinds), else at
// the one container's; they stand a frame's width (the largest) plus a gap apart
const kinds = data.container_kinds || [];
view.containers = [];
for (let c = 0; c < containers; c++) {
  const { length: l, width: w, height: h } = kinds[c] || data.container;
  const y0 = c * (W + gap);
  const floor = new THREE.Mesh(new THREE.PlaneGeometry(l, w), new THREE.MeshLambertMaterial({ color: 0xdfe3e8 }));
  floor.position.set(l / 2, y0 + w / 2, 0);
  scene.add(floor);
  const outline = new THREE.LineSegments(unitEdges, new THREE.LineBasicMaterial({ color: 0x5b636d }));
  outline.scale.set(l, w, h);
  outline.position.set(l / 2, y0 + w / 2, h / 2);
  scene.add(outline);
  view.containers.push([outline.scale.x, outline.scale.y, outline.scale.z]); // what is drawn, for the tests
}

const boxes = placements.map((p) => {
  const [x, y, z] = p.position;
  const [dx, dy, dz] = p.extent;
  const mesh = new THREE.Mesh(unitBox, new THREE.MeshLambertMaterial({ color: p.colour }));
  mesh.scale.set(dx, dy, dz);
  mesh.position.set(x + dx / 2, p.container * (W + gap) + y + dy / 2, z + dz / 2);
  mesh.userData.seq = p.seq;
  const edges = new THREE.LineSegments(unitEdges, edgeMaterial);
  mesh.add(edges); // scaled with its box
  scene.add(mesh);
  return mesh;
});

const highlight = new THREE.LineSegments(unitEdges, new THREE.LineBasicMaterial({ color: 0xff1f5a }));
highlight.visible = false;
scene.add(highlight);

// the camera looks at everything from the front right, above, as the SVG does
const spanY = containers * (W + gap) - gap;
const centre = new THREE.Vector3(L / 2, spanY / 2, H / 2);
const radius = 0.5 * Math.hypot(L, spanY, H);
const distance = radius / Math.sin(THREE.MathUtils.degToRad(camera.fov / 2)) * 0.9;
const direction = new THREE.Vector3(1, 0.8, 0.9).normalize();
camera.position.copy(centre).addScaledVector(direction, distance);
camera.near = distance / 100;
camera.far = distance * 10;
controls.target.copy(centre);
sun.position.copy(centre).add(new THREE.Vector3(0.6, 1.0, 1.6).multiplyScalar(radius * 2));

const pictures = document.getElementById('pictures');
function updatePictureLinks(step) {
  // the drawings of the containers at this step; a signed link's query opens them too
  const query = new URLSearchParams(location.search);
  query.set('upto', String(step));
  pictures.replaceChildren('SVG at this step: ');
  for (let c = 0; c < data.containers_used; c++) {
    const a = document.createElement('a');
    a.href = `containers/${c}/render.svg?${query}`;
    a.textContent = `container ${c}`;
    pictures.append(a, ' ');
  }
}

function describe(p) {
  const [x, y, z] = p.position;
  const [dx, dy, dz] = p.extent;
  return `#${p.seq} ${p.box_id}: container ${p.container}, position (${x}, ${y}, ${z}), ` +
    `orientation ${p.orientation} (${dx} × ${dy} × ${dz})`;
}

function setStep(step) {
  const k = Math.max(0, Math.min(total, Math.round(Number(step)) || 0));
  boxes.forEach((mesh, i) => {
    mesh.visible = i < k;
    mesh.material.emissive.setHex(i === k - 1 ? 0x7a1030 : 0x000000); // the current box glows red
  });
  let drawn = 0;
  scene.traverseVisible((o) => { if (o.isMesh && o.userData.seq !== undefined) drawn += 1; });
  const current = k > 0 ? boxes[k - 1] : null;
  highlight.visible = current !== null;
  if (current) {
    highlight.position.copy(current.position);
    highlight.scale.copy(current.scale).multiplyScalar(1.01);
  }
  view.step = k;
  view.count = drawn;
  slider.value = String(k);
  stepLabel.textContent = `${k} / ${total}`;
  status.textContent = k > 0 ? describe(placements[k - 1]) : 'no box loaded yet';
  status.dataset.step = String(k);
  status.dataset.boxes = String(drawn);
  history.replaceState(null, '', `${location.pathname}${location.search}#step=${k}`);
  updatePictureLinks(k);
  render();
}

function render() {
  renderer.render(scene, camera);
}

function resize() {
  const width = host.clientWidth || window.innerWidth;
  const height = host.clientHeight || Math.max(200, window.innerHeight - 120);
  renderer.setSize(width, height);
  camera.aspect = width / height;
  camera.updateProjectionMatrix();
  render();
}

function stepFromHash() {
  const match = /step=(\d+)/.exec(location.hash);
  return match ? Number(match[1]) : total;
}

slider.max = String(total);
slider.addEventListener('input', () => setStep(slider.value));
document.getElementById('previous').addEventListener('click', () => setStep(view.step - 1));
document.getElementById('next').addEventListener('click', () => setStep(view.step + 1));
document.addEventListener('keydown', (e) => {
  if (e.key === 'ArrowLeft') setStep(view.step - 1);
  if (e.key === 'ArrowRight') setStep(view.step + 1);
});
window.addEventListener('hashchange', () => setStep(stepFromHash()));
window.addEventListener('resize', resize);
controls.update();
resize();
setStep(stepFromHash());
view.readyMs = Math.round(performance.now()); // from navigation start to the first frame drawn
status.dataset.ready = '1';
