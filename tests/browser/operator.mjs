// The operator page of issue #24, in Chromium against a real `oanbv serve`:
// the page sends exactly the view it shows (and the server refuses one it
// did not show), banner / badge / buttons never contradict each other,
// shortcuts never swallow typing (nor typing shortcuts), the page is fast
// on a laptop without a GPU (numbers written to OUT/benchmarks.json and
// asserted), and it fits one screen at 1920×1080 and 1366×768. Every
// operator action is followed by a look at what the server stored.
// Run through e2e.mjs (`--only operator` runs this suite alone).
import fs from 'node:fs';
import path from 'node:path';
import { check, fail, launch, log, makeCapture, newPage, openPage, root, settle, startServer, step, text,
         waitFor } from './harness.mjs';

// The targets (docs/BENCHMARKS.md, "Operator page").
const TARGET = { listMs: 500, sliderMs: 100, decisionMs: 300, idleCpu: 0.05 };

export async function runOperatorSuite(chromium, out) {
  fs.rmSync(out, { recursive: true, force: true });
  const work = path.join(out, 'work');
  fs.mkdirSync(work, { recursive: true });
  step('operator: capture and server');
  const srv = await startServer(work, out);
  const browser = await launch(chromium);
  const bench = { machine: machine() };
  try {
    const capture = path.join(srv.captures, 'capture_0');
    makeCapture(capture, work);
    let n = 0;
    // A new plan: the same scene again, which supersedes the previous plan.
    const newPlan = async () => {
      const dir = path.join(srv.captures, `capture_${++n}`);
      fs.cpSync(capture, dir, { recursive: true });
      return srv.submit(dir);
    };
    const ctx = { srv, browser, out, newPlan, bench };
    await keyboardNeverSurprises(ctx);
    await overrideSendsTheViewShown(ctx);
    await rerankingNeverHidesTheSelection(ctx);
    await statesCannotContradict(ctx);
    await smallerDefects(ctx);
    await keyboardOnlyFlow(ctx);
    await oneScreen(ctx);
    await fastWithoutAGpu(ctx);
  } finally {
    fs.writeFileSync(path.join(out, 'benchmarks.json'), JSON.stringify(bench, null, 2));
    log(`benchmarks: ${JSON.stringify(bench)}`);
    await browser.close().catch(() => {});
    await srv.stop();
  }
}

function machine() {
  const cpus = fs.readFileSync('/proc/cpuinfo', 'utf8').match(/model name\s*:\s*(.*)/);
  const load = fs.readFileSync('/proc/loadavg', 'utf8').split(' ').slice(0, 3).join(' ');
  return { cpu: cpus ? cpus[1] : 'unknown', cores: (fs.readFileSync('/proc/cpuinfo', 'utf8').match(/^processor/mg) || []).length,
           loadavg_at_start: load };
}

// ------------------------------------------------------------ helpers --

// A page on the session's newest plan, settled (ranking shown, map drawn).
// Loads the session's newest plan in the page (L), waits until it is shown.
async function loadNewest(page, row) {
  await page.waitForFunction((r) => document.getElementById('load-current')?.dataset.plan === String(r), row,
                             { timeout: 15000 });
  await page.keyboard.press('l');
  await page.waitForFunction((r) => window.oanbv.state.planRow === r && window.oanbv.state.scene !== null, row,
                             { timeout: 15000 });
}

const decisionsOf = async (ctx, row) => (await ctx.srv.api(`/api/plans/${row}`)).decision_list;
const pick = (page) => page.evaluate(() => JSON.parse(JSON.stringify(window.oanbv.state.pick)));

// Waits until the page's custom pick at `cell` has its evaluation.
async function customEvaluated(page, cell) {
  await page.waitForFunction((c) => {
    const p = window.oanbv.state.pick;
    return p.kind === 'custom' && p.cell[0] === c[0] && p.cell[1] === c[1] && p.result &&
      p.result.cell[0] === c[0] && p.result.cell[1] === c[1] && Math.abs(p.result.pitch - p.pitch) < 1e-9;
  }, cell, { timeout: 15000 });
}

// A reachable cell whose left neighbour (ix - 1) has no terrain data or is
// not reachable, the cell the operator stepped onto.
async function edgeCell(page) {
  return page.evaluate(() => {
    const e = window.oanbv.state.scene.elevation;
    const r = window.oanbv.state.scene.robot.world_from_base;
    let best = null, bestD = Infinity;
    for (let iy = 0; iy < e.height; ++iy) for (let ix = 1; ix < e.width; ++ix) {
      if (e.state[iy * e.width + ix] !== 4 || e.state[iy * e.width + ix - 1] === 4) continue;
      const d = (e.origin[0] + ix * e.resolution - r[3]) ** 2 + (e.origin[1] + iy * e.resolution - r[7]) ** 2;
      if (d < bestD) { bestD = d; best = [ix, iy]; }
    }
    return best && window.oanbv.cellOnScreen(best);
  });
}

async function clickCell(page, at) {
  const box = await page.locator('#map').boundingBox();
  await page.mouse.click(box.x + at.x, box.y + at.y);
}

function noErrors(p) {
  const real = p.errors.filter((e) => !/favicon/.test(e));
  check(real.length === 0, `page errors: ${real.join(' | ')}`);
}

// ------------------------------------------------------------- the tests --

