// fiberfill studio: the page. Every setting and default comes from /api/schema (fiberfill.settings);
// a change sends the settings over the websocket, the newest fill wins, and its fibers are
// drawn as one-pixel lines, or, zoomed in, as camera-facing ribbons of their radius.
import { createViewer, parseDepth, parseGeometry, parseHeader, srgb } from '/viewer/viewer.js';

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

// ---------- the view (fiberfill/viewer/static/viewer.js, shared with the notebook) ----------
const canvas = $('canvas');
const view = createViewer(canvas, $('flat'), {
  colourBy: () => $('colour').value, ghostVisible: () => $('ghost').checked,
  thin: window.studioDraw, stats: window.studio,
});
const { camera, controls } = view;
$('reset').onclick = () => { if (view.geometry) view.frame(view.geometry.header.bounds); view.draw(); };
$('ghost').onchange = () => view.showGhost($('ghost').checked);
// Colour by depth or misfit reads the depth, which follows the fibers (then it recolours).
$('colour').onchange = () => {
  if (view.geometry?.hasDepth || $('colour').value === 'kind') view.recolour();
  writeURL();
};

function showGeometry(buffer, parsed, t0, tRecv) {
  const g = parseGeometry(buffer, parsed), header = g.header, V = header.vertices, F = header.fibers;
  if (state.depth?.header.id === header.id) Object.assign(g, { depth: state.depth.depth, hasDepth: true });
  const shapeKey = JSON.stringify([state.settings.shape, state.settings.args.scale_to || '']);
  const reframe = state.framed !== shapeKey;
  state.framed = shapeKey;
  view.setGeometry(g, reframe);
  state.ghostDone = loadGhost();
  setValue($('command'), header.command + (header.recipe_file ? `\n# ${header.recipe_file}: the "recipe .toml" download` : ''));
  const id = header.id, tBuilt = performance.now();
  // Drawn at once, not at the next animation frame: the draw overlaps the wait for it.
  view.draw({ fibers: true, now: true });
  const tRender = view.renderAt, tRendered = performance.now();
  requestAnimationFrame(() => {
    // This frame shows the fibers drawn above; take the time at the next one, when this
    // one is on screen.
    requestAnimationFrame(() => {
      const ms = performance.now() - t0;
      // ms: input event to frame; answer: until the fibers arrived; build: arrays to
      // buffers; wait: until the draw; draw: the draw to the second animation frame.
      window.studio.latencies.push({
        id, ms, t0, fibers: F, vertices: V, answer: tRecv - t0, build: tBuilt - tRecv,
        wait: tRender - tBuilt, draw: performance.now() - tRender, mode: view.mode,
        render: tRendered - tRender,  // server: its times, with the measures
      });
      if (window.studio.latencies.length > 500) window.studio.latencies.shift();
      writeURL();  // now, not beside the fill: replaceState takes about 10 ms
      window.studio.drawn = { id, fibers: F, vertices: V, seed: header.seed, command: header.command };
      // Read by the tests only: summed when read, not on every fill's frame.
      Object.defineProperty(window.studio.drawn, 'checksum', { enumerable: true, get: () => checksum(g.points) });
      $('latency').textContent = `${F} fibers drawn ${ms.toFixed(0)} ms after the change`;
      // On screen: the server may now read the depth and the measures (page.py's "ack").
      if (ws && ws.readyState === 1) ws.send(JSON.stringify({ type: 'drawn', id }));
      releaseLoad();
    });
  });
}

function checksum(a) {  // an order-sensitive hash of the float32 coordinates' bits
  const bits = new Int32Array(a.buffer, a.byteOffset, a.length);
  let h = 0;
  for (let i = 0; i < bits.length; i++) h = (Math.imul(h, 31) + bits[i]) | 0;
  return h;
}
// A control's value or a text, set only when it changes (a change costs a layout).
function setValue(el, v) { if (el.value !== v) el.value = v; }
function setText(el, v) { if (el.textContent !== v) el.textContent = v; }

async function loadGhost() {
  const key = JSON.stringify([state.settings.shape, state.settings.args.scale_to || '']);
  if (state.ghostKey === key) return;
  state.ghostKey = key;
  const q = new URLSearchParams({ shape: state.settings.shape, scale_to: state.settings.args.scale_to || '' });
  const r = await fetch('/api/ghost?' + q);
  if (!r.ok || state.ghostKey !== key) return;
  const triangles = view.setGhost(await r.arrayBuffer(), $('ghost').checked);
  if (triangles) window.studio.ghost = { key, triangles };
}

