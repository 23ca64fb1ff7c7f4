// The operator page on a capture without a mesh estimate, in Chromium
// against a real `oanbv serve`: the plan's target is the body model fitted
// to the person's points (plan_json.template_fit). The page shows the
// hypotheses next to the camera image with their numbers and the verdict;
// the operator drags a box around the true person (from the simulator's
// instance mask) with the mouse, re-plans with it, and approves the new
// plan with the page's button; then picks hypothesis 1, and marks the
// person with clicks, each re-planning. Every step is checked against what
// the server stored. A plan with a mesh estimate shows none of this.
// Run through e2e.mjs (`--only template_fit` runs this suite alone).
import { execFileSync } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import zlib from 'node:zlib';
import { check, fail, launch, log, oanbv, openPage, settle, startServer, step, text } from './harness.mjs';

// The simulated scene: a standing person outdoors, half hidden by a box,
// whom OpenCV's HOG detector finds once the estimate and the mask are
// removed (so the capture plans with no help from the operator; HOG's box
// also takes in the occluding box, which the operator's box then leaves out).
const SCENE = ['--family', 'outdoor', '--preset', 'standing', '--seed', '5', '--min-visible', '0.5',
               '--max-visible', '0.9', '--width', '320', '--height', '240'];
const VIEWPORT = { width: 1366, height: 768 };  // the smaller of the two one-screen sizes
const BOX_TOLERANCE_PX = 2;  // capture px between the box dragged and the box sent / used
const BOX_MARGIN_PX = 4;     // the operator's box around the true person's pixels

export async function runTemplateFitSuite(chromium, out) {
  fs.rmSync(out, { recursive: true, force: true });
  const work = path.join(out, 'work');
  fs.mkdirSync(work, { recursive: true });
  step('template fit: capture and server');
  const srv = await startServer(work, out);
  const browser = await launch(chromium);
  try {
    const withEstimate = path.join(srv.captures, 'with_estimate');
    execFileSync(oanbv, ['simulate', '--out', withEstimate, ...SCENE, '--quiet', '--overwrite'], { stdio: 'pipe' });
    const capture = path.join(srv.captures, 'no_estimate');
    fs.cpSync(withEstimate, capture, { recursive: true });
    removeEstimate(capture);
    const truthBox = personBox(capture);
    const manifest = JSON.parse(fs.readFileSync(path.join(capture, 'capture.json'), 'utf8'));
    const dragBox = [Math.max(0, truthBox[0] - BOX_MARGIN_PX), Math.max(0, truthBox[1] - BOX_MARGIN_PX),
                     Math.min(manifest.camera.width - 1, truthBox[2] + BOX_MARGIN_PX),
                     Math.min(manifest.camera.height - 1, truthBox[3] + BOX_MARGIN_PX)];
    log(`true person box ${truthBox.join(', ')}; the mouse drags ${dragBox.join(', ')}`);
    const row = await srv.submit(capture);
    const ctx = { srv, browser, out, capture, withEstimate, truthBox, dragBox };
    await markTheBoxAndApprove(ctx, row);
  } finally {
    await browser.close().catch(() => {});
    await srv.stop();
  }
}

// What a capture looks like when the mesh estimator saw no one and no
// segmentation came with it: no human.json, no mask.
function removeEstimate(dir) {
  const file = path.join(dir, 'capture.json');
  const manifest = JSON.parse(fs.readFileSync(file, 'utf8'));
  for (const key of ['human', 'mask']) {
    if (manifest.files[key]) fs.rmSync(path.join(dir, manifest.files[key]), { force: true });
    delete manifest.files[key];
  }
  fs.writeFileSync(file, JSON.stringify(manifest, null, 1));
}

// ------------------------------------------------------------ helpers --