// "Typing swallows shortcuts and shortcuts swallow typing."
async function keyboardNeverSurprises(ctx) {
  step('keyboard: A with no operator name');
  const row = await ctx.newPlan();
  const p = await openPage(ctx, { width: 1920, height: 1080 }, '');
  const { page } = p;
  check(await page.isDisabled('#approve'), 'Approve is enabled without an operator name');
  check(/operator name/.test(await text(page, '#why')), `no reason shown: ${await text(page, '#why')}`);
  await page.keyboard.press('a');
  await page.keyboard.press('a');
  check(await page.inputValue('#operator') === '', `the operator name became "${await page.inputValue('#operator')}"`);
  check(await page.evaluate(() => document.activeElement.id !== 'operator'), 'A moved the focus into the name box');
  check((await decisionsOf(ctx, row)).length === 0, 'an approval was stored without an operator name');

  step('keyboard: Enter leaves the name box');
  await page.keyboard.press('n');  // N focuses the name box; the key itself is not typed
  check(await page.evaluate(() => document.activeElement.id === 'operator'), 'N did not focus the name box');
  await page.keyboard.type('tester');
  await page.keyboard.press('Enter');
  check(await page.evaluate(() => document.activeElement.id !== 'operator'), 'Enter did not leave the name box');
  await page.keyboard.press('r');  // reject needs a reason: nothing stored, but R is a shortcut, not a letter
  check(await page.inputValue('#operator') === 'tester', `the name is "${await page.inputValue('#operator')}"`);
  check(/needs a reason/.test(await text(page, '#message')), `R did not ask for a reason: ${await text(page, '#message')}`);
  check((await decisionsOf(ctx, row)).length === 0, 'a reject without reason was stored');

  step('keyboard: arrows on a focused slider move the slider, not the selection');
  const before = await pick(page);
  await page.focus('#w_v');
  const v0 = Number(await page.inputValue('#w_v'));
  await page.keyboard.press('ArrowDown');
  await page.keyboard.press('ArrowDown');
  check(Number(await page.inputValue('#w_v')) < v0, 'ArrowDown did not move the focused slider');
  const after = await pick(page);
  check(after.kind === 'candidate' && (after.follow || after.id === before.id),
        `the arrow keys on a slider changed the selection: ${JSON.stringify(before)} -> ${JSON.stringify(after)}`);
  await page.keyboard.press('Escape');
  check(await page.evaluate(() => document.activeElement.id !== 'w_v'), 'Esc did not leave the slider');

  step('keyboard: Esc leaves the reason box; typed letters stay letters');
  await page.keyboard.press('e');
  check(await page.evaluate(() => document.activeElement.id === 'reason'), 'E did not focus the reason box');
  await page.keyboard.type('a person? ok');
  check(await page.inputValue('#reason') === 'a person? ok', `the reason is "${await page.inputValue('#reason')}"`);
  check(!(await page.evaluate(() => document.getElementById('help').open)), '? in the reason box opened the help');
  await page.keyboard.press('Escape');
  check(await page.evaluate(() => document.activeElement.id !== 'reason'), 'Esc did not leave the reason box');
  check((await decisionsOf(ctx, row)).length === 0, 'typing a reason stored a decision');

  step('keyboard: every shortcut is listed in ? and in docs/OPERATOR.md');
  await page.keyboard.press('?');
  check(await page.evaluate(() => document.getElementById('help').open), '? did not open the help');
  const listed = await page.$$eval('#help-keys tr', (trs) => trs.flatMap((tr) => tr.dataset.keys.split(' ')));
  const bound = await page.evaluate(() => window.oanbv.shortcuts);
  for (const k of bound) check(listed.includes(k), `shortcut ${k} is not in the help`);
  for (const k of listed) check(bound.includes(k), `the help lists ${k}, which does nothing`);
  await page.keyboard.press('Escape');
  check(!(await page.evaluate(() => document.getElementById('help').open)), 'Esc did not close the help');
  const doc = fs.readFileSync(path.join(root, 'docs/OPERATOR.md'), 'utf8');
  const table = doc.slice(doc.indexOf('## Keyboard shortcuts'));
  const label = { ArrowDown: '↓', ArrowUp: '↑', Home: 'Home', '?': '?', '[': '[', ']': ']' };
  for (const k of bound) {
    const l = label[k] || k.toUpperCase();
    check(table.includes(`| ${l}`) || table.includes(` ${l} `) || table.includes(`${l} /`) || table.includes(`/ ${l}`),
          `docs/OPERATOR.md does not list the shortcut ${l}`);
  }
  noErrors(p);
  await p.context.close();
}

