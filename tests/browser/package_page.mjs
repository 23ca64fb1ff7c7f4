// The operator page of an installed `oanbv serve` (scripts/test-package.sh
// starts it from the unpacked .deb): Chromium opens the printed URL, the
// plan settles, the 3D view (three.js served from the package's share
// directory) draws frames on its canvas, and the page logs no error.
//
//   node tests/browser/package_page.mjs --url URL --oanbv PREFIX/usr/bin/oanbv --out DIR
//
// Only the browser comes from the source tree (playwright-core); the page
// and three.js come from the server. Without Chromium or playwright-core it
// prints SKIPPED (exit 0), or fails under CI=true (harness.mjs).
import fs from 'node:fs';
import path from 'node:path';
import { check, launch, loadChromium, log, newPage, outRoot, settle, step } from './harness.mjs';

const i = process.argv.indexOf('--url');
const url = i > 0 ? process.argv[i + 1] : '';
const chromium = await loadChromium();
let browser = null;
try {
  check(/^http:\/\/\S+\?token=/.test(url || ''), `--url with the printed page URL is required, got '${url}'`);
  fs.mkdirSync(outRoot, { recursive: true });
  step('page');
  browser = await launch(chromium);
  const p = await newPage(browser, { width: 1400, height: 1000 });
  const vendor = [];
  p.page.on('response', (r) => { if (r.url().includes('/vendor/three/')) vendor.push(`${r.status()} ${r.url()}`); });
  await p.page.goto(url);
  await settle(p.page);
  check(await p.page.getAttribute('meta[name="oanbv-three"]', 'content') === 'true',
        'the page says three.js is not available');
  step('3D view');
  await p.page.click('#show-3d');
  await p.page.waitForFunction(() => window.oanbv.frames() > 0, null, { timeout: 30000 });
  const box = await p.page.locator('#view3d canvas').boundingBox();
  check(box && box.width > 100 && box.height > 100, `the 3D view's canvas is not shown (${JSON.stringify(box)})`);
  const note = (await p.page.textContent('#view3d-note')).trim();
  check(note === '', `the 3D view says: ${note}`);
  check(vendor.length >= 2 && vendor.every((v) => v.startsWith('200 ')),
        `three.js modules: ${JSON.stringify(vendor)}`);
  const shot = path.join(outRoot, 'package-3d.png');
  await p.page.screenshot({ path: shot });
  check(p.errors.length === 0, `the page logged errors: ${p.errors.join(' | ')}`);
  log(`3D view drawn (${await p.page.evaluate(() => window.oanbv.frames())} frames; ${vendor.length} three.js modules); ${shot}`);
  console.log('PASSED: package page with its 3D view');
} catch (e) {
  console.error(`FAILED: ${e.message}`);
  process.exitCode = 1;
} finally {
  if (browser) await browser.close();
}
