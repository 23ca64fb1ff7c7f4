// What the browser tests share: the arguments, the Chromium / playwright-core
// check (missing: SKIPPED, or FAILED under CI=true), a simulated capture, a
// real `oanbv serve` on loopback with the URL and token it prints, and a
// Chromium page that records its errors.
import { spawn, execFileSync } from 'node:child_process';
import fs from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
export const root = path.resolve(here, '../..');
const arg = (name, fallback) => {
  const i = process.argv.indexOf(name);
  return i > 0 && i + 1 < process.argv.length ? process.argv[i + 1] : fallback;
};
export const oanbv = path.resolve(arg('--oanbv', path.join(root, 'build/bin/oanbv')));
export const outRoot = path.resolve(arg('--out', path.join(root, 'build/test-output/browser')));
export const only = arg('--only', '');  // run one suite: "e2e", "operator" or "template_fit"
const CHROMIUM = '/usr/bin/chromium';
const PLAYWRIGHT = path.join(root, 'node_modules/playwright-core/index.mjs');

// Exits (0 with SKIPPED, or 1 under CI) when the browser cannot run.
export async function loadChromium() {
  const missing = [CHROMIUM, PLAYWRIGHT].filter((p) => !fs.existsSync(p));
  if (missing.length) {
    const needs = `browser e2e needs ${CHROMIUM} (Debian package chromium) and ` +
                  `node_modules/playwright-core (npm install at the repo root); missing: ${missing.join(', ')}`;
    if (/^(true|1)$/i.test(process.env.CI || '')) {
      // Not the skip word: CTest's SKIP_REGULAR_EXPRESSION must not match a CI failure.
      console.error(`FAILED: under CI the browser test must run; ${needs}`);
      process.exit(1);
    }
    console.log(`SKIPPED: ${needs}`);
    process.exit(0);
  }
  if (!fs.existsSync(oanbv)) {
    console.error(`FAILED: no oanbv binary at ${oanbv}`);
    process.exit(1);
  }
  return (await import(PLAYWRIGHT)).chromium;
}

export const log = (...a) => console.log('e2e:', ...a);

export class Failure extends Error {}
let currentStep = 'start';
export function step(name) { currentStep = name; log(`-- ${name}`); }
export function fail(message) { throw new Failure(`${currentStep}: ${message}`); }
export function check(cond, message) { if (!cond) fail(message); }

export async function waitFor(fn, what, ms = 30000) {
  const t0 = Date.now();
  for (;;) {
    const v = await fn();
    if (v) return v;
    if (Date.now() - t0 > ms) fail(`timed out waiting for ${what}`);
    await new Promise((r) => setTimeout(r, 50));
  }
}

// A capture: the simulator's occluded-person scene, else the analytic fixture.
export function makeCapture(dir, work) {
  try {
    execFileSync(oanbv, ['simulate', '--out', dir, '--width', '320', '--height', '240', '--seed', '3',
                         '--quiet', '--overwrite'], { stdio: 'pipe' });
    return 'simulate';
  } catch (e) {
    log(`simulate failed (${String(e.stderr || e.message).trim().split('\n').pop()}); using the demo fixture`);
    const demo = path.join(work, 'demo');
    execFileSync(oanbv, ['demo', '--out', demo, '--headless'], { stdio: 'pipe' });
    fs.cpSync(path.join(demo, 'capture'), dir, { recursive: true });
    return 'fixture';
  }
}