// "Override sent the wrong view."
async function overrideSendsTheViewShown(ctx) {
  step('override: a custom cell moved onto no data cannot be sent');
  const row = await ctx.newPlan();
  const p = await openPage(ctx);
  const { page } = p;
  const edge = await edgeCell(page);
  check(edge, 'no reachable cell next to an unreachable one');
  const [ex, ey] = edge.cell;
  await clickCell(page, edge);
  await customEvaluated(page, [ex, ey]);
  check((await pick(page)).result.reachable, `cell ${edge.cell} is not reachable`);
  check(/Override with cell \(\d+, \d+\), pitch 0\.00/.test(await text(page, '#override')),
        `Override does not name the cell: ${await text(page, '#override')}`);
  check(await page.getAttribute('#pick', 'data-kind') === 'custom', 'the custom view is not the one shown');
  await page.keyboard.press('c');  // the map has the focus; the pick stays this cell
  check(await page.evaluate(() => document.activeElement.id === 'map'), 'C did not focus the map');
  await page.keyboard.press('ArrowLeft');
  await customEvaluated(page, [ex - 1, ey]);
  const info = await text(page, '#custom-info');
  check(await page.getAttribute('#custom-info', 'data-reachable') === 'false', `cell ${ex - 1} reads reachable: ${info}`);
  check(!/S_total/.test(info), `an unreachable cell shows an S_total: ${info}`);
  check(await page.isDisabled('#override'), 'Override is enabled on an unreachable cell');
  check(await page.isDisabled('#approve'), 'Approve is enabled while a custom view is picked');
  check((await text(page, '#override')).includes(`cell (${ex - 1}, ${ey})`), `Override names ${await text(page, '#override')}`);
  check(/not a valid goal/.test(await text(page, '#why')), `no reason why: ${await text(page, '#why')}`);
  await page.keyboard.press('o');
  await page.keyboard.press('a');
  await page.waitForTimeout(300);
  check((await decisionsOf(ctx, row)).length === 0,
        `O / A stored ${JSON.stringify(await decisionsOf(ctx, row))} while an unreachable cell was shown`);

  step('override: back on the reachable cell, O sends exactly it, with what was shown');
  const posted = [];
  page.on('request', (r) => { if (r.method() === 'POST' && r.url().endsWith('/decisions')) posted.push(r.postDataJSON()); });
  await page.keyboard.press('ArrowRight');
  await customEvaluated(page, [ex, ey]);
  await page.keyboard.press(']');  // pitch up one step: re-evaluated, re-named
  const pitch = Number(await page.inputValue('#custom-pitch'));
  check(Math.abs(pitch - 0.05) < 1e-9, `] set the pitch to ${pitch}`);
  await customEvaluated(page, [ex, ey]);
  check((await text(page, '#override')).startsWith(`Override with cell (${ex}, ${ey}), pitch 0.05`),
        `Override names ${await text(page, '#override')}`);
  await page.waitForFunction(() => {
    const img = document.getElementById('pick-preview');
    return img.src.startsWith('blob:') && /viewpoint\.png\?ix=/.test(img.dataset.src || '');
  }, null, { timeout: 15000 }).catch(() => fail('no preview of the custom view'));
  await page.keyboard.press('o');
  await page.waitForFunction(() => /^Stored as decision/.test(document.getElementById('message').textContent), null,
                             { timeout: 15000 });
  const list = await decisionsOf(ctx, row);
  check(list.length === 1 && list[0].action === 'override' && list[0].candidate_id === null &&
        list[0].custom.cell[0] === ex && list[0].custom.cell[1] === ey && Math.abs(list[0].custom.pitch - 0.05) < 1e-9,
        `stored ${JSON.stringify(list)}, not the custom cell (${ex}, ${ey}) pitch 0.05`);
  check(posted.length === 1 && posted[0].shown && posted[0].shown.custom &&
        posted[0].shown.custom.cell.join() === `${ex},${ey}` && posted[0].shown.plan === row,
        `the page did not send what it showed: ${JSON.stringify(posted)}`);

  step('override: the server refuses a view the page did not show');
  const r = await fetch(`${ctx.srv.base}/api/plans/${row}/decisions`, {
    method: 'POST', headers: { 'Content-Type': 'application/json', ...ctx.srv.auth },
    body: JSON.stringify({ operator: 'op', action: 'override', candidate_id: await page.evaluate(() => window.oanbv.state.topId),
                           shown: { plan: row, custom: { cell: [ex, ey], pitch: 0.05 } } }) });
  check(r.status === 409, `a request unlike its "shown" was answered ${r.status}`);
  check((await decisionsOf(ctx, row)).length === 1, 'the refused request was stored');
  noErrors(p);
  await p.context.close();
}