// The person's box [x0, y0, x1, y1] (pixel centres, inclusive) in the
// simulator's ground-truth instance mask: the pixels whose id is the
// person's (truth/scene.json, human.instance_id).
function personBox(capture) {
  const scene = JSON.parse(fs.readFileSync(path.join(capture, 'truth/scene.json'), 'utf8'));
  const id = scene.human.instance_id;
  const png = readPng(path.join(capture, 'truth/instance_mask.png'));
  let x0 = Infinity, y0 = Infinity, x1 = -1, y1 = -1;
  for (let y = 0; y < png.height; ++y) for (let x = 0; x < png.width; ++x) {
    if (png.at(x, y) !== id) continue;
    x0 = Math.min(x0, x); y0 = Math.min(y0, y); x1 = Math.max(x1, x); y1 = Math.max(y1, y);
  }
  check(x1 >= 0, `no pixel of instance ${id} in truth/instance_mask.png`);
  return [x0, y0, x1, y1];
}

// A grey PNG (8 or 16 bits, not interlaced): what the simulator writes for
// its instance mask. `at(x, y)` is the sample value.
function readPng(file) {
  const buf = fs.readFileSync(file);
  check(buf.readUInt32BE(0) === 0x89504e47, `${file} is not a PNG`);
  let off = 8, width = 0, height = 0, depth = 0, type = -1, interlace = 0;
  const idat = [];
  while (off < buf.length) {
    const len = buf.readUInt32BE(off), kind = buf.toString('latin1', off + 4, off + 8);
    const body = buf.subarray(off + 8, off + 8 + len);
    if (kind === 'IHDR') {
      width = body.readUInt32BE(0); height = body.readUInt32BE(4); depth = body[8]; type = body[9]; interlace = body[12];
    } else if (kind === 'IDAT') {
      idat.push(body);
    } else if (kind === 'IEND') {
      break;
    }
    off += 12 + len;
  }
  check(type === 0 && (depth === 8 || depth === 16) && interlace === 0,
        `${file}: expected a grey 8- or 16-bit PNG, got colour type ${type}, depth ${depth}, interlace ${interlace}`);
  const raw = zlib.inflateSync(Buffer.concat(idat));
  const bpp = depth / 8, stride = width * bpp;
  const data = Buffer.alloc(stride * height);
  // Undo the per-row filters (PNG spec, section 9).
  for (let y = 0; y < height; ++y) {
    const filter = raw[y * (stride + 1)];
    const src = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
    const row = data.subarray(y * stride, (y + 1) * stride);
    const prev = y > 0 ? data.subarray((y - 1) * stride, y * stride) : Buffer.alloc(stride);
    for (let i = 0; i < stride; ++i) {
      const a = i >= bpp ? row[i - bpp] : 0, b = prev[i], c = i >= bpp ? prev[i - bpp] : 0;
      let v = src[i];
      if (filter === 1) v += a;
      else if (filter === 2) v += b;
      else if (filter === 3) v += (a + b) >> 1;
      else if (filter === 4) {
        const p = a + b - c, pa = Math.abs(p - a), pb = Math.abs(p - b), pc = Math.abs(p - c);
        v += pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
      } else if (filter !== 0) fail(`${file}: unknown PNG filter ${filter}`);
      row[i] = v & 0xff;
    }
  }
  const at = depth === 16 ? (x, y) => data.readUInt16BE(y * stride + 2 * x) : (x, y) => data[y * stride + x];
  return { width, height, at };
}

const planOf = (ctx, row) => ctx.srv.api(`/api/plans/${row}`);

function noErrors(p) {
  const real = p.errors.filter((e) => !/favicon/.test(e));
  check(real.length === 0, `page errors: ${real.join(' | ')}`);
}

// The camera image shows `view` ("plan", "camera", "hypothesis-K"), loaded.
async function cameraShows(page, view) {
  await page.waitForFunction((v) => {
    const img = document.getElementById('overlay');
    return img.dataset.view === v && img.dataset.shown === img.dataset.src && img.src.startsWith('blob:') &&
      img.complete && img.naturalWidth > 0;
  }, view, { timeout: 15000 }).catch(async () =>
    fail(`the camera image shows ${await page.getAttribute('#overlay', 'data-view')}, not ${view}`));
}

