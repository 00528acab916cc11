// fiberfill studio: the page. Every setting and default comes from /api/schema (fiberfill.settings);
// a change sends the settings over the websocket, the newest fill wins, and its fibers are
// drawn as one-pixel lines, or, zoomed in, as camera-facing ribbons of their radius.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/OrbitControls.js';

const $ = (id) => document.getElementById(id);
const state = {
  schema: null, settings: { shape: 'start', args: {}, mixture: null },
  fillId: 0, sentAt: new Map(), geometry: null, measures: null, ghostKey: null, framed: null,
};
// What tests and benchmarks read: the latest drawn fill and its latency.
window.studio = { ghost: null, drawn: null, latencies: [], measures: null, errors: [] };

// ?wait=frame holds the load event until the first fibers and the ghost are on screen, so
// that `chromium --headless --screenshot URL` captures them: the page adds an image that
// the server answers only once the page tells it (api_frame_wait, api_frame_drawn).
const frameToken = new URLSearchParams(location.search).get('wait') === 'frame' ? holdLoad() : null;
function holdLoad() {
  const token = Array.from(crypto.getRandomValues(new Uint8Array(16)), (b) => b.toString(16).padStart(2, '0')).join('');
  const img = new Image(); img.alt = ''; img.hidden = true;
  img.src = '/api/frame-wait?token=' + token;
  document.body.appendChild(img);
  return token;
}
function releaseLoad() {
  if (!frameToken || state.loadReleased) return;
  state.loadReleased = true;
  Promise.resolve(state.ghostDone).then(() => requestAnimationFrame(() => requestAnimationFrame(() => {
    fetch('/api/frame-drawn', { method: 'POST', body: JSON.stringify({ token: frameToken }) });
  })));
}

