// Browser test of the radbake page, end to end against a real daemon.
//
//   RADBAKE_SERVER_BIN=.../radbake-server RADBAKE_WEB_DIR=web/dist node web/test/page.test.mjs
//
// Env: RADBAKE_SERVER_BIN  the daemon to start (required unless RADBAKE_URL is set)
//      RADBAKE_WEB_DIR     the built page, passed as --web-dir
//      RADBAKE_URL         test an already running daemon instead of starting one
//      RADBAKE_SCENE       default: ../../scenes/cornell_box.glb from this file
//      CHROMIUM            default: /usr/bin/chromium
//      RADBAKE_ARTIFACTS   screenshots, default: web/test-artifacts
//
// Plain Node and node:assert: each step throws with a message saying what
// the page failed to show, with the page's own state attached. Exit 0 on
// success, 1 on failure.

import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { mkdtemp, mkdir, readFile, rm } from 'node:fs/promises';
import { tmpdir } from 'node:os';
import { dirname, join, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';

const here = dirname(fileURLToPath(import.meta.url));
const SCENE = resolve(process.env.RADBAKE_SCENE || join(here, '../../scenes/cornell_box.glb'));
const CHROMIUM = process.env.CHROMIUM || '/usr/bin/chromium';
const ARTIFACTS = resolve(process.env.RADBAKE_ARTIFACTS || join(here, '../test-artifacts'));
// Generous: a sanitizer or debug build of the daemon bakes several times slower.
const HARD_LIMIT_MS = 600_000;

// Bake settings for the first job: long enough (tens of seconds on lavapipe)
// that the stream can be dropped and resumed while it runs, short enough for
// the test to finish in about two minutes. (The page sends a fresh
// Idempotency-Key per submission, so an earlier run's job on a shared daemon,
// RADBAKE_URL mode, is never handed back.)
const RUN_TAG = `${Date.now() % 100000}`;
const BAKE_SETTINGS = ['lightmap.resolution=128', 'solver.stop_residual=0.02'].join('\n');
// World points on the Cornell box floor (y = 0), found by tracing the light
// (x 0.213..0.343, z 0.227..0.332 at y 0.548) past the two blocks: LIT sees
// the whole light, SHADOW is in the short block's umbra, in front of it as
// seen through the open z = 0 side.
const FLOOR_LIT = [0.40, 0.0005, 0.05];
const FLOOR_SHADOW = [0.12, 0.0005, 0.03];

const t0 = Date.now();
const log = (msg) => console.log(`[${((Date.now() - t0) / 1000).toFixed(1).padStart(5)} s] ${msg}`);

let daemon = null;
let daemonStderr = '';
let browser = null;
let dataDir = null;
let page = null;

async function startDaemon() {
  const bin = process.env.RADBAKE_SERVER_BIN;
  const webDir = process.env.RADBAKE_WEB_DIR;
  assert.ok(bin, 'RADBAKE_SERVER_BIN must name radbake-server (or set RADBAKE_URL)');
  assert.ok(webDir, 'RADBAKE_WEB_DIR must name the built page (node web/build.mjs DIR)');
  dataDir = await mkdtemp(join(tmpdir(), 'radbake-web-test-'));
  const args = ['serve', '--listen', '127.0.0.1:0', '--data-dir', dataDir, '--web-dir', resolve(webDir), '--vulkan-validation'];
  log(`starting ${bin} ${args.join(' ')}`);
  daemon = spawn(bin, args, { stdio: ['ignore', 'pipe', 'pipe'] });
  daemon.stderr.setEncoding('utf8');
  let partial = '';
  daemon.stderr.on('data', (d) => {
    daemonStderr += d;
    // Echo whole lines, marked, so they stand out in the test's log.
    const lines = (partial + d).split('\n');
    partial = lines.pop();
    for (const l of lines) process.stderr.write(`  daemon stderr: ${l}\n`);
  });
  return new Promise((resolveUrl, reject) => {
    let out = '';
    const timer = setTimeout(() => reject(new Error(`daemon did not print "listening on" within 30 s; stdout: ${out}`)), 30_000);
    daemon.stdout.setEncoding('utf8');
    daemon.stdout.on('data', (d) => {
      out += d;
      const m = /listening on (http:\/\/\S+)/.exec(out);
      if (m) {
        clearTimeout(timer);
        resolveUrl(m[1].replace(/\/$/, ''));
      }
    });
    daemon.on('error', (e) => {
      clearTimeout(timer);
      reject(new Error(`cannot start the daemon ${bin}: ${e.message}`));
    });
    daemon.on('exit', (code, sig) => {
      clearTimeout(timer);
      reject(new Error(`daemon exited early (code ${code}, signal ${sig}); stderr:\n${daemonStderr}`));
    });
  });
}

function checkValidation() {
  const lines = daemonStderr.split('\n').filter((l) => l.includes('vulkan validation:'));
  assert.equal(lines.length, 0, `the daemon printed Vulkan validation messages:\n${lines.slice(0, 10).join('\n')}`);
}

const state = () => page.evaluate(() => window.radbake.state());

/** Polls the page's state until pred(state) holds; fails with `what` and the last state. */
async function waitState(what, pred, timeoutMs = 30_000) {
  const end = Date.now() + timeoutMs;
  let s;
  for (;;) {
    checkValidation();
    s = await state();
    if (pred(s)) return s;
    if (Date.now() > end) break;
    await new Promise((r) => setTimeout(r, 100));
  }
  throw new Error(`timed out after ${timeoutMs / 1000} s waiting for: ${what}\npage state: ${JSON.stringify(s, null, 1)}`);
}

let shot = 0;
async function screenshot(name) {
  shot++;
  const file = join(ARTIFACTS, `${String(shot).padStart(2, '0')}-${name}.png`);
  await page.screenshot({ path: file, fullPage: true });
  log(`screenshot ${file}`);
}

async function upload(file, settings, name) {
  await page.setInputFiles('#scene-file', file);
  await page.selectOption('#quality', 'preview');
  await page.fill('#extra-settings', settings);
  await page.fill('#job-name', name);
  await page.click('#submit-btn');
}

/** Mean luminance (0..255) of small windows around world points in the 3D view, plus whole-canvas stats. */
async function viewerSamples(points, half = 3) {
  return page.evaluate(async ({ points, half }) => {
    // Two animation frames: any pending texture upload has been drawn.
    await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
    const c = document.querySelector('#viewer-canvas');
    const tmp = document.createElement('canvas');
    tmp.width = c.width;
    tmp.height = c.height;
    const g = tmp.getContext('2d', { willReadFrequently: true });
    g.drawImage(c, 0, 0);
    const lum = (d, i) => 0.2126 * d[i] + 0.7152 * d[i + 1] + 0.0722 * d[i + 2];
    const all = g.getImageData(0, 0, c.width, c.height).data;
    let sum = 0;
    let sum2 = 0;
    const n = all.length / 4;
    for (let i = 0; i < all.length; i += 4) {
      const l = lum(all, i);
      sum += l;
      sum2 += l * l;
    }
    const mean = sum / n;
    const samples = points.map((p) => {
      const q = window.radbake.project(p[0], p[1], p[2]);
      const x0 = Math.round(q.x) - half;
      const y0 = Math.round(q.y) - half;
      const d = g.getImageData(x0, y0, 2 * half + 1, 2 * half + 1).data;
      let s = 0;
      for (let i = 0; i < d.length; i += 4) s += lum(d, i);
      return { at: q, mean: s / (d.length / 4) };
    });
    return { width: c.width, height: c.height, mean, std: Math.sqrt(Math.max(0, sum2 / n - mean * mean)), samples };
  }, { points, half });
}

async function checkLitScene(label) {
  const v = await viewerSamples([FLOOR_LIT, FLOOR_SHADOW]);
  const [lit, shadow] = v.samples;
  log(`${label}: 3D canvas ${v.width}x${v.height} mean ${v.mean.toFixed(1)} std ${v.std.toFixed(1)}; ` +
    `floor lit ${lit.mean.toFixed(1)} at (${lit.at.x.toFixed(0)}, ${lit.at.y.toFixed(0)}), ` +
    `shadow ${shadow.mean.toFixed(1)} at (${shadow.at.x.toFixed(0)}, ${shadow.at.y.toFixed(0)})`);
  assert.ok(lit.at.inView && shadow.at.inView, `${label}: the floor points are outside the camera's view: ${JSON.stringify(v.samples)}`);
  assert.ok(v.std > 5 && v.mean > 5, `${label}: the 3D canvas looks blank (mean ${v.mean}, std ${v.std})`);
  assert.ok(lit.mean > 20, `${label}: the lit floor is dark (${lit.mean})`);
  assert.ok(lit.mean > shadow.mean * 1.5 + 5,
    `${label}: the lit floor (${lit.mean.toFixed(1)}) is not clearly brighter than the floor in the short block's shadow (${shadow.mean.toFixed(1)})`);
  return { lit: lit.mean, shadow: shadow.mean };
}

async function atlasStats() {
  return page.evaluate(() => {
    const c = document.querySelector('#atlas-canvas');
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let lit = 0;
    for (let i = 0; i < d.length; i += 4) if (d[i] + d[i + 1] + d[i + 2] > 30) lit++;
    return { width: c.width, height: c.height, litFraction: lit / (d.length / 4) };
  });
}

async function main() {
  await mkdir(ARTIFACTS, { recursive: true });
  const base = process.env.RADBAKE_URL ? process.env.RADBAKE_URL.replace(/\/$/, '') : await startDaemon();
  log(`daemon at ${base}`);

  browser = await chromium.launch({
    executablePath: CHROMIUM,
    headless: true,
    args: ['--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--no-sandbox'],
  });
  const context = await browser.newContext({ viewport: { width: 1400, height: 1000 }, acceptDownloads: true });
  page = await context.newPage();
  const pageErrors = [];
  page.on('pageerror', (e) => pageErrors.push(e.message));
  page.on('console', (m) => {
    // 404s are expected: layout.glb is polled until the bake has built its atlas.
    if ((m.type() === 'error' || m.type() === 'warning') && !/status of 404/.test(m.text())) log(`page console ${m.type()}: ${m.text()}`);
  });

  await page.goto(`${base}/`);
  const webgl2 = await page.evaluate(() => !!document.createElement('canvas').getContext('webgl2'));
  assert.ok(webgl2, 'WebGL2 is not available in this Chromium (SwiftShader flags?)');
  await page.waitForFunction(() => window.radbake && window.radbake.state().jobsPolls > 0, null, { timeout: 10_000 });

  // 1. Upload the Cornell box; the page selects the new job.
  await upload(SCENE, BAKE_SETTINGS, `cornell-${RUN_TAG}`);
  let s = await waitState('the uploaded job to be selected', (st) => !!st.selectedJobId, 15_000);
  const jobId = s.selectedJobId;
  log(`job ${jobId} submitted (${s.jobState})`);
  await screenshot('uploaded');

  // 2. Progress reaches the chart, preview frames reach the atlas.
  s = await waitState('progress events and 2 preview frames', (st) => st.chartPoints >= 3 && st.framesApplied >= 2, 60_000);
  const points1 = s.chartPoints;
  s = await waitState('the chart to grow', (st) => st.chartPoints > points1, 20_000);
  const atlas = await atlasStats();
  log(`baking: ${s.progressEvents} progress events, ${s.chartPoints} chart points, ${s.framesReceived} frames, residual ${s.lastResidual.toExponential(2)}; atlas ${atlas.width}x${atlas.height}, ${(atlas.litFraction * 100).toFixed(0)}% non-black`);
  assert.ok(atlas.litFraction > 0.1, `the atlas canvas is (nearly) blank: ${JSON.stringify(atlas)}`);
  assert.equal(s.jobState, 'RUNNING', 'the bake should still be running (settings too fast for this machine?)');
  await screenshot('baking');

  // 3. A forced stream drop shows the banner, reconnects and keeps updating.
  const before = s;
  await page.evaluate(() => window.radbake.dropStream());
  await page.waitForFunction(() => document.querySelector('#job-banner').textContent.includes('stream dropped, reconnecting'), null, { timeout: 5_000, polling: 'raf' })
    .catch(() => { throw new Error('no "stream dropped" banner after dropStream()'); });
  await screenshot('stream-dropped');
  s = await waitState('the stream to reconnect and deliver progress and frames again',
    (st) => st.streamDrops === before.streamDrops + 1 && st.streamConnects > before.streamConnects &&
      (st.streamState === 'open' || st.streamState === 'ended') &&
      st.progressEvents > before.progressEvents + 2 && st.framesReceived > before.framesReceived &&
      !st.banners.some((b) => b.includes('stream dropped')), 30_000);
  await page.waitForFunction(() => !document.querySelector('#job-banner').textContent.includes('stream dropped'), null, { timeout: 5_000 })
    .catch(() => { throw new Error('the "stream dropped" banner stayed on the page after reconnecting'); });
  log(`reconnected: ${s.streamConnects} connections, progress ${before.progressEvents} -> ${s.progressEvents}, frames ${before.framesReceived} -> ${s.framesReceived}`);
  await screenshot('reconnected');

  // 4. The 3D view shows the lit scene from the live lightmap.
  s = await waitState('layout.glb loaded and a lightmap applied', (st) => st.layoutLoaded && st.lightmapSource, 30_000);
  log(`3D view: ${s.meshes} meshes from ${s.layoutSource}, looking in from ${s.openSide}, lightmap ${s.lightmapSource}`);
  assert.equal(s.meshesWithoutUv1, 0, 'some meshes of layout.glb have no TEXCOORD_1');
  const live = await checkLitScene(`live (${s.lightmapSource}, iteration ${s.lastFrame?.iteration})`);
  await screenshot('viewer-live');

  // 5. A second job (queued behind the first) is cancelled from the page.
  await upload(SCENE, BAKE_SETTINGS.replace('resolution=128', 'resolution=64'), `cancel-me-${RUN_TAG}`);
  s = await waitState('the second job to be selected', (st) => st.selectedJobId && st.selectedJobId !== jobId && st.jobState, 15_000);
  const job2 = s.selectedJobId;
  log(`job ${job2} submitted (${s.jobState}); cancelling it`);
  await page.waitForSelector('#cancel-btn:not([disabled])', { timeout: 10_000 });
  await page.click('#cancel-btn');
  s = await waitState('the second job to be CANCELLED', (st) => st.jobState === 'CANCELLED' &&
    st.jobs.some((j) => j.id === job2 && j.state === 'CANCELLED'), 30_000);
  await screenshot('cancelled');

  // 6. Back to the first job: it finishes, the converged lightmap and the report are shown.
  await page.click(`#job-list tr[data-job-id="${jobId}"]:not(.sub)`);
  s = await waitState('the first job to finish with its report and final lightmap',
    (st) => st.selectedJobId === jobId && st.finished && st.reportLoaded && st.lightmapSource === 'final' && st.layoutLoaded, 300_000);
  log(`finished: ${s.jobState} at iteration ${s.lastIteration}, residual ${s.lastResidual.toExponential(2)}, ${s.chartPoints} chart points, ${s.effects} effects`);
  assert.ok(['CONVERGED', 'STOPPED'].includes(s.jobState), `the first job ended ${s.jobState}`);
  assert.ok(s.effects > 0, 'the effect plan is empty');
  const final = await checkLitScene('final (result/preview.png)');
  await screenshot('finished');

  // 7. Download a result through the page's link.
  const [download] = await Promise.all([
    page.waitForEvent('download', { timeout: 15_000 }),
    page.click('#results-links a[data-result="report.json"]'),
  ]);
  const saved = join(dataDir || tmpdir(), `download-${RUN_TAG}-report.json`);
  await download.saveAs(saved);
  const body = await readFile(saved, 'utf8');
  assert.ok(body.length > 0, 'the downloaded report.json is empty');
  const report = JSON.parse(body);
  assert.ok(report.energy_w && Array.isArray(report.effects), 'the downloaded report.json lacks energy_w/effects');
  log(`downloaded ${download.suggestedFilename()}: ${body.length} bytes, valid JSON`);

  // 8. A file that is not a GLB is refused, and the daemon's message is shown.
  await upload({ name: 'not-a-scene.glb', mimeType: 'model/gltf-binary', buffer: Buffer.from('this is not a glTF binary') },
    'lightmap.resolution=64', `bad-${RUN_TAG}`);
  await page.waitForSelector('#upload-message.error', { timeout: 15_000 });
  const msg = await page.textContent('#upload-message');
  log(`bad upload: "${msg}"`);
  assert.match(msg, /bad_scene/, 'the refusal does not show the API error code');
  assert.match(msg, /glTF|GLB|scene/i, 'the refusal does not show the API error message');
  await screenshot('bad-upload');

  // 9. A reload with the finished job in the URL shows it from its results
  // alone: no live stream to replay, the chart comes from report.json.
  await page.goto(`${base}/#job=${encodeURIComponent(jobId)}`);
  await page.reload();
  s = await waitState('the reloaded page to show the finished job from its results',
    (st) => st.selectedJobId === jobId && st.finished && st.reportLoaded && st.lightmapSource === 'final' &&
      st.layoutLoaded && st.chartPoints > 0, 30_000);
  log(`reloaded: ${s.chartPoints} chart points from report.json, stream ${s.streamState}`);
  const reloaded = await checkLitScene('after reload');
  await screenshot('reloaded');

  assert.deepEqual(pageErrors, [], `uncaught errors in the page: ${pageErrors.join('; ')}`);
  checkValidation();
  log(`PASS in ${((Date.now() - t0) / 1000).toFixed(1)} s; floor luminance lit/shadow: live ${live.lit.toFixed(1)}/${live.shadow.toFixed(1)}, final ${final.lit.toFixed(1)}/${final.shadow.toFixed(1)}, reloaded ${reloaded.lit.toFixed(1)}/${reloaded.shadow.toFixed(1)}`);
}

async function cleanup() {
  if (page) await page.screenshot({ path: join(ARTIFACTS, 'last.png'), fullPage: true }).catch(() => {});
  if (browser) await browser.close().catch(() => {});
  if (daemon && daemon.exitCode === null) {
    const exited = new Promise((r) => daemon.once('exit', r));
    daemon.kill('SIGTERM');
    const timer = setTimeout(() => daemon.kill('SIGKILL'), 10_000);
    await exited;
    clearTimeout(timer);
  }
  if (dataDir) await rm(dataDir, { recursive: true, force: true }).catch(() => {});
}

const watchdog = setTimeout(() => {
  console.error(`FAIL: the test ran over ${HARD_LIMIT_MS / 1000} s`);
  cleanup().finally(() => process.exit(1));
}, HARD_LIMIT_MS);

let failed = false;
try {
  await main();
} catch (e) {
  failed = true;
  console.error(`FAIL: ${e.message}`);
  if (e.stack) console.error(e.stack.split('\n').slice(1, 4).join('\n'));
} finally {
  await cleanup();
  clearTimeout(watchdog);
}
process.exit(failed ? 1 : 0);
