// OA-NBV operator page (docs/OPERATOR.md). Plain ES module, no build step.
// Talks to `oanbv serve` over the JSON API in docs/API.md.

// The server's token (docs/API.md, "Access"), as boot.js took it from the
// URL `oanbv serve` printed; every API request sends it as a header.
const BOOT = window.oanbvBoot || { token: sessionStorage.getItem('oanbv.token') || '', early: {} };
const TOKEN = BOOT.token;
const HAS_THREE = document.querySelector('meta[name="oanbv-three"]')?.content === 'true';
const RANKED_SHOWN = 24;      // list rows (previews) shown
const FRUSTA_SHOWN = 10;      // candidate frusta drawn in the 3D view unless all are asked for
const FRUSTUM_DEPTH = 0.35;   // m, drawn frustum length
const STATE_POLL_MS = 2000;   // /api/state (jobs, newest plan) between long-polls
const LONG_POLL_S = 10;       // GET /api/plans/P/decision?wait= (holds a server worker meanwhile)
const RANK_DEBOUNCE_MS = 10;  // slider moves within this are one ranking request
const CUSTOM_DEBOUNCE_MS = 120;  // map cell moves by keyboard within this are one evaluation

const $ = (id) => document.getElementById(id);

const S = {
  planRow: null,        // store id of the plan on screen
  plan: null,           // GET /api/plans/P/compact: the plan without its candidates
  ps: null,             // the plan's state as the server said it (GET /api/plans/P/decisions)
  candidates: [],       // every candidate of the plan (the compact rows as objects)
  byId: new Map(),      // candidate id -> candidate
  details: new Map(),   // candidate id -> Promise of its full JSON (GET /candidates/C)
  weights: null,        // the sliders: the plan's weights (plan_json.options.weights), then the operator's
  planWeights: null,
  ranked: [],           // the server's ranking: candidates in rank order with liveRank, total, eligible
  rankWeights: null,    // the weights S.ranked was ranked with (as the server normalised them)
  rankSeq: 0,           // the last ranking request sent
  rankShown: 0,         // the request whose answer S.ranked is
  rankDue: false,       // a debounced ranking request is waiting to be sent
  topId: null,          // recommendation under S.rankWeights
  // The one view Approve / Override act on, highlighted everywhere (list,
  // preview, map, 3D) and named on the buttons:
  //   {kind: 'candidate', id, follow}  follow: it is the recommendation and
  //                                    follows it when the weights re-rank
  //   {kind: 'custom', cell, pitch, result}  result: the server's evaluation
  //                                    of exactly this cell and pitch, or null
  pick: { kind: 'none' },
  scene: null,
  currentRow: null,     // the session's newest plan
  view: 'live',
  viz: 'map',           // 'map' or '3d'
  three: null,          // 3D view handles
  sending: false,       // a decision is on its way
  reconcileDue: false,  // a decision's answer was not seen: ask the server whether it is stored
  // The template fit of a plan without a mesh estimate (plan_json.template_fit):
  //   fit      the plan's template_fit, or null (then its controls are hidden)
  //   viewed   the hypothesis shown on the camera image
  //   marking  the operator is marking the person on the camera image
  //   mark     {box: [x0, y0, x1, y1]} or {points: [[u, v], ...]}, capture RGB px
  //   drag     the box being dragged: {x0, y0, x1, y1} in CSS px of the image
  tf: { fit: null, viewed: 0, marking: false, mark: null, drag: null },
  allFrusta: false,     // the 3D view draws every candidate, not only the top FRUSTA_SHOWN
};

// ------------------------------------------------------------------ API --

function authHeaders() {
  return TOKEN ? { Authorization: 'Bearer ' + TOKEN } : {};
}

const NEEDS_TOKEN = 'open the URL `oanbv serve` printed (http://…/?token=…): the page needs its token';

// `options.timeoutMs`: give up waiting for the answer after that long (the
// error then has no status, as for a dropped connection).
async function api(path, options = {}) {
  const headers = Object.assign(authHeaders(), options.headers || {});
  const { timeoutMs, ...rest } = options;
  options = rest;
  if (options.body !== undefined && typeof options.body !== 'string') {
    options = Object.assign({}, options, { body: JSON.stringify(options.body) });
    headers['Content-Type'] = 'application/json';
  }
  if (timeoutMs) options = Object.assign({}, options, { signal: AbortSignal.timeout(timeoutMs) });
  // The first GET of a path boot.js already asked for takes that response.
  const early = !options.method && BOOT.early[path];
  if (early) delete BOOT.early[path];
  const res = await (early ? early.catch(() => fetch(path, Object.assign({}, options, { headers })))
                           : fetch(path, Object.assign({}, options, { headers })));
  let body = null;
  try { body = await res.json(); } catch (e) { body = null; }
  if (!res.ok) {
    let message = (body && body.error) || `${res.status} ${res.statusText}`;
    if (res.status === 401) message = `${message}; ${NEEDS_TOKEN}`;
    const err = new Error(message);
    err.status = res.status;
    throw err;
  }
  return body;
}

// Images come from the API, so they need the token too: an <img src> cannot
// send a header, so each is fetched and shown from a blob: URL. Plan images
// do not change, so each path is fetched once (the oldest are let go).
const IMAGE_CACHE = 300;
const imageUrls = new Map();  // path -> Promise of an object URL

function imageUrl(path) {
  let p = imageUrls.get(path);
  if (p) return p;
  p = fetch(path, { headers: authHeaders() }).then(async (res) => {
    if (!res.ok) {
      let message = `${res.status} ${res.statusText}`;
      try { message = (await res.json()).error || message; } catch (e) { /* not JSON */ }
      throw new Error(message);
    }
    return URL.createObjectURL(await res.blob());
  });
  p.catch(() => imageUrls.delete(path));
  imageUrls.set(path, p);
  if (imageUrls.size > IMAGE_CACHE) {
    const [oldest, url] = imageUrls.entries().next().value;
    imageUrls.delete(oldest);
    url.then((u) => URL.revokeObjectURL(u), () => {});
  }
  return p;
}

// `data-src` is the image asked for, `data-shown` the one whose file the
// element holds (it may still be decoding: see `complete`).
async function setImage(img, path) {
  img.dataset.src = path;
  try {
    const u = await imageUrl(path);
    if (img.dataset.src === path) { img.src = u; img.dataset.shown = path; }
  } catch (e) {
    if (img.dataset.src === path) img.title = `image unavailable: ${e.message}`;
  }
}

// Loads an image once it scrolls near the view (what loading="lazy" did).
const lazyImages = new IntersectionObserver((entries) => {
  for (const e of entries) {
    if (!e.isIntersecting) continue;
    lazyImages.unobserve(e.target);
    setImage(e.target, e.target.dataset.lazy);
  }
}, { rootMargin: '300px' });

function setImageLazy(img, path) {
  img.dataset.lazy = path;
  lazyImages.observe(img);
}

// Messages belong to the plan they were said about: loading another plan
// clears them (a "Stored: reject." of plan 1 must not stand under plan 2).
function say(text, kind = '', plan = S.planRow) {
  const m = $('message');
  m.textContent = text;
  m.className = kind;
  m.dataset.plan = plan === null ? '' : String(plan);
  delete m.dataset.decision;
  $('resend').hidden = true;
}

function clearMessagesOf(otherThan) {
  const m = $('message');
  if (m.dataset.plan && m.dataset.plan !== String(otherThan)) say('', '', otherThan);
}

// -------------------------------------------------------------- ranking --

// The server ranks (GET /api/plans/P/ranking: Eq. 2 and the plan's ranking
// rule, in C++); the page shows its answer. Slider moves are debounced, and
// the answer to any request but the last one sent is dropped, so the list
// always shows the ranking of the last weights sent.
let rankTimer = null;

function scheduleRanking() {
  clearTimeout(rankTimer);
  S.rankDue = true;
  updateButtons();
  rankTimer = setTimeout(requestRanking, RANK_DEBOUNCE_MS);
}

function rankingSettled() { return !S.rankDue && S.rankShown === S.rankSeq; }

async function requestRanking() {
  clearTimeout(rankTimer);
  rankTimer = null;
  S.rankDue = false;
  if (S.planRow === null || !S.weights) return;
  const row = S.planRow, seq = ++S.rankSeq;
  const query = KEYS.map((k) => `${k}=${encodeURIComponent(S.weights[k])}`).join('&');
  try {
    const r = await api(`/api/plans/${row}/ranking?${query}`);
    if (seq !== S.rankSeq || row !== S.planRow) return;  // a newer request was sent
    applyRanking(r, seq);
  } catch (e) {
    if (seq === S.rankSeq) say(`cannot re-rank the candidates: ${e.message}`, 'error');
  }
}

function applyRanking(r, seq) {
  const oldTop = S.topId;
  S.ranked = r.candidates.map(([id, rank, total], i) =>
    Object.assign({}, S.byId.get(id), { liveRank: rank, total, eligible: i < r.n_eligible }));
  S.rankIndex = new Map(S.ranked.map((c) => [c.id, c]));
  S.rankWeights = r.weights;
  S.stability = r.stability || null;  // how clear the choice is at these weights
  S.topId = r.recommended_id >= 0 ? r.recommended_id : null;
  S.rankShown = seq;
  // Re-ranking never leaves a hidden selection: a pick that followed the
  // recommendation follows the new one (and says so); another candidate
  // stays picked and shown (named on the buttons, first in the list when it
  // ranks below the rows shown, and scrolled into sight when it ranks
  // among them but below the fold).
  if (S.pick.kind === 'candidate' && S.pick.follow && S.pick.id !== S.topId) {
    if (S.topId !== null) {
      S.pick = { kind: 'candidate', id: S.topId, follow: true };
      if (oldTop !== null) say(`Re-ranked: the selection follows the new recommendation, candidate ${S.topId}.`);
    } else {
      S.pick = { kind: 'none' };
    }
  } else if (S.pick.kind === 'none' && S.topId !== null) {
    S.pick = { kind: 'candidate', id: S.topId, follow: true };
  }
  renderAll();
  if (S.pick.kind === 'candidate' && !S.pick.follow) {
    const li = document.querySelector(`#ranked li[data-id="${S.pick.id}"]`);
    if (li) li.scrollIntoView({ block: 'nearest' });
  }
}

function findRanked(id) { return id === null || id === undefined ? undefined : (S.rankIndex || new Map()).get(id); }
function pickedId() { return S.pick.kind === 'candidate' ? S.pick.id : null; }

// -------------------------------------------------------------- weights --

const KEYS = ['w_v', 'w_a', 'w_o'];

function showWeights() {
  if (!S.weights) return;
  for (const k of KEYS) {
    $(k).value = Math.round(S.weights[k] * 1000);
    $(k + '-value').textContent = S.weights[k].toFixed(3);
  }
}

// Moving one slider rescales the other two in proportion so the three keep
// summing to 1 (Eq. 2 needs w_v + w_a + w_o = 1).
function setWeight(key, value) {
  if (!S.weights) return;
  value = Math.min(1, Math.max(0, value));
  const others = KEYS.filter((k) => k !== key);
  const rest = others.reduce((s, k) => s + S.weights[k], 0);
  const remaining = 1 - value;
  const w = {};
  w[key] = value;
  for (const k of others) w[k] = rest > 1e-12 ? remaining * S.weights[k] / rest : remaining / others.length;
  S.weights = w;
  showWeights();
  scheduleRanking();
}

// ------------------------------------------------------------- rendering --

function fmt(v, d) { return (v === undefined || v === null) ? '–' : Number(v).toFixed(d); }
// A signed number as the operator reads it: "−0.30" with a real minus sign.
function signed(v, d) { return fmt(v, d).replace('-', '−'); }

// One request answer, one repaint: list, selection, buttons, map, 3D.
function renderAll() {
  renderRanked();
  renderPick();
  drawMap();
  updateFrusta();
}

const rowNodes = new Map();  // candidate id -> its <li>, kept while the plan is on screen