// "Approve would send a candidate the operator is not looking at."
async function rerankingNeverHidesTheSelection(ctx) {
  step('re-rank: Home, then w_v = 0.6: the selection follows the new #1 and says so');
  const row = await ctx.newPlan();
  const p = await openPage(ctx);
  const { page } = p;
  const settled = () => page.waitForFunction(() => {
    const st = window.oanbv.state;
    return !st.rankDue && st.rankShown === st.rankSeq;
  }, null, { timeout: 15000 });
  // How clear the choice is, in words, as the server computed it for the
  // plan's weights (the compact plan's ranking) and for the operator's.
  const shownChoice = () => page.evaluate(() => {
    const el = document.getElementById('choice');
    return { hidden: el.hidden, text: el.textContent, tossUp: el.dataset.tossUp };
  });
  const serverChoice = async (w) => (await ctx.srv.api(`/api/plans/${row}/ranking?` +
    `w_v=${w.w_v}&w_a=${w.w_a}&w_o=${w.w_o}`)).stability;
  const planW = await page.evaluate(() => window.oanbv.state.planWeights);
  let st = await serverChoice(planW), shown = await shownChoice();
  check(!shown.hidden && shown.text === st.summary && shown.tossUp === String(st.toss_up),
        `the page says ${JSON.stringify(shown)}, the server ${JSON.stringify(st)}`);
  check(/^(Toss-up|Clear choice): /.test(shown.text), `not a verdict: ${shown.text}`);
  log(`choice: ${shown.text}`);
  // Near-duplicates are marked: a row at the base position of a row above it.
  const dup = await page.evaluate(() => {
    const seen = new Map();
    for (const li of document.querySelectorAll('#ranked li')) {
      const c = window.oanbv.state.byId.get(Number(li.dataset.id));
      const first = seen.get(c.position_index);
      if (first !== undefined && !li.classList.contains('same-base')) return `candidate ${c.id} is not marked`;
      if (first === undefined && li.classList.contains('same-base')) return `candidate ${c.id} is marked alone`;
      if (first === undefined) seen.set(c.position_index, c.id);
    }
    return '';
  });
  check(dup === '', dup);
  // The walk to the view to send: its length in the list, its path on the map.
  const topNow = await page.evaluate(() => window.oanbv.state.topId);
  const walkM = await page.evaluate((id) => window.oanbv.state.byId.get(id).walk_m, topNow);
  check(typeof walkM === 'number' && walkM > 0, `candidate ${topNow} has no walk: ${walkM}`);
  const rowText = await text(page, `#ranked li[data-id="${topNow}"] .pose`);
  check(rowText.includes(`walk ${walkM.toFixed(1)} m`), `the list row says "${rowText}", not walk ${walkM.toFixed(1)} m`);
  await page.waitForFunction((id) => document.getElementById('map').dataset.walk === String(id), topNow,
                             { timeout: 15000 }).catch(() => fail(`the map does not draw the walk to ${topNow}`));

  // What each view would show of the body: the row's words are the plan's
  // prediction, and the filter keeps exactly the views that pass it.
  step('body parts: the row says what the plan predicts; the face filter keeps the views with the face');
  const detail = await ctx.srv.api(`/api/plans/${row}/candidates/${topNow}`);
  check(detail.body && Array.isArray(detail.body.keypoints), `candidate ${topNow} has no body prediction: ${JSON.stringify(detail.body)}`);
  const bodyText = await text(page, `#ranked li[data-id="${topNow}"] .body-words`);
  const expectWords = `${detail.body.face ? 'face' : 'no face'} · ${detail.body.keypoints.length}/17 keypoints`;
  check(bodyText.startsWith(expectWords), `the row says "${bodyText}", the plan "${expectWords}"`);
  log(`recommended view would show: ${bodyText}`);
  await page.selectOption('#body-filter', 'face');
  const filtered = await page.evaluate(() => {
    const st = window.oanbv.state;
    const shown = [...document.querySelectorAll('#ranked li')].filter((li) => !li.classList.contains('selected'));
    return { bad: shown.filter((li) => li.dataset.face !== 'true').map((li) => li.dataset.id),
             n: shown.length, note: document.getElementById('body-filter-note').textContent,
             withFace: st.ranked.filter((c) => c.face === true).length, total: st.ranked.length };
  });
  check(filtered.withFace > 0 && filtered.n > 0, `no view shows the face: ${JSON.stringify(filtered)}`);
  check(filtered.bad.length === 0, `the face filter lists views without the face: ${filtered.bad.join(', ')}`);
  check(filtered.note.startsWith(`${filtered.withFace} of ${filtered.total} views`),
        `the filter says "${filtered.note}", the plan has ${filtered.withFace} of ${filtered.total} with the face`);
  log(`face filter: ${filtered.note}`);
  await page.selectOption('#body-filter', '');

  // First weights where the recommendation changes (the w_v = 0.6, else another).
  await page.keyboard.press('Home');
  const top0 = await page.evaluate(() => window.oanbv.state.topId);
  let top1 = top0;
  for (const [k, v] of [['w_v', '600'], ['w_a', '1000'], ['w_v', '1000'], ['w_o', '1000']]) {
    await page.fill(`#${k}`, v);
    await settled();
    top1 = await page.evaluate(() => window.oanbv.state.topId);
    if (top1 !== top0) break;
  }
  check(top1 !== top0, 'no weights changed the recommendation');
  st = await serverChoice(await page.evaluate(() => window.oanbv.state.rankWeights));
  shown = await shownChoice();
  check(shown.text === st.summary && st.recommended_id === top1,
        `after re-ranking the page says "${shown.text}", the server "${st.summary}"`);
  await page.keyboard.press('Escape');
  const sel = await pick(page);
  check(sel.kind === 'candidate' && sel.id === top1, `the selection is ${JSON.stringify(sel)}, the new #1 ${top1}`);
  check((await text(page, '#approve')).startsWith(`Approve ${top1}`), `Approve names ${await text(page, '#approve')}`);
  check(/follows the new recommendation/.test(await text(page, '#message')), `not said: ${await text(page, '#message')}`);

  step('re-rank: a candidate picked by hand stays picked, visible and named');
  for (let i = 0; i < 3; ++i) await page.keyboard.press('ArrowDown');
  const chosen = (await pick(page)).id;
  check(chosen !== top1, 'ArrowDown did not move the selection');
  await page.fill('#w_o', '1000');
  await settled();
  await page.keyboard.press('Escape');
  check((await pick(page)).id === chosen, 're-ranking changed a candidate picked by hand');
  check((await text(page, '#approve')).startsWith(`Approve ${chosen}`), `Approve names ${await text(page, '#approve')}`);
  const visible = await page.evaluate((id) => {
    const li = document.querySelector(`#ranked li[data-id="${id}"]`);
    if (!li || !li.classList.contains('selected')) return false;
    const l = li.getBoundingClientRect(), o = document.getElementById('ranked').getBoundingClientRect();
    return l.top >= o.top - 1 && l.top < o.bottom && l.bottom <= window.innerHeight;
  }, chosen);
  check(visible, `candidate ${chosen} is not visible in the list after re-ranking`);
  check(await page.getAttribute('#pick', 'data-id') === String(chosen), 'the preview shows another candidate');
  await page.keyboard.press('a');
  await page.waitForFunction(() => /^Stored as decision/.test(document.getElementById('message').textContent), null,
                             { timeout: 15000 });
  const list = await decisionsOf(ctx, row);
  check(list.length === 1 && list[0].action === 'approve' && list[0].candidate_id === chosen,
        `stored ${JSON.stringify(list.map((d) => [d.action, d.candidate_id]))}, not approve ${chosen}`);
  noErrors(p);
  await p.context.close();
}