// ---------- the view ----------
// Two layers: a 2D canvas (#flat, white) under the WebGL canvas (#canvas, transparent).
// With a GPU, WebGL draws everything and #flat stays white. With software WebGL (headless
// chromium's SwiftShader: about 0.6 us per vertex, 40 ms for 2048 fibers of 31 vertices)
// thin fibers are drawn by the page itself into #flat, one-pixel lines with a depth
// buffer (about 5 ms), and WebGL draws only the ghost, and only when the view changes.
const canvas = $('canvas');
const flat = $('flat');
function softwareGL() {
  const gl = document.createElement('canvas').getContext('webgl2');
  const info = gl && gl.getExtension('WEBGL_debug_renderer_info');
  const name = info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : '';
  gl?.getExtension('WEBGL_lose_context')?.loseContext();
  return /swiftshader|llvmpipe|software/i.test(name);
}
const SOFTWARE = softwareGL();
// 'cpu' or 'webgl' for thin fibers; a page may set window.studioDraw first (the tests do).
const THIN = window.studioDraw || (SOFTWARE ? 'cpu' : 'webgl');
// Multisampling costs a software rasteriser several times the draw; only on a real GPU.
const renderer = new THREE.WebGLRenderer({ canvas, antialias: !SOFTWARE, alpha: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
renderer.setClearColor(0x000000, 0);
const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(30, 1, 0.1, 10000);
const controls = new OrbitControls(camera, canvas);
controls.addEventListener('change', () => draw({ view: true }));
controls.listenToKeyEvents(canvas);  // the focused view: arrows pan, shift+arrows orbit
scene.add(new THREE.HemisphereLight(0xffffff, 0x888888, 2.0));
const sun = new THREE.DirectionalLight(0xffffff, 1.5);
sun.position.set(1, 2, 3);
scene.add(sun);
// What was (re)allocated, for the tests: buffers are reused while they are large enough.
window.studio.allocations = { lines: 0, raster: 0 };
window.studio.draws = { gl: 0, flat: 0 };  // draws of each layer
window.studio.thin = THIN;

const ribbonMaterial = new THREE.ShaderMaterial({
  uniforms: { pixelWidth: { value: 1.0 }, viewportHeight: { value: 600 } },
  vertexShader: `
    attribute vec3 instanceStart; attribute vec3 instanceEnd;
    attribute vec3 instanceColor; attribute float instanceRadius;
    uniform float pixelWidth; uniform float viewportHeight;
    varying vec3 vColor; varying float vSide;
    void main() {
      vec4 a = modelViewMatrix * vec4(instanceStart, 1.0);
      vec4 b = modelViewMatrix * vec4(instanceEnd, 1.0);
      vec4 p = mix(a, b, position.x);
      vec3 side = cross(b.xyz - a.xyz, p.xyz);
      float len = length(side);
      side = len > 0.0 ? side / len : vec3(1.0, 0.0, 0.0);
      float pix = -p.z * 2.0 / (projectionMatrix[1][1] * viewportHeight);
      float r = instanceRadius > 0.0 ? max(instanceRadius, 0.5 * pixelWidth * pix) : 0.0;
      p.xyz += side * r * position.y;
      vColor = instanceColor; vSide = position.y;
      gl_Position = projectionMatrix * p;
    }`,
  fragmentShader: `
    varying vec3 vColor; varying float vSide;
    void main() {
      float s = sqrt(max(0.0, 1.0 - vSide * vSide));
      gl_FragColor = vec4(vColor * (0.55 + 0.45 * s), 1.0);
    }`,
});
// Thin fibers (under 1.5 pixels wide at the target) are drawn as plain one-pixel lines
// (WebGL's, or the page's own with software WebGL). Zoomed in, or for thick fibers, they
// become ribbons of their true width.
const lineMaterial = new THREE.ShaderMaterial({
  vertexShader: `
    attribute vec3 color; varying vec3 vColor;
    void main() { vColor = color; gl_Position = projectionMatrix * modelViewMatrix * vec4(position, 1.0); }`,
  fragmentShader: `varying vec3 vColor; void main() { gl_FragColor = vec4(vColor, 1.0); }`,
});
let fibers = null;  // the fibers object in the scene: WebGL lines or ribbons, or none (cpu lines)
let lines = null, ribbons = null;
let ghost = null;

function pixelsPerUnit() {
  const dist = camera.position.distanceTo(controls.target);
  return canvas.height / (2 * dist * Math.tan(THREE.MathUtils.degToRad(camera.fov) / 2));
}
// Which way the fibers are drawn now: 'ribbons' (zoomed in, or thick), else THIN's lines.
function fiberMode() {
  const g = state.geometry;
  if (!g) return 'none';
  return 2 * g.maxRadius * pixelsPerUnit() >= 1.5 ? 'ribbons' : THIN;
}
function chooseFibers(mode) {
  const g = state.geometry;
  if (mode === 'ribbons' && !ribbons) ribbons = makeRibbons(g);
  if (mode === 'webgl' && !lines?.userData.current) updateLines(g);
  const want = mode === 'ribbons' ? ribbons : mode === 'webgl' ? lines : null;
  if (fibers !== want) { if (fibers) scene.remove(fibers); fibers = want; if (fibers) scene.add(fibers); }
}
// One indexed line draw of the shared points, its buffers reused while they are large
// enough (bufferSubData instead of new buffers) and drawn up to the current fill's size.
function updateLines(g) {
  const V = g.header.vertices, F = g.counts.length, nIndex = 2 * Math.max(V - F, 0);
  let geo = lines?.geometry;
  if (!geo || geo.attributes.position.count < V || geo.index.count < nIndex) {
    if (geo) geo.dispose();
    const cap = Math.ceil(V * 1.25), icap = Math.ceil(nIndex * 1.25);
    geo = new THREE.BufferGeometry();
    geo.setAttribute('position', new THREE.BufferAttribute(new Float32Array(3 * cap), 3).setUsage(THREE.DynamicDrawUsage));
    geo.setAttribute('color', new THREE.BufferAttribute(new Uint8Array(3 * cap), 3, true).setUsage(THREE.DynamicDrawUsage));
    geo.setIndex(new THREE.BufferAttribute(new Uint32Array(icap), 1).setUsage(THREE.DynamicDrawUsage));
    if (lines) scene.remove(lines);
    if (fibers === lines) fibers = null;
    lines = new THREE.LineSegments(geo, lineMaterial);
    lines.frustumCulled = false;
    window.studio.allocations.lines += 1;
  }
  const index = geo.index.array;
  let k = 0, off = 0;
  for (let f = 0; f < F; f++) {
    for (let v = off; v < off + g.counts[f] - 1; v++) { index[k++] = v; index[k++] = v + 1; }
    off += g.counts[f];
  }
  const pos = geo.attributes.position, col = geo.attributes.color;
  pos.array.set(g.points); col.array.set(g.colour);
  for (const [a, n] of [[pos, 3 * V], [col, 3 * V], [geo.index, nIndex]]) {
    a.clearUpdateRanges(); a.addUpdateRange(0, n); a.needsUpdate = true;
  }
  geo.setDrawRange(0, nIndex);
  lines.userData.current = true;
}
function makeRibbons(g) {
  const V = g.header.vertices;
  const geo = new THREE.InstancedBufferGeometry();
  geo.setAttribute('position', new THREE.Float32BufferAttribute([0, -1, 0, 0, 1, 0, 1, -1, 0, 1, 1, 0], 3));
  geo.setIndex([0, 2, 1, 2, 3, 1]);
  const buf = new THREE.InstancedInterleavedBuffer(g.points, 3, 1);
  geo.setAttribute('instanceStart', new THREE.InterleavedBufferAttribute(buf, 3, 0));
  geo.setAttribute('instanceEnd', new THREE.InterleavedBufferAttribute(buf, 3, 3));
  geo.setAttribute('instanceColor', new THREE.InstancedBufferAttribute(g.colour, 3, true));
  geo.setAttribute('instanceRadius', new THREE.InstancedBufferAttribute(g.radius, 1));
  geo.instanceCount = Math.max(V - 1, 0);
  const obj = new THREE.Mesh(geo, ribbonMaterial);
  obj.frustumCulled = false;
  return obj;
}

// The page's own line rasteriser (THIN === 'cpu'): every segment one pixel wide, clipped
// to the view, depth-tested per pixel, the colour of its nearer end; like WebGL's lines.
const raster = { ctx: flat.getContext('2d', { alpha: false }), image: null, rgba: null, depth: null, sx: null, sy: null, sz: null, drawn: true };  // alpha: false starts black: clearFlat paints it white
function rasterFibers(g) {
  const W = canvas.width, H = canvas.height, r = raster;
  if (!r.image || r.image.width !== W || r.image.height !== H) {
    flat.width = W; flat.height = H;
    r.image = r.ctx.createImageData(W, H);
    r.rgba = new Uint32Array(r.image.data.buffer);
    r.depth = new Float32Array(W * H);
    window.studio.allocations.raster += 1;
  }
  const rgba = r.rgba, depth = r.depth;
  rgba.fill(0xffffffff);
  depth.fill(Infinity);
  const V = g.header.vertices;
  if (!r.sx || r.sx.length < V) {
    const cap = Math.ceil(V * 1.25);
    r.sx = new Float32Array(cap); r.sy = new Float32Array(cap); r.sz = new Float32Array(cap);
  }
  const sx = r.sx, sy = r.sy, sz = r.sz, p = g.points, colour = g.colour32;
  camera.updateMatrixWorld();
  const m = new THREE.Matrix4().multiplyMatrices(camera.projectionMatrix, camera.matrixWorldInverse).elements;
  const near = camera.near;
  for (let v = 0; v < V; v++) {
    const x = p[3 * v], y = p[3 * v + 1], z = p[3 * v + 2];
    const w = m[3] * x + m[7] * y + m[11] * z + m[15];
    if (w < near) { sz[v] = NaN; continue; }  // behind the near plane: its segments are left out
    sx[v] = ((m[0] * x + m[4] * y + m[8] * z + m[12]) / w + 1) * 0.5 * W;
    sy[v] = (1 - (m[1] * x + m[5] * y + m[9] * z + m[13]) / w) * 0.5 * H;
    sz[v] = (m[2] * x + m[6] * y + m[10] * z + m[14]) / w;
  }
  const Wmax = W - 1e-3, Hmax = H - 1e-3, counts = g.counts;
  let off = 0;
  for (let f = 0; f < counts.length; f++) {
    const end = off + counts[f] - 1;
    for (let v = off; v < end; v++) {
      let x0 = sx[v], y0 = sy[v], z0 = sz[v], x1 = sx[v + 1], y1 = sy[v + 1], z1 = sz[v + 1];
      if (!(z0 <= 1 && z1 <= 1)) continue;  // NaN (behind) or beyond the far plane
      const c0 = colour[v], c1 = colour[v + 1];
      if (!(x0 >= 0 && x0 <= Wmax && x1 >= 0 && x1 <= Wmax && y0 >= 0 && y0 <= Hmax && y1 >= 0 && y1 <= Hmax)) {
        // Liang-Barsky: the part of the segment inside the view, if any.
        const dx = x1 - x0, dy = y1 - y0;
        let t0 = 0, t1 = 1, ok = true;
        for (const [pp, q] of [[-dx, x0], [dx, Wmax - x0], [-dy, y0], [dy, Hmax - y0]]) {
          if (pp === 0) { if (q < 0) { ok = false; break; } continue; }
          const t = q / pp;
          if (pp < 0) { if (t > t1) { ok = false; break; } if (t > t0) t0 = t; } else { if (t < t0) { ok = false; break; } if (t < t1) t1 = t; }
        }
        if (!ok) continue;
        const dz = z1 - z0;
        x1 = x0 + t1 * dx; y1 = y0 + t1 * dy; z1 = z0 + t1 * dz;
        x0 += t0 * dx; y0 += t0 * dy; z0 += t0 * dz;
      }
      const dx = x1 - x0, dy = y1 - y0, n = Math.ceil(Math.max(Math.abs(dx), Math.abs(dy)));
      const ix = n ? dx / n : 0, iy = n ? dy / n : 0, iz = n ? (z1 - z0) / n : 0, half = n >> 1;
      let x = x0, y = y0, z = z0;
      for (let s = 0; s <= n; s++) {
        const i = (y | 0) * W + (x | 0);
        if (z < depth[i]) { depth[i] = z; rgba[i] = s <= half ? c0 : c1; }
        x += ix; y += iy; z += iz;
      }
    }
    off += counts[f];
  }
  r.ctx.putImageData(r.image, 0, 0);
  r.drawn = true;
}
function clearFlat() {
  if (!raster.drawn) return;
  raster.ctx.fillStyle = '#fff';
  raster.ctx.fillRect(0, 0, flat.width, flat.height);
  raster.drawn = false;
}

function resize() {
  const w = canvas.clientWidth, h = canvas.clientHeight;
  if (canvas.width !== Math.floor(w * renderer.getPixelRatio()) || canvas.height !== Math.floor(h * renderer.getPixelRatio())) {
    renderer.setSize(w, h, false);
    camera.aspect = w / Math.max(h, 1);
    camera.updateProjectionMatrix();
    dirty.gl = dirty.flat = true;
  }
  ribbonMaterial.uniforms.viewportHeight.value = canvas.height;
}
// What the next frame must redraw: the WebGL layer (ghost, and fibers unless cpu lines),
// the 2D layer (cpu lines). A new fill in cpu mode touches only the 2D layer.
const dirty = { gl: true, flat: true };
function render() {
  state.renderAt = performance.now();
  resize();
  const mode = fiberMode();
  if (mode !== dirty.mode) { dirty.gl = dirty.flat = true; dirty.mode = mode; }
  chooseFibers(mode);
  if (mode === 'cpu') { if (dirty.flat) { rasterFibers(state.geometry); window.studio.draws.flat += 1; } } else clearFlat();
  if (dirty.gl) { renderer.render(scene, camera); window.studio.draws.gl += 1; }
  dirty.gl = dirty.flat = false;
}
let drawQueued = false;
// Redraw at the next animation frame (``now``: at once); ``what``: {view} (camera, size,
// ghost: both layers) or {fibers} (new fibers or colours: the layer they are drawn on).
function draw(what = { view: true }) {
  if (what.view) dirty.gl = dirty.flat = true;
  if (what.fibers) { if (fiberMode() === 'cpu') dirty.flat = true; else dirty.gl = true; }
  if (what.now) { render(); return; }  // a draw queued before finds nothing dirty
  if (drawQueued) return;
  drawQueued = true;
  requestAnimationFrame(() => { drawQueued = false; render(); });
}
window.addEventListener('resize', () => draw());
// For benchmarks: the time of one draw of both layers, read back to be sure it ran.
window.studio.timeDraw = () => {
  const t = performance.now(), px = new Uint8Array(4), gl = renderer.getContext();
  dirty.gl = dirty.flat = true;
  render();
  gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
  return performance.now() - t;
};

function frame(bounds) {
  const lo = new THREE.Vector3(...bounds[0]), hi = new THREE.Vector3(...bounds[1]);
  const centre = lo.clone().add(hi).multiplyScalar(0.5);
  const radius = hi.clone().sub(lo).length() / 2;
  const dist = radius / Math.sin(THREE.MathUtils.degToRad(camera.fov) / 2) * 1.05;
  controls.target.copy(centre);
  camera.position.copy(centre).add(new THREE.Vector3(0.75, 0.35, 1).normalize().multiplyScalar(dist));
  camera.near = dist / 100; camera.far = dist * 10;
  camera.up.set(0, 1, 0);
  camera.updateProjectionMatrix();
  controls.update();
}
$('reset').onclick = () => { if (state.geometry) frame(state.geometry.header.bounds); draw(); };
$('ghost').onchange = () => { if (ghost) ghost.visible = $('ghost').checked; draw(); };
$('colour').onchange = () => { if (state.geometry) { recolour(); draw({ fibers: true }); } };

function srgb(c) { return c <= 0.0031308 ? 12.92 * c : 1.055 * Math.pow(c, 1 / 2.4) - 0.055; }
const PALETTE = [[0.55, 0.42, 0.3], [0.2, 0.4, 0.75], [0.8, 0.3, 0.25], [0.3, 0.6, 0.3], [0.6, 0.4, 0.7], [0.85, 0.65, 0.2]];
function ramp(t) {  // dark blue (deep) .. yellow (surface), viridis-like
  const stops = [[0.27, 0.0, 0.33], [0.23, 0.32, 0.55], [0.13, 0.57, 0.55], [0.37, 0.79, 0.38], [0.99, 0.91, 0.14]];
  const x = Math.min(Math.max(t, 0), 1) * (stops.length - 1), i = Math.min(Math.floor(x), stops.length - 2), f = x - i;
  return stops[i].map((v, k) => v + f * (stops[i + 1][k] - v));
}

// Per-vertex colours: RGB bytes for WebGL (g.colour) and packed RGBA for the rasteriser.
function recolour() {
  const g = state.geometry, mode = $('colour').value;
  const col = g.colour, col32 = g.colour32, V = g.header.vertices;
  let off = 0;
  const kindRGB = g.header.kinds.map((k, i) => (k.color ? k.color.map(srgb) : PALETTE[i % PALETTE.length]));
  let deepest = 1e-9;
  if (mode === 'depth') for (let v = 0; v < V; v++) deepest = Math.max(deepest, -g.depth[v]);
  for (let f = 0; f < g.counts.length; f++) {
    const n = g.counts[f], rgb = kindRGB[g.kinds[f]] || PALETTE[0];
    let outside = false;
    if (mode === 'misfit') for (let v = off; v < off + n; v++) if (g.depth[v] > 0) { outside = true; break; }
    for (let v = off; v < off + n; v++) {
      let c = rgb;
      if (mode === 'depth') c = ramp(1 - Math.max(-g.depth[v], 0) / deepest);
      else if (mode === 'misfit') c = g.depth[v] > 0 ? [0.85, 0.1, 0.1] : (outside ? [0.95, 0.6, 0.2] : [0.75, 0.75, 0.75]);
      const r = c[0] * 255, gr = c[1] * 255, b = c[2] * 255;
      col[3 * v] = r; col[3 * v + 1] = gr; col[3 * v + 2] = b;
      col32[v] = (0xff000000 | (col[3 * v + 2] << 16) | (col[3 * v + 1] << 8) | col[3 * v]) >>> 0;
    }
    off += n;
  }
  if (lines) lines.userData.current = false;  // refilled from g when next drawn
  if (ribbons) ribbons.geometry.attributes.instanceColor.needsUpdate = true;
}

function showGeometry(buffer, t0, tRecv) {
  const view = new DataView(buffer);
  const hlen = view.getUint32(0, true);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, hlen)));
  let at = 4 + hlen;
  const V = header.vertices, F = header.fibers;
  const take = (Type, n) => { const a = new Type(buffer, at, n); at += n * 4; return a; };
  const points = take(Float32Array, 3 * V), counts = take(Int32Array, F), kinds = take(Int32Array, F);
  const radii = take(Float32Array, F), depth = take(Float32Array, V);
  const radius = new Float32Array(V), colour = new Uint8Array(3 * V), colour32 = new Uint32Array(V);
  let off = 0;
  for (let f = 0; f < F; f++) { radius.fill(radii[f], off, off + counts[f] - 1); off += counts[f]; }
  state.geometry = { header, points, counts, kinds, radii, depth, radius, colour, colour32 };
  state.geometry.maxRadius = radii.reduce((a, b) => Math.max(a, b), 0);
  recolour();
  // Ribbons are built from a fill's own arrays when first needed (zoomed in).
  if (ribbons) { if (fibers === ribbons) { scene.remove(ribbons); fibers = null; } ribbons.geometry.dispose(); ribbons = null; }
  const shapeKey = JSON.stringify([state.settings.shape, state.settings.args.scale_to || '']);
  if (state.framed !== shapeKey) { state.framed = shapeKey; frame(header.bounds); }
  state.ghostDone = loadGhost();
  $('command').value = header.command + (header.recipe_file ? `\n# ${header.recipe_file}: the "recipe .toml" download` : '');
  const id = header.id, tBuilt = performance.now();
  // Drawn at once, not at the next animation frame: the draw overlaps the wait for it.
  draw({ fibers: true, now: true });
  const tRender = state.renderAt;
  requestAnimationFrame(() => {
    // This frame shows the fibers drawn above; take the time at the next one, when this
    // one is on screen.
    requestAnimationFrame(() => {
      const ms = performance.now() - t0;
      // ms: input event to frame; answer: until the fibers arrived; build: arrays to
      // buffers; wait: until the draw; draw: the draw to the second animation frame.
      window.studio.latencies.push({
        id, ms, t0, fibers: F, vertices: V, answer: tRecv - t0, build: tBuilt - tRecv,
        wait: tRender - tBuilt, draw: performance.now() - tRender, mode: dirty.mode,
      });
      if (window.studio.latencies.length > 500) window.studio.latencies.shift();
      window.studio.drawn = { id, fibers: F, vertices: V, seed: header.seed, checksum: checksum(points), command: header.command };
      $('latency').textContent = `${F} fibers drawn ${ms.toFixed(0)} ms after the change`;
      releaseLoad();
    });
  });
}

