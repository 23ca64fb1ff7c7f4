// End-to-end test of the operator page: Playwright (playwright-core) drives
// Debian's Chromium against a real `oanbv serve` on loopback.
//
//   node tests/browser/e2e.mjs --oanbv build/bin/oanbv [--out DIR]
//
// Steps: simulate a capture, start the server and take the page's URL (with
// its token) from what `oanbv serve` prints, submit the capture, open the
// URL (the page takes the token out of the address bar), see the
// recommendation and the plan's weights, move a weight slider and see the list become the server's
// ranking for the new weights (a late answer to an older request is
// dropped), approve with the answer lost on the way back (the page finds
// its request_id among the stored decisions and says "was stored as
// decision N"), override with a custom map cell whose request never reaches
// the server (the page says it was NOT stored; Send again stores it once and
// shows the stored decision id), re-observe from the
// approved goal (after-move capture), see the old plan superseded, and find
// both decisions in the review view with the credential they were made with;
// a reload keeps working (the token stays in the tab's sessionStorage).
// Then the operator-page suite of issue #24 (tests/browser/operator.mjs)
// and the template-fit suite (tests/browser/template_fit.mjs: a capture
// without a mesh estimate, the person marked with a box, the new plan approved).
// Screenshots go to --out (default build/test-output/browser); `--only e2e`,
// `--only operator` or `--only template_fit` runs one of them. When /usr/bin/chromium or
// playwright-core is missing it prints SKIPPED and exits 0, except under CI
// (CI=true), where it fails saying what is missing.
import { execFile } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import { promisify } from 'node:util';
import { check, fail, launch, step as setStep, loadChromium, log, makeCapture, newPage, only, oanbv, outRoot, startServer,
         waitFor } from './harness.mjs';
import { runOperatorSuite } from './operator.mjs';
import { runTemplateFitSuite } from './template_fit.mjs';

const chromium = await loadChromium();
const KEYS = ['w_v', 'w_a', 'w_o'];
const servers = [], browsers = [];