// "The superseded banner named the wrong plan"; the badge said APPROVED under it.
async function statesCannotContradict(ctx) {
  step('state: approved, then superseded: badge, banner and buttons agree');
  const row = await ctx.newPlan();
  const p = await openPage(ctx);
  const { page } = p;
  await page.keyboard.press('a');
  await page.waitForFunction(() => document.getElementById('state').dataset.state === 'approved', null, { timeout: 15000 });
  check((await decisionsOf(ctx, row)).length === 1, 'the approval was not stored');
  const newer = await ctx.newPlan();
  await page.waitForSelector('#banner.superseded', { timeout: 15000 });
  const agree = async (want) => {
    const badge = await page.getAttribute('#state', 'data-state');
    check(badge === 'superseded', `the badge says ${badge} under a SUPERSEDED banner`);
    check(await page.isDisabled('#approve') && await page.isDisabled('#override'), 'Approve / Override enabled on a superseded plan');
    const load = await text(page, '#load-current');
    check(load === `Load the current plan ${want} (L)`, `the banner says "${load}", the newest plan is ${want}`);
    const st = await ctx.srv.api('/api/state');
    check(st.current_plan === want, `the server's current plan is ${st.current_plan}`);
  };
  await agree(newer);
  const newest = await ctx.newPlan();
  await page.waitForFunction((r) => document.getElementById('load-current')?.dataset.plan === String(r), newest,
                             { timeout: 15000 }).catch(() => fail('the banner does not name the newest plan'));
  await agree(newest);
  check(/Stored as decision/.test(await text(page, '#message')), 'the message of this plan vanished while it is shown');

  step('state: L loads the newest plan; the old plan\'s messages go with it');
  await loadNewest(page, newest);
  await settle(page);
  check(!(await page.isVisible('#banner.superseded')), 'the newest plan shows a SUPERSEDED banner');
  check(await page.getAttribute('#state', 'data-state') === 'pending', 'the newest plan is not pending');
  check(!(await page.isVisible('#load-current')), 'a "Load the current plan" button on the current plan');
  check(!/Stored as decision/.test(await text(page, '#message')), `an old plan's message stays: ${await text(page, '#message')}`);
  noErrors(p);
  await p.context.close();
}

// Pitch per plan, person off the map.
async function smallerDefects(ctx) {
  step('smaller: the custom pitch starts at 0 on every plan');
  await ctx.newPlan();
  const p = await openPage(ctx);
  const { page } = p;
  await page.keyboard.press(']');
  await page.keyboard.press(']');
  check(Math.abs(Number(await page.inputValue('#custom-pitch')) - 0.1) < 1e-9, '] did not raise the pitch');
  const next = await ctx.newPlan();
  await loadNewest(page, next);
  check(Number(await page.inputValue('#custom-pitch')) === 0, `the pitch kept ${await page.inputValue('#custom-pitch')} across plans`);
  check(await text(page, '#custom-pitch-value') === '0.00', 'the pitch label kept the old value');

  step('smaller: a person off the map gets a marker at the edge');
  check(await page.getAttribute('#map', 'data-person') === 'on-map', 'the person of the simulated scene is off its map');
  // The same capture with its map moved 40 m away: the person is off it.
  const dir = path.join(ctx.srv.captures, 'capture_offmap');
  fs.cpSync(path.join(ctx.srv.captures, 'capture_0'), dir, { recursive: true });
  const manifest = JSON.parse(fs.readFileSync(path.join(dir, 'capture.json'), 'utf8'));
  const ef = path.join(dir, manifest.files.elevation);
  const elev = JSON.parse(fs.readFileSync(ef, 'utf8'));
  elev.origin = [elev.origin[0] + 40, elev.origin[1]];
  fs.writeFileSync(ef, JSON.stringify(elev));
  const off = await ctx.srv.submit(dir);
  await loadNewest(page, off);
  check(await page.getAttribute('#map', 'data-person') === 'off-map', 'the page thinks the person is on the map');
  // The arrow is drawn in magenta at the map's edge.
  const magenta = await page.evaluate(() => {
    const c = document.getElementById('map'), g = c.getContext('2d');
    const d = g.getImageData(0, 0, c.width, c.height).data;
    let n = 0;
    for (let y = 0; y < c.height; ++y) for (let x = 0; x < c.width; ++x) {
      if (x > 24 && y > 24 && x < c.width - 24 && y < c.height - 24) continue;  // the edge band only
      const i = 4 * (y * c.width + x);
      if (d[i] > 230 && d[i + 1] < 90 && d[i + 2] > 220) ++n;
    }
    return n;
  });
  check(magenta > 10, `no person marker on the map (${magenta} magenta pixels)`);
  noErrors(p);
  await p.context.close();
}