// ---------- the connection ----------
let ws = null;
function connect() {
  ws = new WebSocket(`ws://${location.host}/ws`);
  ws.binaryType = 'arraybuffer';
  ws.onopen = () => refill();
  ws.onmessage = (ev) => {
    if (ev.data instanceof ArrayBuffer) {
      const tRecv = performance.now(), parsed = parseHeader(ev.data), header = parsed.header;
      if (header.id !== state.fillId) return;  // superseded: never shown late
      if (header.type === 'depth') {  // the depth of the fibers shown (or about to be)
        state.depth = parseDepth(ev.data);
        if (view.geometry?.header.id === header.id) view.setDepth(state.depth.depth);
        return;
      }
      busy(false);
      showError(null);
      showGeometry(ev.data, parsed, state.sentAt.get(header.id), tRecv);
      return;
    }
    const msg = JSON.parse(ev.data);
    if (msg.id !== null && msg.id !== state.fillId) return;
    if (msg.type === 'progress') {
      clearTimeout(busyTimer);
      $('progress').hidden = false; $('progress').value = msg.fraction;
      $('status').textContent = `${msg.stage} ${Math.round(100 * msg.fraction)} %`;
    } else if (msg.type === 'measures') {
      const seen = window.studio.latencies.findLast((x) => x.id === msg.id);
      if (seen) seen.server = msg.server;  // the server's part of that change (page.py)
      state.measures = msg.measures; window.studio.measures = msg.measures; window.studio.measuresId = msg.id; showMeasures();
    } else if (msg.type === 'error') {
      busy(false); showError(msg.message); writeURL();
      releaseLoad();  // ?wait=frame: the screenshot shows the message rather than wait
    }
  };
  ws.onclose = () => { $('status').textContent = 'disconnected: is the studio still running?'; releaseLoad(); };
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
    if (!$('progress').hidden) $('progress').hidden = true;
    setText($('status'), '');
  }
}
function showError(text) {
  if ($('error').hidden !== !text) $('error').hidden = !text;
  setText($('error'), text || '');
  if (text) window.studio.errors.push(text);
}

function refill(t0 = performance.now()) {
  if (!ws || ws.readyState !== 1) { writeURL(); return; }
  state.fillId += 1;
  state.sentAt.set(state.fillId, t0);
  if (state.sentAt.size > 200) state.sentAt.delete(state.sentAt.keys().next().value);
  // depth: false while colouring by kind (the depth follows the fibers); ack: the page
  // says when the fibers are drawn, and only then does the server read depth and measures.
  const depth = $('colour').value !== 'kind';
  ws.send(JSON.stringify({ type: 'fill', id: state.fillId, settings: payload(), depth, ack: true }));
  // The URL is written when the fibers are drawn (or the error shown), not beside the fill.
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
  if ($('colour').value !== 'kind') q.set('colour', $('colour').value);  // the view's, not the fill's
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
  if ([...$('colour').options].some((o) => o.value === q.get('colour'))) $('colour').value = q.get('colour');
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
    else if (f.slider) toggleSlider(f, input, div);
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

// A setting that is off until toggled on (--flex; off, one with a default has it:
// --flex-allowance), with a slider over the schema's range on a log scale (40 steps: 0.1
// to 10 puts 1 in the middle); the box takes any value.
function toggleSlider(f, input, div) {
  const [lo, hi] = f.slider, steps = 40;
  const on = document.createElement('input'); on.type = 'checkbox'; on.id = 'toggle-' + f.dest;
  const onLabel = document.createElement('label'); onLabel.htmlFor = on.id; onLabel.textContent = 'on';
  on.setAttribute('aria-label', `${f.label} on`);
  const r = document.createElement('input'); r.type = 'range'; r.id = 'slider-' + f.dest;
  r.min = 0; r.max = steps; r.step = 1; r.value = String(steps / 2);
  r.setAttribute('aria-label', `${f.label}, from ${lo} to ${hi} on a log scale`);
  const value = (i) => String(+(lo * (hi / lo) ** (i / steps)).toPrecision(2));
  const sync = () => {  // the toggle and the slider follow the box
    const v = Number(input.value);
    on.checked = input.value.trim() !== ''; r.disabled = !on.checked;
    if (v > 0) r.value = String(Math.min(steps, Math.max(0, Math.round(steps * Math.log(v / lo) / Math.log(hi / lo)))));
    const off = f.default == null ? 'off' : `off: the default, ${f.default}${f.unit ? ' ' + f.unit : ''}`;
    r.setAttribute('aria-valuetext', on.checked ? `${f.label} ${input.value}` : off);
  };
  on.onchange = (ev) => { input.value = on.checked ? value(Number(r.value)) : ''; sync(); changed(f, input, ev); };
  r.oninput = (ev) => { input.value = value(Number(r.value)); sync(); changed(f, input, ev); };
  input.addEventListener('input', sync);
  sync();
  const row = document.createElement('div'); row.className = 'count-row';
  input.replaceWith(row); row.append(on, onLabel, r, input);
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
  view.draw();
  connect();
})();
