// fusiond's dashboard: polls the API every 2 s, lists scans and mesh jobs with their progress,
// and shows the selected one's previews, intensity histograms, statistics, downloads and a 3D
// view of its mesh (three.js, GLB through GLTFLoader). State for tests and scripts is mirrored
// into data-* attributes (data-loaded on previews, data-state on the viewer). While a scan is
// open it is fused live: its panel polls the scan every LIVE_POLL_MS for frames received /
// fused / lost and the lag, plots the camera path top-down, and refreshes the live preview
// images when their ETag changes (conditional requests: an unchanged preview is a 304).

const POLL_MS = 2000;
const LIVE_POLL_MS = 700;
const OPEN_STATES = new Set(['receiving', 'queued', 'running']);
const FORMATS = ['ply', 'obj', 'off', 'stl', 'glb'];

let selected = null;  // {kind: 'scans' | 'meshes', id}
let shownKey = '';    // what the detail pane shows now (kind, id, state, updated)
let viewerKey = '';   // the mesh the 3D view holds
let liveTimer = null; // polls the selected open scan

const $ = (sel) => document.querySelector(sel);

// A token for a fusiond started with --token-file, kept in this browser: sent as a Bearer header
// on the API calls, and as access_token on what the browser fetches by itself (previews,
// downloads, the 3D view's GLB), which cannot carry headers.
// A link may carry it in its fragment, which browsers never send to a server:
// http://host:8080/#token=T (or #scans/ID&token=T); it is then kept and taken out of the address.
let token = localStorage.getItem('fusiond-token') || '';
{
  const parts = location.hash.replace(/^#/, '').split('&');
  const given = parts.find((p) => p.startsWith('token='));
  if (given) {
    let value = '';
    try {
      value = decodeURIComponent(given.slice('token='.length)).trim();
    } catch (e) {
      value = '';  // a mangled link (bad % escape): keep the token this browser has
    }
    if (value) {
      token = value;
      localStorage.setItem('fusiond-token', token);
    }
    const rest = parts.filter((p) => p !== given).join('&');
    history.replaceState(null, '', location.pathname + location.search + (rest ? `#${rest}` : ''));
  }
}
const authHeaders = (h = {}) => (token ? {...h, Authorization: `Bearer ${token}`} : h);
const withToken = (url) =>
  token ? `${url}${url.includes('?') ? '&' : '?'}access_token=${encodeURIComponent(token)}` : url;

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === 'class') e.className = v;
    else if (k === 'text') e.textContent = v;
    else if (k.startsWith('on')) e.addEventListener(k.slice(2), v);
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c);
  return e;
}