// The whole flow by keyboard only, each step checked against the store.
async function keyboardOnlyFlow(ctx) {
  step('keyboard only: name, approve #2, override a custom cell, reject');
  const row = await ctx.newPlan();
  const p = await openPage(ctx, { width: 1366, height: 768 }, '');
  const { page } = p;
  const k = (key) => page.keyboard.press(key);
  const stored = async (n) => {
    await page.waitForFunction(() => /^Stored as decision/.test(document.getElementById('message').textContent), null,
                               { timeout: 15000 }).catch(async () => fail(`the page says ${await text(page, '#message')}`));
    const list = await decisionsOf(ctx, row);
    check(list.length === n, `${list.length} decisions stored, expected ${n}`);
    await page.evaluate(() => { document.getElementById('message').textContent = ''; });
    return list[n - 1];
  };
  await k('n');
  await page.keyboard.type('kb-only');
  await k('Enter');
  await k('Home');
  await k('ArrowDown');
  const second = (await pick(page)).id;
  check((await text(page, '#approve')).startsWith(`Approve ${second}`), `Approve names ${await text(page, '#approve')}`);
  await k('a');
  const d1 = await stored(1);
  check(d1.action === 'approve' && d1.candidate_id === second && d1.operator === 'kb-only',
        `stored ${JSON.stringify([d1.action, d1.candidate_id, d1.operator])}`);

  await k('c');
  const start = (await pick(page)).cell;
  check(start, 'C did not propose a cell');
  await customEvaluated(page, start);
  // Step right until a reachable cell (the cell C proposes is reachable; one move shows moving works).
  await k('ArrowRight');
  let cell = [start[0] + 1, start[1]];
  await customEvaluated(page, cell);
  if (!(await pick(page)).result.reachable) {
    await k('ArrowLeft');
    cell = start;
    await customEvaluated(page, cell);
  }
  await k('[');
  await customEvaluated(page, cell);
  await k('Escape');  // leave the map
  await k('o');
  const d2 = await stored(2);
  check(d2.action === 'override' && d2.custom && d2.custom.cell.join() === cell.join() &&
        Math.abs(d2.custom.pitch + 0.05) < 1e-9, `stored ${JSON.stringify(d2.custom)}, not cell ${cell} pitch -0.05`);
  check(await page.getAttribute('#state', 'data-state') === 'overridden', 'the badge is not overridden');

  await k('e');
  await page.keyboard.type('wrong person');
  await k('Enter');
  await k('r');
  const d3 = await stored(3);
  check(d3.action === 'reject' && d3.reason === 'wrong person', `stored ${JSON.stringify([d3.action, d3.reason])}`);
  check(await page.getAttribute('#state', 'data-state') === 'rejected', 'the badge is not rejected');
  check(/REJECTED/.test(await text(page, '#banner')), 'the banner does not say REJECTED');
  noErrors(p);
  await p.context.close();
}

// At 1920×1080 and 1366×768: image, list, decision controls with banner,
// and map or 3D view, all without scrolling. Narrow screens stack.
async function oneScreen(ctx) {
  await ctx.newPlan();
  for (const viewport of [{ width: 1920, height: 1080 }, { width: 1366, height: 768 }]) {
    step(`one screen at ${viewport.width}×${viewport.height}`);
    const p = await openPage(ctx, viewport);
    const { page } = p;
    const inView = async (sel) => {
      const b = await page.locator(sel).first().boundingBox();
      check(b && b.width > 20 && b.height > 10, `${sel} is not shown (${JSON.stringify(b)})`);
      check(b.x >= 0 && b.y >= 0 && b.x + b.width <= viewport.width + 0.5 && b.y + b.height <= viewport.height + 0.5,
            `${sel} at ${JSON.stringify(b)} is outside the ${viewport.width}×${viewport.height} screen`);
    };
    for (const sel of ['#overlay', '#ranked li', '#approve', '#override', '#reject', '#replan', '#banner', '#state',
                       '#pick-preview', '#map', '#custom-pitch', '#w_v']) await inView(sel);
    check(await page.evaluate(() => document.scrollingElement.scrollHeight <= window.innerHeight + 1),
          'the page scrolls');
    const mapBox = await page.locator('#map').boundingBox();
    check(mapBox.width >= 250, `the map is only ${mapBox.width} px wide`);
    await page.screenshot({ path: path.join(ctx.out, `screen-${viewport.width}x${viewport.height}-map.png`) });
    await page.keyboard.press('m');
    await page.waitForFunction(() => window.oanbv.frames() > 0, null, { timeout: 30000 });
    await inView('#view3d canvas');
    check(!(await page.isVisible('#map')), 'the map still shows with the 3D view');
    await page.screenshot({ path: path.join(ctx.out, `screen-${viewport.width}x${viewport.height}-3d.png`) });
    noErrors(p);
    await p.context.close();
  }
  step('narrow screen stacks the columns');
  const p = await openPage(ctx, { width: 800, height: 1000 });
  const boxes = await p.page.evaluate(() => ['col-view', 'col-decide', 'col-list'].map((id) => {
    const r = document.getElementById(id).getBoundingClientRect();
    return { x: r.x, top: r.top, bottom: r.bottom, width: r.width };
  }));
  check(boxes[1].top >= boxes[0].bottom - 1 && boxes[2].top >= boxes[1].bottom - 1 && boxes.every((b) => b.width > 700),
        `the columns are not stacked: ${JSON.stringify(boxes)}`);
  await p.page.screenshot({ path: path.join(ctx.out, 'screen-800x1000.png'), fullPage: true });
  noErrors(p);
  await p.context.close();
}