// Viewport px of capture pixel (u, v) on the camera image, from the image
// element's box and the picture's natural size (object-fit: contain).
async function capturePxOnScreen(page, capture, u, v) {
  const manifest = JSON.parse(fs.readFileSync(path.join(capture, 'capture.json'), 'utf8'));
  const r = await page.evaluate(() => {
    const img = document.getElementById('overlay');
    const b = img.getBoundingClientRect();
    return { x: b.x, y: b.y, w: img.clientWidth, h: img.clientHeight, nw: img.naturalWidth, nh: img.naturalHeight };
  });
  check(r.nw > 0 && r.nh > 0 && r.w > 0 && r.h > 0, `the camera image is not shown: ${JSON.stringify(r)}`);
  const s = Math.min(r.w / r.nw, r.h / r.nh);
  const sx = (r.nw * s) / manifest.camera.width, sy = (r.nh * s) / manifest.camera.height;
  return { x: r.x + (r.w - r.nw * s) / 2 + (u + 0.5) * sx, y: r.y + (r.h - r.nh * s) / 2 + (v + 0.5) * sy };
}

// Watches the decisions the page posts.
function postedDecisions(page) {
  const posted = [];
  page.on('request', (r) => {
    if (r.method() === 'POST' && /\/decisions$/.test(r.url())) posted.push(r.postDataJSON());
  });
  return posted;
}

async function stored(page) {
  await page.waitForFunction(() => /^(Stored|Already stored) as decision/.test(document.getElementById('message').textContent),
                             null, { timeout: 20000 })
    .catch(async () => fail(`no decision stored; the page says: ${await text(page, '#message')}`));
  return Number((await text(page, '#message')).match(/decision (\d+)/)[1]);
}

// Waits for the replan's new plan to become the session's newest, loads it
// with the banner's button, and returns its row.
async function loadReplanned(ctx, page, oldRow) {
  const t0 = Date.now();
  await page.waitForFunction((r) => {
    const b = document.getElementById('load-current');
    return b && Number(b.dataset.plan) > r;
  }, oldRow, { timeout: 120000 }).catch(() => fail(`no new plan after the replan of plan ${oldRow}`));
  const row = Number(await page.getAttribute('#load-current', 'data-plan'));
  log(`replan of plan ${oldRow}: plan ${row} after ${Date.now() - t0} ms`);
  await page.click('#load-current');
  await page.waitForFunction((r) => window.oanbv.state.planRow === r, row, { timeout: 15000 });
  await settle(page);
  return row;
}

// The elements of the one-screen layout, and the template-fit controls, in
// the viewport without scrolling.
async function oneScreen(page) {
  for (const sel of ['#overlay', '#hyps .hyp', '#tf-summary', '#mark-start', '#mark-replan', '#ranked li',
                     '#approve', '#replan', '#banner', '#pick-preview', '#map']) {
    const b = await page.locator(sel).first().boundingBox();
    check(b && b.width > 10 && b.height > 8, `${sel} is not shown (${JSON.stringify(b)})`);
    check(b.x >= 0 && b.y >= 0 && b.x + b.width <= VIEWPORT.width + 0.5 && b.y + b.height <= VIEWPORT.height + 0.5,
          `${sel} at ${JSON.stringify(b)} is outside the ${VIEWPORT.width}×${VIEWPORT.height} screen`);
  }
  check(await page.evaluate(() => document.scrollingElement.scrollHeight <= window.innerHeight + 1), 'the page scrolls');
  const map = await page.locator('#map').boundingBox();
  check(map.width >= 250, `the map is only ${map.width} px wide with the template fit shown`);
}

function near(a, b, tol) { return a.length === b.length && a.every((v, i) => Math.abs(v - b[i]) <= tol); }

// ------------------------------------------------------------- the tests --