function checksum(a) {  // order-sensitive sum over the float32 coordinates
  let s = 0;
  for (let i = 0; i < a.length; i++) s = (s + a[i] * ((i % 7) + 1)) % 1e9;
  return s;
}

async function loadGhost() {
  const key = JSON.stringify([state.settings.shape, state.settings.args.scale_to || '']);
  if (state.ghostKey === key) return;
  state.ghostKey = key;
  const q = new URLSearchParams({ shape: state.settings.shape, scale_to: state.settings.args.scale_to || '' });
  const r = await fetch('/api/ghost?' + q);
  if (!r.ok || state.ghostKey !== key) return;
  const b = await r.arrayBuffer();
  const v = new DataView(b), nv = v.getUint32(0, true), nf = v.getUint32(4, true);
  if (ghost) { scene.remove(ghost); ghost.geometry.dispose(); ghost = null; }
  if (!nf) return;
  const geo = new THREE.BufferGeometry();
  geo.setAttribute('position', new THREE.BufferAttribute(new Float32Array(b, 8, 3 * nv), 3));
  geo.setIndex(new THREE.BufferAttribute(new Uint32Array(b, 8 + 12 * nv, 3 * nf), 1));
  geo.computeVertexNormals();
  ghost = new THREE.Mesh(geo, new THREE.MeshStandardMaterial({
    color: 0x8aa6c8, transparent: true, opacity: 0.18, depthWrite: false, side: THREE.FrontSide, roughness: 0.6,
  }));
  ghost.renderOrder = 1;
  ghost.visible = $('ghost').checked;
  scene.add(ghost);
  window.studio.ghost = { key, triangles: nf };
  draw();
}