function median(xs) { const s = xs.slice().sort((a, b) => a - b); return s[Math.floor(s.length / 2)]; }

// Issue #24's numbers, measured here (docs/BENCHMARKS.md, "Operator page").
async function fastWithoutAGpu(ctx) {
  step('speed: ranked list after navigation');
  const row = await ctx.newPlan();
  const b = ctx.bench;
  // Timed in the page, from its navigation start (performance.now()'s
  // origin) to the first frame after the recommended row is in the list;
  // the harness's own view (goto until Playwright sees the row over CDP)
  // is recorded beside it: on this 2-core machine it adds the node and
  // browser processes' scheduling to the page's time.
  const listTimes = [], wallTimes = [];
  let p = null;
  for (let i = 0; i < 3; ++i) {
    if (p) await p.context.close();
    p = await newPage(ctx.browser, { width: 1920, height: 1080 });
    await p.page.addInitScript(() => {
      localStorage.setItem('oanbv.operator', 'bench');
      const seen = new MutationObserver(() => {
        if (!document.querySelector('#ranked li.recommended')) return;
        seen.disconnect();
        requestAnimationFrame(() => { window.__listShownMs = performance.now(); });
      });
      seen.observe(document, { subtree: true, childList: true, attributes: true });
    });
    const t0 = Date.now();
    await p.page.goto(ctx.srv.pageUrl, { waitUntil: 'commit' });
    await p.page.waitForSelector('#ranked li.recommended', { timeout: 30000 });
    wallTimes.push(Date.now() - t0);
    listTimes.push(Math.round(await p.page.waitForFunction(() => window.__listShownMs, null, { timeout: 10000 })
      .then((h) => h.jsonValue())));
  }
  const { page } = p;
  await settle(page);
  b.ranked_list_ms = { runs: listTimes, median: median(listTimes),
                       harness_wall_runs: wallTimes, harness_wall_median: median(wallTimes) };
  const compact = await page.evaluate(() => performance.getEntriesByType('resource')
    .filter((e) => /\/compact$/.test(e.name)).map((e) => ({ ms: e.duration, bytes: e.decodedBodySize, transferred: e.encodedBodySize }))[0]);
  const full = await fetch(`${ctx.srv.base}/api/plans/${row}`, { headers: ctx.srv.auth }).then((r) => r.text());
  b.plan_fetch = { compact_ms: compact && compact.ms, compact_bytes: compact && compact.bytes, full_bytes: full.length };
  check(compact && compact.bytes < full.length / 2, `the compact plan is not compact: ${JSON.stringify(b.plan_fetch)}`);

  step('speed: a slider move repainted');
  await page.keyboard.press('m');  // with the 3D view shown, the heavier case
  await page.waitForFunction(() => window.oanbv.frames() > 0, null, { timeout: 30000 });
  // A readable 3D view: the top 10 frusta by default, all on demand.
  const nCandidates = await page.evaluate(() => window.oanbv.state.candidates.length);
  check(await page.evaluate(() => window.oanbv.frustaShown()) === 10,
        `the 3D view draws ${await page.evaluate(() => window.oanbv.frustaShown())} frusta, not the top 10`);
  await page.click('#all-frusta');
  check(await page.evaluate(() => window.oanbv.frustaShown()) === nCandidates, 'All candidates did not draw them all');
  check((await text(page, '#all-frusta')) === 'Top 10 only', `the button says ${await text(page, '#all-frusta')}`);
  await page.click('#all-frusta');
  check(await page.evaluate(() => window.oanbv.frustaShown()) === 10, 'Top 10 only did not go back');
  const moves = await page.evaluate(async () => {
    const st = window.oanbv.state;
    const out = [];
    const slider = document.getElementById('w_a');
    for (let i = 0; i < 10; ++i) {
      const f0 = window.oanbv.frames();
      const t0 = performance.now();
      slider.value = String(100 + 40 * i);
      slider.dispatchEvent(new Event('input', { bubbles: true }));
      await new Promise((resolve) => {
        const tick = () => (!st.rankDue && st.rankShown === st.rankSeq ? resolve() : requestAnimationFrame(tick));
        requestAnimationFrame(tick);
      });
      await new Promise((r) => requestAnimationFrame(() => r()));  // the repaint after the list changed
      const list = performance.now() - t0;
      // The 3D view draws after the list (in a task after that frame).
      await new Promise((resolve) => {
        const tick = () => (window.oanbv.frames() > f0 ? resolve() : setTimeout(tick, 2));
        tick();
      });
      await new Promise((r) => requestAnimationFrame(() => r()));
      out.push([list, performance.now() - t0]);
    }
    return out;
  });
  const lists = moves.map((m) => m[0]), views = moves.map((m) => m[1]);
  b.slider_repaint_ms = { list: lists.map(Math.round), list_median: Math.round(median(lists)),
                          list_max: Math.round(Math.max(...lists)),
                          view3d: views.map(Math.round), view3d_median: Math.round(median(views)) };

  step('speed: a decision shown after the server\'s answer');
  await page.keyboard.press('Home');
  const decisionTimes = [];
  for (let i = 0; i < 3; ++i) {
    await page.evaluate(() => {
      const m = document.getElementById('message');
      window.__shownAt = null;
      new MutationObserver((_, obs) => {
        if (/^Stored as decision/.test(m.textContent)) {
          window.__shownAt = performance.timeOrigin + performance.now();
          obs.disconnect();
        }
      }).observe(m, { childList: true, characterData: true, subtree: true });
    });
    const answered = page.waitForEvent('requestfinished', (r) => r.method() === 'POST' && /\/decisions$/.test(r.url()));
    await page.keyboard.press(i % 2 ? 'a' : 'o');
    const t = (await answered).timing();
    await page.waitForFunction(() => window.__shownAt !== null, null, { timeout: 15000 });
    const shownAt = await page.evaluate(() => window.__shownAt);
    decisionTimes.push(Math.round(shownAt - (t.startTime + t.responseEnd)));
  }
  check((await decisionsOf(ctx, row)).length >= 2, 'the decisions were not stored');
  b.decision_shown_ms = { runs: decisionTimes, max: Math.max(...decisionTimes) };

  step('speed: idle CPU of the page');
  const cdp = await p.context.newCDPSession(page);
  await cdp.send('Performance.enable');
  await page.waitForTimeout(1000);
  const metric = async () => Object.fromEntries((await cdp.send('Performance.getMetrics')).metrics.map((m) => [m.name, m.value]));
  // CPU time of the page's renderer and of the GPU process (swiftshader
  // renders there), from the browser; the only page open is this one.
  const bcdp = await ctx.browser.newBrowserCDPSession();
  const cpu = async () => {
    const info = await bcdp.send('SystemInfo.getProcessInfo');
    const by = {};
    for (const pr of info.processInfo) by[pr.type] = (by[pr.type] || 0) + pr.cpuTime;
    return by;
  };
  const frames0 = await page.evaluate(() => window.oanbv.frames());
  const m0 = await metric();
  const c0 = await cpu();
  const idleS = 5;
  await page.waitForTimeout(idleS * 1000);
  const m1 = await metric();
  const c1 = await cpu();
  const frames1 = await page.evaluate(() => window.oanbv.frames());
  const wall = m1.Timestamp - m0.Timestamp;
  const busy = (m1.TaskDuration - m0.TaskDuration) / wall;
  const share = (k) => Math.round(1000 * ((c1[k] || 0) - (c0[k] || 0)) / wall) / 1000;
  const loadavg = fs.readFileSync('/proc/loadavg', 'utf8').split(' ').slice(0, 3).map(Number);
  b.idle = { seconds: Math.round(wall * 10) / 10, main_thread_share: Math.round(busy * 1000) / 1000,
             renderer_cpu_share: share('renderer'), gpu_cpu_share: share('gpu'), browser_cpu_share: share('browser'),
             frames_drawn: frames1 - frames0, loadavg };
  log(`speed: ${JSON.stringify(b)}`);
  // Load-independent: nothing runs while nothing changes, and a decision
  // is shown from the server's answer itself.
  check(frames1 === frames0, `the 3D view drew ${frames1 - frames0} frames while nothing moved`);
  check(busy < TARGET.idleCpu, `idle, the page's main thread is busy ${(100 * busy).toFixed(1)} % of the time`);
  check(share('renderer') + share('gpu') < TARGET.idleCpu,
        `idle, the page's renderer and GPU processes use ${(100 * (share('renderer') + share('gpu'))).toFixed(1)} % of a core`);
  check(b.decision_shown_ms.max <= TARGET.decisionMs, `a decision shown ${b.decision_shown_ms.max} ms after the answer (target ${TARGET.decisionMs})`);
  // Latencies depend on the load of this shared 2-core machine: the
  // targets are asserted when it is not oversubscribed (1-minute load per
  // core below 1 at the start and the end of the measurement); otherwise
  // the numbers are recorded (benchmarks.json) and only the issue's own
  // numbers are a bound (the list 1.8-2.7 s after load; a slider drag
  // 7.3 s for 10 moves).
  const cores = b.machine.cores || 2;
  const quiet = Number(b.machine.loadavg_at_start.split(' ')[0]) / cores < 1 && loadavg[0] / cores < 1;
  b.targets_asserted = quiet;
  const list = quiet ? TARGET.listMs : 2700, slider = quiet ? TARGET.sliderMs : 730;
  if (!quiet) log(`speed: load ${loadavg.join(' ')} on ${cores} cores: latency targets recorded, not asserted`);
  check(b.ranked_list_ms.median <= list, `ranked list after ${b.ranked_list_ms.median} ms (bound ${list})`);
  check(b.slider_repaint_ms.list_median <= slider, `a slider move repainted after ${b.slider_repaint_ms.list_median} ms median (bound ${slider})`);
  noErrors(p);
  await p.context.close();
}