function rowNode(c) {
  let li = rowNodes.get(c.id);
  if (li) return li;
  li = document.createElement('li');
  li.dataset.id = c.id;
  const img = document.createElement('img');
  img.alt = `preview of candidate ${c.id}`;
  setImageLazy(img, `/api/plans/${S.planRow}/previews/${c.id}.png?width=240`);
  const info = document.createElement('div');
  info.innerHTML = '<div class="title"></div><div class="scores"></div><div class="small muted pose"></div><div class="bar"></div>';
  const pose = info.querySelector('.pose');
  pose.textContent = `base (${fmt(c.x, 2)}, ${fmt(c.y, 2)}) m, yaw ${fmt(c.yaw, 2)}, ` +
    `pitch ${fmt(c.pitch, 2)} rad · n_in ${c.n_in}, n_occ ${c.n_occ}` + (c.reachable ? '' : ' · unreachable') +
    (typeof c.walk_m === 'number' ? ` · walk ${fmt(c.walk_m, 1)} m` : '') +
    (typeof c.unmapped_share === 'number' && c.unmapped_share >= 0.25
      ? ` · looks across unmapped ground (${Math.round(100 * c.unmapped_share)} % of the body)` : '');
  if (Array.isArray(c.regions)) pose.after(bodyLine(c));
  li.dataset.face = c.face === true ? 'true' : (c.face === false ? 'false' : '');
  li.append(img, info);
  li.addEventListener('click', () => select(c.id));
  rowNodes.set(c.id, li);
  return li;
}

// ------------------------------------------------------- body parts --

// The regions of plan_json.candidates[].body, in the compact rows' order.
const REGIONS = ['head', 'torso', 'left arm', 'right arm', 'left leg', 'right leg'];
const COCO = ['nose', 'left eye', 'right eye', 'left ear', 'right ear', 'left shoulder',
  'right shoulder', 'left elbow', 'right elbow', 'left wrist', 'right wrist', 'left hip',
  'right hip', 'left knee', 'right knee', 'left ankle', 'right ankle'];

function keypointCount(mask) {
  let n = 0;
  for (let k = 0; k < COCO.length; ++k) if (mask & (1 << k)) ++n;
  return n;
}

// A small figure seen from the front (the person's left on the right), each
// region filled by its predicted visible share, and the words beside it.
function bodyLine(c) {
  const NS = 'http://www.w3.org/2000/svg';
  const div = document.createElement('div');
  div.className = 'body small';
  const svg = document.createElementNS(NS, 'svg');
  svg.setAttribute('viewBox', '0 0 22 34');
  svg.setAttribute('role', 'img');
  // [region index, element, attributes]
  const shapes = [
    [0, 'circle', { cx: 11, cy: 4, r: 3.5 }],
    [1, 'rect', { x: 7, y: 8.5, width: 8, height: 11, rx: 1 }],
    [2, 'rect', { x: 16, y: 8.5, width: 3, height: 11, rx: 1 }],
    [3, 'rect', { x: 3, y: 8.5, width: 3, height: 11, rx: 1 }],
    [4, 'rect', { x: 11.5, y: 20.5, width: 3.5, height: 13, rx: 1 }],
    [5, 'rect', { x: 7, y: 20.5, width: 3.5, height: 13, rx: 1 }],
  ];
  for (const [r, kind, attrs] of shapes) {
    const el = document.createElementNS(NS, kind);
    for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, v);
    const share = Math.max(0, Math.min(1, c.regions[r]));
    // grey (not seen) to green (all seen)
    const mix = (a, b) => Math.round(a + (b - a) * share);
    el.setAttribute('fill', `rgb(${mix(90, 60)},${mix(96, 200)},${mix(104, 90)})`);
    const t = document.createElementNS(NS, 'title');
    t.textContent = `${REGIONS[r]} ${Math.round(100 * share)} %`;
    el.appendChild(t);
    svg.appendChild(el);
  }
  const n = keypointCount(c.keypoints || 0);
  const hidden = REGIONS.filter((_, r) => c.regions[r] < 0.5);
  svg.setAttribute('aria-label', REGIONS.map((name, r) => `${name} ${Math.round(100 * c.regions[r])} %`).join(', '));
  const words = document.createElement('span');
  words.className = 'body-words';
  words.textContent = `${c.face ? 'face' : 'no face'} · ${n}/17 keypoints` +
    (hidden.length ? ` · hides ${hidden.join(', ')}` : ' · every region half or more');
  div.append(svg, words);
  return div;
}

// The operator's body filter: does candidate c pass?
function passesBodyFilter(c, f) {
  if (!f) return true;
  if (!Array.isArray(c.regions)) return false;
  const half = (r) => c.regions[r] >= 0.5;
  switch (f) {
    case 'face': return c.face === true;
    case 'head': return half(0);
    case 'torso': return half(1);
    case 'arms': return half(2) && half(3);
    case 'legs': return half(4) && half(5);
    case 'kp12': return keypointCount(c.keypoints || 0) >= 12;
    default: return true;
  }
}

function renderRanked() {
  const ol = $('ranked');
  const filter = $('body-filter').value;
  const hasBody = S.candidates.some((c) => Array.isArray(c.regions));
  $('body-filter').disabled = !hasBody;
  $('body-filter-label').title = hasBody ? '' : 'this plan has no body-part prediction (a mesh estimate without part labels)';
  const matching = filter ? S.ranked.filter((c) => passesBodyFilter(c, filter)) : S.ranked;
  $('body-filter-note').textContent = filter
    ? `${matching.length} of ${S.ranked.length} views` +
      (matching.length && !matching[0].eligible ? ' (none of them can be recommended)' : '')
    : '';
  const rows = matching.slice(0, RANKED_SHOWN);
  const sel = pickedId();
  // The picked candidate is always in the list, first when it ranks below
  // the rows shown, so the operator sees what Approve sends.
  if (sel !== null && !rows.some((c) => c.id === sel)) {
    const c = findRanked(sel);
    if (c) rows.unshift(c);
  }
  const best = S.ranked.length ? Math.max(1e-9, S.ranked[0].total) : 1;
  const frag = document.createDocumentFragment();
  const firstAtBase = new Map();  // position_index -> the first listed candidate there
  for (const c of rows) {
    const li = rowNode(c);
    li.dataset.rank = c.liveRank;
    li.classList.toggle('selected', c.id === sel);
    li.classList.toggle('recommended', c.id === S.topId);
    li.classList.toggle('ineligible', !c.eligible);
    const title = li.querySelector('.title');
    title.textContent = `#${c.liveRank}  candidate ${c.id}`;
    if (c.id === S.topId) title.insertAdjacentHTML('beforeend', '<span class="rec-tag">RECOMMENDED</span>');
    if (c.id === sel) title.insertAdjacentHTML('beforeend', '<span class="sel-tag">TO SEND</span>');
    // Near-duplicates: the same base position at another pitch.
    const first = firstAtBase.get(c.position_index);
    li.classList.toggle('same-base', first !== undefined);
    if (first !== undefined) {
      const tag = document.createElement('span');
      tag.className = 'same-tag';
      tag.textContent = `same base as ${first}, another pitch`;
      title.appendChild(tag);
    } else {
      firstAtBase.set(c.position_index, c.id);
    }
    li.querySelector('.scores').innerHTML =
      `S<sub>total</sub> <b class="total">${fmt(c.total, 4)}</b> · S<sub>v</sub> ${fmt(c.S_v, 3)} · ` +
      `S<sub>a</sub> ${fmt(c.S_a, 4)} · S<sub>o</sub> ${fmt(c.S_o, 3)}`;
    li.querySelector('.bar').style.width = `${Math.max(0, Math.min(100, 100 * c.total / best))}%`;
    // A template-fit plan: this view's S_total under each hypothesis (the
    // plan's top candidates; plan weights), so the operator sees whether it
    // holds whatever the body's pose.
    let under = li.querySelector('.under');
    const totals = underHypotheses(c.id);
    if (totals && !under) {
      under = document.createElement('div');
      under.className = 'under small muted';
      li.querySelector('.pose').after(under);
    }
    if (under) {
      under.hidden = !totals;
      if (totals) under.textContent = `S_total under hypotheses ${totals.map(([k]) => k).join(' / ')}: ` +
        `${totals.map(([, t]) => fmt(t, 3)).join(' / ')} (plan weights)`;
    }
    frag.appendChild(li);
  }
  ol.replaceChildren(frag);
  const changed = S.planWeights && S.rankWeights &&
    KEYS.some((k) => Math.abs(S.rankWeights[k] - S.planWeights[k]) > 5e-4);
  $('rank-note').textContent = `${S.candidates.length} candidates` +
    (changed ? ' · re-ranked with your weights' : ' · plan weights');
  // In words: a clear choice or a toss-up (core/planning/stability.h).
  const st = S.stability, choice = $('choice');
  choice.hidden = !st;
  if (st) {
    choice.textContent = st.summary;
    choice.className = 'choice small ' + (st.toss_up ? 'toss-up' : 'clear');
    choice.dataset.tossUp = String(!!st.toss_up);
  }
}

// [[hypothesis index, S_total], ...] of a candidate among the plan's top
// candidates of a template fit (plan_json.template_fit), else null.
function underHypotheses(id) {
  const fit = S.tf && S.tf.fit;
  if (!fit) return null;
  const out = [];
  for (const h of fit.hypotheses || []) {
    const t = (h.top_candidates || []).find(([cid]) => cid === id);
    if (t) out.push([h.index, t[1]]);
  }
  return out.length ? out : null;
}

function select(id) {
  if (id === null || id === undefined) return;
  S.pick = { kind: 'candidate', id, follow: id === S.topId };
  renderAll();
  const li = document.querySelector(`#ranked li[data-id="${id}"]`);
  if (li) li.scrollIntoView({ block: 'nearest' });
}

function moveSelection(step) {
  if (!S.ranked.length) return;
  const cur = pickedId() !== null ? pickedId() : S.topId;
  let i = S.ranked.findIndex((c) => c.id === cur);
  i = Math.max(0, Math.min(S.ranked.length - 1, (i < 0 ? 0 : i + step)));
  select(S.ranked[i].id);
  S.pick.follow = false;  // chosen by the operator: stays when the weights change
}

function customName(cell, pitch) { return `cell (${cell.join(', ')}), pitch ${signed(pitch, 2)}`; }

// Whether the custom pick's evaluation is the one of the cell and pitch on screen.
function customReady() {
  const p = S.pick;
  return p.kind === 'custom' && p.result && p.result.cell[0] === p.cell[0] && p.result.cell[1] === p.cell[1] &&
    Math.abs(p.result.pitch - p.pitch) < 1e-9;
}

// What each button would send, or why it cannot: the one rule for the
// buttons, their shortcuts and the line under them.
function sendable(action) {
  const common = () => {
    if (!S.plan || !S.ps) return 'no plan loaded';
    if (!S.ps.current) {
      return `plan ${S.planRow} is superseded` +
        (S.ps.current_plan ? `: load the current plan ${S.ps.current_plan} (L)` : '');
    }
    if (!$('operator').value.trim()) return 'type your operator name first (N)';
    if (S.sending) return 'a decision is on its way';
    if (!rankingSettled()) return 'waiting for the ranking of your weights';
    return null;
  };
  const why = common();
  const p = S.pick;
  if (action === 'approve') {
    if (p.kind === 'custom') return { why: why || 'a custom viewpoint is picked: Override sends it (↓/Home picks a candidate)', label: 'Approve' };
    if (p.kind !== 'candidate') return { why: why || 'no candidate sees the target: override with a custom viewpoint or replan', label: 'Approve' };
    const c = findRanked(p.id);
    const label = `Approve ${p.id}`;
    if (why) return { why, label };
    if (!c || !c.reachable) return { why: `candidate ${p.id} is not reachable`, label };
    if (!(c.n_in > 0)) return { why: `candidate ${p.id} does not see the target`, label };
    return { why: null, label, body: { action: 'approve', candidate_id: p.id } };
  }
  // override
  if (p.kind === 'custom') {
    const label = `Override with ${customName(p.cell, p.pitch)}`;
    if (why) return { why, label };
    if (!customReady()) return { why: `evaluating ${customName(p.cell, p.pitch)}…`, label };
    if (!p.result.reachable) return { why: `${customName(p.cell, p.pitch)} is not a valid goal: ${p.result.message || p.result.cell_state}`, label };
    return { why: null, label, body: { action: 'override', custom: { cell: p.cell.slice(), pitch: p.pitch } } };
  }
  if (p.kind === 'candidate') {
    const c = findRanked(p.id);
    const label = `Override with ${p.id}`;
    if (why) return { why, label };
    if (!c || !c.reachable) return { why: `candidate ${p.id} is not reachable`, label };
    return { why: null, label, body: { action: 'override', candidate_id: p.id } };
  }
  return { why: why || 'nothing picked', label: 'Override' };
}

