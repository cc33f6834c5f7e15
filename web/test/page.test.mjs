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
// Two scenarios, both run by default, each with a daemon of its own:
//   plain  the daemon without tokens: upload, live stream, drop and reconnect,
//          3D view, cancel, results, refusal, reload (RADBAKE_URL runs this
//          one against a daemon that is already running)
//   auth   a daemon started with --auth-token-file: the page asks for the
//          token, shows a wrong one's refusal, streams over ticketed
//          WebSockets, downloads with the header and keeps the token across
//          a reload (needs RADBAKE_SERVER_BIN; skipped with RADBAKE_URL alone)
// `--scenario=plain` or `--scenario=auth` runs only that one.
//
// Plain Node and node:assert: each step throws with a message saying what
// the page failed to show, with the page's own state attached. Exit 0 on
// success, 1 on failure.

import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import { createHash, randomBytes } from 'node:crypto';
import { mkdtemp, mkdir, readFile, rm, writeFile } from 'node:fs/promises';
import http from 'node:http';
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

const SCENARIOS = (() => {
  const arg = process.argv.slice(2).find((a) => a.startsWith('--scenario='));
  const only = arg ? arg.slice('--scenario='.length) : '';
  assert.ok(['', 'plain', 'auth'].includes(only), `unknown ${arg}: --scenario=plain or --scenario=auth`);
  return only ? [only] : ['plain', 'auth'];
})();

// Every daemon the test started ({name, proc, stderr, dataDir}), all checked for validation messages.
const daemons = [];
let browser = null;
let workDir = null; // downloads and the token file
let page = null;

async function startDaemon(name, extraArgs = []) {
  const bin = process.env.RADBAKE_SERVER_BIN;
  const webDir = process.env.RADBAKE_WEB_DIR;
  assert.ok(bin, 'RADBAKE_SERVER_BIN must name radbake-server (or set RADBAKE_URL)');
  assert.ok(webDir, 'RADBAKE_WEB_DIR must name the built page (node web/build.mjs DIR)');
  const d = { name, proc: null, stderr: '', dataDir: await mkdtemp(join(tmpdir(), `radbake-web-test-${name}-`)) };
  daemons.push(d);
  const args = ['serve', '--listen', '127.0.0.1:0', '--data-dir', d.dataDir, '--web-dir', resolve(webDir), '--vulkan-validation', ...extraArgs];
  log(`starting ${bin} ${args.join(' ')}`);
  const daemon = spawn(bin, args, { stdio: ['ignore', 'pipe', 'pipe'] });
  d.proc = daemon;
  daemon.stderr.setEncoding('utf8');
  let partial = '';
  daemon.stderr.on('data', (chunk) => {
    d.stderr += chunk;
    // Echo whole lines, marked, so they stand out in the test's log.
    const lines = (partial + chunk).split('\n');
    partial = lines.pop();
    for (const l of lines) process.stderr.write(`  ${name} daemon stderr: ${l}\n`);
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
      reject(new Error(`daemon exited early (code ${code}, signal ${sig}); stderr:\n${d.stderr}`));
    });
  });
}

