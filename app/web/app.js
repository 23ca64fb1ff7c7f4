// OA-NBV operator page (docs/OPERATOR.md). Plain ES module, no build step.
// Talks to `oanbv serve` over the JSON API in docs/API.md.

// The server's token (docs/API.md, "Access"): read once from the URL
// `oanbv serve` printed, kept for this tab only (sessionStorage, so a reload
// works) and taken out of the address bar, so it does not stay in the
// history or show on a screen share. Every API request sends it as a header.
const TOKEN = (() => {
  const url = new URL(location.href);
  const given = url.searchParams.get('token');
  if (given !== null) {
    sessionStorage.setItem('oanbv.token', given);
    url.searchParams.delete('token');
    history.replaceState(history.state, '', url.pathname + url.search + url.hash);
  }
  return sessionStorage.getItem('oanbv.token') || '';
})();
const HAS_THREE = document.querySelector('meta[name="oanbv-three"]')?.content === 'true';
const RANKED_SHOWN = 24;      // list rows (previews) shown
const FRUSTUM_DEPTH = 0.35;   // m, drawn frustum length
const POLL_MS = 1500;
const RANK_DEBOUNCE_MS = 60;  // slider moves within this are one ranking request

const $ = (id) => document.getElementById(id);

const S = {
  planRow: null,        // store id of the plan on screen
  plan: null,           // GET /api/plans/:id response
  candidates: [],       // plan_json.candidates
  byId: new Map(),      // candidate id -> plan_json candidate
  weights: null,        // the sliders: the plan's weights (plan_json.options.weights), then the operator's
  planWeights: null,
  ranked: [],           // the server's ranking: candidates in rank order with liveRank, total, eligible
  rankWeights: null,    // the weights S.ranked was ranked with (as the server normalised them)
  rankSeq: 0,           // the last ranking request sent
  rankShown: 0,         // the request whose answer S.ranked is
  rankDue: false,       // a debounced ranking request is waiting to be sent
  topId: null,          // recommendation under S.rankWeights
  selected: null,       // selected candidate id (null = follow the recommendation)
  custom: null,         // POST viewpoint result
  customCell: null,     // [ix, iy]
  scene: null,
  currentRow: null,     // the session's current plan (from /api/state)
  version: -1,
  view: 'live',
  three: null,          // 3D view handles
  lastPick: 'candidate',  // what Override sends: 'candidate' or 'custom'
  reconcileDue: false,  // a decision's answer was not seen: ask the server whether it is stored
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
  const res = await fetch(path, Object.assign({}, options, { headers }));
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

async function setImage(img, path) {
  img.dataset.src = path;
  try {
    const u = await imageUrl(path);
    if (img.dataset.src === path) img.src = u;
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

function say(text, kind = '') {
  const m = $('message');
  m.textContent = text;
  m.className = kind;
  delete m.dataset.decision;
  $('resend').hidden = true;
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
  rankTimer = setTimeout(requestRanking, RANK_DEBOUNCE_MS);
}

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
    S.ranked = r.candidates.map(([id, rank, total], i) =>
      Object.assign({}, S.byId.get(id), { liveRank: rank, total, eligible: i < r.n_eligible }));
    S.rankWeights = r.weights;
    S.topId = r.recommended_id >= 0 ? r.recommended_id : null;
    S.rankShown = seq;
    renderRanked();
    renderSelection();
    updateFrusta();
    drawMap();
  } catch (e) {
    if (seq === S.rankSeq) say(`cannot re-rank the candidates: ${e.message}`, 'error');
  }
}

function selectedId() { return S.selected !== null ? S.selected : S.topId; }
function findRanked(id) { return S.ranked.find((c) => c.id === id); }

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

function renderRanked() {
  const ol = $('ranked');
  ol.textContent = '';
  const rows = S.ranked.slice(0, RANKED_SHOWN);
  const sel = selectedId();
  // Keep the selected candidate visible even when it ranks lower.
  if (sel !== null && !rows.some((c) => c.id === sel)) {
    const c = findRanked(sel);
    if (c) rows.push(c);
  }
  const best = rows.length ? Math.max(1e-9, rows[0].total) : 1;
  for (const c of rows) {
    const li = document.createElement('li');
    li.dataset.id = c.id;
    li.dataset.rank = c.liveRank;
    if (c.id === sel) li.classList.add('selected');
    if (c.id === S.topId) li.classList.add('recommended');
    if (!c.eligible) li.classList.add('ineligible');
    const img = document.createElement('img');
    img.alt = `preview of candidate ${c.id}`;
    setImageLazy(img, `/api/plans/${S.planRow}/previews/${c.id}.png?width=240`);
    const info = document.createElement('div');
    const title = document.createElement('div');
    title.className = 'title';
    title.textContent = `#${c.liveRank}  candidate ${c.id}`;
    if (c.id === S.topId) {
      const tag = document.createElement('span');
      tag.className = 'rec-tag';
      tag.textContent = 'RECOMMENDED';
      title.appendChild(tag);
    }
    const scores = document.createElement('div');
    scores.className = 'scores';
    scores.innerHTML =
      `S<sub>total</sub> <b class="total">${fmt(c.total, 4)}</b> · S<sub>v</sub> ${fmt(c.S_v, 3)} · ` +
      `S<sub>a</sub> ${fmt(c.S_a, 4)} · S<sub>o</sub> ${fmt(c.S_o, 3)}`;
    const pose = document.createElement('div');
    pose.className = 'small muted';
    pose.textContent = `base (${fmt(c.base.x, 2)}, ${fmt(c.base.y, 2)}) m, yaw ${fmt(c.base.yaw, 2)}, ` +
      `pitch ${fmt(c.pitch, 2)} rad · n_in ${c.n_in}, n_occ ${c.n_occ}` +
      (c.reason ? ` · ${c.reason}` : '') + (c.reachable ? '' : ` · unreachable: ${c.reachability_note}`) +
      (typeof c.unmapped_share === 'number' && c.unmapped_share >= 0.25
        ? ` · looks across unmapped ground (${Math.round(100 * c.unmapped_share)} % of the body)` : '');
    const bar = document.createElement('div');
    bar.className = 'bar';
    bar.style.width = `${Math.max(0, Math.min(100, 100 * c.total / best))}%`;
    info.append(title, scores, pose, bar);
    li.append(img, info);
    li.addEventListener('click', () => select(c.id));
    ol.appendChild(li);
  }
  const changed = S.planWeights && S.rankWeights &&
    KEYS.some((k) => Math.abs(S.rankWeights[k] - S.planWeights[k]) > 5e-4);
  $('rank-note').textContent = `${S.candidates.length} candidates` +
    (changed ? ' · re-ranked with your weights' : ' · plan weights');
}

function select(id) {
  S.selected = id;
  S.lastPick = 'candidate';
  renderRanked();
  renderSelection();
  updateFrusta();
  drawMap();
  const li = document.querySelector(`#ranked li[data-id="${id}"]`);
  if (li) li.scrollIntoView({ block: 'nearest' });
}

function moveSelection(step) {
  if (!S.ranked.length) return;
  const cur = selectedId();
  let i = S.ranked.findIndex((c) => c.id === cur);
  i = Math.max(0, Math.min(S.ranked.length - 1, (i < 0 ? 0 : i + step)));
  select(S.ranked[i].id);
}

function renderSelection() {
  const c = findRanked(selectedId());
  $('selection').textContent = c
    ? `Selected: candidate ${c.id} (rank ${c.liveRank}${c.id === S.topId ? ', the recommendation' : ''}), ` +
      `S_total ${fmt(c.total, 4)}`
    : 'No candidate sees the target: override with a custom viewpoint or replan.';
  updateButtons();
}

function planState() { return S.plan ? S.plan.state : 'none'; }
function isCurrent() { return S.plan && S.currentRow === S.planRow && !S.plan.superseded; }

function updateButtons() {
  const have = !!S.plan;
  const current = isCurrent();
  $('approve').disabled = !have || !current || selectedId() === null;
  $('override').disabled = !have || !current || (selectedId() === null && !(S.custom && S.custom.reachable));
  $('override-custom').disabled = !have || !current || !(S.custom && S.custom.reachable);
  $('reject').disabled = !have;
  $('replan').disabled = !have;
}

function renderState() {
  const st = planState();
  const badge = $('state');
  badge.dataset.state = st;
  badge.textContent = S.plan ? st : 'no plan';
  const banner = $('banner');
  banner.className = '';
  if (S.plan && !isCurrent()) {
    banner.hidden = false;
    banner.className = 'superseded';
    const why = S.plan.superseded_reason ? ` (${S.plan.superseded_reason})` : '';
    banner.innerHTML = '';
    banner.append(`SUPERSEDED: plan ${S.planRow} is no longer current${why}; approving it would be refused. `);
    if (S.currentRow) {
      const b = document.createElement('button');
      b.id = 'load-current';
      b.textContent = `Load the current plan ${S.currentRow} (L)`;
      b.addEventListener('click', () => loadPlan(S.currentRow));
      banner.append(b);
    }
  } else if (S.plan && (st === 'rejected' || st === 'replan')) {
    // The latest decision withdrew the goal: the robot has nowhere to go.
    banner.hidden = false;
    const list = S.plan.decision_list || [];
    const d = list[list.length - 1];
    banner.textContent = `${st === 'rejected' ? 'REJECTED' : 'REPLAN'} by ${d ? d.operator : '?'}` +
      (d && d.reason ? `: “${d.reason}”` : '') + '. The robot has no goal for this plan.';
  } else if (S.plan && S.plan.goal) {
    banner.hidden = false;
    banner.className = 'decided';
    const g = S.plan.goal;
    const what = g.custom ? `custom viewpoint at cell (${g.cell.join(', ')})` : `candidate ${g.candidate_id}`;
    banner.textContent = `${st.toUpperCase()}: ${what} by ${g.operator}; the robot's goal is base ` +
      `(${fmt(g.base_pose_in_world.x, 2)}, ${fmt(g.base_pose_in_world.y, 2)}) m, yaw ` +
      `${fmt(g.base_pose_in_world.yaw, 2)}, pitch ${fmt(g.camera_pitch, 2)} rad.`;
  } else if (S.plan) {
    banner.hidden = false;
    banner.textContent = 'PENDING: the robot waits for your decision.';
  } else {
    banner.hidden = true;
  }
  renderDecisions();
  updateButtons();
}

function renderDecisions() {
  const div = $('decisions');
  div.textContent = '';
  const list = (S.plan && S.plan.decision_list) || [];
  for (const d of list) {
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
  setImage($('overlay'), `/api/plans/${S.planRow}/overlay.png`);
  $('plan-facts').textContent = [
    `capture ${p.capture_hash} (${p.capture_dir})`,
    ...(p.providers || []),
    ...(p.notes || []).map((n) => 'note: ' + n),
    p.generator_message,
  ].filter(Boolean).join(' · ');
}

// ------------------------------------------------------------- plan load --

async function loadPlan(row) {
  try {
    const plan = await api(`/api/plans/${row}`);
    const fresh = row !== S.planRow;
    S.plan = plan;
    S.planRow = row;
    S.candidates = plan.plan_json.candidates || [];
    S.byId = new Map(S.candidates.map((c) => [c.id, c]));
    if (fresh) {
      const w = plan.plan_json.options.weights;
      S.planWeights = { w_v: w.w_v, w_a: w.w_a, w_o: w.w_o };
      S.weights = Object.assign({}, S.planWeights);
      S.selected = null;
      S.custom = null;
      S.customCell = null;
      $('custom-info').textContent = 'No custom viewpoint yet.';
      $('custom-preview').hidden = true;
      S.ranked = [];
      S.rankWeights = null;
      S.topId = null;
      showWeights();
      renderPlanFacts();
    }
    renderState();
    await requestRanking();
    if (fresh) loadScene(row);
  } catch (e) {
    say(`cannot load plan ${row}: ${e.message}`, 'error');
  }
}

async function refreshPlan() {
  if (S.planRow === null) return;
  try {
    const plan = await api(`/api/plans/${S.planRow}`);
    S.plan = plan;
    renderState();
  } catch (e) {
    say(`cannot refresh plan: ${e.message}`, 'error');
  }
}

async function poll() {
  try {
    const st = await api('/api/state');
    $('where').textContent = `mission ${st.mission.name} · session ${st.session}`;
    $('busy').textContent = st.jobs.length ? `planning ${st.jobs.length} capture(s)…` : '';
    const changed = st.version !== S.version || st.current_plan !== S.currentRow;
    S.version = st.version;
    S.currentRow = st.current_plan;
    if (S.planRow === null && st.current_plan) await loadPlan(st.current_plan);
    else if (changed) await refreshPlan();
    if (S.reconcileDue) await reconcile();
  } catch (e) {
    $('where').textContent = `server unreachable: ${e.message}`;
    if (pendingDecision()) S.reconcileDue = true;  // ask again once it answers
  }
  setTimeout(poll, POLL_MS);
}

// ------------------------------------------------------------- decisions --

function operatorName() {
  const name = $('operator').value.trim();
  if (!name) {
    say('Type your operator name first (top right).', 'error');
    $('operator').focus();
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
  if (b.custom) return `${b.action} with the custom viewpoint at cell (${b.custom.cell.join(', ')})`;
  if (b.candidate_id !== undefined) return `${b.action} of candidate ${b.candidate_id}`;
  return b.action;
}

function acknowledged(text, id) {
  say(text, 'ok');
  $('message').dataset.decision = id;
}

async function decide(action, extra = {}) {
  if (!S.plan) return;
  const operator = operatorName();
  if (!operator) return;
  const body = Object.assign({ operator, action, weights: S.weights }, extra);
  if (action === 'reject' || action === 'replan') {
    const reason = $('reason').value.trim();
    if (!reason) {
      say(`${action} needs a reason: type it in the reason box, then press ${action === 'reject' ? 'R' : 'P'} again.`, 'error');
      $('reason').focus();
      return;
    }
    body.reason = reason;
  } else if ($('reason').value.trim()) {
    body.reason = $('reason').value.trim();
  }
  body.request_id = newRequestId();
  await sendDecision({ plan: S.planRow, body });
}

async function sendDecision(p) {
  setPendingDecision(p);
  say(`Sending your ${describe(p)}…`);
  let out;
  try {
    out = await api(`/api/plans/${p.plan}/decisions`, { method: 'POST', body: p.body, timeoutMs: DECISION_TIMEOUT_MS });
  } catch (e) {
    if (e.status && e.status < 500) {
      // The server answered and refused it: nothing was stored.
      setPendingDecision(null);
      say(`Your ${describe(p)} was NOT stored: refused (${e.status}): ${e.message}`, 'error');
      if (e.status === 409) await poll_once();
      return;
    }
    // No answer, or a server error: it may or may not be stored.
    say(`No answer to your ${describe(p)} (${e.message}); checking whether it was stored…`, 'error');
    await reconcile();
    return;
  }
  setPendingDecision(null);
  const d = out.decision;
  acknowledged(`${out.already_stored ? 'Already stored' : 'Stored'} as decision ${d.id}: ${describe(p)}` +
               (out.job ? `; replanning (job ${out.job})` : '') + '.', d.id);
  $('reason').value = '';
  if (p.plan === S.planRow) await refreshPlan();
}

// Says whether the decision whose answer was not seen is stored.
async function reconcile() {
  S.reconcileDue = false;
  const p = pendingDecision();
  if (!p) return;
  let plan;
  try {
    plan = await api(`/api/plans/${p.plan}`);
  } catch (e) {
    S.reconcileDue = e.status === undefined || e.status >= 500;
    say(`Not known yet whether your ${describe(p)} was stored (${e.message}); ` +
        'the page asks again when the server answers.', 'error');
    return;
  }
  const d = (plan.decision_list || []).find((x) => x.request_id === p.body.request_id);
  if (d) {
    setPendingDecision(null);
    acknowledged(`Your ${describe(p)} was stored as decision ${d.id}.`, d.id);
    if (p.plan === S.planRow) { S.plan = plan; renderState(); }
    return;
  }
  say(`Your ${describe(p)} was NOT stored — send again (it cannot be stored twice).`, 'error');
  $('resend').hidden = false;
}

function resend() {
  const p = pendingDecision();
  if (p) sendDecision(p);
}

async function poll_once() {
  try {
    const st = await api('/api/state');
    S.currentRow = st.current_plan;
    await refreshPlan();
  } catch (e) { /* the poll loop reports it */ }
}

function approve() {
  const id = selectedId();
  if (id === null) { say('Nothing to approve: no candidate sees the target.', 'error'); return; }
  decide('approve', { candidate_id: id });
}

// Override sends whatever the operator picked last: the custom viewpoint
// (map click) or a listed candidate.
function override() {
  const id = selectedId();
  if (S.custom && S.custom.reachable && S.lastPick === 'custom') {
    decide('override', { custom: { cell: S.customCell, pitch: S.custom.pitch } });
  } else if (id !== null) {
    decide('override', { candidate_id: id });
  }
}

function overrideCustom() {
  if (!(S.custom && S.custom.reachable)) return;
  decide('override', { custom: { cell: S.customCell, pitch: S.custom.pitch } });
}

// ----------------------------------------------------- custom viewpoint --

async function evaluateCustom() {
  if (!S.customCell || !S.plan) return;
  const pitch = Number($('custom-pitch').value);
  try {
    const v = await api(`/api/plans/${S.planRow}/viewpoint`, {
      method: 'POST', body: { cell: S.customCell, pitch, weights: S.weights } });
    S.custom = v;
    const sc = v.score;
    $('custom-info').innerHTML = '';
    $('custom-info').append(
      `Cell (${v.cell.join(', ')}) · ${v.cell_state} · base (${fmt(v.base_pose_in_world.x, 2)}, ` +
      `${fmt(v.base_pose_in_world.y, 2)}) m, yaw ${fmt(v.base_pose_in_world.yaw, 2)}, pitch ${fmt(v.pitch, 2)}. ` +
      `S_total ${fmt(sc.S_total, 4)} · S_v ${fmt(sc.S_v, 3)} · S_a ${fmt(sc.S_a, 4)} · S_o ${fmt(sc.S_o, 3)}. ${v.message}` +
      (typeof v.unmapped_share === 'number' && v.unmapped_share >= 0.25
        ? ` Looks across unmapped ground (${Math.round(100 * v.unmapped_share)} % of the body).` : ''));
    $('custom-info').dataset.reachable = v.reachable;
    const img = $('custom-preview');
    img.hidden = !v.reachable;
    if (v.reachable) setImage(img, v.preview_url);
    if (v.reachable) S.lastPick = 'custom';
    updateFrusta();
    updateButtons();
    drawMap();
  } catch (e) {
    S.custom = null;
    $('custom-info').textContent = `Not a valid viewpoint: ${e.message}`;
    $('custom-info').dataset.reachable = 'false';
    $('custom-preview').hidden = true;
    updateButtons();
    drawMap();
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

function drawMap() {
  const g = mapGeometry();
  const canvas = $('map');
  const ctx = canvas.getContext('2d');
  ctx.fillStyle = '#0b0d10';
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  if (!g) {
    ctx.fillStyle = '#8d98a8';
    ctx.fillText(S.scene ? 'this capture has no elevation map' : 'loading…', 10, 20);
    return;
  }
  const { e, px } = g;
  let lo = Infinity, hi = -Infinity;
  for (const h of e.heights) if (h !== null) { lo = Math.min(lo, h); hi = Math.max(hi, h); }
  for (let iy = 0; iy < e.height; ++iy) {
    for (let ix = 0; ix < e.width; ++ix) {
      const i = iy * e.width + ix;
      const st = e.state[i];
      ctx.fillStyle = CELL_COLORS[st] || '#000';
      ctx.globalAlpha = e.heights[i] === null ? 1 : 0.55 + 0.45 * ((e.heights[i] - lo) / Math.max(1e-6, hi - lo));
      ctx.fillRect(ix * px, g.h - (iy + 1) * px, px, px);
    }
  }
  ctx.globalAlpha = 1;
  // Candidates by base position (the best pitch of each position shown).
  const best = new Map();
  for (const c of S.ranked) if (!best.has(c.position_index)) best.set(c.position_index, c);
  const top = S.ranked.length ? Math.max(1e-9, S.ranked[0].total) : 1;
  for (const c of best.values()) {
    const p = worldToCanvas(c.base.x, c.base.y);
    ctx.fillStyle = c.eligible ? scoreCss(c.total / top) : '#555';
    ctx.fillRect(p.x - 2, p.y - 2, 4, 4);
  }
  const mark = (c, color, r) => {
    if (!c) return;
    const p = worldToCanvas(c.base.x, c.base.y);
    ctx.strokeStyle = color; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.arc(p.x, p.y, r, 0, 2 * Math.PI); ctx.stroke();
    ctx.beginPath(); ctx.moveTo(p.x, p.y);
    ctx.lineTo(p.x + 2 * r * Math.cos(c.base.yaw), p.y - 2 * r * Math.sin(c.base.yaw)); ctx.stroke();
  };
  mark(findRanked(S.topId), '#ff3df5', 6);
  if (selectedId() !== S.topId) mark(findRanked(selectedId()), '#ffffff', 6);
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
  const t = S.scene.target_centroid_in_world;
  const tp = worldToCanvas(t[0], t[1]);
  ctx.strokeStyle = '#ff3df5'; ctx.lineWidth = 2;
  ctx.beginPath(); ctx.moveTo(tp.x - 5, tp.y - 5); ctx.lineTo(tp.x + 5, tp.y + 5);
  ctx.moveTo(tp.x + 5, tp.y - 5); ctx.lineTo(tp.x - 5, tp.y + 5); ctx.stroke();
  if (S.customCell) {
    const p = cellToCanvas(S.customCell[0], S.customCell[1]);
    ctx.strokeStyle = S.custom && S.custom.reachable ? '#00e5ff' : '#ff5555';
    ctx.lineWidth = 2;
    ctx.strokeRect(p.x - Math.max(4, px), p.y - Math.max(4, px), 2 * Math.max(4, px), 2 * Math.max(4, px));
  }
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
  S.customCell = cell;
  evaluateCustom();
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
    const p = cellToCanvas(bestCell[0], bestCell[1]);
    const canvas = $('map');
    const rect = canvas.getBoundingClientRect();
    return { cell: bestCell, x: p.x * rect.width / canvas.width, y: p.y * rect.height / canvas.height };
  },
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

async function loadScene(row) {
  try {
    const scene = await api(`/api/plans/${row}/scene`);
    if (row !== S.planRow) return;
    S.scene = scene;
    const pr = scene.robot.pitch_range;
    const pitch = $('custom-pitch');
    pitch.min = pr[0]; pitch.max = pr[1];
    drawMap();
    await build3d();
  } catch (e) {
    $('view3d-note').textContent = `3D data unavailable: ${e.message}`;
    drawMap();
  }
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
    renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
  } catch (e) {
    note.textContent = `3D view unavailable (WebGL): ${e.message}`;
    return;
  }
  note.textContent = '';
  const width = host.clientWidth || 600, height = host.clientHeight || 360;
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

  let frame = 0;
  const animate = () => {
    frame = requestAnimationFrame(animate);
    controls.update();
    renderer.render(scene, camera);
  };
  animate();
  const onResize = () => {
    const W = host.clientWidth || width, H = host.clientHeight || height;
    camera.aspect = W / H;
    camera.updateProjectionMatrix();
    renderer.setSize(W, H);
  };
  window.addEventListener('resize', onResize);
  S.three = {
    THREE, scene, frusta, highlight, K, w, h,
    dispose() {
      cancelAnimationFrame(frame);
      window.removeEventListener('resize', onResize);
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
  const byId = new Map(S.ranked.map((c) => [c.id, c]));
  const top = S.ranked.length ? Math.max(1e-9, S.ranked[0].total) : 1;
  S.candidates.forEach((c0, i) => {
    const c = byId.get(c0.id);
    const rgb = c && c.eligible ? scoreRgb(c.total / top) : [0.25, 0.25, 0.25];
    for (let k = 0; k < 16; ++k) colors.setXYZ(i * 16 + k, rgb[0], rgb[1], rgb[2]);
  });
  colors.needsUpdate = true;
  // Recommendation and selection drawn larger, on top.
  T.highlight.clear();
  const add = (id, color, depth) => {
    const c = byId.get(id);
    if (!c) return;
    const pts = frustumSegments(c, T.K, T.w, T.h, depth).flat();
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.Float32BufferAttribute(pts, 3));
    T.highlight.add(new THREE.LineSegments(g, new THREE.LineBasicMaterial({ color, depthTest: false })));
  };
  add(S.topId, 0xff3df5, FRUSTUM_DEPTH * 2.2);
  if (selectedId() !== S.topId) add(selectedId(), 0xffffff, FRUSTUM_DEPTH * 2.2);
  if (S.custom && S.custom.reachable) {
    const pts = frustumSegments(S.custom, T.K, T.w, T.h, FRUSTUM_DEPTH * 2.2).flat();
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.Float32BufferAttribute(pts, 3));
    T.highlight.add(new THREE.LineSegments(g, new THREE.LineBasicMaterial({ color: 0x00e5ff, depthTest: false })));
  }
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

async function loadTimeline(session) {
  const div = $('timeline');
  div.textContent = '';
  if (!session) return;
  const t = await api(`/api/sessions/${session}/timeline`);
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
    card.append(left, right);
    div.appendChild(card);
  }
}

// ------------------------------------------------------------- keyboard --

function typing(el) {
  return el && (el.tagName === 'INPUT' && el.type !== 'range' || el.tagName === 'TEXTAREA' || el.tagName === 'SELECT');
}

function onKey(ev) {
  if (ev.ctrlKey || ev.metaKey || ev.altKey) return;
  if (typing(document.activeElement)) {
    if (ev.key === 'Escape') document.activeElement.blur();
    if (ev.key === 'Enter' && document.activeElement === $('reason')) document.activeElement.blur();
    return;
  }
  const k = ev.key;
  if (document.activeElement === $('map') && S.customCell &&
      ['ArrowUp', 'ArrowDown', 'ArrowLeft', 'ArrowRight', 'Enter'].includes(k)) {
    const [ix, iy] = S.customCell;
    const d = { ArrowUp: [0, 1], ArrowDown: [0, -1], ArrowLeft: [-1, 0], ArrowRight: [1, 0], Enter: [0, 0] }[k];
    S.customCell = [ix + d[0], iy + d[1]];
    drawMap();
    if (k === 'Enter') evaluateCustom();
    ev.preventDefault();
    return;
  }
  const actions = {
    'ArrowDown': () => moveSelection(1), 'j': () => moveSelection(1),
    'ArrowUp': () => moveSelection(-1), 'k': () => moveSelection(-1),
    'Home': () => select(S.topId),
    'a': approve, 'o': override,
    'r': () => decide('reject'), 'p': () => decide('replan'),
    'c': () => {
      $('map').focus();
      if (!S.customCell && S.scene && S.scene.elevation) {
        const c = window.oanbv.reachableCellOnMap(0.5);
        if (c) S.customCell = c.cell;
        drawMap();
      }
    },
    '[': () => nudgePitch(-1), ']': () => nudgePitch(1),
    'l': () => { if (S.currentRow) loadPlan(S.currentRow); },
    'v': () => showView(S.view === 'live' ? 'review' : 'live'),
    '?': () => $('help').showModal(),
  };
  const fn = actions[k] || actions[k.toLowerCase()];
  if (fn) {
    ev.preventDefault();
    fn();
  }
}

function nudgePitch(dir) {
  const p = $('custom-pitch');
  p.value = Number(p.value) + dir * Number(p.step);
  $('custom-pitch-value').textContent = Number(p.value).toFixed(2);
  if (S.customCell) evaluateCustom();
}

// ----------------------------------------------------------------- wiring --

function init() {
  $('operator').value = localStorage.getItem('oanbv.operator') || '';
  $('operator').addEventListener('change', () => localStorage.setItem('oanbv.operator', $('operator').value.trim()));
  for (const k of KEYS) $(k).addEventListener('input', () => setWeight(k, Number($(k).value) / 1000));
  $('reset-weights').addEventListener('click', () => {
    if (!S.planWeights) return;
    S.weights = Object.assign({}, S.planWeights);
    showWeights();
    scheduleRanking();
  });
  $('approve').addEventListener('click', approve);
  $('override').addEventListener('click', override);
  $('override-custom').addEventListener('click', overrideCustom);
  $('reject').addEventListener('click', () => decide('reject'));
  $('replan').addEventListener('click', () => decide('replan'));
  $('resend').addEventListener('click', resend);
  $('map').addEventListener('click', onMapClick);
  $('custom-pitch').addEventListener('input', () => {
    $('custom-pitch-value').textContent = Number($('custom-pitch').value).toFixed(2);
  });
  $('custom-pitch').addEventListener('change', () => { if (S.customCell) evaluateCustom(); });
  $('tab-live').addEventListener('click', () => showView('live'));
  $('tab-review').addEventListener('click', () => showView('review'));
  $('help-button').addEventListener('click', () => $('help').showModal());
  $('review-session').addEventListener('change', () => loadTimeline($('review-session').value));
  $('review-refresh').addEventListener('click', loadReview);
  document.addEventListener('keydown', onKey);
  showWeights();
  drawMap();
  updateButtons();
  if (!TOKEN) say(`No token: ${NEEDS_TOKEN} (unless the server runs with --no-token).`, 'error');
  S.reconcileDue = !!pendingDecision();  // a decision sent before a reload
  poll();
}

init();