// The view that will be sent, shown once: preview, name, scores. The
// #pick element's data attributes are what the page says it showed (the
// "shown" of a decision, docs/API.md).
function renderPick() {
  const p = S.pick;
  const box = $('pick');
  const img = $('pick-preview');
  box.dataset.kind = p.kind;
  delete box.dataset.id; delete box.dataset.cell; delete box.dataset.pitch;
  if (p.kind === 'candidate') {
    const c = findRanked(p.id);
    box.dataset.id = p.id;
    setImage(img, `/api/plans/${S.planRow}/previews/${p.id}.png?width=240`);
    $('selection').textContent = c
      ? `To send: candidate ${c.id}, rank ${c.liveRank}` +
        (c.id === S.topId ? ' (the recommendation' + (p.follow ? ', followed when the weights change)' : ')') : ', not the recommendation') +
        `. S_total ${fmt(c.total, 4)} · S_v ${fmt(c.S_v, 3)} · S_a ${fmt(c.S_a, 4)} · S_o ${fmt(c.S_o, 3)}; ` +
        `base (${fmt(c.x, 2)}, ${fmt(c.y, 2)}) m, yaw ${fmt(c.yaw, 2)}, pitch ${fmt(c.pitch, 2)} rad.`
      : `To send: candidate ${p.id}.`;
    showDetails(p.id);
  } else if (p.kind === 'custom') {
    box.dataset.cell = p.cell.join(',');
    box.dataset.pitch = String(p.pitch);
    const r = customReady() ? p.result : null;
    if (r && r.reachable) setImage(img, r.preview_url);
    else { img.removeAttribute('src'); delete img.dataset.src; }
    $('selection').textContent = `To send: custom viewpoint at ${customName(p.cell, p.pitch)}` +
      (!r ? ' (evaluating…)' : r.reachable ? `, S_total ${fmt(r.score.S_total, 4)}.` : ': not reachable, cannot be sent.');
  } else {
    img.removeAttribute('src'); delete img.dataset.src;
    $('selection').textContent = S.plan ? 'No candidate sees the target: override with a custom viewpoint or replan.' : '';
  }
  updateButtons();
}

// Details of the picked candidate (why it ranks where it does), fetched on
// selection rather than with the plan.
function showDetails(id) {
  let d = S.details.get(id);
  if (!d) {
    d = api(`/api/plans/${S.planRow}/candidates/${id}`);
    d.catch(() => S.details.delete(id));
    S.details.set(id, d);
  }
  const row = S.planRow;
  d.then((c) => {
    if (S.planRow !== row || pickedId() !== id) return;
    // The walk there (the server's shortest path over reachable cells),
    // drawn on the map.
    S.walk = c.walk ? { id, xy: c.walk.xy, length: c.walk.length_m } : null;
    drawMap();
    const extra = [c.reason, c.reachable ? '' : `unreachable: ${c.reachability_note}`, c.generator && `generator ${c.generator}`]
      .filter(Boolean).join(' · ');
    if (extra) $('selection').dataset.details = extra;
    const sel = $('selection');
    if (extra && !sel.textContent.includes(extra)) sel.textContent += ` ${extra}.`;
  }, () => {});
}

function updateButtons() {
  const have = !!S.plan;
  const a = sendable('approve'), o = sendable('override');
  setButton($('approve'), a, 'A');
  setButton($('override'), o, 'O');
  const oc = $('override-custom');
  if (S.pick.kind === 'custom') {
    oc.textContent = o.label;
    oc.disabled = !!o.why;
  } else {
    oc.textContent = 'Override with this viewpoint';
    oc.disabled = true;
  }
  $('reject').disabled = !have || S.sending;
  $('replan').disabled = !have || S.sending;
  updateTemplateButtons();
  const why = [a.why && `Approve: ${a.why}`, o.why && `Override: ${o.why}`].filter(Boolean);
  // One line: when both refuse for the same reason, say it once.
  $('why').textContent = a.why && a.why === o.why ? `Cannot send: ${a.why}.` : why.join('. ') + (why.length ? '.' : '');
}

function setButton(b, s, key) {
  b.textContent = `${s.label} `;
  const k = document.createElement('kbd');
  k.textContent = key;
  b.appendChild(k);
  b.disabled = !!s.why;
  b.title = s.why ? `Cannot send: ${s.why}` : `${s.label} (${key})`;
}

// Banner, header badge and buttons all derive from S.ps, the plan state the
// server last sent: they cannot contradict each other.
function renderState() {
  const ps = S.ps;
  const badge = $('state');
  const banner = $('banner');
  banner.className = '';
  banner.textContent = '';
  if (!S.plan || !ps) {
    badge.dataset.state = 'none';
    badge.textContent = 'no plan';
    banner.hidden = true;
    renderDecisions();
    updateButtons();
    return;
  }
  const st = ps.state;
  banner.hidden = false;
  if (!ps.current) {
    badge.dataset.state = 'superseded';
    badge.textContent = st === 'superseded' ? 'superseded' : `superseded · was ${st}`;
    banner.className = 'superseded';
    const why = ps.superseded_reason ? ` (${ps.superseded_reason})` : '';
    banner.append(`SUPERSEDED: plan ${S.planRow} is no longer current${why}; approving it would be refused.` +
      (st !== 'superseded' && st !== 'pending' ? ` Its state: ${st}.` : ''));
    if (ps.current_plan && ps.current_plan !== S.planRow) {
      const b = document.createElement('button');
      b.id = 'load-current';
      b.dataset.plan = ps.current_plan;
      b.textContent = `Load the current plan ${ps.current_plan} (L)`;
      b.addEventListener('click', () => loadPlan(ps.current_plan));
      banner.append(b);
    }
  } else {
    badge.dataset.state = st;
    badge.textContent = st;
    if (st === 'rejected' || st === 'replan') {
      // The latest decision withdrew the goal: the robot has nowhere to go.
      const list = ps.decision_list || [];
      const d = list[list.length - 1];
      banner.textContent = `${st === 'rejected' ? 'REJECTED' : 'REPLAN'} by ${d ? d.operator : '?'}` +
        (d && d.reason ? `: “${d.reason}”` : '') + '. The robot has no goal for this plan.';
    } else if (ps.goal) {
      banner.className = 'decided';
      const g = ps.goal;
      const what = g.custom ? `custom viewpoint at cell (${g.cell.join(', ')})` : `candidate ${g.candidate_id}`;
      banner.textContent = `${st.toUpperCase()}: ${what} by ${g.operator}; the robot's goal is base ` +
        `(${fmt(g.base_pose_in_world.x, 2)}, ${fmt(g.base_pose_in_world.y, 2)}) m, yaw ` +
        `${fmt(g.base_pose_in_world.yaw, 2)}, pitch ${fmt(g.camera_pitch, 2)} rad.`;
    } else {
      banner.textContent = 'PENDING: the robot waits for your decision.';
    }
  }
  banner.dataset.plan = S.planRow;
  banner.dataset.current = ps.current;
  renderDecisions();
  updateButtons();
}

function renderDecisions() {
  const div = $('decisions');
  div.textContent = '';
  const list = (S.ps && S.ps.decision_list) || [];
  for (const d of list.slice().reverse()) {
    const p = document.createElement('div');
    p.className = 'decision';
    p.dataset.action = d.action;
    p.dataset.id = d.id;
    const what = d.candidate_id !== null ? `candidate ${d.candidate_id}`
      : (d.custom ? `custom cell (${d.custom.cell.join(', ')}), pitch ${fmt(d.custom.pitch, 2)}` : '');
    p.textContent = `#${d.id} · ${new Date(d.time * 1000).toLocaleTimeString()} · ${d.operator} · ${d.action}` +
      (what ? ` · ${what}` : '') + (d.reason ? ` · “${d.reason}”` : '') + ` · ${who(d)}`;
    div.appendChild(p);
  }
}

// The credential and client address a decision was stored with.
function who(d) {
  return `via ${d.credential || 'unknown'}` + (d.remote_addr ? ` from ${d.remote_addr}` : '');
}

function renderPlanFacts() {
  const p = S.plan.plan_json;
  $('plan-label').textContent = `plan ${S.planRow} · ${p.plan_id}`;
  renderTemplateFit();
  $('plan-facts').textContent = [
    `capture ${p.capture_hash} (${p.capture_dir})`,
    ...(p.providers || []),
    ...(p.notes || []).map((n) => 'note: ' + n),
    p.generator_message,
  ].filter(Boolean).join(' · ');
}

// --------------------------------------------------------- template fit --

// A plan of a capture without a mesh estimate targets the body model fitted
// to the person's points (plan_json.template_fit, docs/API.md). The page
// shows each hypothesis on the camera image with what the plan would
// recommend under it, lets the operator re-plan with another one, and lets
// them mark the person on the camera image (a box or points) and re-plan
// with that. Both re-plans are replan decisions (decide), so the reason,
// the acknowledgement and the superseded banner are the ones of any replan.
const MARK_CLICK_PX = 4;   // a press that moves less than this (CSS px) is a click: a point
const MARK_MAX_POINTS = 64;
const MARK_MIN_BOX_PX = 2; // smallest box side sent, capture px

function hypothesisAt(index) {
  const fit = S.tf.fit;
  return fit ? (fit.hypotheses || []).find((h) => h.index === index) : undefined;
}

// "lying_prone" reads "prone" on a 64 px thumbnail.
function shortPreset(preset) { return String(preset || '?').replace(/^lying_/, ''); }

function renderTemplateFit() {
  const T = S.tf;
  const fit = (S.plan && S.plan.plan_json && S.plan.plan_json.template_fit) || null;
  T.fit = fit;
  T.marking = false;
  T.mark = null;
  T.drag = null;
  const panel = $('camera-panel');
  panel.classList.toggle('template', !!fit);
  panel.classList.remove('marking');
  $('tf-side').hidden = !fit;
  $('template-fit').hidden = !fit;
  $('tf-detail').hidden = false;
  $('mark-info').hidden = true;
  $('mark-layer').hidden = !fit;
  $('camera-title').textContent = fit ? 'Camera with the template fit' : 'Camera with the aligned mesh';
  $('hyps').textContent = '';
  if (!fit) {
    showCameraImage();
    return;
  }
  const hyps = fit.hypotheses || [];
  T.viewed = hypothesisAt(fit.chosen) ? fit.chosen : (hyps.length ? hyps[0].index : 0);
  for (const h of hyps) {
    const b = document.createElement('button');
    b.className = 'hyp' + (h.index === fit.chosen ? ' chosen' : '');
    b.dataset.index = h.index;
    b.title = `hypothesis ${h.index}: ${h.preset}, cost ${fmt(h.cost, 3)} m` +
      (h.index === fit.chosen ? ' (this plan uses it)' : '') + ' — click to show it on the camera image (H)';
    const img = document.createElement('img');
    img.alt = `hypothesis ${h.index} (${h.preset}) on the camera image`;
    setImage(img, h.overlay_url);
    const label = document.createElement('span');
    label.textContent = `${h.index} ${shortPreset(h.preset)}`;
    b.append(img, label);
    $('hyps').appendChild(b);
  }
  const person = fit.person || {};
  const chosen = hypothesisAt(fit.chosen);
  const sum = $('tf-summary');
  sum.dataset.depends = String(fit.depends_on_guess);
  sum.title = `${person.message || ''}${person.box ? ` (box ${boxName(person.box)})` : ''}`;
  sum.textContent = `Template fit to ${fit.target_points} points (person: ${person.provider || '?'}), ` +
    `hypothesis ${fit.chosen}` + (chosen ? ` (${chosen.preset})` : '') + ` of ${hyps.length}. `;
  const verdict = document.createElement('span');
  verdict.className = 'verdict';
  verdict.textContent = fit.depends_on_guess === true ? 'Verdict: depends on the guess: check the body on the camera image.'
    : fit.depends_on_guess === false ? 'Verdict: the choice does not depend on the guess.'
      : 'Verdict: not known (one hypothesis only, or no recommendation).';
  sum.appendChild(verdict);
  $('mark-start').replaceChildren('Mark the person ', kbd('B'));
  $('mark-info').textContent = '';
  showHypothesis(T.viewed);
}

function kbd(key) {
  const k = document.createElement('kbd');
  k.textContent = key;
  return k;
}

function boxName(b) {
  const r = (v) => Math.round(v);
  return `(${r(b[0])}, ${r(b[1])})-(${r(b[2])}, ${r(b[3])})`;
}

// "box (12, 30)-(80, 140)" or "3 points: (40, 52), (44, 80), (51, 99)".
function markName(m) {
  if (m.box) return `box ${boxName(m.box)}`;
  const pts = m.points || [];
  const shown = pts.slice(0, 3).map((p) => `(${Math.round(p[0])}, ${Math.round(p[1])})`).join(', ');
  return `${pts.length} point${pts.length === 1 ? '' : 's'}: ${shown}${pts.length > 3 ? ', …' : ''}`;
}