async function markTheBoxAndApprove(ctx, row0) {
  step('template fit: the plan of a capture without an estimate is a template fit');
  const plan0 = await planOf(ctx, row0);
  const fit0 = plan0.plan_json.template_fit;
  check(fit0 && Array.isArray(fit0.hypotheses), `plan ${row0} has no template_fit: ${JSON.stringify(fit0)}`);
  check(fit0.person.provider === 'hog people detector',
        `the person of plan ${row0} came from "${fit0.person.provider}", expected the HOG detector`);
  check(fit0.hypotheses.length >= 2, `only ${fit0.hypotheses.length} hypothesis: hypothesis 1 cannot be picked`);
  log(`plan ${row0}: ${fit0.hypotheses.length} hypotheses, chosen ${fit0.chosen}, depends_on_guess ${fit0.depends_on_guess}`);

  step('template fit: the page shows the hypotheses, their numbers and the verdict');
  const p = await openPage(ctx, VIEWPORT, 'tf-op');
  try {
    await flow(ctx, p, row0, plan0, fit0);
  } catch (e) {
    // What the operator saw when it failed.
    await p.page.screenshot({ path: path.join(ctx.out, 'template-fit-failed.png') }).catch(() => {});
    log(`at the failure the page says "${await text(p.page, '#message').catch(() => '?')}"; page errors: ${p.errors.join(' | ')}`);
    throw e;
  }
  await p.context.close();
}