// ---------- the connection ----------
let ws = null;
function connect() {
  ws = new WebSocket(`ws://${location.host}/ws`);
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => refill();
  ws.onmessage = (ev) => {
    if (ev.data instanceof ArrayBuffer) {
      const id = new DataView(ev.data).getUint32(0, true) && JSON.parse(new TextDecoder().decode(new Uint8Array(ev.data, 4, new DataView(ev.data).getUint32(0, true)))).id;
      if (id !== state.fillId) return;  // superseded: never shown late
      busy(false);
      showError(null);
      showGeometry(ev.data, state.sentAt.get(id), performance.now());
      return;
    }
    const msg = JSON.parse(ev.data);
    if (msg.id !== null && msg.id !== state.fillId) return;
    if (msg.type === 'progress') {
      clearTimeout(busyTimer);
      $('progress').hidden = false; $('progress').value = msg.fraction;
      $('status').textContent = `${msg.stage} ${Math.round(100 * msg.fraction)} %`;
    } else if (msg.type === 'measures') {
      state.measures = msg.measures; window.studio.measures = msg.measures; window.studio.measuresId = msg.id; showMeasures();
    } else if (msg.type === 'error') {
      busy(false); showError(msg.message);
    }
  };
  ws.onclose = () => { $('status').textContent = 'disconnected: is the studio still running?'; };
}