// Shows hypothesis `index` on the camera image, with its numbers.
function showHypothesis(index) {
  const T = S.tf;
  const h = hypothesisAt(index);
  if (!T.fit || !h) return;
  T.viewed = index;
  for (const b of $('hyps').children) b.classList.toggle('viewed', Number(b.dataset.index) === index);
  const rec = S.plan.plan_json.recommended_id;
  const used = index === T.fit.chosen;
  const best = h.best_candidate === null || h.best_candidate === undefined
    ? 'under it no candidate sees the body'
    : h.best_candidate === rec ? `it would recommend the same candidate`
      : `it would recommend candidate ${h.best_candidate} (S_total ${fmt(h.best_S_total, 4)})`;
  const d = $('tf-detail');
  d.textContent = `Hypothesis ${index} (${h.preset}${used ? ', used by this plan' : ''}): ` +
    `yaw ${fmt(h.yaw, 2)} rad, ${fmt(h.height, 2)} m tall, cost ${fmt(h.cost, 3)} m · ` +
    (rec >= 0 ? `recommendation ${rec}: S_total ${fmt(h.recommendation_S_total, 4)} under it · ` : '') + `${best}.`;
  d.title = `fit cost ${fmt(h.cost, 3)} m = points ${fmt(h.points_cost, 3)} m and free space ` +
    `${typeof h.free_space_cost === 'number' ? fmt(100 * h.free_space_cost, 0) : '–'} % (vertices seen through); ` +
    'S_total with the plan\'s weights';
  d.dataset.index = index;
  showCameraImage();
  updateTemplateButtons();
}

function nextHypothesis() {
  const T = S.tf;
  if (!T.fit) { say('H: this plan has a mesh estimate; hypotheses exist only for a template fit.', 'error'); return; }
  if (T.marking) { say('Finish marking the person first (Re-plan: this person), or press Esc to cancel.', 'error'); return; }
  const hyps = T.fit.hypotheses || [];
  if (!hyps.length) return;
  const i = hyps.findIndex((h) => h.index === T.viewed);
  showHypothesis(hyps[(i + 1) % hyps.length].index);
}

// The camera image shows the plan's aligned body, another hypothesis, or,
// while the person is marked, the image as captured (no guess drawn on it).
function showCameraImage() {
  const T = S.tf, img = $('overlay');
  if (S.planRow === null) return;
  const h = T.fit ? hypothesisAt(T.viewed) : undefined;
  if (T.fit && T.marking) {
    img.dataset.view = 'camera';
    img.alt = 'the camera image as captured: drag a box around the person or click points on them';
    setImage(img, `/api/plans/${S.planRow}/camera.png`);
  } else if (h && T.viewed !== T.fit.chosen) {
    img.dataset.view = `hypothesis-${h.index}`;
    img.alt = `camera image with hypothesis ${h.index} (${h.preset})`;
    setImage(img, h.overlay_url);
  } else {
    img.dataset.view = 'plan';
    img.alt = T.fit ? 'camera image with the body this plan uses' : 'camera image with the aligned body mesh';
    setImage(img, `/api/plans/${S.planRow}/overlay.png`);
  }
  drawMarks();
}

function toggleMarking() {
  const T = S.tf;
  if (!T.fit) { say('B: this plan has a mesh estimate; marking the person is for a template fit.', 'error'); return; }
  if (T.marking) cancelMarking();
  else startMarking();
}

function startMarking() {
  const T = S.tf;
  T.marking = true;
  T.mark = null;
  T.drag = null;
  $('camera-panel').classList.add('marking');
  $('mark-start').replaceChildren('Cancel marking ', kbd('Esc'));
  $('tf-detail').hidden = true;
  $('mark-info').hidden = false;
  renderMarkInfo();
  showCameraImage();
  updateTemplateButtons();
}

function cancelMarking() {
  const T = S.tf;
  T.marking = false;
  T.mark = null;
  T.drag = null;
  $('camera-panel').classList.remove('marking');
  $('mark-start').replaceChildren('Mark the person ', kbd('B'));
  $('mark-info').textContent = '';
  $('mark-info').hidden = true;
  $('tf-detail').hidden = false;
  showCameraImage();
  updateTemplateButtons();
}

// Esc while dragging drops that box; otherwise it leaves marking.
function escapeMarking() {
  if (S.tf.drag) {
    S.tf.drag = null;
    drawMarks();
    renderMarkInfo();
  } else {
    cancelMarking();
  }
}

function renderMarkInfo() {
  const m = S.tf.mark;
  $('mark-info').textContent = m ? `${markName(m)} (capture px); Esc cancels.`
    : 'Drag a box around the person, or click points on them; Esc cancels.';
}

// Where the capture's RGB image lies in the displayed image (object-fit:
// contain letterboxes it), in CSS px of the image element: `ox`, `oy` the
// picture's corner, `sx`, `sy` CSS px per capture pixel. The capture's
// size is its camera's (the scene); the displayed file's naturalWidth /
// naturalHeight give the aspect, so a downscaled file maps the same.
function imageGeometry() {
  const img = $('overlay');
  const nw = img.naturalWidth, nh = img.naturalHeight;
  if (!nw || !nh) return null;
  const cw = img.clientWidth, ch = img.clientHeight;
  const s = Math.min(cw / nw, ch / nh);
  const cam = S.scene && S.scene.camera;
  const W = cam ? cam.width : nw, H = cam ? cam.height : nh;
  return { ox: (cw - nw * s) / 2, oy: (ch - nh * s) / 2, sx: nw * s / W, sy: nh * s / H, W, H };
}

// CSS px of the image element -> capture pixel (pixel centres at integers).
function toCapturePx(g, x, y) {
  const clamp = (v, hi) => Math.max(0, Math.min(hi, v));
  return [clamp(Math.round((x - g.ox) / g.sx - 0.5), g.W - 1), clamp(Math.round((y - g.oy) / g.sy - 0.5), g.H - 1)];
}

function insidePicture(g, x, y) {
  return x >= g.ox && y >= g.oy && x <= g.ox + g.W * g.sx && y <= g.oy + g.H * g.sy;
}

function markPointer(ev) {
  const r = $('mark-layer').getBoundingClientRect();
  return [ev.clientX - r.left, ev.clientY - r.top];
}

function onMarkDown(ev) {
  if (!S.tf.marking || ev.button !== 0) return;
  const [x, y] = markPointer(ev);
  S.tf.drag = { x0: x, y0: y, x1: x, y1: y };
  $('mark-layer').setPointerCapture(ev.pointerId);
  ev.preventDefault();
}

function onMarkMove(ev) {
  const d = S.tf.drag;
  if (!d) return;
  [d.x1, d.y1] = markPointer(ev);
  drawMarks();
}

function onMarkUp(ev) {
  const d = S.tf.drag;
  S.tf.drag = null;
  if (!d || !S.tf.marking) return;
  [d.x1, d.y1] = markPointer(ev);
  const g = imageGeometry();
  if (!g) return;
  if (Math.hypot(d.x1 - d.x0, d.y1 - d.y0) < MARK_CLICK_PX) {
    // A click: one more point on the person (a box drawn before is replaced).
    if (!insidePicture(g, d.x1, d.y1)) {
      say('Click on the picture itself, not beside it.', 'error');
    } else {
      const pts = S.tf.mark && S.tf.mark.points ? S.tf.mark.points : [];
      if (pts.length >= MARK_MAX_POINTS) say(`At most ${MARK_MAX_POINTS} points; re-plan, or Esc to start again.`, 'error');
      else S.tf.mark = { points: pts.concat([toCapturePx(g, d.x1, d.y1)]) };
    }
  } else {
    const a = toCapturePx(g, d.x0, d.y0), b = toCapturePx(g, d.x1, d.y1);
    const box = [Math.min(a[0], b[0]), Math.min(a[1], b[1]), Math.max(a[0], b[0]), Math.max(a[1], b[1])];
    if (box[2] - box[0] < MARK_MIN_BOX_PX || box[3] - box[1] < MARK_MIN_BOX_PX) {
      say('That box is too small (or outside the picture): drag around the whole person.', 'error');
    } else {
      S.tf.mark = { box };
    }
  }
  renderMarkInfo();
  drawMarks();
  updateTemplateButtons();
}

// The marks over the camera image: drawn on events (a drag, a click, a
// resize), never per frame.
function drawMarks() {
  const c = $('mark-layer');
  const T = S.tf;
  const ctx = c.getContext('2d');
  const dpr = window.devicePixelRatio || 1;
  const w = Math.round(c.clientWidth * dpr), h = Math.round(c.clientHeight * dpr);
  if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.clearRect(0, 0, c.width, c.height);
  if (!T.fit || !T.marking) return;
  const g = imageGeometry();
  if (!g) return;
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  const X = (u) => g.ox + (u + 0.5) * g.sx, Y = (v) => g.oy + (v + 0.5) * g.sy;
  const person = T.fit.person;
  if (person && person.box) {
    // The box this plan's person came from, for comparison.
    ctx.setLineDash([4, 3]);
    ctx.strokeStyle = '#ff3df5';
    ctx.lineWidth = 1;
    const b = person.box;
    ctx.strokeRect(X(b[0]), Y(b[1]), X(b[2]) - X(b[0]), Y(b[3]) - Y(b[1]));
    ctx.setLineDash([]);
  }
  ctx.strokeStyle = '#00e5ff';
  ctx.fillStyle = '#00e5ff';
  ctx.lineWidth = 2;
  const d = T.drag;
  if (d && Math.hypot(d.x1 - d.x0, d.y1 - d.y0) >= MARK_CLICK_PX) {
    ctx.strokeRect(Math.min(d.x0, d.x1), Math.min(d.y0, d.y1), Math.abs(d.x1 - d.x0), Math.abs(d.y1 - d.y0));
  } else if (T.mark && T.mark.box) {
    const b = T.mark.box;
    ctx.strokeRect(X(b[0]), Y(b[1]), X(b[2]) - X(b[0]), Y(b[3]) - Y(b[1]));
  }
  if (T.mark && T.mark.points) {
    for (const p of T.mark.points) {
      ctx.beginPath();
      ctx.arc(X(p[0]), Y(p[1]), 4, 0, 2 * Math.PI);
      ctx.fill();
    }
  }
}

function updateTemplateButtons() {
  const T = S.tf;
  if (!T.fit) return;
  const busy = !S.plan || S.sending;
  $('mark-replan').disabled = busy || !T.mark;
  const h = hypothesisAt(T.viewed);
  const used = !h || T.viewed === T.fit.chosen;
  $('tf-use').disabled = busy || used || T.marking;
  $('tf-use').textContent = used ? `Hypothesis ${T.viewed}: this plan` : `Re-plan: hypothesis ${T.viewed}`;
}

async function replanWithPerson() {
  const m = S.tf.mark;
  if (!S.tf.fit || !m) return;
  const person = m.box ? { box: m.box.slice() } : { points: m.points.map((p) => p.slice()) };
  const stored = await decide('replan', { fields: { person }, reason: `operator marked the person: ${markName(person)}` });
  if (stored && S.tf.marking) cancelMarking();
}

async function replanWithHypothesis(index) {
  const h = hypothesisAt(index);
  if (!h || index === S.tf.fit.chosen) return;
  await decide('replan', { fields: { hypothesis: index }, reason: `operator picked hypothesis ${index} (${h.preset})` });
}

function initTemplateFit() {
  const layer = $('mark-layer');
  layer.addEventListener('pointerdown', onMarkDown);
  layer.addEventListener('pointermove', onMarkMove);
  layer.addEventListener('pointerup', onMarkUp);
  layer.addEventListener('pointercancel', () => { S.tf.drag = null; drawMarks(); });
  $('mark-start').addEventListener('click', toggleMarking);
  $('mark-replan').addEventListener('click', replanWithPerson);
  $('tf-use').addEventListener('click', () => replanWithHypothesis(S.tf.viewed));
  $('hyps').addEventListener('click', (ev) => {
    const b = ev.target.closest('.hyp');
    if (!b) return;
    if (S.tf.marking) { say('Finish marking the person first, or press Esc to cancel.', 'error'); return; }
    showHypothesis(Number(b.dataset.index));
  });
  $('overlay').addEventListener('load', () => { if (S.tf.marking) drawMarks(); });
  new ResizeObserver(() => { if (S.tf.marking) drawMarks(); }).observe($('camera-wrap'));
}

// ------------------------------------------------------------- plan load --

// The compact rows (docs/API.md, "Compact plan") as candidate objects.
function candidatesOf(table) {
  const cols = table.columns;
  return table.rows.map((r) => {
    const c = {};
    cols.forEach((k, i) => { c[k] = r[i]; });
    return c;
  });
}

