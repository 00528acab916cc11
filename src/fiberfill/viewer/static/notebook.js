// The notebook side of fiberfill.viewer.widget.Viewer (an anywidget). It draws with the
// studio's own viewer.js. No server, no CDN: viewer.js and three.js come from the package
// over the widget's comm as text, once per page, and are imported from blob URLs; the
// fibers, the ghost and the depth come as binary buffers in the studio's own messages.
function moduleURL(text, swaps) {
  for (const [from, to] of swaps) text = text.split(from).join(to);
  return URL.createObjectURL(new Blob([text], { type: 'text/javascript' }));
}
// The viewer module of this page, by the modules' digest: loaded once for every widget.
function viewerModule(key, modules) {
  const cache = (globalThis.__fiberfillViewer ??= {});
  if (!cache[key] && modules) {
    const three = moduleURL(modules.three, []);
    const orbit = moduleURL(modules.orbit, [["from 'three'", `from '${three}'`], ['from "three"', `from "${three}"`]]);
    const viewer = moduleURL(modules.viewer, [["from 'three/addons/OrbitControls.js'", `from '${orbit}'`], ["from 'three'", `from '${three}'`]]);
    cache[key] = import(viewer);
  }
  return cache[key];
}
function arrayBuffer(view) {  // a comm buffer (DataView) as an ArrayBuffer of its own bytes
  const b = view.buffer || view;
  return view.byteOffset === 0 && view.byteLength === b.byteLength ? b : b.slice(view.byteOffset, view.byteOffset + view.byteLength);
}

function layout(el, height) {
  el.innerHTML = `
    <div class="ff-view" style="height:${height}px">
      <canvas class="ff-flat" aria-hidden="true"></canvas>
      <canvas class="ff-gl" tabindex="0" role="img" aria-label="the fibers in their shape: drag to orbit, right-drag to pan, wheel to zoom; arrow keys pan, shift+arrows orbit"></canvas>
      <div class="ff-bar">
        <button type="button" class="ff-reset">reset view</button>
        <label><input type="checkbox" class="ff-ghost"> ghost</label>
        <label>colour by <select class="ff-colour"><option value="kind">kind</option><option value="depth">depth</option><option value="misfit">misfit</option></select></label>
        <span class="ff-status" role="status">loading…</span>
      </div>
    </div>`;
  const q = (c) => el.querySelector(c);
  return { gl: q('.ff-gl'), flat: q('.ff-flat'), reset: q('.ff-reset'), ghost: q('.ff-ghost'), colour: q('.ff-colour'), status: q('.ff-status') };
}

function render({ model, el }) {
  const t0 = performance.now();
  el.dataset.renderAt = Date.now();  // the page's clock, for benchmarks
  const ui = layout(el, model.get('height'));
  ui.ghost.checked = model.get('ghost');
  ui.colour.value = model.get('colour');
  const key = model.get('modules_key');
  let view = null, depthAsked = false;
  const needDepth = () => {
    if (ui.colour.value !== 'kind' && !depthAsked) { depthAsked = true; model.send({ type: 'depth' }); }
  };
  const onMessage = async (msg, buffers) => {
    if (msg.type === 'modules') {
      viewerModule(key, msg.modules);  // compiled while the fibers come
    } else if (msg.type === 'geometry') {
      const times = { asked: tAsked - t0, arrived: performance.now() - t0 };
      const mod = await viewerModule(key, null);
      times.module = performance.now() - t0;
      if (!view) {
        view = mod.createViewer(ui.gl, ui.flat, { colourBy: () => ui.colour.value, ghostVisible: () => ui.ghost.checked, stats: {} });
      }
      const g = mod.parseGeometry(arrayBuffer(buffers[0]));
      view.setGeometry(g, true);
      times.built = performance.now() - t0;
      view.draw({ fibers: true, now: true });
      times.drawn = performance.now() - t0;
      requestAnimationFrame(() => {
        el.dataset.times = JSON.stringify(times);  // ms from the widget's render call
        el.dataset.frameAt = Date.now();  // the first frame with the fibers, page's clock
        el.dataset.fibers = g.header.fibers;
        el.dataset.openMs = (performance.now() - t0).toFixed(0);
        ui.status.textContent = `${g.header.fibers} fibers`;
      });
      needDepth();
    } else if (view && msg.type === 'ghost') {
      el.dataset.ghost = view.setGhost(arrayBuffer(buffers[0]), ui.ghost.checked);
    } else if (view && msg.type === 'depth') {
      view.setDepth(new Float32Array(arrayBuffer(buffers[0])));
    }
  };
  const handler = (msg, buffers) => { onMessage(msg, buffers); };
  model.on('msg:custom', handler);
  ui.reset.onclick = () => { if (view?.geometry) { view.frame(view.geometry.header.bounds); view.draw(); } };
  ui.ghost.onchange = () => { model.set('ghost', ui.ghost.checked); model.save_changes(); view?.showGhost(ui.ghost.checked); };
  ui.colour.onchange = () => { model.set('colour', ui.colour.value); model.save_changes(); needDepth(); view?.recolour(); };
  const tAsked = performance.now();
  model.send({ type: 'ready', modules: !globalThis.__fiberfillViewer?.[key] });
  return () => { model.off('msg:custom', handler); };
}
export default { render };