async function main() {
  const out = path.join(outRoot, 'e2e');
  fs.rmSync(out, { recursive: true, force: true });
  const work = path.join(out, 'work');
  fs.mkdirSync(work, { recursive: true });
  setStep('capture');
  // Under --captures, the one folder a server reads capture directories from
  // without --allow-dir.
  const captures = path.join(work, 'captures');
  fs.mkdirSync(captures, { recursive: true });
  const captureA = path.join(captures, 'capture_a');
  const source = makeCapture(captureA, work);
  log(`capture A from ${source}: ${captureA}`);

  setStep('server');
  const srv = await startServer(work, out);
  servers.push(srv);
  const { pageUrl, token, base, auth, api } = srv;
  const anonymous = await fetch(`${base}/api/plans`);
  check(anonymous.status === 401, `the API answered ${anonymous.status} without the token`);
  const sub = await api('/api/captures', { capture_dir: captureA });
  const planA = sub.plan.plan;
  const recommended = sub.plan.recommended_id;
  log(`plan ${planA}, recommended candidate ${recommended}`);
  check(recommended >= 0, 'the plan has no recommendation');

  setStep('browser');
  const browser = await launch(chromium);
  browsers.push(browser);
  const { page, errors: pageErrors, allow } = await newPage(browser, { width: 1400, height: 1000 });
  // While a step cuts the decision request off on purpose, the browser logs
  // that failed request; only that one error is expected.
  const CUT = /Failed to load resource: net::ERR_CONNECTION_(RESET|REFUSED)/;
  const shot = async (name) => {
    await page.screenshot({ path: path.join(out, name), fullPage: true });
    log(`screenshot ${path.join(out, name)}`);
  };

  setStep('recommendation');
  await page.goto(pageUrl);
  await page.fill('#operator', 'e2e-operator');
  await page.waitForFunction(() => !location.search.includes('token='), null, { timeout: 5000 });
  check(!page.url().includes(token), `the token stays in the address bar: ${page.url()}`);
  await page.waitForSelector('#ranked li.recommended', { timeout: 30000 });
  const recId = Number(await page.getAttribute('#ranked li.recommended', 'data-id'));
  check(recId === recommended, `page recommends ${recId}, the plan ${recommended}`);
  check((await page.textContent('#state')).trim().toLowerCase() === 'pending', 'state is not pending');
  // The sliders start at the plan's own weights.
  const planWeights = (await api(`/api/plans/${planA}`)).plan_json.options.weights;
  for (const k of KEYS) {
    const shown = (await page.textContent(`#${k}-value`)).trim();
    check(shown === planWeights[k].toFixed(3), `slider ${k} shows ${shown}, the plan has ${planWeights[k]}`);
  }
  await page.waitForFunction(() => window.oanbv.state.scene !== null, null, { timeout: 30000 });
  await page.waitForTimeout(1500);  // previews and the 3D view settle
  await shot('01-recommendation.png');

  setStep('weights');
  // The page has the server's answer to its last ranking request on screen.
  const settled = () => page.waitForFunction(() => {
    const st = window.oanbv.state;
    return !st.rankDue && st.rankSeq > 0 && st.rankShown === st.rankSeq;
  }, null, { timeout: 15000 });
  const rows = () => page.$$eval('#ranked li', (lis) => lis.map((li) => ({
    id: Number(li.dataset.id), rank: Number(li.dataset.rank), total: li.querySelector('.total').textContent,
    recommended: li.classList.contains('recommended') })));
  // The list shown is the server's ranking for the weights on the sliders, row by row.
  const checkListIsServerRanking = async () => {
    const w = await page.evaluate(() => window.oanbv.state.weights);
    const ranking = await api(`/api/plans/${planA}/ranking?` + KEYS.map((k) => `${k}=${w[k]}`).join('&'));
    const shown = await rows();
    check(shown.length > 0, 'the ranked list is empty');
    shown.forEach((row, i) => {
      const [id, rank, total] = ranking.candidates[i];
      check(row.id === id && row.rank === rank && row.total === total.toFixed(4),
            `row ${i} shows ${JSON.stringify(row)}, the server ranks [${id}, ${rank}, ${total}]`);
      check(row.recommended === (id === ranking.recommended_id), `row ${i}: wrong RECOMMENDED mark`);
    });
    return ranking;
  };
  await settled();
  await checkListIsServerRanking();
  const order = async () => (await rows()).slice(0, 8).map((r) => r.id);
  const before = await order();
  let after = before, movedKey = null;
  for (const key of ['w_v', 'w_a']) {
    await page.fill(`#${key}`, '1000');  // all weight on one term
    await settled();
    after = await order();
    movedKey = key;
    if (after.join() !== before.join()) break;
  }
  check(after.join() !== before.join(), `moving a weight slider did not change the ranking (${before})`);
  await checkListIsServerRanking();
  const sum = await page.evaluate(() => ['w_v', 'w_a', 'w_o'].reduce(
    (s, k) => s + Number(document.getElementById(k + '-value').textContent), 0));
  check(Math.abs(sum - 1) < 0.002, `the weights sum to ${sum}, not 1`);

  setStep('stale ranking answers');
  // The answer to an older request arrives after the newer one's: it must be dropped.
  let held = null, routed = 0;
  await page.route('**/ranking?*', (route) => {
    ++routed;
    if (!held) held = route;  // request 1 waits until request 2 is answered and shown
    else route.continue().catch(() => {});
  });
  await page.fill('#w_o', '1000');  // request 1 (all weight on w_o)
  await waitFor(() => held, 'the first ranking request', 5000);
  await page.fill(`#${movedKey}`, '1000');  // request 2 (back to the previous weights)
  await settled();
  const late = page.waitForResponse((r) => r.url().includes('/ranking?') && r.url().includes('w_o=1'));
  await held.continue();
  await late;
  await page.waitForTimeout(300);  // the page has handled the late answer
  check(routed === 2, `expected two ranking requests, saw ${routed}`);
  check(await page.evaluate(() => window.oanbv.state.rankShown === window.oanbv.state.rankSeq),
        'the page shows the answer to an older ranking request');
  await checkListIsServerRanking();
  await page.unroute('**/ranking?*');
  const top = Number(await page.getAttribute('#ranked li.recommended', 'data-id'));
  log(`ranking ${before.slice(0, 5)} -> ${after.slice(0, 5)}; top now ${top}`);
  await shot('02-reweighted.png');

  setStep('approve, answer lost');
  const DECISIONS = '**/api/plans/*/decisions';
  const message = () => page.textContent('#message');
  // The server stores the approval, and the page never sees its answer.
  let reached = 0;
  allow(CUT);
  await page.route(DECISIONS, async (route) => {
    if (route.request().method() !== 'POST') return route.continue();  // the plan state (GET) still answers
    ++reached;
    await route.fetch();
    await route.abort('connectionreset');
  });
  await page.keyboard.press('Escape');  // leave the slider: shortcuts are off while it has the focus
  await page.keyboard.press('a');
  await page.waitForFunction(() => /was stored as decision \d+/.test(document.getElementById('message').textContent),
                             null, { timeout: 15000 }).catch(async () => fail(`the page says: ${await message()}`));
  await page.unroute(DECISIONS);
  allow(null);
  check(reached === 1, `the page sent the approval ${reached} times`);
  await page.waitForFunction(() => document.getElementById('state').textContent.trim() === 'approved', null,
                             { timeout: 15000 });
  const planAfterApprove = await api(`/api/plans/${planA}`);
  const approvals = planAfterApprove.decision_list.filter((d) => d.action === 'approve');
  check(approvals.length === 1, `${approvals.length} approvals stored`);
  const approve = approvals[0];
  const ackedApprove = Number((await message()).match(/decision (\d+)/)[1]);
  check(ackedApprove === approve.id, `the page says decision ${ackedApprove}, the store has ${approve.id}`);
  check(/^page-[0-9a-f]{24}$/.test(approve.request_id || ''), `request_id ${approve.request_id}`);
  check(approve && approve.candidate_id === top, `stored approval ${JSON.stringify(approve)} is not candidate ${top}`);
  check(approve.operator === 'e2e-operator', 'operator name not stored');
  check(Math.abs(approve.goal.weights.w_v + approve.goal.weights.w_a - 1) < 0.01 || approve.goal.weights.w_v > 0.99 ||
        approve.goal.weights.w_a > 0.99, 'the operator weights were not stored with the goal');
  await shot('03-approved.png');

  setStep('override custom cell');
  const cell = await page.evaluate(() => window.oanbv.reachableCellOnMap(0.4));
  check(cell, 'no reachable cell on the map');
  await page.locator('#map').scrollIntoViewIfNeeded();
  const box = await page.locator('#map').boundingBox();
  await page.mouse.click(box.x + cell.x, box.y + cell.y);
  try {
    await page.waitForFunction(() => document.getElementById('custom-info').dataset.reachable === 'true', null,
                               { timeout: 15000 });
  } catch (e) {
    fail(`clicking cell ${cell.cell} did not give a reachable viewpoint: ${await page.textContent('#custom-info')}`);
  }
  const info = await page.textContent('#custom-info');
  check(/S_total/.test(info), `custom viewpoint not scored: ${info}`);
  // The request never reaches the server: the page must say it is not stored.
  allow(CUT);
  await page.route(DECISIONS, (route) => (route.request().method() === 'POST'
    ? route.abort('connectionrefused') : route.continue()));
  await page.click('#override-custom');
  await page.waitForFunction(() => /NOT stored/.test(document.getElementById('message').textContent), null,
                             { timeout: 15000 }).catch(async () => fail(`the page says: ${await message()}`));
  await page.unroute(DECISIONS);
  allow(null);
  check((await api(`/api/plans/${planA}`)).decision_list.length === 1, 'the lost override was stored');
  check(await page.isVisible('#resend'), 'no Send again button');
  await page.click('#resend');
  await page.waitForFunction(() => document.getElementById('state').textContent.trim() === 'overridden', null,
                             { timeout: 15000 });
  const goal = await api(`/api/plans/${planA}/goal`);
  check(goal.custom === true && goal.cell[0] === cell.cell[0] && goal.cell[1] === cell.cell[1],
        `goal is not the custom cell: ${JSON.stringify(goal)}`);
  const acked = await message();
  check(new RegExp(`^Stored as decision ${goal.decision}\\b`).test(acked),
        `the page does not show the stored decision ${goal.decision}: ${acked}`);
  check(await page.getAttribute('#message', 'data-decision') === String(goal.decision), 'data-decision');
  check(await page.locator(`#decisions .decision[data-id="${goal.decision}"]`).count() === 1,
        'the decision list does not show the stored decision id');
  await shot('04-overridden.png');

  setStep('after move');
  const captureB = path.join(captures, 'capture_b');
  const g = goal.base_pose_in_world;
  let moved = false;
  if (source === 'simulate') {
    try {
      // Not execFileSync: a blocked event loop misses the server closing an
      // idle kept-alive connection, and the next fetch would use the dead socket.
      await promisify(execFile)(oanbv, ['simulate', '--from-capture', captureA, '--base-pose',
                                        `${g.x},${g.y},${g.yaw}`, '--pitch', '0', '--out', captureB,
                                        '--quiet', '--overwrite']);
      moved = true;
    } catch (e) {
      log(`re-observation failed (${String(e.stderr || e.message).trim().split('\n').pop()}); re-submitting A`);
    }
  }
  if (!moved) fs.cpSync(captureA, captureB, { recursive: true });
  const subB = await api('/api/captures', { capture_dir: captureB });
  const planB = subB.plan.plan;
  await page.waitForSelector('#banner.superseded', { timeout: 15000 });
  check(await page.isDisabled('#approve'), 'approve must be disabled on a superseded plan');
  await shot('05-superseded.png');
  // The server refuses a stale approval even if a client tries.
  const stale = await fetch(`${base}/api/plans/${planA}/decisions`, {
    method: 'POST', headers: { 'Content-Type': 'application/json', ...auth },
    body: JSON.stringify({ operator: 'e2e-operator', action: 'approve' }) });
  check(stale.status === 409, `stale approval answered ${stale.status}`);
  await page.click('#load-current');
  await page.waitForFunction((row) => window.oanbv.state.planRow === row &&
    document.getElementById('state').textContent.trim() === 'pending', planB, { timeout: 15000 });

  setStep('review');
  await page.keyboard.press('v');
  await page.waitForSelector(`.entry[data-plan="${planA}"]`, { timeout: 15000 });
  const entry = page.locator(`.entry[data-plan="${planA}"]`);
  check(await entry.locator('.dec[data-action="approve"]').count() === 1, 'approval missing from the review');
  check(await entry.locator('.dec[data-action="override"]').count() === 1, 'override missing from the review');
  check(await entry.locator('.after img').count() === 1, 'after-move capture missing from the review');
  const credential = (await api('/api/health')).credential;
  check(await entry.locator(`.dec[data-credential="${credential}"]`).count() === 2,
        `the review does not show the credential ${credential} on both decisions`);
  await page.waitForTimeout(1500);
  await shot('06-review.png');

  setStep('reload');
  // The token is gone from the URL but kept for this tab: a reload still works.
  await page.reload({ waitUntil: 'domcontentloaded' });
  await page.waitForFunction((row) => window.oanbv.state.planRow === row, planB, { timeout: 15000 });
  check(!page.url().includes(token), 'the token is back in the address bar after a reload');

  const real = pageErrors.filter((e) => !/favicon/.test(e));
  check(real.length === 0, `page errors: ${real.join(' | ')}`);
  log('PASSED');
}

let code = 0;
try {
  if (!only || only === 'e2e') await main();
  if (!only || only === 'operator') await runOperatorSuite(chromium, path.join(outRoot, 'operator'));
  if (!only || only === 'template_fit') await runTemplateFitSuite(chromium, path.join(outRoot, 'template_fit'));
  log('ALL PASSED');
} catch (e) {
  console.error(`e2e: FAILED at ${e.message}${e.cause ? ` (${e.cause.message || e.cause})` : ''}`);
  if (!(e instanceof Error) || !/^[^:]+: /.test(e.message)) console.error(e.stack);
  code = 1;
} finally {
  for (const b of browsers) await b.close().catch(() => {});
  for (const s of servers) await s.stop();
}
process.exit(code);