const svgNS = 'http://www.w3.org/2000/svg';
function svg(tag, attrs = {}) {
  const e = document.createElementNS(svgNS, tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  return e;
}

async function getJson(path) {
  const r = await fetch(path, {cache: 'no-store', headers: authHeaders()});
  const body = await r.json().catch(() => ({}));
  if (!r.ok) {
    const e = new Error(body.error ? `${body.error.code}: ${body.error.message}` : `HTTP ${r.status}`);
    e.status = r.status;
    throw e;
  }
  return body;
}

function when(iso) {
  const d = new Date(iso);
  return isNaN(d) ? iso : d.toLocaleString();
}

function progressCell(rec) {
  const p = el('progress', {max: '1', value: String(rec.progress ?? 0)});
  return el('td', {}, p, ` ${Math.round((rec.progress ?? 0) * 100)}%`);
}

function renderTable(kind, records) {
  const body = $(`#${kind} tbody`);
  body.replaceChildren();
  $(`#${kind}-empty`).hidden = records.length > 0;
  for (const rec of records) {
    const tr = el('tr', {'data-id': rec.id, 'data-state': rec.state,
                         onclick: () => select(kind, rec.id)});
    if (selected && selected.id === rec.id) tr.classList.add('selected');
    tr.append(el('td', {text: rec.name || rec.id.slice(0, 8)}),
              el('td', {class: `state-${rec.state}`,
                        text: rec.state + (rec.state === 'failed' && rec.error ? ` (${rec.error})` : '')}),
              progressCell(rec),
              el('td', {text: kind === 'scans' ? String(rec.frames) : rec.stage || ''}),
              el('td', {text: when(rec.updated)}));
    body.append(tr);
  }
}

function select(kind, id) {
  selected = {kind, id};
  location.hash = `${kind}/${id}`;
  shownKey = '';
  refresh();
}

// A bar chart of the 256-bin intensity histograms before and after, drawn over each other.
function histogramChart(h) {
  const W = 720, H = 220, left = 40, bottom = 24, top = 10;
  const bins = h.before.length;
  const max = Math.max(1, ...h.before, ...h.after);
  const bw = (W - left - 10) / bins;
  const chart = svg('svg', {class: 'histogram', viewBox: `0 0 ${W} ${H}`, 'data-bins': String(bins),
                            role: 'img', 'aria-label': 'intensity histograms before and after'});
  const sum = (a) => a.reduce((s, v) => s + v, 0);
  chart.dataset.totalBefore = String(sum(h.before));
  chart.dataset.totalAfter = String(sum(h.after));
  for (const [cls, data] of [['before', h.before], ['after', h.after]]) {
    const g = svg('g', {class: cls});
    data.forEach((v, i) => {
      if (!v) return;
      const bh = (H - bottom - top) * v / max;
      g.append(svg('rect', {x: (left + i * bw).toFixed(2), y: (H - bottom - bh).toFixed(2),
                            width: Math.max(bw, 1).toFixed(2), height: bh.toFixed(2)}));
    });
    chart.append(g);
  }
  chart.append(svg('line', {x1: left, y1: H - bottom, x2: W - 10, y2: H - bottom, stroke: '#999'}));
  for (const [x, label] of [[0, '0'], [128, '128'], [255, '255']]) {
    const t = svg('text', {x: (left + x * bw).toFixed(1), y: H - 8, 'text-anchor': 'middle'});
    t.textContent = label;
    chart.append(t);
  }
  const ymax = svg('text', {x: left - 4, y: top + 10, 'text-anchor': 'end'});
  ymax.textContent = String(max);
  chart.append(ymax);
  const legend = el('p', {class: 'muted'});
  legend.append(el('span', {style: 'color: var(--accent)', text: '■ before'}), '  ',
                el('span', {style: 'color: var(--after)', text: '■ after'}),
                ` — intensity I = (R+G+B)/3, ${bins} bins, vertex counts`);
  return el('div', {}, chart, legend);
}

function showDetail(rec) {
  const kind = selected.kind;
  const base = `/v1/${kind}/${rec.id}`;
  $('#detail').hidden = false;
  $('#detail').dataset.id = rec.id;
  $('#detail-title').textContent = `${kind === 'scans' ? 'Scan' : 'Mesh job'} ${rec.name || rec.id} — ${rec.state}`;
  const done = rec.state === 'done';

  const previews = $('#previews');
  previews.replaceChildren();
  stopLive();
  $('#live').hidden = true;
  if (kind === 'scans' && done) {
    for (const [label, q] of [['normals', ''], ['colour', '?kind=color']]) {
      const img = el('img', {src: withToken(`${base}/preview.png${q}`), alt: `${label} preview`,
                             class: 'preview'});
      img.addEventListener('load', () => { img.dataset.loaded = String(img.naturalWidth); });
      img.addEventListener('error', () => { img.dataset.loaded = 'error'; });
      previews.append(img);
    }
  } else if (kind === 'scans' && OPEN_STATES.has(rec.state)) {
    startLive(rec.id);
  } else {
    previews.append(el('span', {class: 'muted', text: kind === 'scans' ? 'Previews appear once the scan is done.' : 'Mesh jobs have no preview images.'}));
  }

  const downloads = $('#downloads');
  downloads.replaceChildren();
  if (done) {
    const enhanced = kind === 'meshes' || (rec.stats && rec.stats.enhance);
    const variants = kind === 'scans' ? (enhanced ? ['enhanced', 'raw'] : ['raw']) : [''];
    for (const v of variants) {
      const li = el('li', {}, v ? `${v}: ` : '');
      for (const f of FORMATS) {
        const q = new URLSearchParams({format: f});
        if (v) q.set('variant', v);
        li.append(el('a', {href: withToken(`${base}/mesh?${q}`), download: '', text: f.toUpperCase()}),
                  ' ');
      }
      downloads.append(li);
    }
    if (kind === 'scans') downloads.append(el('li', {}, el('a', {href: withToken(`${base}/trajectory`), text: 'trajectory (TUM)'})));
  }

  const hist = $('#histograms');
  hist.replaceChildren();
  const stats = rec.stats || {};
  const h = kind === 'scans' ? stats.enhance && stats.enhance.histograms : stats.histograms;
  if (h && h.before && h.after) hist.append(histogramChart(h));
  else hist.append(el('span', {class: 'muted', text: done ? 'No histograms: the job did not enhance a coloured mesh.' : 'Histograms appear once the job is done.'}));

  // The statistics, without the long histogram arrays.
  $('#stats').textContent = JSON.stringify(rec.stats ?? {}, (k, v) => (k === 'histograms' ? '(charted above)' : v), 2);

  if (done) {
    loadViewer(withToken(`${base}/mesh?format=glb`));  // a scan's enhanced mesh when it has one
  } else {
    const viewer = $('#viewer');
    viewer.dataset.state = 'idle';
    viewerKey = '';
    viewer.replaceChildren(el('span', {class: 'muted', text: 'The mesh appears once the job is done.'}));
  }
}

// The live panel of an open scan: figures, camera path and previews, polled until it is done.
function startLive(id) {
  const base = `/v1/scans/${id}`;
  const live = $('#live');
  live.hidden = false;
  live.dataset.id = id;
  live.dataset.changes = '0';
  $('#live-figures').textContent = 'waiting for the first fused frame…';
  $('#live-path').replaceChildren();
  const previews = $('#previews');
  const imgs = [['normals', ''], ['colour', '?kind=color']].map(([label, q]) => {
    const img = el('img', {alt: `live ${label} preview`, class: 'preview live'});
    img.dataset.url = `${base}/preview.png${q}`;
    previews.append(img);
    return img;
  });
  let busy = false;
  const tick = async () => {
    if (busy) return;
    busy = true;
    try {
      const rec = await getJson(base);
      showLive(rec);
      if (rec.live && rec.live.preview) for (const img of imgs) await refreshPreview(img);
    } catch (e) {
      $('#live-figures').textContent = `live: ${e.message}`;
    } finally {
      busy = false;
    }
  };
  tick();
  liveTimer = setInterval(tick, LIVE_POLL_MS);
}

function stopLive() {
  if (liveTimer) clearInterval(liveTimer);
  liveTimer = null;
}

// Fetches a live preview through the browser's cache (no-cache: revalidated with If-None-Match,
// a 304 when unchanged) and shows it when its ETag differs from the one shown.
async function refreshPreview(img) {
  const r = await fetch(img.dataset.url, {cache: 'no-cache', headers: authHeaders()});
  if (!r.ok) return;
  const tag = r.headers.get('ETag') || '';
  if (tag && tag === img.dataset.etag) return;
  const blob = await r.blob();
  const old = img.src;
  img.src = URL.createObjectURL(blob);
  if (old.startsWith('blob:')) URL.revokeObjectURL(old);
  img.dataset.etag = tag;
  img.addEventListener('load', () => { img.dataset.loaded = String(img.naturalWidth); }, {once: true});
  if (img.alt.startsWith('live normals')) {
    const live = $('#live');
    live.dataset.changes = String(Number(live.dataset.changes) + 1);
  }
}

function showLive(rec) {
  const live = $('#live');
  const l = rec.live;
  live.dataset.state = rec.state;
  if (!l) {
    $('#live-figures').textContent = rec.state === 'receiving'
      ? `${rec.frames} frames received; not fused live (fusion is off or busy): fused after finish`
      : `${rec.state}: ${rec.stage || ''}`;
    return;
  }
  live.dataset.fused = String(l.frames_fused);
  const pct = Math.round((l.last_inlier_fraction || 0) * 100);
  $('#live-figures').textContent =
    `${l.frames_received} received · ${l.frames_fused} fused · ${l.frames_waiting} waiting · ` +
    `${l.frames_lost} lost · lag ${l.lag_s.toFixed(1)} s · tracking: ${l.tracking}` +
    (l.last_inlier_fraction ? ` (${pct}% inliers)` : '') +
    (l.waiting_for ? ` · ${l.waiting_for}` : '') + (l.error ? ` · ${l.error}` : '');
  drawPath(l.path || []);
}

// The camera path seen from above (x right, z up the plot), scaled to fit.
function drawPath(path) {
  const plot = $('#live-path');
  plot.replaceChildren();
  plot.dataset.points = String(path.length);
  if (!path.length) return;
  const xs = path.map((p) => p[0]), zs = path.map((p) => p[2]);
  const [x0, x1, z0, z1] = [Math.min(...xs), Math.max(...xs), Math.min(...zs), Math.max(...zs)];
  const span = Math.max(x1 - x0, z1 - z0, 0.05);
  const at = (p) => [10 + 180 * (p[0] - x0) / span, 190 - 180 * (p[2] - z0) / span];
  const points = path.map((p) => at(p).map((v) => v.toFixed(1)).join(',')).join(' ');
  plot.append(svg('polyline', {points, class: 'path'}));
  const [cx, cy] = at(path[path.length - 1]);
  plot.append(svg('circle', {cx: cx.toFixed(1), cy: cy.toFixed(1), r: '4', class: 'camera'}));
}

let stopViewer = null;
async function loadViewer(url) {
  if (viewerKey === url) return;
  viewerKey = url;
  if (stopViewer) stopViewer();
  stopViewer = null;
  const viewer = $('#viewer');
  viewer.dataset.state = 'loading';
  viewer.replaceChildren(el('span', {class: 'muted', text: 'loading mesh…'}));
  try {
    const THREE = await import('three');
    const {GLTFLoader} = await import('three/addons/loaders/GLTFLoader.js');
    const {OrbitControls} = await import('three/addons/controls/OrbitControls.js');
    const gltf = await new GLTFLoader().loadAsync(url);
    if (viewerKey !== url) return;
    let vertices = 0;
    gltf.scene.traverse((o) => {
      if (!o.isMesh) return;
      vertices += o.geometry.attributes.position.count;
      if (!o.geometry.attributes.normal) o.geometry.computeVertexNormals();
      const colors = !!o.geometry.attributes.color;
      o.material = new THREE.MeshStandardMaterial({vertexColors: colors, color: colors ? 0xffffff : 0xb0b8c4,
                                                   side: THREE.DoubleSide, roughness: 0.9});
    });
    viewer.dataset.vertices = String(vertices);
    viewer.dataset.state = 'loaded';
    let renderer;
    try {
      renderer = new THREE.WebGLRenderer({antialias: true});
    } catch (e) {
      viewer.dataset.webgl = 'unavailable';
      viewer.replaceChildren(el('span', {class: 'muted', text: `Mesh loaded (${vertices} vertices), but this browser has no WebGL to draw it.`}));
      return;
    }
    viewer.dataset.webgl = 'yes';
    const w = viewer.clientWidth || 480, hgt = viewer.clientHeight || 320;
    renderer.setSize(w, hgt);
    renderer.setPixelRatio(window.devicePixelRatio || 1);
    const scene = new THREE.Scene();
    scene.background = new THREE.Color(0x222222);
    scene.add(new THREE.HemisphereLight(0xffffff, 0x444444, 2.0));
    const sun = new THREE.DirectionalLight(0xffffff, 1.5);
    sun.position.set(1, 2, 3);
    scene.add(sun);
    scene.add(gltf.scene);
    // Frame the mesh: the camera looks at the bounding sphere's centre from +z (OpenCV: y down).
    const box = new THREE.Box3().setFromObject(gltf.scene);
    const sphere = box.getBoundingSphere(new THREE.Sphere());
    const camera = new THREE.PerspectiveCamera(50, w / hgt, sphere.radius / 100, sphere.radius * 100);
    camera.up.set(0, -1, 0);
    camera.position.copy(sphere.center).add(new THREE.Vector3(0, 0, -2.2 * sphere.radius));
    const controls = new OrbitControls(camera, renderer.domElement);
    controls.target.copy(sphere.center);
    controls.update();
    viewer.replaceChildren(renderer.domElement);
    let running = true;
    const frame = () => {
      if (!running) return;
      controls.update();
      renderer.render(scene, camera);
      requestAnimationFrame(frame);
    };
    frame();
    stopViewer = () => { running = false; controls.dispose(); renderer.dispose(); };
  } catch (e) {
    if (viewerKey !== url) return;
    viewer.dataset.state = 'error';
    viewer.replaceChildren(el('span', {class: 'error', text: `3D view: ${e.message}`}));
  }
}

async function refresh() {
  try {
    const [scans, meshes] = await Promise.all([getJson('/v1/scans?limit=100'), getJson('/v1/meshes?limit=100')]);
    $('#health').textContent = `up — ${scans.scans.length} scans, ${meshes.meshes.length} mesh jobs`;
    $('#health').className = 'muted';
    delete $('#health').dataset.auth;
    if (!selected) {
      // Open the newest finished scan (or mesh job) when nothing is chosen.
      const first = scans.scans.find((r) => r.state === 'done');
      const firstMesh = meshes.meshes.find((r) => r.state === 'done');
      if (first) selected = {kind: 'scans', id: first.id};
      else if (firstMesh) selected = {kind: 'meshes', id: firstMesh.id};
    }
    renderTable('scans', scans.scans);
    renderTable('meshes', meshes.meshes);
    if (selected) {
      const list = selected.kind === 'scans' ? scans.scans : meshes.meshes;
      let rec = list.find((r) => r.id === selected.id);
      if (!rec) rec = await getJson(`/v1/${selected.kind}/${selected.id}`).catch(() => null);
      if (rec) {
        // An open scan's panel updates itself (startLive); it is redrawn when its state changes.
        const key = `${selected.kind}/${rec.id}/${rec.state}` +
                    (OPEN_STATES.has(rec.state) ? '' : `/${rec.updated}`);
        if (key !== shownKey) {
          shownKey = key;
          showDetail(rec);
        }
      }
    }
  } catch (e) {
    const health = $('#health');
    health.className = 'error';
    if (e.status === 401 || e.status === 403) {
      // fusiond has a token file: say what to do rather than that it is unreachable.
      health.dataset.auth = e.status === 401 ? 'needed' : 'refused';
      health.textContent = e.status === 401
        ? (token ? 'this token is not one of fusiond\'s: enter another' : 'fusiond needs a token: enter it')
        : `this token may not read: ${e.message}`;
    } else {
      delete health.dataset.auth;
      health.textContent = `cannot reach fusiond: ${e.message}`;
    }
  }
}

async function submitMesh(ev) {
  ev.preventDefault();
  const form = ev.target.elements;
  const status = $('#mesh-form-status');
  const file = form.file.files[0];
  if (!file) return;
  const q = new URLSearchParams();
  if (form.name.value) q.set('name', form.name.value);
  q.set('subdivide', form.subdivide.value || '0');
  q.set('smooth', form.smooth.value);
  if (form.smooth.value !== 'none') q.set('iterations', form.iterations.value || '10');
  q.set('equalize', form.equalize.value);
  status.textContent = 'uploading…';
  status.className = 'muted';
  try {
    const r = await fetch(`/v1/meshes?${q}`, {method: 'POST', body: file,
                                              headers: authHeaders({'Content-Type': 'application/octet-stream'})});
    const body = await r.json();
    if (!r.ok) throw new Error(body.error ? body.error.message : `HTTP ${r.status}`);
    status.textContent = `queued ${body.id}`;
    select('meshes', body.id);
  } catch (e) {
    status.textContent = e.message;
    status.className = 'error';
  }
}

const m = /^#(scans|meshes)\/([0-9a-f]{32})(&|$)/.exec(location.hash);
if (m) selected = {kind: m[1], id: m[2]};
$('#mesh-form').addEventListener('submit', submitMesh);
$('#token').value = token;
$('#token').addEventListener('change', (ev) => {
  token = ev.target.value.trim();
  localStorage.setItem('fusiond-token', token);
  shownKey = '';  // redraw the detail pane with the new token
  refresh();
});
refresh();
setInterval(refresh, POLL_MS);