// The indicator shows only for a fill that takes a while: for a quick one it would flash,
// and its animation repaints the page every frame, beside the fill and the draw.
let busyTimer = null;
function busy(on) {
  clearTimeout(busyTimer);
  busyTimer = null;
  if (on) {
    busyTimer = setTimeout(() => {
      $('progress').hidden = false; $('status').textContent = 'filling…'; $('progress').removeAttribute('value');
    }, 250);
  } else {
    $('progress').hidden = true; $('status').textContent = '';
  }
}
function showError(text) {
  $('error').hidden = !text;
  $('error').textContent = text || '';
  if (text) window.studio.errors.push(text);
}

function refill(t0 = performance.now()) {
  if (!ws || ws.readyState !== 1) { writeURL(); return; }
  state.fillId += 1;
  state.sentAt.set(state.fillId, t0);
  if (state.sentAt.size > 200) state.sentAt.delete(state.sentAt.keys().next().value);
  ws.send(JSON.stringify({ type: 'fill', id: state.fillId, settings: payload() }));
  writeURL();  // after the send: the fill need not wait for it
  busy(true);
}

function payload() {
  const s = state.settings, args = {};
  for (const [k, v] of Object.entries(s.args)) if (v !== '' && v !== false && v != null && !(usesKinds() && FIBER_ONLY.includes(k))) args[k] = v;
  return { shape: s.shape, args, mixture: s.mixture };
}
const FIBER_ONLY = ['crimp', 'phi', 'theta', 'length', 'radius'];
function usesKinds() { return Boolean(state.settings.args.recipe || state.settings.mixture); }