// `given`: the compact plan when the caller already has it.
async function loadPlan(row, given = null) {
  try {
    const plan = given || await api(`/api/plans/${row}/compact`);
    const fresh = row !== S.planRow;
    S.plan = plan;
    S.planRow = row;
    S.ps = {
      plan: row, state: plan.state, current: plan.current && !plan.superseded,
      superseded_reason: plan.superseded_reason, decision_list: plan.decision_list, goal: plan.goal,
      current_plan: S.currentRow && S.currentRow > row ? S.currentRow : (plan.current ? row : S.currentRow),
    };
    if (fresh) {
      clearMessagesOf(row);
      S.candidates = candidatesOf(plan.candidates);
      S.byId = new Map(S.candidates.map((c) => [c.id, c]));
      S.details = new Map();
      S.walk = null;
      rowNodes.clear();
      const w = plan.plan_json.options.weights;
      S.planWeights = { w_v: w.w_v, w_a: w.w_a, w_o: w.w_o };
      S.weights = Object.assign({}, S.planWeights);
      S.pick = { kind: 'none' };
      S.scene = null;
      S.mapBase = null;
      // A new plan starts from its own defaults, not the last plan's.
      const pitch = $('custom-pitch');
      pitch.value = 0;
      $('custom-pitch-value').textContent = Number(pitch.value).toFixed(2);
      $('custom-info').textContent = 'No custom viewpoint yet: click a cell on the map, or press C.';
      delete $('custom-info').dataset.reachable;
      S.ranked = [];
      S.rankIndex = new Map();
      S.rankWeights = null;
      S.topId = null;
      clearTimeout(rankTimer);
      S.rankDue = false;
      showWeights();
      renderPlanFacts();
      // The ranking at the plan's weights came with the plan: the list shows
      // without another round trip.
      applyRanking(plan.ranking, ++S.rankSeq);
    }
    renderState();
    if (fresh) loadScene(row);
  } catch (e) {
    say(`cannot load plan ${row}: ${e.message}`, 'error');
  }
}

// The plan's state from the server (one answer: state, current, newest
// plan, decisions, goal).
async function refreshState() {
  if (S.planRow === null) return;
  const row = S.planRow;
  try {
    const ps = await api(`/api/plans/${row}/decisions`);
    if (row !== S.planRow) return;
    if (ps.current_plan) S.currentRow = ps.current_plan;
    S.ps = ps;
    renderState();
  } catch (e) {
    say(`cannot refresh the plan's state: ${e.message}`, 'error');
  }
}

// /api/state: the session's newest plan and the planning jobs.
async function pollState() {
  const st = await api('/api/state');
  $('where').textContent = `mission ${st.mission.name} · session ${st.session}`;
  $('busy').textContent = st.jobs.length ? `planning ${st.jobs.length} capture(s)…` : '';
  const newer = st.current_plan !== S.currentRow;
  S.currentRow = st.current_plan;
  return newer;
}

function sleep(ms) { return new Promise((r) => setTimeout(r, ms)); }

// The server pushes plan changes through the long-poll on the session's
// newest plan (GET /api/plans/P/decision?wait=): it answers when that plan
// gets a decision or is superseded by a newer one; then the page asks for
// the state of the plan on screen. Between answers /api/state is asked
// every few seconds for planning jobs only.
const seenDecision = new Map();  // plan row -> the newest decision id its long-poll answered with

async function watch() {
  // At the start the newest plan is asked for with the session's state, not
  // after it: the ranked list shows one round trip sooner.
  try {
    const [, plan] = await Promise.all([pollState(), api('/api/plans/current/compact').catch(() => null)]);
    if (plan && S.planRow === null) await loadPlan(plan.plan, plan);
  } catch (e) { /* the loop below reports it */ }
  for (;;) {
    try {
      const newer = await pollState();
      if (S.planRow === null && S.currentRow) await loadPlan(S.currentRow);
      else if (newer) await refreshState();
      if (S.reconcileDue) await reconcile();
      if (!S.currentRow) { await sleep(STATE_POLL_MS); continue; }
      const target = S.currentRow;
      const list = (S.planRow === target && S.ps && S.ps.decision_list) || null;
      const since = Math.max(list && list.length ? list[list.length - 1].id : 0, seenDecision.get(target) || 0);
      const t0 = performance.now();
      const r = await api(`/api/plans/${target}/decision?wait=${LONG_POLL_S}&since=${since}`,
                          { timeoutMs: (LONG_POLL_S + 10) * 1000 });
      if (r.decision) seenDecision.set(target, r.decision.id);
      const changed = !r.timed_out || !r.current;
      if (changed) {
        if (!r.current) await pollState();  // which plan is newest now
        await refreshState();
      }
      // A long-poll the server answered at once (its waiting slots taken,
      // or the plan already superseded) must not spin.
      if (performance.now() - t0 < 500) await sleep(STATE_POLL_MS);
    } catch (e) {
      $('where').textContent = `server unreachable: ${e.message}`;
      if (pendingDecision()) S.reconcileDue = true;  // ask again once it answers
      await sleep(STATE_POLL_MS);
    }
  }
}

// ------------------------------------------------------------- decisions --

function operatorName() {
  const name = $('operator').value.trim();
  if (!name) {
    say('Type your operator name first (top right, or press N).', 'error');
    return null;
  }
  localStorage.setItem('oanbv.operator', name);
  return name;
}

// Every decision carries a request_id, new for each operator action: the
// server stores it once however often it is sent (docs/API.md, "Stored
// once"). Until its answer is seen the decision is kept for this tab, so
// that after a dropped connection, a timeout or a reload the page can say
// whether it was stored, by finding its request_id in the plan's decisions.
const PENDING_KEY = 'oanbv.pendingDecision';
const DECISION_TIMEOUT_MS = 20000;

function newRequestId() {
  const bytes = crypto.getRandomValues(new Uint8Array(12));  // also on plain http (not randomUUID)
  return 'page-' + Array.from(bytes, (b) => b.toString(16).padStart(2, '0')).join('');
}

function pendingDecision() {
  try { return JSON.parse(sessionStorage.getItem(PENDING_KEY)); } catch (e) { return null; }
}

function setPendingDecision(p) {
  if (p) sessionStorage.setItem(PENDING_KEY, JSON.stringify(p));
  else sessionStorage.removeItem(PENDING_KEY);
}

// "approve of candidate 12", "override with the custom viewpoint at cell (3, 4)", "reject".
function describe(p) {
  const b = p.body;
  if (b.person) return `${b.action} with the person marked (${markName(b.person)})`;
  if (b.hypothesis !== undefined) return `${b.action} with hypothesis ${b.hypothesis}`;
  if (b.custom) return `${b.action} with the custom viewpoint at cell (${b.custom.cell.join(', ')})`;
  if (b.candidate_id !== undefined) return `${b.action} of candidate ${b.candidate_id}`;
  return b.action;
}

function acknowledged(text, id, plan) {
  say(text, 'ok', plan);
  $('message').dataset.decision = id;
}

// What the page shows as the view to send, read back from the screen
// (#pick), for the server to compare with the request (docs/API.md, "What
// the operator saw").
function shownView() {
  const box = $('pick');
  const shown = { plan: S.planRow };
  if (box.dataset.kind === 'candidate') shown.candidate_id = Number(box.dataset.id);
  if (box.dataset.kind === 'custom') {
    shown.custom = { cell: box.dataset.cell.split(',').map(Number), pitch: Number(box.dataset.pitch) };
  }
  return shown;
}

// `extra` (a replan of a template fit): `fields` go into the request
// (`person` or `hypothesis`), and `reason` is what is stored when the
// reason box is empty: a true account of what the operator did.
// Resolves true once the server has stored the decision.
async function decide(action, extra = null) {
  if (!S.plan) return false;
  let body;
  const typed = $('reason').value.trim();
  if (action === 'approve' || action === 'override') {
    const s = sendable(action);
    if (s.why) { say(`${s.label}: cannot send: ${s.why}.`, 'error'); return false; }
    body = Object.assign({}, s.body, { shown: shownView() });
  } else {
    body = Object.assign({ action }, extra ? extra.fields : {});
    const reason = typed || (extra && extra.reason) || '';
    if (!reason) {
      say(`${action} needs a reason: type it in the reason box (E), then press ${action === 'reject' ? 'R' : 'P'}.`, 'error');
      return false;
    }
    body.reason = reason;
  }
  const operator = operatorName();
  if (!operator) return false;
  body = Object.assign({ operator, weights: S.weights }, body);
  if (typed) body.reason = typed;
  body.request_id = newRequestId();
  return sendDecision({ plan: S.planRow, body });
}

async function sendDecision(p) {
  setPendingDecision(p);
  S.sending = true;
  updateButtons();
  say(`Sending your ${describe(p)}…`, '', p.plan);
  let out;
  try {
    out = await api(`/api/plans/${p.plan}/decisions`, { method: 'POST', body: p.body, timeoutMs: DECISION_TIMEOUT_MS });
  } catch (e) {
    S.sending = false;
    if (e.status && e.status < 500) {
      // The server answered and refused it: nothing was stored.
      setPendingDecision(null);
      say(`Your ${describe(p)} was NOT stored: refused (${e.status}): ${e.message}`, 'error', p.plan);
      if (e.status === 409) { await pollState().catch(() => {}); await refreshState(); }
      updateButtons();
      return false;
    }
    // No answer, or a server error: it may or may not be stored.
    say(`No answer to your ${describe(p)} (${e.message}); checking whether it was stored…`, 'error', p.plan);
    const stored = await reconcile();
    updateButtons();
    return stored;
  }
  S.sending = false;
  setPendingDecision(null);
  const d = out.decision;
  // Shown from the answer itself, without another round trip.
  if (p.plan === S.planRow && S.ps) {
    const list = (S.ps.decision_list || []).filter((x) => x.id !== d.id);
    list.push(d);
    S.ps = Object.assign({}, S.ps, { state: out.state, goal: out.goal, decision: d, decision_list: list });
    renderState();
  }
  acknowledged(`${out.already_stored ? 'Already stored' : 'Stored'} as decision ${d.id}: ${describe(p)}` +
               (out.job ? `; replanning (job ${out.job})` : '') + '.', d.id, p.plan);
  $('reason').value = '';
  updateButtons();
  if (out.job && !out.already_stored) watchJob(out.job, p);
  return true;
}

// A replan's job: the new plan arrives through the long-poll (the banner
// then offers it), but a job that fails makes no plan, so the page asks
// after it until it ends and says why it failed.
async function watchJob(job, p) {
  for (;;) {
    await sleep(STATE_POLL_MS);
    let j;
    try { j = await api(`/api/jobs/${job}`); } catch (e) {
      if (e.status === 404) return;  // not known after a server restart: the banner tells the rest
      continue;
    }
    if (j.state === 'done') return;
    if (j.state === 'failed') {
      say(`Your ${describe(p)} failed (job ${job}): ${j.error}. No new plan was made.`, 'error', p.plan);
      return;
    }
  }
}

// Says whether the decision whose answer was not seen is stored.
async function reconcile() {
  S.reconcileDue = false;
  const p = pendingDecision();
  if (!p) return false;
  let ps;
  try {
    ps = await api(`/api/plans/${p.plan}/decisions`);
  } catch (e) {
    S.reconcileDue = e.status === undefined || e.status >= 500;
    say(`Not known yet whether your ${describe(p)} was stored (${e.message}); ` +
        'the page asks again when the server answers.', 'error', p.plan);
    return false;
  }
  const d = (ps.decision_list || []).find((x) => x.request_id === p.body.request_id);
  if (d) {
    setPendingDecision(null);
    acknowledged(`Your ${describe(p)} was stored as decision ${d.id}.`, d.id, p.plan);
    if (p.plan === S.planRow) { S.ps = ps; renderState(); }
    return true;
  }
  say(`Your ${describe(p)} was NOT stored — send again (it cannot be stored twice).`, 'error', p.plan);
  $('resend').hidden = false;
  return false;
}

function resend() {
  const p = pendingDecision();
  if (p) sendDecision(p);
}

// ----------------------------------------------------- custom viewpoint --

let customTimer = null;

// Picks the custom viewpoint at `cell` with the pitch slider's value: it is
// what Override sends from now on, and it is evaluated (after `delay` ms,
// so that arrow-key moves coalesce).
function pickCustom(cell, delay = 0) {
  const pitch = Number($('custom-pitch').value);
  const prev = S.pick.kind === 'custom' ? S.pick.result : null;
  S.pick = { kind: 'custom', cell, pitch, result: prev };
  $('custom-info').textContent = `Cell (${cell.join(', ')}), pitch ${signed(pitch, 2)}: evaluating…`;
  delete $('custom-info').dataset.reachable;
  renderAll();
  clearTimeout(customTimer);
  customTimer = setTimeout(evaluateCustom, delay);
}

