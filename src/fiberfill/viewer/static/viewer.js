// The fibers' view, shared by the studio's page (studio.js) and the notebook widget
// (fiberfill/viewer/widget.py with notebook.js): one module, loaded by both. It draws one fill, given as the
// studio's binary geometry message (parseGeometry: a JSON header, then float32/int32
// arrays), inside the shape's translucent ghost, coloured by kind, depth or misfit, with
// orbit controls; as one-pixel lines or, zoomed in, camera-facing ribbons of their radius.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/OrbitControls.js';

function softwareGL() {
  const gl = document.createElement('canvas').getContext('webgl2');
  const info = gl && gl.getExtension('WEBGL_debug_renderer_info');
  const name = info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : '';
  gl?.getExtension('WEBGL_lose_context')?.loseContext();
  return /swiftshader|llvmpipe|software/i.test(name);
}

export const SOFTWARE = softwareGL();

// A binary message's JSON header (wire.py: [header length u32] header JSON, padded to 4
// bytes) and where its arrays start.
export function parseHeader(buffer) {
  const hlen = new DataView(buffer).getUint32(0, true);
  return { header: JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, hlen))), at: 4 + hlen };
}

// The studio's geometry message: [header length u32] header JSON (padded to 4 bytes),
// points (V, 3) f32 (or u16 steps across the header's "quantised" box), counts (F,) i32,
// kinds (F,) i32, radii (F,) f32, depth (V,) f32 (wire.geometry_message; without depth
// when the header says "depth": false, then g.hasDepth is false and the depth zeros).
// Quantised points stay steps (g.steps, g.box: lo and step (3,)), read so by the page's
// rasteriser; g.points (float32) is made from them when first read (WebGL, tests).
export function parseGeometry(buffer, parsed = parseHeader(buffer)) {
  const header = parsed.header;
  let at = parsed.at;
  const V = header.vertices, F = header.fibers;
  const take = (Type, n) => { const a = new Type(buffer, at, n); at += n * 4; return a; };
  const g = { header };
  if (header.quantised) {  // uint16 steps across the points' box
    const [lo, hi] = header.quantised;
    g.steps = new Uint16Array(buffer, at, 3 * V);
    g.box = { lo, step: [0, 1, 2].map((k) => (hi[k] - lo[k]) / 65535) };
    at += 4 * Math.ceil(3 * V / 2);
    let points = null;
    Object.defineProperty(g, 'points', { enumerable: true, get: () => (points ||= stepsToPoints(g.steps, g.box)) });
  } else g.points = take(Float32Array, 3 * V);
  g.counts = take(Int32Array, F); g.kinds = take(Int32Array, F);
  // Without depth (the notebook sends it later, when colour by depth asks for it): zeros.
  g.radii = take(Float32Array, F); g.hasDepth = header.depth !== false;
  g.depth = g.hasDepth ? take(Float32Array, V) : new Float32Array(V);
  return g;
}

function stepsToPoints(q, box) {
  const points = new Float32Array(q.length), [l0, l1, l2] = box.lo, [s0, s1, s2] = box.step;
  for (let i = 0; i < q.length; i += 3) {
    points[i] = l0 + q[i] * s0; points[i + 1] = l1 + q[i + 1] * s1; points[i + 2] = l2 + q[i + 2] * s2;
  }
  return points;
}

// A fill's depth sent after its fibers (wire.depth_message): header, then depth (V,) f32.
export function parseDepth(buffer) {
  const { header, at } = parseHeader(buffer);
  return { header, depth: new Float32Array(buffer, at, header.vertices) };
}

export function srgb(c) { return c <= 0.0031308 ? 12.92 * c : 1.055 * Math.pow(c, 1 / 2.4) - 0.055; }
const PALETTE = [[0.55, 0.42, 0.3], [0.2, 0.4, 0.75], [0.8, 0.3, 0.25], [0.3, 0.6, 0.3], [0.6, 0.4, 0.7], [0.85, 0.65, 0.2]];
function ramp(t) {  // dark blue (deep) .. yellow (surface), viridis-like
  const stops = [[0.27, 0.0, 0.33], [0.23, 0.32, 0.55], [0.13, 0.57, 0.55], [0.37, 0.79, 0.38], [0.99, 0.91, 0.14]];
  const x = Math.min(Math.max(t, 0), 1) * (stops.length - 1), i = Math.min(Math.floor(x), stops.length - 2), f = x - i;
  return stops[i].map((v, k) => v + f * (stops[i + 1][k] - v));
}