// ---------- settings in the URL ----------
function writeURL() {
  const q = new URLSearchParams();
  q.set('shape', state.settings.shape);
  for (const [k, v] of Object.entries(payload().args)) q.set(k, v === true ? '1' : String(v));
  if (state.settings.mixture) q.set('mixture', JSON.stringify(state.settings.mixture));
  history.replaceState(null, '', '?' + q.toString());
}
function readURL() {
  const q = new URLSearchParams(location.search), fields = new Map(state.schema.fields.map((f) => [f.dest, f]));
  if (q.get('shape')) state.settings.shape = q.get('shape');
  for (const [k, v] of q) {
    const f = fields.get(k);
    if (f) state.settings.args[k] = f.kind === 'flag' ? v === '1' : v;
  }
  if (q.get('mixture')) try { state.settings.mixture = JSON.parse(q.get('mixture')); } catch { /* left out */ }
  if (!state.settings.args.seed) state.settings.args.seed = String(newSeed());
}
function newSeed() { return Math.floor(Math.random() * 2 ** 31); }

// ---------- the panel ----------
function buildPanel() {
  const form = $('settings'), groups = new Map();
  for (const f of state.schema.fields) {
    if (!groups.has(f.group)) {
      const fs = document.createElement('fieldset');
      fs.innerHTML = `<legend>${f.group}</legend>`;
      form.appendChild(fs); groups.set(f.group, fs);
    }
    groups.get(f.group).appendChild(fieldElement(f));
  }
}

function fieldElement(f) {
  const div = document.createElement('div');
  div.className = 'field'; div.dataset.dest = f.dest; div.title = f.help;
  const label = document.createElement('label');
  label.textContent = f.label + (f.metavar ? ' ' + [].concat(f.metavar).join(' ') : '');
  label.htmlFor = 'opt-' + f.dest;  // a click on the flag focuses its control; readers say it
  div.appendChild(label);
  let input;
  const value = state.settings.args[f.dest];
  if (f.kind === 'flag') {
    input = document.createElement('input'); input.type = 'checkbox'; input.checked = Boolean(value);
    label.prepend(input);
  } else if (f.kind === 'choice' || f.dest === 'crimp' || f.dest === 'recipe') {
    input = document.createElement('select');
    const opts = f.dest === 'crimp' ? Object.entries(state.schema.presets).map(([k, p]) => [k, `${k}: ${p.look}`])
      : f.dest === 'recipe' ? Object.entries(state.schema.recipes).map(([k, r]) => [k, k])
        : f.choices.map((c) => [c, c]);
    const dflt = f.dest === 'crimp' ? '(default)' : f.dest === 'recipe' ? '(none: one kind)' : null;
    if (dflt) input.appendChild(new Option(dflt, ''));
    for (const [k, text] of opts) input.appendChild(new Option(text, k));
    input.value = value ?? (f.default ?? '');
    div.appendChild(input);
  } else {
    input = document.createElement('input'); input.type = 'text';
    input.placeholder = f.default == null ? '(default)' : [].concat(f.default).join(' ');
    input.value = value ?? '';
    if (f.kind === 'int') input.inputMode = 'numeric';
    div.appendChild(input);
    if (f.dest === 'seed') {
      const b = document.createElement('button'); b.type = 'button'; b.textContent = 'new seed'; b.id = 'new-seed';
      b.onclick = (ev) => { input.value = String(newSeed()); changed(f, input, ev); };
      div.appendChild(b);
    }
    if (f.dest === 'count') countSlider(f, input, div);
  }
  input.name = f.dest; input.id = 'opt-' + f.dest;
  input.setAttribute('aria-describedby', 'help-' + f.dest);
  input.addEventListener(f.kind === 'flag' || input.tagName === 'SELECT' ? 'change' : 'input', (ev) => changed(f, input, ev));
  const help = document.createElement('small'); help.textContent = f.help; help.id = 'help-' + f.dest;
  div.appendChild(help);
  return div;
}

// The count slider stops at counts a person asks for: 10, 15, 20, 30, 50, 70 in every
// decade up to the studio's limit (a quarter of the way is 100, half 1000); the box
// beside it takes any count. Arrow keys step one stop.
function countStops(limit) {
  const out = [];
  for (let d = 10; d <= limit; d *= 10) for (const m of [1, 1.5, 2, 3, 5, 7]) if (m * d <= limit) out.push(m * d);
  if (out.at(-1) !== limit) out.push(limit);
  return out;
}
function countSlider(f, input, div) {
  const stops = countStops(state.schema.limits.fibers);
  const r = document.createElement('input'); r.type = 'range'; r.id = 'count-slider';
  r.min = 0; r.max = stops.length - 1; r.step = 1;
  r.setAttribute('aria-label', 'fiber count, in steps');
  const nearest = () => {  // the stop nearest the box's count, on a log scale
    const n = Number(input.value || f.default);
    if (!(n > 0)) return;
    let best = 0;
    for (let i = 0; i < stops.length; i++) if (Math.abs(Math.log(stops[i] / n)) < Math.abs(Math.log(stops[best] / n))) best = i;
    r.value = best; r.setAttribute('aria-valuetext', `${n} fibers`);
  };
  r.oninput = (ev) => { input.value = String(stops[Number(r.value)]); r.setAttribute('aria-valuetext', `${input.value} fibers`); changed(f, input, ev); };
  input.addEventListener('input', nearest);
  nearest();
  const row = document.createElement('div'); row.className = 'count-row';
  input.replaceWith(row); row.append(input, r);
  div.appendChild(row);
}

function changed(f, input, ev) {
  const t0 = ev && ev.timeStamp ? ev.timeStamp : performance.now();
  state.settings.args[f.dest] = f.kind === 'flag' ? input.checked : input.value;
  if (f.dest === 'recipe') { state.settings.mixture = null; buildMixture(); }
  if (f.dest === 'scale_to') state.ghostKey = null;
  markFiberFields();
  refill(t0);
}