async function flow(ctx, p, row0, plan0, fit0) {
  const { page } = p;
  const posted = postedDecisions(page);
  check(await page.isVisible('#hyps') && await page.isVisible('#template-fit'), 'the template-fit controls are hidden');
  const thumbs = await page.$$eval('#hyps .hyp', (bs) => bs.map((b) => Number(b.dataset.index)));
  check(thumbs.join() === fit0.hypotheses.map((h) => h.index).join(),
        `the page shows hypotheses ${thumbs}, the plan has ${fit0.hypotheses.map((h) => h.index)}`);
  await page.waitForFunction(() => [...document.querySelectorAll('#hyps .hyp img')]
    .every((i) => i.src.startsWith('blob:') && i.complete && i.naturalWidth > 0), null, { timeout: 15000 })
    .catch(() => fail('the hypotheses\' overlays did not load'));
  const summary = await text(page, '#tf-summary');
  const verdict = fit0.depends_on_guess === true ? 'depends on the guess: check the body on the camera image'
    : fit0.depends_on_guess === false ? 'the choice does not depend on the guess' : 'not known';
  check(summary.includes(verdict), `the verdict is not "${verdict}": ${summary}`);
  check(summary.includes('hog people detector'), `the summary does not name the person's provider: ${summary}`);
  await cameraShows(page, 'plan');
  const rec0 = plan0.plan_json.recommended_id;
  const detailOf = async (h) => {
    const d = await text(page, '#tf-detail');
    check(d.startsWith(`Hypothesis ${h.index} (${h.preset}`), `the detail is not of hypothesis ${h.index}: ${d}`);
    check(d.includes(`yaw ${h.yaw.toFixed(2)} rad`) && d.includes(`${h.height.toFixed(2)} m tall`) &&
          d.includes(`cost ${h.cost.toFixed(3)} m`), `the detail lacks yaw, height or cost of ${JSON.stringify(h)}: ${d}`);
    if (h.recommendation_S_total !== null) {
      check(d.includes(`S_total ${h.recommendation_S_total.toFixed(4)}`), `the detail lacks the recommendation's S_total: ${d}`);
    }
    if (h.best_candidate !== null) {
      const want = h.best_candidate === rec0 ? 'it would recommend the same candidate'
        : `it would recommend candidate ${h.best_candidate} (S_total ${h.best_S_total.toFixed(4)})`;
      check(d.includes(want), `the detail does not say "${want}": ${d}`);
    }
  };
  // The plan's top candidates list their S_total under every hypothesis,
  // as the server scored them.
  for (const [id] of fit0.hypotheses[0].top_candidates) {
    const want = `S_total under hypotheses ${fit0.hypotheses.map((h) => h.index).join(' / ')}: ` +
      fit0.hypotheses.map((h) => h.top_candidates.find(([c]) => c === id)[1].toFixed(3)).join(' / ');
    const got = await page.evaluate((cid) => {
      const el = document.querySelector(`#ranked li[data-id="${cid}"] .under`);
      return el && !el.hidden ? el.textContent : null;
    }, id);
    check(got && got.startsWith(want), `candidate ${id}: the list says ${JSON.stringify(got)}, expected "${want}"`);
  }
  const h0 = fit0.hypotheses.find((h) => h.index === fit0.chosen);
  await detailOf(h0);
  check(await page.isDisabled('#tf-use'), 'Re-plan with the hypothesis this plan already uses is enabled');
  const h1 = fit0.hypotheses.find((h) => h.index === 1);
  await page.click('#hyps .hyp[data-index="1"]');
  await cameraShows(page, 'hypothesis-1');
  await detailOf(h1);
  await page.keyboard.press('h');  // H: the next one
  const next = fit0.hypotheses[(fit0.hypotheses.findIndex((h) => h.index === 1) + 1) % fit0.hypotheses.length];
  await cameraShows(page, next.index === fit0.chosen ? 'plan' : `hypothesis-${next.index}`);
  await detailOf(next);
  await oneScreen(page);
  await page.screenshot({ path: path.join(ctx.out, 'template-fit-1366x768.png') });

  step('template fit: B marks the person; Esc drops a box being dragged, then leaves marking');
  await page.keyboard.press('b');
  check(await page.evaluate(() => document.getElementById('camera-panel').classList.contains('marking')), 'B did not start marking');
  await cameraShows(page, 'camera');
  const [bx0, by0, bx1, by1] = ctx.dragBox;
  let a = await capturePxOnScreen(page, ctx.capture, bx0, by0);
  let b = await capturePxOnScreen(page, ctx.capture, bx1, by1);
  await page.mouse.move(a.x, a.y);
  await page.mouse.down();
  await page.mouse.move((a.x + b.x) / 2, (a.y + b.y) / 2, { steps: 3 });
  await page.keyboard.press('Escape');
  await page.mouse.move(b.x, b.y, { steps: 3 });
  await page.mouse.up();
  check(await page.evaluate(() => window.oanbv.state.tf.mark === null && window.oanbv.state.tf.marking),
        `Esc during the drag: ${JSON.stringify(await page.evaluate(() => window.oanbv.state.tf))}`);
  check(await page.isDisabled('#mark-replan'), 'Re-plan with this person is enabled with nothing marked');
  await page.keyboard.press('Escape');
  check(!(await page.evaluate(() => window.oanbv.state.tf.marking)), 'Esc did not leave marking');
  check(posted.length === 0, `the page posted ${JSON.stringify(posted)}`);

  step('template fit: drag a box around the true person and re-plan with it');
  await page.click('#mark-start');
  await cameraShows(page, 'camera');
  a = await capturePxOnScreen(page, ctx.capture, bx0, by0);
  b = await capturePxOnScreen(page, ctx.capture, bx1, by1);
  await page.mouse.move(a.x, a.y);
  await page.mouse.down();
  await page.mouse.move((a.x + b.x) / 2, (a.y + b.y) / 2, { steps: 4 });
  await page.mouse.move(b.x, b.y, { steps: 4 });
  await page.mouse.up();
  const marked = await page.evaluate(() => window.oanbv.state.tf.mark);
  check(marked && marked.box && near(marked.box, ctx.dragBox, BOX_TOLERANCE_PX),
        `the page marked ${JSON.stringify(marked)}, the mouse dragged ${ctx.dragBox}`);
  check((await text(page, '#mark-info')).startsWith(`box (${marked.box[0]}, ${marked.box[1]})-(${marked.box[2]}, ${marked.box[3]})`),
        `the page does not say which box: ${await text(page, '#mark-info')}`);
  await page.screenshot({ path: path.join(ctx.out, 'template-fit-box.png') });
  check(await page.inputValue('#reason') === '', 'the reason box is not empty');
  await page.click('#mark-replan');
  const replanId = await stored(page);
  check(posted.length === 1 && posted[0].action === 'replan' && posted[0].person && near(posted[0].person.box, marked.box, 0) &&
        posted[0].hypothesis === undefined, `the page posted ${JSON.stringify(posted)}`);
  const replan = (await planOf(ctx, row0)).decision_list.find((d) => d.id === replanId);
  const boxText = `box (${marked.box[0]}, ${marked.box[1]})-(${marked.box[2]}, ${marked.box[3]})`;
  check(replan && replan.action === 'replan' && replan.reason === `operator marked the person: ${boxText}`,
        `stored ${JSON.stringify(replan)}`);
  check(!(await page.evaluate(() => window.oanbv.state.tf.marking)), 'the page is still marking after the re-plan');

  step('template fit: the new plan used the operator\'s box');
  const row1 = await loadReplanned(ctx, page, row0);
  const plan1 = await planOf(ctx, row1);
  const fit1 = plan1.plan_json.template_fit;
  check(fit1 && fit1.person.provider === 'operator box', `plan ${row1}'s person: ${JSON.stringify(fit1 && fit1.person)}`);
  check(Array.isArray(fit1.person.box) && near(fit1.person.box, ctx.dragBox, BOX_TOLERANCE_PX),
        `plan ${row1} used the box ${fit1.person.box}, the mouse dragged ${ctx.dragBox}`);
  const hint = plan1.plan_json.extraction_options.person_hint;
  check(hint && near(hint.box, marked.box, 0), `plan ${row1} records the hint ${JSON.stringify(hint)}`);
  check((await text(page, '#tf-summary')).includes('operator box'), `the page does not say the person came from the operator's box`);
  check(await page.getAttribute('#state', 'data-state') === 'pending', 'the new plan is not pending');

  step('template fit: approve the new plan with the page\'s button');
  await page.click('#approve');
  const approveId = await stored(page);
  const decisions1 = (await planOf(ctx, row1)).decision_list;
  check(decisions1.length === 1 && decisions1[0].id === approveId && decisions1[0].action === 'approve' &&
        decisions1[0].candidate_id === plan1.plan_json.recommended_id,
        `stored ${JSON.stringify(decisions1.map((d) => [d.id, d.action, d.candidate_id]))}, ` +
        `not an approve of the recommended candidate ${plan1.plan_json.recommended_id}`);
  const goal = await ctx.srv.api(`/api/plans/${row1}/goal`);
  check(goal.candidate_id === plan1.plan_json.recommended_id && goal.recommended === true, `goal ${JSON.stringify(goal)}`);
  await page.waitForFunction(() => document.getElementById('state').dataset.state === 'approved', null, { timeout: 15000 });

  step('template fit: pick hypothesis 1 and re-plan with it');
  check(fit1.hypotheses.some((h) => h.index === 1), `plan ${row1} has no hypothesis 1`);
  const p1 = fit1.hypotheses.find((h) => h.index === 1);
  if (fit1.chosen === 1) fail(`plan ${row1} already uses hypothesis 1`);
  await page.click('#hyps .hyp[data-index="1"]');
  await cameraShows(page, 'hypothesis-1');
  check(!(await page.isDisabled('#tf-use')), 'Re-plan with hypothesis 1 is disabled');
  await page.click('#tf-use');
  const pickId = await stored(page);
  const last = posted[posted.length - 1];
  check(last.action === 'replan' && last.hypothesis === 1 && last.person === undefined, `the page posted ${JSON.stringify(last)}`);
  const pick = (await planOf(ctx, row1)).decision_list.find((d) => d.id === pickId);
  check(pick && pick.action === 'replan' && pick.reason === `operator picked hypothesis 1 (${p1.preset})`,
        `stored ${JSON.stringify(pick)}`);
  const row2 = await loadReplanned(ctx, page, row1);
  const plan2 = await planOf(ctx, row2);
  check(plan2.plan_json.template_fit && plan2.plan_json.template_fit.chosen === 1,
        `plan ${row2}: template_fit.chosen is ${plan2.plan_json.template_fit && plan2.plan_json.template_fit.chosen}`);
  check(plan2.plan_json.extraction_options.template_hypothesis === 1,
        `plan ${row2} records template_hypothesis ${plan2.plan_json.extraction_options.template_hypothesis}`);
  if (plan2.plan_json.template_fit.person.provider !== 'operator box') {
    log(`note: plan ${row2} (hypothesis 1 of plan ${row1}) found the person by ` +
        `"${plan2.plan_json.template_fit.person.provider}", not the operator's box of plan ${row1}`);
  }
  check(await page.getAttribute('#hyps .hyp.chosen', 'data-index') === '1', 'the page does not mark hypothesis 1 as used');
  check((await text(page, '#tf-detail')).startsWith('Hypothesis 1 ('), 'the page does not show hypothesis 1 first');

  step('template fit: click points on the person and re-plan with them');
  await page.keyboard.press('b');
  await cameraShows(page, 'camera');
  const cx = Math.round((bx0 + bx1) / 2);
  const clicks = [[cx, Math.round(by0 + 0.3 * (by1 - by0))], [cx, Math.round(by0 + 0.5 * (by1 - by0))],
                  [cx, Math.round(by0 + 0.7 * (by1 - by0))]];
  for (const [u, v] of clicks) {
    const at = await capturePxOnScreen(page, ctx.capture, u, v);
    await page.mouse.click(at.x, at.y);
  }
  const pts = await page.evaluate(() => window.oanbv.state.tf.mark);
  check(pts && pts.points && pts.points.length === 3 && pts.points.every((q, i) => near(q, clicks[i], BOX_TOLERANCE_PX)),
        `the page marked ${JSON.stringify(pts)}, the mouse clicked ${JSON.stringify(clicks)}`);
  await page.click('#mark-replan');
  await stored(page);
  const lastPoints = posted[posted.length - 1];
  check(lastPoints.person && lastPoints.person.points && lastPoints.person.points.length === 3,
        `the page posted ${JSON.stringify(lastPoints)}`);
  const row3 = await loadReplanned(ctx, page, row2);
  const fit3 = (await planOf(ctx, row3)).plan_json.template_fit;
  check(fit3 && fit3.person.provider === 'operator clicks', `plan ${row3}'s person: ${JSON.stringify(fit3 && fit3.person)}`);

  step('template fit: a box on the sky (no depth) makes no plan, and the page says why');
  await page.keyboard.press('b');
  await cameraShows(page, 'camera');
  a = await capturePxOnScreen(page, ctx.capture, 195, 4);
  b = await capturePxOnScreen(page, ctx.capture, 250, 40);
  await page.mouse.move(a.x, a.y);
  await page.mouse.down();
  await page.mouse.move(b.x, b.y, { steps: 6 });
  await page.mouse.up();
  check(near((await page.evaluate(() => window.oanbv.state.tf.mark)).box, [195, 4, 250, 40], BOX_TOLERANCE_PX),
        'the sky box was not marked');
  p.allow(/status of 400/);  // the refusal is the point of this step
  await page.click('#mark-replan');
  await page.waitForFunction(() => /NOT stored/.test(document.getElementById('message').textContent), null,
                             { timeout: 60000 }).catch(async () => fail(`the page says: ${await text(page, '#message')}`));
  p.allow(null);
  log(`sky box: ${await text(page, '#message')}`);
  check((await ctx.srv.api('/api/state')).current_plan === row3, 'a plan was made from a box on the sky');
  // Refused before anything was stored: no decision, the plan still pending.
  const sky = await ctx.srv.api(`/api/plans/${row3}/decisions`);
  check(sky.decision_list.length === 0 && sky.state === 'pending',
        `a box on the sky was stored: ${JSON.stringify({ state: sky.state, decisions: sky.decision_list })}`);

  step('template fit: a plan with a mesh estimate shows none of it');
  const rowMesh = await ctx.srv.submit(ctx.withEstimate);
  await page.waitForFunction((r) => document.getElementById('load-current')?.dataset.plan === String(r), rowMesh,
                             { timeout: 15000 });
  await page.click('#load-current');
  await page.waitForFunction((r) => window.oanbv.state.planRow === r, rowMesh, { timeout: 15000 });
  await settle(page);
  check((await planOf(ctx, rowMesh)).plan_json.template_fit === null, `plan ${rowMesh} of the capture with an estimate is a template fit`);
  check(!(await page.isVisible('#hyps')) && !(await page.isVisible('#template-fit')),
        'the template-fit controls show on a plan with a mesh estimate');
  await page.keyboard.press('b');
  check(!(await page.evaluate(() => window.oanbv.state.tf.marking)), 'B started marking on a plan with a mesh estimate');
  check(/mesh estimate/.test(await text(page, '#message')), `B did not say why: ${await text(page, '#message')}`);
  check((await planOf(ctx, rowMesh)).decision_list.length === 0, 'a decision was stored on the plan with an estimate');
  noErrors(p);
}