// A view in ``canvas`` (WebGL) over ``flat`` (a 2D canvas). opts: colourBy() -> 'kind' |
// 'depth' | 'misfit'; ghostVisible() -> bool; thin: 'cpu' | 'webgl' to force a way of
// drawing thin fibers; stats: an object that gets draws, allocations, thin, timeDraw.
export function createViewer(canvas, flat, opts) {
  const stats = opts.stats || {};
  const vs = { geometry: null, renderAt: 0 };
  // Two layers: a 2D canvas (#flat, white) under the WebGL canvas (#canvas, transparent).
  // With a GPU, WebGL draws everything and #flat stays white. With software WebGL (headless
  // chromium's SwiftShader: about 0.6 us per vertex, 40 ms for 2048 fibers of 31 vertices)
  // thin fibers are drawn by the page itself into #flat, one-pixel lines with a depth
  // buffer (about 5 ms), and WebGL draws only the ghost, and only when the view changes.
  // 'cpu' or 'webgl' for thin fibers; a page may ask for one (opts.thin: the tests do).
  const THIN = opts.thin || (SOFTWARE ? 'cpu' : 'webgl');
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
  stats.allocations = { lines: 0, raster: 0 };
  stats.draws = { gl: 0, flat: 0 };  // draws of each layer
  stats.thin = THIN;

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
    const g = vs.geometry;
    if (!g) return 'none';
    return 2 * g.maxRadius * pixelsPerUnit() >= 1.5 ? 'ribbons' : THIN;
  }
  function chooseFibers(mode) {
    const g = vs.geometry;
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
      stats.allocations.lines += 1;
    }
    const index = geo.index.array;
    let k = 0, off = 0;
    for (let f = 0; f < F; f++) {
      for (let v = off; v < off + g.counts[f] - 1; v++) { index[k++] = v; index[k++] = v + 1; }
      off += g.counts[f];
    }
    const pos = geo.attributes.position, col = geo.attributes.color;
    pos.array.set(g.points); col.array.set(rgbColours(g));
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
    geo.setAttribute('instanceColor', new THREE.InstancedBufferAttribute(rgbColours(g), 3, true));
    const radius = new Float32Array(V), F = g.counts.length;  // per segment start; 0 across fibers
    for (let f = 0, off = 0; f < F; off += g.counts[f], f++) radius.fill(g.radii[f], off, off + g.counts[f] - 1);
    geo.setAttribute('instanceRadius', new THREE.InstancedBufferAttribute(radius, 1));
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
      stats.allocations.raster += 1;
    }
    const rgba = r.rgba, depth = r.depth;
    rgba.fill(0xffffffff);
    depth.fill(Infinity);
    const V = g.header.vertices;
    if (!r.sx || r.sx.length < V) {
      const cap = Math.ceil(V * 1.25);
      r.sx = new Float32Array(cap); r.sy = new Float32Array(cap); r.sz = new Float32Array(cap);
    }
    const sx = r.sx, sy = r.sy, sz = r.sz, p = g.steps || g.points, colour = g.colour32;
    camera.updateMatrixWorld();
    const mat = new THREE.Matrix4().multiplyMatrices(camera.projectionMatrix, camera.matrixWorldInverse);
    // Quantised points are read as steps: the step and the box's corner go into the matrix.
    if (g.steps) mat.multiply(new THREE.Matrix4().makeTranslation(...g.box.lo).scale(new THREE.Vector3(...g.box.step)));
    const m = mat.elements, near = camera.near;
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

  // The canvas's CSS size, from the ResizeObserver below: read in a draw, clientWidth would
  // force a layout of the page (after a fill changes its text) in the middle of the draw.
  let cssSize = null;
  function resize() {
    const [w, h] = cssSize || [canvas.clientWidth, canvas.clientHeight];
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
    vs.renderAt = performance.now();
    resize();
    const mode = fiberMode();
    if (mode !== dirty.mode) { dirty.gl = dirty.flat = true; dirty.mode = mode; }
    chooseFibers(mode);
    if (mode === 'cpu') { if (dirty.flat) { rasterFibers(vs.geometry); stats.draws.flat += 1; } } else clearFlat();
    if (dirty.gl) { renderer.render(scene, camera); stats.draws.gl += 1; }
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
  // Redrawn when its own size changes (a notebook's other outputs moving it are no reason).
  let shownSize = '';
  new ResizeObserver((entries) => {
    const box = entries.at(-1).contentRect, size = `${box.width}x${box.height}`;
    cssSize = [box.width, box.height];
    if (size !== shownSize) { shownSize = size; draw(); }
  }).observe(canvas);
  // For benchmarks: the time of one draw of both layers, read back to be sure it ran.
  stats.timeDraw = () => {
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
  // Per-vertex colours, packed RGBA (g.colour32, the rasteriser's); the RGB bytes WebGL
  // reads (g.colour) are unpacked from them when it first needs them (rgbColours).
  function recolour() {
    const g = vs.geometry, mode = opts.colourBy();
    const col32 = g.colour32, V = g.header.vertices, depth = g.depth;
    let off = 0;
    const pack = (c) => (0xff000000 | ((c[2] * 255) << 16) | ((c[1] * 255) << 8) | (c[0] * 255)) >>> 0;
    const kind32 = g.header.kinds.map((k, i) => pack(k.color ? k.color.map(srgb) : PALETTE[i % PALETTE.length]));
    const [red, orange, grey] = [[0.85, 0.1, 0.1], [0.95, 0.6, 0.2], [0.75, 0.75, 0.75]].map(pack);
    let deepest = 1e-9;
    if (mode === 'depth') for (let v = 0; v < V; v++) deepest = Math.max(deepest, -depth[v]);
    for (let f = 0; f < g.counts.length; f++) {
      const n = g.counts[f];
      if (mode === 'depth') {
        for (let v = off; v < off + n; v++) col32[v] = pack(ramp(1 - Math.max(-depth[v], 0) / deepest));
      } else if (mode === 'misfit') {
        let outside = false;
        for (let v = off; v < off + n; v++) if (depth[v] > 0) { outside = true; break; }
        for (let v = off; v < off + n; v++) col32[v] = depth[v] > 0 ? red : (outside ? orange : grey);
      } else col32.fill(kind32[g.kinds[f]] ?? pack(PALETTE[0]), off, off + n);
      off += n;
    }
    g.rgbCurrent = false;
    if (lines) lines.userData.current = false;  // refilled from g when next drawn
    if (ribbons) { rgbColours(g); ribbons.geometry.attributes.instanceColor.needsUpdate = true; }
  }
  function rgbColours(g) {
    if (!g.rgbCurrent) {
      const col = g.colour, col32 = g.colour32;
      for (let v = 0; v < col32.length; v++) {
        const c = col32[v];
        col[3 * v] = c & 255; col[3 * v + 1] = (c >>> 8) & 255; col[3 * v + 2] = (c >>> 16) & 255;
      }
      g.rgbCurrent = true;
    }
    return g.colour;
  }

  // A fill's arrays (parseGeometry's) to the view's: per-vertex colours; framed on its
  // bounds when ``reframe``. Drawn by the next draw().
  function setGeometry(g, reframe) {
    const V = g.header.vertices;
    vs.geometry = Object.assign(g, { colour: new Uint8Array(3 * V), colour32: new Uint32Array(V) });
    vs.geometry.maxRadius = g.radii.reduce((a, b) => Math.max(a, b), 0);
    recolour();
    // Ribbons are built from a fill's own arrays when first needed (zoomed in).
    if (ribbons) { if (fibers === ribbons) { scene.remove(ribbons); fibers = null; } ribbons.geometry.dispose(); ribbons = null; }
    if (reframe) frame(g.header.bounds);
  }
  // The shape's ghost from the studio's ghost message ([nv u32][nf u32] vertices f32 (nv, 3),
  // faces u32 (nf, 3)); returns its triangle count (0: no ghost).
  function setGhost(b, visible) {
    const v = new DataView(b), nv = v.getUint32(0, true), nf = v.getUint32(4, true);
    if (ghost) { scene.remove(ghost); ghost.geometry.dispose(); ghost = null; }
    if (!nf) return 0;
    const geo = new THREE.BufferGeometry();
    geo.setAttribute('position', new THREE.BufferAttribute(new Float32Array(b, 8, 3 * nv), 3));
    geo.setIndex(new THREE.BufferAttribute(new Uint32Array(b, 8 + 12 * nv, 3 * nf), 1));
    geo.computeVertexNormals();
    ghost = new THREE.Mesh(geo, new THREE.MeshStandardMaterial({
      color: 0x8aa6c8, transparent: true, opacity: 0.18, depthWrite: false, side: THREE.FrontSide, roughness: 0.6,
    }));
    ghost.renderOrder = 1;
    ghost.visible = visible;
    scene.add(ghost);
    draw();
    return nf;
  }
  return {
    camera, controls, renderer, draw, frame, setGeometry, setGhost,
    get geometry() { return vs.geometry; },
    get renderAt() { return vs.renderAt; },
    get mode() { return dirty.mode; },
    recolour() { if (vs.geometry) { recolour(); draw({ fibers: true }); } },
    // The depth of the fibers shown, come later: recoloured only if the colours read it.
    setDepth(depth) {
      if (!vs.geometry) return;
      Object.assign(vs.geometry, { depth, hasDepth: true });
      if (opts.colourBy() !== 'kind') this.recolour();
    },
    showGhost(on) { if (ghost) ghost.visible = on; draw(); },
  };
}