function checkValidation() {
  for (const d of daemons) {
    const lines = d.stderr.split('\n').filter((l) => l.includes('vulkan validation:'));
    assert.equal(lines.length, 0, `the ${d.name} daemon printed Vulkan validation messages:\n${lines.slice(0, 10).join('\n')}`);
  }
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

/** A fresh browser context (its own sessionStorage) and page; uncaught page errors go to the returned list. */
async function newPage() {
  const context = await browser.newContext({ viewport: { width: 1400, height: 1000 }, acceptDownloads: true });
  page = await context.newPage();
  const pageErrors = [];
  page.on('pageerror', (e) => pageErrors.push(e.message));
  page.on('console', (m) => {
    // 404s are expected: layout.glb is polled until the bake has built its atlas; so are the
    // 401s of the auth scenario, which the page answers with its token prompt.
    if ((m.type() === 'error' || m.type() === 'warning') && !/status of 40[14]/.test(m.text())) log(`page console ${m.type()}: ${m.text()}`);
  });
  return { context, pageErrors };
}

async function main() {
  await mkdir(ARTIFACTS, { recursive: true });
  workDir = await mkdtemp(join(tmpdir(), 'radbake-web-test-'));
  browser = await chromium.launch({
    executablePath: CHROMIUM,
    headless: true,
    args: ['--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--no-sandbox'],
  });
  const passed = [];
  for (const name of SCENARIOS) {
    if (name === 'plain') await scenarioPlain();
    else if (!process.env.RADBAKE_SERVER_BIN) {
      log('auth scenario skipped: it starts a daemon of its own, which needs RADBAKE_SERVER_BIN');
      continue;
    } else await scenarioAuth();
    passed.push(name);
  }
  log(`PASS (${passed.join(', ')}) in ${((Date.now() - t0) / 1000).toFixed(1)} s`);
}

/** The daemon without tokens: everything the page does, through the page only. */
async function scenarioPlain() {
  const base = process.env.RADBAKE_URL ? process.env.RADBAKE_URL.replace(/\/$/, '') : await startDaemon('plain');
  log(`daemon at ${base}`);
  const { context, pageErrors } = await newPage();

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
  const saved = join(workDir, `download-${RUN_TAG}-report.json`);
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
  log(`plain: pass in ${((Date.now() - t0) / 1000).toFixed(1)} s; floor luminance lit/shadow: live ${live.lit.toFixed(1)}/${live.shadow.toFixed(1)}, final ${final.lit.toFixed(1)}/${final.shadow.toFixed(1)}, reloaded ${reloaded.lit.toFixed(1)}/${reloaded.shadow.toFixed(1)}`);
  await context.close();
}

// Bake settings for the auth scenario's job: a couple of seconds, enough for a
// stream that connects, is dropped once and reconnects.
const SMALL_BAKE_SETTINGS = ['lightmap.resolution=32', 'solver.stop_residual=0.02'].join('\n');

/** The status of a WebSocket upgrade request made outside the page (101 if it was accepted). */
function upgradeStatus(base, path) {
  const u = new URL(path, base);
  return new Promise((resolveStatus, reject) => {
    const req = http.request({
      host: u.hostname,
      port: u.port,
      path: u.pathname + u.search,
      headers: {
        Connection: 'Upgrade',
        Upgrade: 'websocket',
        'Sec-WebSocket-Version': '13',
        'Sec-WebSocket-Key': randomBytes(16).toString('base64'),
      },
    });
    req.setTimeout(10_000, () => req.destroy(new Error(`no answer to the upgrade of ${path}`)));
    req.on('upgrade', (resp, socket) => {
      socket.destroy();
      resolveStatus(resp.statusCode);
    });
    req.on('response', (resp) => {
      resp.resume();
      resolveStatus(resp.statusCode);
    });
    req.on('error', reject);
    req.end();
  });
}

/** The daemon's 401 ErrorResponse for GET /v1/jobs with these headers, as the page should quote it. */
async function refusal(base, headers) {
  const resp = await fetch(`${base}/v1/jobs`, { headers });
  assert.equal(resp.status, 401, `GET /v1/jobs with headers ${JSON.stringify(headers)} answered ${resp.status}, not 401`);
  const body = await resp.json();
  assert.equal(body.error?.code, 'unauthorized', `the 401 is not an ErrorResponse with code unauthorized: ${JSON.stringify(body)}`);
  return body.error.message;
}

const ticketOf = (url) => new URL(url).searchParams.get('ticket');

/**
 * A daemon with --auth-token-file: the page asks for the token (a wrong one is
 * refused with the daemon's message, and it asks again), keeps it in
 * sessionStorage, streams over ticketed WebSockets only, downloads a result
 * with the header and, reloaded, goes on without asking.
 */
async function scenarioAuth() {
  const ta = Date.now();
  const token = `web-test-${randomBytes(16).toString('hex')}`;
  const wrong = `web-test-${randomBytes(16).toString('hex')}`;
  const other = `web-test-${randomBytes(16).toString('hex')}`; // in the file as its digest only
  const tokenFile = join(workDir, 'tokens');
  await writeFile(tokenFile, `# the browser test's tokens\n${token}\nsha256:${createHash('sha256').update(other).digest('hex')}\n`, { mode: 0o600 });
  const base = await startDaemon('auth', ['--auth-token-file', tokenFile]);
  log(`auth: daemon at ${base}`);
  const bearer = { Authorization: `Bearer ${token}` };
  // What the daemon says to a request without a token and to one with a wrong token: the page must show it.
  const noTokenMessage = await refusal(base, {});
  const wrongTokenMessage = await refusal(base, { Authorization: `Bearer ${wrong}` });

  const { context, pageErrors } = await newPage();
  const sockets = []; // every WebSocket the page opened, by URL
  page.on('websocket', (ws) => sockets.push(ws.url()));

  // 1. A fresh tab: the page asks for the token, quoting the daemon.
  await page.goto(`${base}/`);
  await page.waitForSelector('#token-dialog[open]', { timeout: 10_000 })
    .catch(() => { throw new Error('the page did not show its token prompt for a daemon with --auth-token-file'); });
  let s = await state();
  assert.equal(await page.getAttribute('#token-input', 'type'), 'password', 'the token input is not of type password');
  assert.ok(s.tokenMessage.includes(noTokenMessage), `the prompt does not show the daemon's 401 message "${noTokenMessage}": "${s.tokenMessage}"`);
  assert.equal(s.jobsPolls, 0, 'the job list was read without a token');
  await screenshot('auth-prompt');

  // 2. A wrong token: the daemon's refusal is shown and the page asks again.
  await page.fill('#token-input', wrong);
  await page.click('#token-submit');
  s = await waitState('the prompt again, with the refusal of the wrong token',
    (st) => st.tokenPromptOpen && st.tokenPrompts === 2 && st.tokenMessage.includes(wrongTokenMessage), 10_000);
  assert.equal(s.jobsPolls, 0, 'the job list was read with a wrong token');
  assert.equal(await page.evaluate(() => sessionStorage.getItem('radbake.token')), null, 'the refused token was kept');
  log(`auth: wrong token refused: "${s.tokenMessage}"`);
  await screenshot('auth-wrong-token');

  // 3. The right token: the job list comes, the token is kept for the tab (and only there).
  await page.fill('#token-input', token);
  await page.click('#token-submit');
  s = await waitState('the job list after the right token', (st) => !st.tokenPromptOpen && st.tokenKnown && st.jobsPolls > 0, 10_000);
  assert.equal(s.tokenPrompts, 2, `the page asked ${s.tokenPrompts} times, not twice`);
  const stored = await page.evaluate(() => ({ session: sessionStorage.getItem('radbake.token'), local: JSON.stringify({ ...localStorage }) }));
  assert.equal(stored.session, token, 'the token is not in sessionStorage under radbake.token');
  assert.ok(!stored.local.includes(token), 'the token was written to localStorage');
  assert.ok(await page.isVisible('#forget-token'), 'no "forget token" control while a token is set');

  // 4. A small bake through the page, its stream on a ticket; dropped once, it reconnects on a fresh one.
  await upload(SCENE, SMALL_BAKE_SETTINGS, `auth-${RUN_TAG}`);
  s = await waitState('the job to be selected and its stream to connect',
    (st) => !!st.selectedJobId && st.streamConnects > 0 && (st.streamState === 'open' || st.streamState === 'ended'), 20_000);
  const jobId = s.selectedJobId;
  log(`auth: job ${jobId} submitted, stream ${s.streamState} (${s.streamTicketed} ticketed of ${s.streamConnects})`);
  if (s.streamState === 'open' && (s.jobState === 'QUEUED' || s.jobState === 'RUNNING')) {
    await page.evaluate(() => window.radbake.dropStream());
    // (The daemon's own end of the stream may just beat the drop: then there is nothing to reconnect.)
    s = await waitState('the stream to reconnect on a fresh ticket',
      (st) => (st.streamDrops === 1 && st.streamConnects === 2 && (st.streamState === 'open' || st.streamState === 'ended')) ||
        (st.streamDrops === 0 && st.streamState === 'ended'), 15_000);
    log(s.streamDrops ? 'auth: dropped the stream and it reconnected' : 'auth: the stream ended as it was dropped');
  } else {
    log('auth: the bake ended before the stream could be dropped; the reload below takes the second ticket');
  }
  s = await waitState('the bake to finish, streamed to its end, with layout, final lightmap and report',
    (st) => st.finished && st.reportLoaded && st.layoutLoaded && st.lightmapSource === 'final' && st.streamState === 'ended', 60_000);
  log(`auth: ${s.jobState} at iteration ${s.lastIteration}: ${s.progressEvents} progress events, ${s.framesReceived} frames over ` +
    `${s.streamConnects} connections (${s.streamTicketed} ticketed)`);
  assert.ok(['CONVERGED', 'STOPPED'].includes(s.jobState), `the job ended ${s.jobState}`);
  assert.ok(s.progressEvents > 0, 'no progress came over the stream');
  assert.equal(s.streamTicketed, s.streamConnects, 'a stream connection went without a ticket');
  await screenshot('auth-finished');

  // 5. Every socket the page opened carried its own ticket, and the daemon upgraded no other:
  // its 101s are exactly the page's sockets; a socket without a ticket, or on a used one, is refused.
  assert.equal(sockets.length, s.streamConnects, `the page opened ${sockets.length} WebSockets, its stream counted ${s.streamConnects}`);
  const tickets = sockets.map(ticketOf);
  assert.ok(tickets.every((t) => t && /^\d+\.[0-9a-f]+\.[0-9a-f]+$/.test(t)), `a WebSocket without a ticket: ${sockets.join(', ')}`);
  assert.equal(new Set(tickets).size, tickets.length, 'a ticket was used twice');
  const metrics = await fetch(`${base}/metrics`, { headers: bearer });
  assert.equal(metrics.status, 200, `GET /metrics with the token answered ${metrics.status}`);
  const upgrades = Number(/^radbake_http_requests_total\{code="101"\} (\d+)$/m.exec(await metrics.text())?.[1] ?? 0);
  assert.equal(upgrades, sockets.length, `the daemon upgraded ${upgrades} connections, the page opened ${sockets.length} with tickets`);
  const events = new URL(sockets[0]).pathname;
  assert.equal(await upgradeStatus(base, `${events}?preview=png`), 401, 'the event stream upgraded without a ticket');
  assert.equal(await upgradeStatus(base, `${events}?ticket=${encodeURIComponent(tickets[0])}`), 401, 'the page\'s used ticket opened the stream again');

  // 6. A result downloaded through its link, which needs the header.
  const reportPath = new URL(await page.getAttribute('#results-links a[data-result="report.json"]', 'href'), base).pathname;
  assert.equal((await fetch(`${base}${reportPath}`)).status, 401, `${reportPath} is served without a token`);
  const [download] = await Promise.all([
    page.waitForEvent('download', { timeout: 15_000 }),
    page.click('#results-links a[data-result="report.json"]'),
  ]);
  const saved = join(workDir, `download-auth-${RUN_TAG}-report.json`);
  await download.saveAs(saved);
  const report = JSON.parse(await readFile(saved, 'utf8'));
  assert.ok(report.energy_w && Array.isArray(report.effects), 'the downloaded report.json lacks energy_w/effects');
  assert.equal(download.suggestedFilename(), `${jobId}-report.json`, 'the download lost its file name');
  log(`auth: downloaded ${download.suggestedFilename()} with the token`);

  // 7. A reload keeps the token (sessionStorage): no prompt, the finished job from its results,
  // its stream on a new ticket.
  const before = sockets.length;
  await page.reload();
  s = await waitState('the reloaded page to show the finished job without asking for the token',
    (st) => st.jobsPolls > 0 && st.selectedJobId === jobId && st.finished && st.reportLoaded && st.streamState === 'ended', 20_000);
  assert.equal(s.tokenPrompts, 0, 'the reloaded page asked for the token again');
  assert.equal(sockets.length, before + 1, `the reloaded page opened ${sockets.length - before} WebSockets, not 1`);
  const reloadTicket = ticketOf(sockets[sockets.length - 1]);
  assert.ok(reloadTicket && !tickets.includes(reloadTicket), 'the reloaded page\'s stream did not take a fresh ticket');
  await screenshot('auth-reloaded');

  // 8. "forget token": dropped from the tab, the page asks again.
  await page.click('#forget-token');
  s = await waitState('the prompt after "forget token"', (st) => st.tokenPromptOpen && !st.tokenKnown, 10_000);
  assert.equal(await page.evaluate(() => sessionStorage.getItem('radbake.token')), null, '"forget token" left the token in sessionStorage');

  assert.deepEqual(pageErrors, [], `uncaught errors in the page: ${pageErrors.join('; ')}`);
  checkValidation();
  log(`auth: pass in ${((Date.now() - ta) / 1000).toFixed(1)} s`);
  await context.close();
}

async function cleanup() {
  if (page) await page.screenshot({ path: join(ARTIFACTS, 'last.png'), fullPage: true }).catch(() => {});
  if (browser) await browser.close().catch(() => {});
  await Promise.all(daemons.map(async ({ proc, dataDir }) => {
    if (proc && proc.exitCode === null && proc.signalCode === null) {
      const exited = new Promise((r) => proc.once('exit', r));
      proc.kill('SIGTERM');
      const timer = setTimeout(() => proc.kill('SIGKILL'), 10_000);
      await exited;
      clearTimeout(timer);
    }
    await rm(dataDir, { recursive: true, force: true }).catch(() => {});
  }));
  if (workDir) await rm(workDir, { recursive: true, force: true }).catch(() => {});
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