async function evaluateCustom() {
  clearTimeout(customTimer);
  const p = S.pick;
  if (p.kind !== 'custom' || !S.plan) return;
  const row = S.planRow, cell = p.cell.slice(), pitch = p.pitch;
  const stillPicked = () => row === S.planRow && S.pick.kind === 'custom' && S.pick.cell[0] === cell[0] &&
    S.pick.cell[1] === cell[1] && S.pick.pitch === pitch;
  try {
    const v = await api(`/api/plans/${row}/viewpoint`, {
      method: 'POST', body: { cell, pitch, weights: S.weights } });
    if (!stillPicked()) return;
    S.pick.result = v;
    const sc = v.score;
    const info = $('custom-info');
    if (v.reachable) {
      info.textContent =
        `Cell (${v.cell.join(', ')}) · ${v.cell_state} · base (${fmt(v.base_pose_in_world.x, 2)}, ` +
        `${fmt(v.base_pose_in_world.y, 2)}) m, yaw ${fmt(v.base_pose_in_world.yaw, 2)}, pitch ${fmt(v.pitch, 2)}. ` +
        `S_total ${fmt(sc.S_total, 4)} · S_v ${fmt(sc.S_v, 3)} · S_a ${fmt(sc.S_a, 4)} · S_o ${fmt(sc.S_o, 3)}. ${v.message}` +
        (typeof v.unmapped_share === 'number' && v.unmapped_share >= 0.25
          ? ` Looks across unmapped ground (${Math.round(100 * v.unmapped_share)} % of the body).` : '');
    } else {
      // No score for a cell the robot cannot stand on: it is not a goal.
      info.textContent = `Cell (${v.cell.join(', ')}) · ${v.cell_state}: NOT reachable, cannot be sent. ${v.message}`;
    }
    info.dataset.reachable = v.reachable;
    renderAll();
  } catch (e) {
    if (!stillPicked()) return;
    S.pick.result = { cell, pitch, reachable: false, message: e.message, cell_state: 'invalid' };
    $('custom-info').textContent = `Not a valid viewpoint: ${e.message}`;
    $('custom-info').dataset.reachable = 'false';
    renderAll();
  }
}
// ------------------------------------------------------------------ map --

const CELL_COLORS = ['#111418', '#d0453a', '#e09a3a', '#6b7a99', '#3fbf5f'];  // CellState 0..4

function mapGeometry() {
  const e = S.scene && S.scene.elevation;
  if (!e) return null;
  const canvas = $('map');
  const px = Math.max(1, Math.floor(Math.min(canvas.width / e.width, canvas.height / e.height)));
  return { e, px, w: e.width * px, h: e.height * px };
}

// World x to the right, world y up (iy = 0 at the bottom).
function cellToCanvas(ix, iy) {
  const g = mapGeometry();
  return { x: (ix + 0.5) * g.px, y: g.h - (iy + 0.5) * g.px };
}
function worldToCanvas(x, y) {
  const g = mapGeometry();
  const fx = (x - g.e.origin[0]) / g.e.resolution, fy = (y - g.e.origin[1]) / g.e.resolution;
  return { x: (fx + 0.5) * g.px, y: g.h - (fy + 0.5) * g.px };
}

// The terrain layer changes only with the plan: drawn once into an
// offscreen canvas, then copied under the markers on every repaint.
function mapBase(g) {
  if (S.mapBase) return S.mapBase;
  const { e, px } = g;
  const c = document.createElement('canvas');
  c.width = $('map').width; c.height = $('map').height;
  const ctx = c.getContext('2d');
  ctx.fillStyle = '#0b0d10';
  ctx.fillRect(0, 0, c.width, c.height);
  let lo = Infinity, hi = -Infinity;
  for (const h of e.heights) if (h !== null) { lo = Math.min(lo, h); hi = Math.max(hi, h); }
  for (let iy = 0; iy < e.height; ++iy) {
    for (let ix = 0; ix < e.width; ++ix) {
      const i = iy * e.width + ix;
      ctx.fillStyle = CELL_COLORS[e.state[i]] || '#000';
      ctx.globalAlpha = e.heights[i] === null ? 1 : 0.55 + 0.45 * ((e.heights[i] - lo) / Math.max(1e-6, hi - lo));
      ctx.fillRect(ix * px, g.h - (iy + 1) * px, px, px);
    }
  }
  S.mapBase = c;
  return c;
}

function drawMap() {
  const g = mapGeometry();
  const canvas = $('map');
  const ctx = canvas.getContext('2d');
  ctx.globalAlpha = 1;
  if (!g) {
    ctx.fillStyle = '#0b0d10';
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    ctx.fillStyle = '#8d98a8';
    ctx.fillText(S.scene ? 'this capture has no elevation map' : 'loading…', 10, 20);
    return;
  }
  ctx.drawImage(mapBase(g), 0, 0);
  // Candidates by base position (the best pitch of each position shown).
  const best = new Map();
  for (const c of S.ranked) if (!best.has(c.position_index)) best.set(c.position_index, c);
  const top = S.ranked.length ? Math.max(1e-9, S.ranked[0].total) : 1;
  for (const c of best.values()) {
    const p = worldToCanvas(c.x, c.y);
    ctx.fillStyle = c.eligible ? scoreCss(c.total / top) : '#555';
    ctx.fillRect(p.x - 2, p.y - 2, 4, 4);
  }
  const mark = (c, color, r) => {
    if (!c) return;
    const p = worldToCanvas(c.x, c.y);
    ctx.strokeStyle = color; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.arc(p.x, p.y, r, 0, 2 * Math.PI); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(p.x, p.y);
    ctx.lineTo(p.x + 2 * r * Math.cos(c.yaw), p.y - 2 * r * Math.sin(c.yaw)); ctx.stroke();
  };
  // The walk to the view to send, when its details have come.
  if (S.walk && S.walk.id === pickedId() && S.walk.xy.length > 1) {
    ctx.strokeStyle = '#ffffff'; ctx.lineWidth = 1.5; ctx.setLineDash([4, 3]);
    ctx.beginPath();
    S.walk.xy.forEach(([x, y], i) => {
      const q = worldToCanvas(x, y);
      if (i === 0) ctx.moveTo(q.x, q.y); else ctx.lineTo(q.x, q.y);
    });
    ctx.stroke();
    ctx.setLineDash([]);
  }
  canvas.dataset.walk = S.walk && S.walk.id === pickedId() ? String(S.walk.id) : '';
  mark(findRanked(S.topId), '#ff3df5', 6);
  if (pickedId() !== null && pickedId() !== S.topId) mark(findRanked(pickedId()), '#ffffff', 7);
  // Robot and target.
  const r = S.scene.robot.world_from_base;
  const rp = worldToCanvas(r[3], r[7]);
  const yaw = Math.atan2(r[4], r[0]);
  ctx.fillStyle = '#4aa3ff';
  ctx.beginPath();
  ctx.moveTo(rp.x + 9 * Math.cos(yaw), rp.y - 9 * Math.sin(yaw));
  ctx.lineTo(rp.x + 6 * Math.cos(yaw + 2.5), rp.y - 6 * Math.sin(yaw + 2.5));
  ctx.lineTo(rp.x + 6 * Math.cos(yaw - 2.5), rp.y - 6 * Math.sin(yaw - 2.5));
  ctx.fill();
  drawPerson(ctx, g);
  if (S.pick.kind === 'custom') {
    const p = cellToCanvas(S.pick.cell[0], S.pick.cell[1]);
    const ok = customReady() && S.pick.result.reachable;
    ctx.strokeStyle = ok ? '#00e5ff' : '#ff5555';
    ctx.lineWidth = 2;
    const h = Math.max(4, g.px);
    ctx.strokeRect(p.x - h, p.y - h, 2 * h, 2 * h);
    if (customReady() && !S.pick.result.reachable) {
      ctx.beginPath(); ctx.moveTo(p.x - h, p.y - h); ctx.lineTo(p.x + h, p.y + h);
      ctx.moveTo(p.x + h, p.y - h); ctx.lineTo(p.x - h, p.y + h); ctx.stroke();
    }
  }
  canvas.dataset.person = S.personOnMap ? 'on-map' : 'off-map';
}

// The person as a magenta ×, or, when the target lies beyond the map, an
// arrow at the map's edge pointing to it with its distance.
function drawPerson(ctx, g) {
  const t = S.scene.target_centroid_in_world;
  const tp = worldToCanvas(t[0], t[1]);
  ctx.strokeStyle = '#ff3df5'; ctx.fillStyle = '#ff3df5'; ctx.lineWidth = 2;
  const inside = tp.x >= 0 && tp.y >= 0 && tp.x <= g.w && tp.y <= g.h;
  S.personOnMap = inside;
  if (inside) {
    ctx.beginPath(); ctx.moveTo(tp.x - 5, tp.y - 5); ctx.lineTo(tp.x + 5, tp.y + 5);
    ctx.moveTo(tp.x + 5, tp.y - 5); ctx.lineTo(tp.x - 5, tp.y + 5); ctx.stroke();
    return;
  }
  const cx = g.w / 2, cy = g.h / 2;
  const dx = tp.x - cx, dy = tp.y - cy;
  const s = Math.min((g.w / 2 - 10) / Math.max(1e-9, Math.abs(dx)), (g.h / 2 - 10) / Math.max(1e-9, Math.abs(dy)));
  const ex = cx + dx * s, ey = cy + dy * s, a = Math.atan2(dy, dx);
  ctx.beginPath();
  ctx.moveTo(ex + 9 * Math.cos(a), ey + 9 * Math.sin(a));
  ctx.lineTo(ex + 7 * Math.cos(a + 2.4), ey + 7 * Math.sin(a + 2.4));
  ctx.lineTo(ex + 7 * Math.cos(a - 2.4), ey + 7 * Math.sin(a - 2.4));
  ctx.fill();
  const r = S.scene.robot.world_from_base;
  const dist = Math.hypot(t[0] - r[3], t[1] - r[7]);
  ctx.font = '11px system-ui, sans-serif';
  const label = `person ${dist.toFixed(1)} m (off map)`;
  const w = ctx.measureText(label).width;
  ctx.fillText(label, Math.min(Math.max(4, ex - w / 2), g.w - w - 4), Math.min(Math.max(12, ey + (dy > 0 ? -12 : 20)), g.h - 4));
}

function canvasToCell(x, y) {
  const g = mapGeometry();
  if (!g) return null;
  const ix = Math.floor(x / g.px), iy = Math.floor((g.h - y) / g.px);
  if (ix < 0 || iy < 0 || ix >= g.e.width || iy >= g.e.height) return null;
  return [ix, iy];
}

function onMapClick(ev) {
  const canvas = $('map');
  const rect = canvas.getBoundingClientRect();
  const x = (ev.clientX - rect.left) * canvas.width / rect.width;
  const y = (ev.clientY - rect.top) * canvas.height / rect.height;
  const cell = canvasToCell(x, y);
  if (!cell) return;
  pickCustom(cell);
}

// Test and tooling hook: canvas coordinates (CSS px, relative to the map) of
// the reachable cell nearest to `fraction` of the way from the robot to the target.
window.oanbv = {
  state: S,
  reachableCellOnMap(fraction = 0.5) {
    const g = mapGeometry();
    if (!g) return null;
    const r = S.scene.robot.world_from_base, t = S.scene.target_centroid_in_world;
    const x = r[3] + fraction * (t[0] - r[3]), y = r[7] + fraction * (t[1] - r[7]);
    let bestCell = null, bestD = Infinity;
    for (let iy = 0; iy < g.e.height; ++iy) for (let ix = 0; ix < g.e.width; ++ix) {
      if (g.e.state[iy * g.e.width + ix] !== 4) continue;
      const cx = g.e.origin[0] + ix * g.e.resolution, cy = g.e.origin[1] + iy * g.e.resolution;
      const d = (cx - x) ** 2 + (cy - y) ** 2;
      if (d < bestD) { bestD = d; bestCell = [ix, iy]; }
    }
    if (!bestCell) return null;
    return this.cellOnScreen(bestCell);
  },
  // CSS px of a cell's centre, relative to the map.
  cellOnScreen(cell) {
    const p = cellToCanvas(cell[0], cell[1]);
    const canvas = $('map');
    const rect = canvas.getBoundingClientRect();
    return { cell, x: p.x * rect.width / canvas.width, y: p.y * rect.height / canvas.height };
  },
  // Frames the 3D view has drawn (it draws on demand, not every frame).
  frames() { return S.three ? S.three.frames() : 0; },
  frustaShown() { return S.three ? S.three.frustaShown : null; },
};

// ------------------------------------------------------------------- 3D --