function markFiberFields() {
  for (const d of FIBER_ONLY) {
    const el = document.querySelector(`.field[data-dest="${d}"]`);
    if (el) el.classList.toggle('off', usesKinds());
  }
}

// ---------- the mixture editor ----------
function currentMixture() {
  if (state.settings.mixture) return state.settings.mixture;
  const r = state.settings.args.recipe;
  return r ? state.schema.recipes[r] : null;
}
function toHex(rgb) { return '#' + rgb.map((c) => Math.round(srgb(c) * 255).toString(16).padStart(2, '0')).join(''); }
function fromHex(hex) {
  return [1, 3, 5].map((i) => { const c = parseInt(hex.slice(i, i + 2), 16) / 255; return +(c <= 0.04045 ? c / 12.92 : ((c + 0.055) / 1.055) ** 2.4).toFixed(4); });
}
function lengthText(l) {
  if (l == null) return '';
  if (typeof l === 'number') return String(l);
  if (Array.isArray(l)) return l.join(' ');
  return Object.entries(l).map(([k, v]) => `${k}=${v}`).join(' ');
}
function parseLength(text) {
  const t = text.trim();
  if (t.includes('=')) return Object.fromEntries(t.split(/\s+/).map((p) => { const [k, v] = p.split('='); return [k, Number(v)]; }));
  const parts = t.split(/\s+/).map(Number);
  return parts.length === 1 ? parts[0] : parts;
}
function buildMixture() {
  const box = $('mixture'); box.innerHTML = '';
  const m = currentMixture();
  if (!m) { box.textContent = 'one kind (the fibers options); pick a recipe or add kinds'; return; }
  m.kind.forEach((k, i) => {
    const row = document.createElement('div'); row.className = 'kind';
    const add = (name, el) => { const l = document.createElement('label'); l.textContent = name; l.appendChild(el); row.appendChild(l); return el; };
    const text = (name, v, set) => { const e = document.createElement('input'); e.value = v ?? ''; e.dataset.key = name; e.oninput = (ev) => edit(i, set(e.value), ev); return add(name, e); };
    text('name', k.name, (v) => ({ name: v }));
    text('proportion', k.proportion, (v) => ({ proportion: Number(v) }));
    const c = document.createElement('input'); c.type = 'color'; c.value = toHex(k.color || [0.5, 0.45, 0.4]); c.dataset.key = 'color';
    c.oninput = (ev) => edit(i, { color: fromHex(c.value) }, ev); add('colour', c);
    const crimp = document.createElement('select'); crimp.dataset.key = 'crimp';
    for (const p of Object.keys(state.schema.presets)) crimp.appendChild(new Option(p, p));
    if (typeof k.crimp !== 'string') crimp.appendChild(new Option('custom φ/θ', '__custom'));
    crimp.value = typeof k.crimp === 'string' ? k.crimp : '__custom';
    crimp.onchange = (ev) => { if (crimp.value !== '__custom') edit(i, { crimp: crimp.value }, ev); }; add('crimp', crimp);
    text('length', lengthText(k.length), (v) => ({ length: parseLength(v) }));
    text('vertices', k.vertices, (v) => ({ vertices: v === '' ? undefined : Number(v) }));
    text('radius', k.radius, (v) => ({ radius: v === '' ? undefined : Number(v) }));
    const del = document.createElement('button'); del.type = 'button'; del.textContent = 'remove';
    del.onclick = (ev) => { const mm = ownMixture(); mm.kind.splice(i, 1); if (!mm.kind.length) state.settings.mixture = null; buildMixture(); markFiberFields(); refill(ev.timeStamp); };
    row.appendChild(del);
    box.appendChild(row);
  });
}
function ownMixture() {  // editing a shipped recipe makes it the page's own mixture
  if (!state.settings.mixture) {
    const base = currentMixture();
    state.settings.mixture = base ? structuredClone(base) : { name: 'studio-mixture', kind: [] };
    state.settings.args.recipe = '';
    $('opt-recipe').value = '';
  }
  return state.settings.mixture;
}
function edit(i, change, ev) {
  const m = ownMixture();
  for (const [k, v] of Object.entries(change)) if (v === undefined || (typeof v === 'number' && Number.isNaN(v) && k !== 'proportion')) delete m.kind[i][k]; else m.kind[i][k] = v;
  markFiberFields();
  refill(ev && ev.timeStamp);
}
$('add-kind').onclick = (ev) => {
  const m = ownMixture();
  const d = state.schema.kind_defaults;
  m.kind.push({ name: `kind${m.kind.length + 1}`, proportion: 1.0, crimp: d.crimp, length: d.length, radius: d.radius, color: [0.5, 0.45, 0.4] });
  buildMixture(); markFiberFields(); refill(ev.timeStamp);
};
$('load-recipe').onchange = async (ev) => {
  const file = ev.target.files[0];
  if (!file) return;
  const r = await fetch('/api/recipe-table', { method: 'POST', body: JSON.stringify({ text: await file.text() }) });
  const out = await r.json();
  if (!r.ok) { showError(out.error); return; }
  state.settings.mixture = out.recipe; state.settings.args.recipe = ''; $('opt-recipe').value = '';
  buildMixture(); markFiberFields(); refill();
  ev.target.value = '';
};