// `oanbv serve` on a free port with its own database under `work`; resolves
// once it printed the operator page's URL.
export async function startServer(work, out, extra = []) {
  const captures = path.join(work, 'captures');
  fs.mkdirSync(captures, { recursive: true });
  const portFile = path.join(work, 'port');
  const server = spawn(oanbv, ['serve', '--port', '0', '--port-file', portFile, '--db', path.join(work, 'sessions.db'),
                               '--captures', captures, '--positions', '30', '--pitches', '6',
                               '--mission', 'e2e', '--session', 'browser', ...extra],
                       { stdio: ['ignore', 'pipe', 'pipe'] });
  const serverLog = fs.createWriteStream(path.join(out, 'server.log'));
  server.stdout.pipe(serverLog);
  server.stderr.pipe(serverLog);
  let printed = '';
  server.stdout.on('data', (d) => { printed += d; });
  const pageUrl = await waitFor(() => (printed.match(/operator page at (http:\/\/\S+)/) || [])[1],
                                'the URL printed by oanbv serve', 20000);
  const url = new URL(pageUrl);
  const token = url.searchParams.get('token');
  check(/^[0-9a-f]{32,}$/.test(token || ''), `the printed URL carries no token: ${pageUrl}`);
  const base = url.origin;
  const auth = { Authorization: `Bearer ${token}` };
  const api = async (p, body) => {
    const r = await fetch(base + p, body ? { method: 'POST', body: JSON.stringify(body),
                                             headers: { 'Content-Type': 'application/json', ...auth } }
                                         : { headers: auth });
    const j = await r.json();
    if (!r.ok) fail(`${p} -> ${r.status}: ${j.error}`);
    return j;
  };
  // Submits a capture directory and returns its plan row once planned
  // (polling the job when the server could not wait for it: all its
  // waiting slots may be held by open pages' long-polls).
  const submit = async (dir) => {
    const r = await api('/api/captures', { capture_dir: dir });
    if (r.plan && r.plan.plan) return r.plan.plan;
    const id = r.job;
    const job = await waitFor(async () => {
      const j = await api(`/api/jobs/${id}`);
      if (j.state === 'failed') fail(`planning ${dir} failed: ${j.error}`);
      return j.state === 'done' ? j : null;
    }, `the plan of ${dir}`, 120000);
    return job.plan;
  };
  const stop = async () => {
    server.kill('SIGTERM');
    await new Promise((r) => { server.once('exit', r); setTimeout(r, 3000); });
  };
  return { server, pageUrl, token, base, auth, api, submit, captures, stop };
}

export const CHROMIUM_ARGS = ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
                              '--disable-background-networking', '--disable-component-update', '--disable-sync',
                              '--enable-unsafe-swiftshader', '--use-angle=swiftshader'];

export async function launch(chromium) {
  return chromium.launch({ executablePath: CHROMIUM, args: CHROMIUM_ARGS });
}

// A page that collects its errors (`errors`); `allow(re)` excuses console
// errors matching re while a step provokes them on purpose.
export async function newPage(browser, viewport) {
  const context = await browser.newContext({ viewport });
  const page = await context.newPage();
  const errors = [];
  let allowed = null;
  page.on('pageerror', (e) => errors.push(e.message));
  page.on('console', (m) => {
    if (m.type() !== 'error') return;
    if (allowed && allowed.test(m.text())) return;
    errors.push('console: ' + m.text());
  });
  return { context, page, errors, allow(re) { allowed = re; } };
}

// The operator page's state has settled: a plan shown with its scene, state
// and the ranking of the last weights sent.
export async function settle(page) {
  await page.waitForFunction(() => {
    const st = window.oanbv.state;
    return st.planRow !== null && st.scene !== null && st.ps && st.rankSeq > 0 && !st.rankDue &&
      st.rankShown === st.rankSeq && document.querySelector('#ranked li');
  }, null, { timeout: 30000 });
}

// A page (newPage) on the operator page of ctx.srv as `operator`, settled.
export async function openPage(ctx, viewport = { width: 1920, height: 1080 }, operator = 'op') {
  const p = await newPage(ctx.browser, viewport);
  await p.page.addInitScript((name) => { localStorage.setItem('oanbv.operator', name); }, operator);
  await p.page.goto(ctx.srv.pageUrl);
  await settle(p.page);
  return p;
}

// An element's text, trimmed.
export const text = (page, sel) => page.textContent(sel).then((t) => (t || '').trim());