function scoreRgb(f) {
  // Low -> high: dark blue, cyan, yellow.
  f = Math.max(0, Math.min(1, f));
  const stops = [[0.17, 0.24, 0.57], [0.0, 0.75, 0.85], [0.96, 0.88, 0.30]];
  const s = f < 0.5 ? 0 : 1, u = f < 0.5 ? f / 0.5 : (f - 0.5) / 0.5;
  return stops[s].map((v, i) => v + (stops[s + 1][i] - v) * u);
}
function scoreCss(f) {
  const [r, g, b] = scoreRgb(f);
  return `rgb(${Math.round(255 * r)},${Math.round(255 * g)},${Math.round(255 * b)})`;
}

function frustumSegments(c, K, w, h, depth) {
  // Image corners at `depth` in the camera (OpenCV optical frame), to world.
  const [fx, , cx, , fy, cy] = K;
  const m = c.world_from_camera;
  const tf = (x, y, z) => [m[0] * x + m[1] * y + m[2] * z + m[3], m[4] * x + m[5] * y + m[6] * z + m[7],
                           m[8] * x + m[9] * y + m[10] * z + m[11]];
  const o = [m[3], m[7], m[11]];
  const corners = [[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]].map(([u, v]) =>
    tf((u - cx) / fx * depth, (v - cy) / fy * depth, depth));
  const seg = [];
  for (let i = 0; i < 4; ++i) {
    seg.push(o, corners[i]);
    seg.push(corners[i], corners[(i + 1) % 4]);
  }
  return seg;  // 16 points
}

// The candidates' camera poses (GET /api/plans/P/frusta), needed only by
// the 3D view: fetched the first time it is shown for a plan.
async function loadFrusta() {
  const row = S.planRow;
  if (S.frustaRow === row) return;
  const f = await api(`/api/plans/${row}/frusta`);
  if (row !== S.planRow) throw new Error('another plan was loaded');
  for (const [id, m] of f.rows) {
    const c = S.byId.get(id);
    if (c) c.world_from_camera = m;
  }
  for (const c of S.ranked) c.world_from_camera = S.byId.get(c.id).world_from_camera;
  S.frustaRow = row;
}

async function build3d() {
  const note = $('view3d-note');
  if (!HAS_THREE) {
    note.textContent = '3D view unavailable: three.js is not installed next to the server (npm install).';
    return;
  }
  let THREE, OrbitControls;
  try {
    THREE = await import('three');
    ({ OrbitControls } = await import('three/addons/controls/OrbitControls.js'));
  } catch (e) {
    note.textContent = `3D view unavailable: ${e.message}`;
    return;
  }
  const host = $('view3d');
  if (S.three) {
    S.three.dispose();
    S.three = null;
  }
  let renderer;
  try {
    // No multisampling: without a GPU it multiplies the cost of every frame.
    renderer = new THREE.WebGLRenderer({ antialias: false, preserveDrawingBuffer: true });
  } catch (e) {
    note.textContent = `3D view unavailable (WebGL): ${e.message}`;
    return;
  }
  note.textContent = '';
  const width = host.clientWidth || 600, height = host.clientHeight || 360;  // hidden: resized when shown
  renderer.setSize(width, height);
  renderer.setPixelRatio(Math.min(2, window.devicePixelRatio || 1));
  host.querySelectorAll('canvas').forEach((c) => c.remove());
  host.appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x0b0d10);
  const camera = new THREE.PerspectiveCamera(55, width / height, 0.05, 200);
  camera.up.set(0, 0, 1);  // world z up (REP-103)
  scene.add(new THREE.AmbientLight(0xffffff, 0.6));
  const sun = new THREE.DirectionalLight(0xffffff, 0.9);
  sun.position.set(3, 2, 6);
  scene.add(sun);
  const sc = S.scene;

  // Point cloud.
  {
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.Float32BufferAttribute(sc.cloud.positions, 3));
    g.setAttribute('color', new THREE.Float32BufferAttribute(sc.cloud.colors.map((v) => v / 255), 3));
    scene.add(new THREE.Points(g, new THREE.PointsMaterial({ size: 0.025, vertexColors: true })));
  }
  // Aligned body mesh.
  if (sc.mesh.vertices.length) {
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.Float32BufferAttribute(sc.mesh.vertices, 3));
    g.setIndex(sc.mesh.faces);
    g.computeVertexNormals();
    scene.add(new THREE.Mesh(g, new THREE.MeshLambertMaterial({
      color: 0x5ac8ff, transparent: true, opacity: 0.8, side: THREE.DoubleSide })));
  }
  // Elevation map, one quad per cell with data, coloured by traversability.
  if (sc.elevation) {
    const e = sc.elevation, r = e.resolution / 2;
    const pos = [], col = [];
    const colors = CELL_COLORS.map((c) => new THREE.Color(c));
    for (let iy = 0; iy < e.height; ++iy) for (let ix = 0; ix < e.width; ++ix) {
      const h = e.heights[iy * e.width + ix];
      if (h === null) continue;
      const x = e.origin[0] + ix * e.resolution, y = e.origin[1] + iy * e.resolution, z = h + 0.005;
      const q = [[x - r, y - r], [x + r, y - r], [x + r, y + r], [x - r, y - r], [x + r, y + r], [x - r, y + r]];
      const c = colors[e.state[iy * e.width + ix]];
      for (const [qx, qy] of q) { pos.push(qx, qy, z); col.push(c.r, c.g, c.b); }
    }
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.Float32BufferAttribute(pos, 3));
    g.setAttribute('color', new THREE.Float32BufferAttribute(col, 3));
    scene.add(new THREE.Mesh(g, new THREE.MeshBasicMaterial({
      vertexColors: true, transparent: true, opacity: 0.45, side: THREE.DoubleSide, depthWrite: false })));
  }
  // Robot: a box in the base frame, nose along +x.
  {
    const m = sc.robot.world_from_base;
    const box = new THREE.Mesh(new THREE.BoxGeometry(0.7, 0.3, 0.25),
                               new THREE.MeshLambertMaterial({ color: 0x4aa3ff }));
    const nose = new THREE.Mesh(new THREE.ConeGeometry(0.08, 0.2, 12), new THREE.MeshLambertMaterial({ color: 0xffffff }));
    nose.rotation.z = -Math.PI / 2;
    nose.position.set(0.45, 0, 0);
    const robot = new THREE.Group();
    robot.add(box, nose);
    const M = new THREE.Matrix4().set(...m);
    robot.applyMatrix4(M);
    scene.add(robot);
  }
  // Candidate frusta (colours updated by updateFrusta when the weights move).
  const K = sc.camera.K, w = sc.camera.width, h = sc.camera.height;
  try {
    await loadFrusta();
  } catch (e) {
    renderer.dispose();
    renderer.domElement.remove();
    note.textContent = `3D view unavailable: ${e.message}`;
    return;
  }
  const pos = [];
  for (const c of S.candidates) for (const p of frustumSegments(c, K, w, h, FRUSTUM_DEPTH)) pos.push(...p);
  const fg = new THREE.BufferGeometry();
  fg.setAttribute('position', new THREE.Float32BufferAttribute(pos, 3));
  fg.setAttribute('color', new THREE.Float32BufferAttribute(new Float32Array(pos.length), 3));
  const frusta = new THREE.LineSegments(fg, new THREE.LineBasicMaterial({ vertexColors: true, transparent: true, opacity: 0.55 }));
  scene.add(frusta);
  const highlight = new THREE.Group();
  scene.add(highlight);

  const t = sc.target_centroid_in_world;
  const rb = sc.robot.world_from_base;
  camera.position.set(rb[3] - 2.0, rb[7] - 2.0, t[2] + 3.0);
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.target.set(t[0], t[1], t[2]);
  controls.update();

  // Drawn on demand (an orbit, a new colour, a resize), at most once per
  // animation frame: a laptop without a GPU renders in software, and a
  // frame every 16 ms kept a core busy while nothing moved.
  let frame = 0, frames = 0;
  let disposed = false;
  const draw = () => {
    frame = 0;
    if (disposed) return;
    ++frames;
    renderer.render(scene, camera);
  };
  // An orbit draws in the next frame. A change from elsewhere (new weights,
  // another pick) draws in a task after that frame, so the list and the
  // map repaint first instead of waiting for a software-rendered 3D frame.
  let later = 0;
  const requestDraw = (deferred = false) => {
    if (frame || later) return;
    if (deferred) later = requestAnimationFrame(() => setTimeout(() => { later = 0; draw(); }, 0));
    else frame = requestAnimationFrame(draw);
  };
  controls.addEventListener('change', () => requestDraw());
  const onResize = () => {
    const W = host.clientWidth || width, H = host.clientHeight || height;
    camera.aspect = W / H;
    camera.updateProjectionMatrix();
    renderer.setSize(W, H);
    requestDraw();
  };
  const resizer = new ResizeObserver(onResize);
  resizer.observe(host);
  S.three = {
    THREE, scene, frusta, highlight, K, w, h, requestDraw,
    frames: () => frames,
    dispose() {
      disposed = true;
      if (frame) cancelAnimationFrame(frame);
      if (later) cancelAnimationFrame(later);
      resizer.disconnect();
      controls.dispose();
      renderer.dispose();
      renderer.domElement.remove();
    },
  };
  updateFrusta();
}

function updateFrusta() {
  const T = S.three;
  if (!T) return;
  const { THREE } = T;
  const colors = T.frusta.geometry.getAttribute('color');
  const byId = S.rankIndex || new Map();
  const top = S.ranked.length ? Math.max(1e-9, S.ranked[0].total) : 1;
  S.candidates.forEach((c0, i) => {
    const c = byId.get(c0.id);
    const rgb = c && c.eligible ? scoreRgb(c.total / top) : [0.25, 0.25, 0.25];
    for (let k = 0; k < 16; ++k) colors.setXYZ(i * 16 + k, rgb[0], rgb[1], rgb[2]);
  });
  colors.needsUpdate = true;
  // Readable by default: the top FRUSTA_SHOWN eligible views under the
  // current weights (plus the recommendation and the view to send, drawn
  // below); every candidate when the operator asks for all.
  const shown = new Set();
  if (!S.allFrusta)
    for (const c of S.ranked) {
      if (shown.size >= FRUSTA_SHOWN || !c.eligible) break;
      shown.add(c.id);
    }
  const index = [];
  S.candidates.forEach((c0, i) => {
    if (S.allFrusta || shown.has(c0.id)) for (let k = 0; k < 16; ++k) index.push(i * 16 + k);
  });
  T.frusta.geometry.setIndex(index);
  T.frustaShown = S.allFrusta ? S.candidates.length : shown.size;
  const all = $('all-frusta');
  all.textContent = S.allFrusta ? `Top ${FRUSTA_SHOWN} only` : `All ${S.candidates.length} candidates`;
  all.title = S.allFrusta ? `Draw only the top ${FRUSTA_SHOWN} views` : 'Draw every candidate\'s frustum';
  // Recommendation and the view to send drawn larger, on top.
  for (const child of T.highlight.children) child.geometry.dispose();
  T.highlight.clear();
  const add = (c, color) => {
    if (!c) return;
    const pts = frustumSegments(c, T.K, T.w, T.h, FRUSTUM_DEPTH * 2.2).flat();
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.Float32BufferAttribute(pts, 3));
    T.highlight.add(new THREE.LineSegments(g, new THREE.LineBasicMaterial({ color, depthTest: false })));
  };
  add(byId.get(S.topId), 0xff3df5);
  if (pickedId() !== null && pickedId() !== S.topId) add(byId.get(pickedId()), 0xffffff);
  if (customReady() && S.pick.result.reachable) add(S.pick.result, 0x00e5ff);
  T.requestDraw(true);
}

// --------------------------------------------------------------- review --

async function showView(view) {
  S.view = view;
  $('live').hidden = view !== 'live';
  $('review').hidden = view !== 'review';
  $('tab-live').classList.toggle('active', view === 'live');
  $('tab-review').classList.toggle('active', view === 'review');
  if (view === 'review') await loadReview();
}

async function loadReview() {
  try {
    const m = await api('/api/missions');
    const sel = $('review-session');
    const keep = sel.value;
    sel.textContent = '';
    for (const mission of m.missions) for (const s of mission.sessions) {
      const o = document.createElement('option');
      o.value = s.id;
      o.textContent = `${mission.name} / ${s.name} (${s.plans} plans, ${s.decisions} decisions)`;
      sel.appendChild(o);
    }
    sel.value = keep || String(m.active_session);
    if (!sel.value && sel.options.length) sel.value = sel.options[sel.options.length - 1].value;
    await loadTimeline(sel.value);
  } catch (e) {
    say(`cannot load the review: ${e.message}`, 'error');
  }
}