// ---------- measures ----------
const MEASURES = [
  ['fibers', 'fibers'], ['vertex containment', 'vertex_containment', '%'], ['fiber containment', 'fiber_containment', '%'],
  ['worst protrusion', 'worst_protrusion'], ['  relative to length', 'worst_protrusion_rel'],
  ['uniformity CV', 'uniformity_cv'], ['  (uniform points)', 'uniformity_cv_poisson'], ['depth KS distance', 'depth_ks'],
  ['volume fraction', 'volume_fraction'], ['overlapping fibers', 'overlapping_fibers'],
  ['t1 placement (s)', 't1'], ['t2 per round (s)', 't2'], ['I rounds', 'I'], ['re-placements', 'replaced'],
  ['dropped', 'dropped'], ['fill (s)', 'fill_seconds'], ['measures (s)', 'measure_seconds'],
];
function showMeasures() {
  const m = state.measures || {}, t = $('measures');
  t.innerHTML = '';
  for (const [label, key, unit] of MEASURES) {
    if (!(key in m)) continue;
    const v = m[key];
    const text = v == null ? '-' : unit === '%' ? (100 * v).toFixed(3) + ' %' : typeof v === 'number' && !Number.isInteger(v) ? v.toPrecision(4) : String(v);
    const tr = t.insertRow(); tr.insertCell().textContent = label; const td = tr.insertCell(); td.textContent = text; td.dataset.key = key;
  }
}

// ---------- export, recipe, command, render ----------
async function download(url, body, fallback) {
  showError(null);
  const r = await fetch(url, { method: 'POST', body: JSON.stringify(body) });
  if (!r.ok) { showError((await r.json()).error); return; }
  const name = (r.headers.get('content-disposition') || '').match(/filename="?([^";]+)"?/);
  const a = document.createElement('a');
  a.href = URL.createObjectURL(await r.blob());
  a.download = name ? name[1] : fallback;
  document.body.appendChild(a); a.click(); a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 60000);
}
$('export').onclick = () => download('/api/export', { settings: payload(), format: $('format').value }, 'fiberfill' + $('format').value);
$('recipe').onclick = () => download('/api/recipe', { settings: payload() }, 'studio-recipe.toml');
$('copy').onclick = () => { navigator.clipboard?.writeText($('command').value.split('\n')[0]); };
$('render-close').onclick = () => { $('render-view').hidden = true; };
// The image shows over the view it renders (same camera), where the person is looking.
$('render').onclick = async () => {
  const w = 640, h = Math.round(640 * canvas.clientHeight / Math.max(canvas.clientWidth, 1));
  const t0 = performance.now();
  $('render-img').removeAttribute('src'); $('render-view').hidden = false;
  const tick = setInterval(() => { $('render-status').textContent = `rendering… ${((performance.now() - t0) / 1000).toFixed(0)} s`; }, 250);
  $('render-status').textContent = 'rendering…';
  try {
    const r = await fetch('/api/render', {
      method: 'POST', body: JSON.stringify({
        settings: payload(), width: w, height: h, samples: $('samples').value, ghost: $('ghost').checked, look: $('look').value,
        camera: { origin: camera.position.toArray(), target: controls.target.toArray(), up: camera.up.toArray(), fov: camera.fov },
      }),
    });
    if (!r.ok) { $('render-status').textContent = (await r.json()).error; return; }
    const url = URL.createObjectURL(await r.blob());
    $('render-img').src = url; $('render-link').href = url;
    $('render-status').textContent = `rendered in ${((performance.now() - t0) / 1000).toFixed(1)} s (click to download)`;
  } finally { clearInterval(tick); }
};

// ---------- shapes and uploads ----------
function buildShapes() {
  const sel = $('shape');
  sel.appendChild(new Option(`start: ${state.schema.start_shape}`, 'start'));
  for (const b of state.schema.builtins) sel.appendChild(new Option(b, 'builtin:' + b));
  sel.value = [...sel.options].some((o) => o.value === state.settings.shape) ? state.settings.shape : 'start';
  sel.onchange = (ev) => setShape(sel.value, ev);
}
function setShape(key, ev) {
  state.settings.shape = key;
  if (!key.startsWith('upload:') && state.settings.shape !== 'start') { state.settings.args.scale_to = ''; $('opt-scale_to').value = ''; }
  refill(ev && ev.timeStamp);
}
async function upload(file) {
  showError(null);
  $('status').textContent = `uploading ${file.name}…`;
  const r = await fetch('/api/upload?name=' + encodeURIComponent(file.name), { method: 'POST', body: file });
  const out = await r.json();
  $('status').textContent = '';
  if (!r.ok) { showError(out.error); return; }
  $('shape').appendChild(new Option(`uploaded: ${out.name}`, out.shape));
  $('shape').value = out.shape;
  if (!state.settings.args.scale_to) { state.settings.args.scale_to = '50'; $('opt-scale_to').value = '50'; }
  setShape(out.shape);
}
$('upload').onchange = (ev) => { if (ev.target.files[0]) upload(ev.target.files[0]); ev.target.value = ''; };
const viewEl = $('view');
viewEl.addEventListener('dragover', (ev) => { ev.preventDefault(); $('drop').hidden = false; });
viewEl.addEventListener('dragleave', () => { $('drop').hidden = true; });
viewEl.addEventListener('drop', (ev) => { ev.preventDefault(); $('drop').hidden = true; const f = ev.dataTransfer.files[0]; if (f) upload(f); });

// ---------- start ----------
(async () => {
  state.schema = await (await fetch('/api/schema')).json();
  readURL();
  for (const [suffix, what] of Object.entries(state.schema.formats)) $('format').appendChild(new Option(`${suffix}  ${what}`, suffix));
  for (const name of state.schema.looks) $('look').appendChild(new Option(name, name));
  $('look').value = state.schema.render.look;  // fiberfill render's defaults
  $('samples').placeholder = `${state.schema.render.samples[$('look').value]}`;
  $('look').onchange = () => { $('samples').placeholder = `${state.schema.render.samples[$('look').value]}`; };
  buildShapes(); buildPanel(); buildMixture(); markFiberFields();
  resize();
  connect();
})();