// Predicted vs actual of one move (GET .../timeline, prediction_check):
// the server compares; the page only shows its numbers.
function predictionCheck(c) {
  const box = document.createElement('div');
  box.className = 'check small';
  box.dataset.held = c.compared ? String(c.held) : 'none';
  const head = document.createElement('div');
  head.textContent = `Predicted vs actual (plan ${c.after_plan}): ${c.summary}`;
  box.appendChild(head);
  const views = [['seen before', c.before], ['predicted', c.predicted], ['seen after', c.observed]];
  const kp = (v) => v && v.keypoints ? `${v.n_keypoints} of 17` : '–';
  const yes = (v) => v && v.face !== null && v.face !== undefined ? (v.face ? 'yes' : 'no') : '–';
  const rows = [
    ['keypoints', kp],
    ['face', yes],
    ['visible share', (v) => v ? fmt(v.visible_share, 2) : '–'],
    ['area A', (v) => v && v.area !== undefined ? `${fmt(100 * v.area, 1)} %` : '–'],
  ];
  const table = document.createElement('table');
  const hr = table.insertRow();
  hr.insertCell().textContent = '';
  for (const [name] of views) {
    const th = document.createElement('th');
    th.textContent = name;
    hr.appendChild(th);
  }
  for (const [name, f] of rows) {
    const r = table.insertRow();
    r.dataset.row = name;
    r.insertCell().textContent = name;
    for (const [, v] of views) r.insertCell().textContent = f(v);
  }
  box.appendChild(table);
  if (c.pose_error) {
    const e = document.createElement('div');
    e.className = 'muted';
    e.textContent = `after capture ${fmt(c.pose_error.position_m, 2)} m, ` +
      `${fmt(c.pose_error.angle_rad, 2)} rad from the goal · ${c.rule}`;
    box.appendChild(e);
  }
  return box;
}

async function loadTimeline(session) {
  const div = $('timeline');
  div.textContent = '';
  $('prediction-totals').textContent = '';
  if (!session) return;
  const t = await api(`/api/sessions/${session}/timeline`);
  if (t.predictions) {
    $('prediction-totals').textContent = `This session: ${t.predictions.session.text} · ` +
      `mission ${t.mission ? t.mission.name : ''}: ${t.predictions.mission.text}`;
  }
  if (!t.entries.length) { div.textContent = 'No plans in this session yet.'; return; }
  for (const e of t.entries) {
    const card = document.createElement('div');
    card.className = 'entry';
    card.dataset.plan = e.plan;
    const left = document.createElement('div');
    const img = document.createElement('img');
    img.alt = `capture of plan ${e.plan}`;
    setImageLazy(img, e.urls.overlay);
    left.appendChild(img);
    const right = document.createElement('div');
    const h = document.createElement('div');
    h.innerHTML = `<b>Plan ${e.plan}</b> · <span class="badge" data-state="${e.state}">${e.state}</span> · ` +
      `${new Date(e.created * 1000).toLocaleString()}`;
    const facts = document.createElement('div');
    facts.className = 'small muted';
    facts.textContent = `capture ${e.capture_hash} · ${e.capture_dir} · ${e.n_candidates} candidates, ` +
      `recommended ${e.recommended_id}` + (e.superseded ? ` · superseded: ${e.superseded_reason}` : '');
    right.append(h, facts);
    for (const d of e.decision_list) {
      const row = document.createElement('div');
      row.className = `dec ${d.action}`;
      row.dataset.action = d.action;
      row.dataset.credential = d.credential || 'unknown';
      const p = document.createElement('div');
      if (d.preview_url) {
        const pi = document.createElement('img');
        pi.alt = `preview of the decision ${d.id}`;
        setImageLazy(pi, d.preview_url + (d.preview_url.includes('?') ? '&' : '?') + 'width=240');
        p.appendChild(pi);
      }
      const txt = document.createElement('div');
      const what = d.candidate_id !== null ? `candidate ${d.candidate_id}`
        : (d.custom ? `custom viewpoint: cell (${d.custom.cell.join(', ')}), pitch ${fmt(d.custom.pitch, 2)} rad` : '');
      txt.textContent = `${new Date(d.time * 1000).toLocaleTimeString()} · ${d.operator} · ${d.action.toUpperCase()}` +
        (what ? ` · ${what}` : '') + (d.reason ? ` · “${d.reason}”` : '') +
        (d.goal && d.goal.score ? ` · S_total ${fmt(d.goal.score.S_total, 4)}` : '') + ` · ${who(d)}`;
      row.append(p, txt);
      right.appendChild(row);
    }
    if (e.after_move) {
      const a = document.createElement('div');
      a.className = 'after small';
      a.append(`After the move: capture of plan ${e.after_move.plan}`);
      const ai = document.createElement('img');
      ai.alt = `after-move capture (plan ${e.after_move.plan})`;
      setImageLazy(ai, e.after_move.overlay);
      a.append(document.createElement('br'), ai);
      right.appendChild(a);
    }
    if (e.prediction_check) right.appendChild(predictionCheck(e.prediction_check));
    card.append(left, right);
    div.appendChild(card);
  }
}

async function loadScene(row) {
  try {
    const scene = await api(`/api/plans/${row}/scene`);
    if (row !== S.planRow) return;
    S.scene = scene;
    S.mapBase = null;
    const pr = scene.robot.pitch_range;
    const pitch = $('custom-pitch');
    pitch.min = pr[0]; pitch.max = pr[1];
    pitch.value = Math.min(pr[1], Math.max(pr[0], 0));
    $('custom-pitch-value').textContent = Number(pitch.value).toFixed(2);
    drawMap();
    if (S.three) { S.three.dispose(); S.three = null; }
    if (S.viz === '3d') await build3d();
  } catch (e) {
    $('view3d-note').textContent = `3D data unavailable: ${e.message}`;
    drawMap();
  }
}

// Map or 3D view in the same place (one screen on a laptop). The 3D view
// is built the first time it is shown for a plan.
async function showViz(which) {
  S.viz = which;
  $('map').hidden = which !== 'map';
  $('view3d').hidden = which !== '3d';
  $('show-map').classList.toggle('active', which === 'map');
  $('show-3d').classList.toggle('active', which === '3d');
  $('viz-help').textContent = which === 'map'
    ? 'click a cell to propose a custom viewpoint (C focuses the map)'
    : 'drag to orbit, wheel to zoom';
  if (which === '3d' && S.scene && !S.three) await build3d();
  else if (which === '3d' && S.three) S.three.requestDraw();
}

// ------------------------------------------------------------- keyboard --

// A control that takes keys itself: shortcuts are off while it has the
// focus (typing "r" in a name is a letter, ↑ on a slider moves the slider).
function takesKeys(el) {
  return !!el && (el.tagName === 'INPUT' || el.tagName === 'TEXTAREA' || el.tagName === 'SELECT' ||
                  el.isContentEditable);
}

const MAP_STEPS = { ArrowUp: [0, 1], ArrowDown: [0, -1], ArrowLeft: [-1, 0], ArrowRight: [1, 0] };

function focusMapCell() {
  $('map').focus();
  if (S.pick.kind !== 'custom' && S.scene && S.scene.elevation) {
    const c = window.oanbv.reachableCellOnMap(0.5);
    if (c) pickCustom(c.cell);
  }
}

const ACTIONS = {
  ArrowDown: () => moveSelection(1), j: () => moveSelection(1),
  ArrowUp: () => moveSelection(-1), k: () => moveSelection(-1),
  Home: () => select(S.topId),
  a: () => decide('approve'), o: () => decide('override'),
  r: () => decide('reject'), p: () => decide('replan'),
  e: () => $('reason').focus(), n: () => $('operator').focus(),
  c: () => { if (S.viz !== 'map') showViz('map'); focusMapCell(); },
  '[': () => nudgePitch(-1), ']': () => nudgePitch(1),
  m: () => showViz(S.viz === 'map' ? '3d' : 'map'),
  h: () => nextHypothesis(),
  b: () => toggleMarking(),
  l: () => { const n = S.ps && S.ps.current_plan; if (n && n !== S.planRow) loadPlan(n); },
  v: () => showView(S.view === 'live' ? 'review' : 'live'),
  '?': () => $('help').showModal(),
};
window.oanbv.shortcuts = Object.keys(ACTIONS);

function onKey(ev) {
  if (ev.ctrlKey || ev.metaKey || ev.altKey) return;
  if ($('help').open) return;  // the dialog has the keys (Esc closes it)
  const el = document.activeElement;
  if (takesKeys(el)) {
    // Enter or Esc leaves the field; every other key is the field's.
    if (ev.key === 'Escape' || ev.key === 'Enter') {
      if (el === $('operator')) saveOperator();
      el.blur();
      ev.preventDefault();
    }
    return;
  }
  const k = ev.key;
  if (el === $('map')) {
    if (MAP_STEPS[k]) {
      const d = MAP_STEPS[k];
      const base = S.pick.kind === 'custom' ? S.pick.cell : (window.oanbv.reachableCellOnMap(0.5) || {}).cell;
      if (base) {
        const g = mapGeometry();
        const cell = [Math.max(0, Math.min(g.e.width - 1, base[0] + d[0])),
                      Math.max(0, Math.min(g.e.height - 1, base[1] + d[1]))];
        pickCustom(cell, CUSTOM_DEBOUNCE_MS);
      }
      ev.preventDefault();
      return;
    }
    if (k === 'Enter') { evaluateCustom(); ev.preventDefault(); return; }
    if (k === 'Escape') { $('map').blur(); ev.preventDefault(); return; }
  }
  if (k === 'Escape' && S.tf.marking) { escapeMarking(); ev.preventDefault(); return; }
  if (k === 'Enter' || k === ' ') return;  // a focused button's own keys
  const fn = ACTIONS[k] || ACTIONS[k.toLowerCase()];
  if (fn) {
    ev.preventDefault();
    fn();
  }
}

function nudgePitch(dir) {
  const p = $('custom-pitch');
  p.value = Number(p.value) + dir * Number(p.step);
  pitchChanged();
}

// The pitch belongs to the custom viewpoint: a change re-picks it.
function pitchChanged() {
  $('custom-pitch-value').textContent = Number($('custom-pitch').value).toFixed(2);
  if (S.pick.kind === 'custom') pickCustom(S.pick.cell, CUSTOM_DEBOUNCE_MS);
}

function saveOperator() {
  localStorage.setItem('oanbv.operator', $('operator').value.trim());
  updateButtons();
}

// ----------------------------------------------------------------- wiring --

function init() {
  $('operator').value = localStorage.getItem('oanbv.operator') || '';
  $('operator').addEventListener('change', saveOperator);
  $('operator').addEventListener('input', updateButtons);
  for (const k of KEYS) $(k).addEventListener('input', () => setWeight(k, Number($(k).value) / 1000));
  $('reset-weights').addEventListener('click', () => {
    if (!S.planWeights) return;
    S.weights = Object.assign({}, S.planWeights);
    showWeights();
    scheduleRanking();
  });
  $('body-filter').addEventListener('change', () => renderRanked());
  $('approve').addEventListener('click', () => decide('approve'));
  $('override').addEventListener('click', () => decide('override'));
  $('override-custom').addEventListener('click', () => { if (S.pick.kind === 'custom') decide('override'); });
  $('reject').addEventListener('click', () => decide('reject'));
  $('replan').addEventListener('click', () => decide('replan'));
  $('resend').addEventListener('click', resend);
  $('map').addEventListener('click', onMapClick);
  $('custom-pitch').addEventListener('input', () => {
    $('custom-pitch-value').textContent = Number($('custom-pitch').value).toFixed(2);
  });
  $('custom-pitch').addEventListener('change', pitchChanged);
  $('show-map').addEventListener('click', () => showViz('map'));
  $('show-3d').addEventListener('click', () => showViz('3d'));
  $('all-frusta').addEventListener('click', () => {
    S.allFrusta = !S.allFrusta;
    updateFrusta();
  });
  $('tab-live').addEventListener('click', () => showView('live'));
  $('tab-review').addEventListener('click', () => showView('review'));
  $('help-button').addEventListener('click', () => $('help').showModal());
  initTemplateFit();
  $('review-session').addEventListener('change', () => loadTimeline($('review-session').value));
  $('review-refresh').addEventListener('click', loadReview);
  document.addEventListener('keydown', onKey);
  showWeights();
  drawMap();
  renderState();
  if (!TOKEN) say(`No token: ${NEEDS_TOKEN} (unless the server runs with --no-token).`, 'error', null);
  S.reconcileDue = !!pendingDecision();  // a decision sent before a reload
  watch();
}

init();
