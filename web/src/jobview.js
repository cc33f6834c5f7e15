// The selected job: its live stream feeding the atlas, the chart, the 3D
// view, the effect plan and, once finished, the results and report.
//
// Sources of truth, in order: the WebSocket stream (status on every change,
// progress per iteration, preview frames); the job-list poll, used only while
// the stream is down so the view never freezes; and at the end the result
// files, which replace whatever the live frames showed.

import {
  getJob, cancelJob, fetchOptional, hasResults, num, layoutUrl, resultUrl, jobUrl,
  resultNames, eventTicket, TERMINAL_STATES, ApiError,
} from './api.js';
import { JobStream, PREVIEW_FORMAT_PNG } from './stream.js';
import { ResidualChart } from './residual-chart.js';
import { Viewer } from './viewer.js';
import { el, fmtResidual, fmtSeconds, fmtInt } from './format.js';

const LAYOUT_POLL_MS = 1000;

export class JobView {
  constructor(root, { onChanged }) {
    this.root = root;
    this.onChanged = onChanged; // tells the page to refresh the job list
    this.$ = (sel) => root.querySelector(sel);
    this.atlasCanvas = this.$('#atlas-canvas');
    this.atlasInfo = this.$('#atlas-info');
    this.chart = new ResidualChart(this.$('#residual-chart'));
    this.viewer = new Viewer(this.$('#viewer'));
    this.$('#cancel-btn').addEventListener('click', () => this.cancel());
    this.$('#reframe-btn').addEventListener('click', () => {
      if (this.viewer.root) {
        this.viewer.frame();
        this.viewer.requestRender();
      }
    });
    this.id = null;
    this.reset();
  }

  /** Per-job state; everything the test hook reports lives here. */
  reset() {
    this.status = null;
    this.lastProgress = null;
    this.progressEvents = 0;
    this.framesReceived = 0;
    this.framesApplied = 0;
    this.lastFrame = null; // header of the last applied frame
    this.bitmap = null; // ImageBitmap currently shown
    this.decoding = false;
    this.pendingFrame = null; // newest frame waiting for the decoder
    this.finalApplied = false;
    this.finishing = false;
    this.finished = false;
    this.layoutLoaded = false;
    this.layoutSource = null;
    this.report = null;
    this.streamState = 'closed';
    this.streamInfo = {};
    this.actionMessage = '';
    this.renderQueued = false;
    // Every async task checks its generation so a late answer for a job the
    // user has navigated away from is dropped.
    this.generation = (this.generation || 0) + 1;
  }

  show(id, initialStatus) {
    if (id === this.id) return;
    this.close();
    this.reset();
    this.id = id;
    this.status = initialStatus || null;
    this.root.hidden = false;
    this.chart.clear();
    this.viewer.clear();
    const ctx = this.atlasCanvas.getContext('2d');
    ctx.clearRect(0, 0, this.atlasCanvas.width, this.atlasCanvas.height);
    this.$('#report').replaceChildren(el('p', { class: 'muted' }, 'The report appears when the bake has finished.'));
    this.render();

    const gen = this.generation;
    const eventsPath = initialStatus?.links?.events || `${jobUrl(id)}/events`;
    this.stream = new JobStream(eventsPath, {
      onStatus: (s) => gen === this.generation && this.onStatus(s),
      onProgress: (p) => gen === this.generation && this.onProgress(p),
      onPreview: (f) => gen === this.generation && this.onPreview(f),
      onState: (st, info) => {
        if (gen !== this.generation) return;
        this.streamState = st;
        this.streamInfo = info;
        this.scheduleRender();
      },
    }, {
      // A fresh ticket per connection when the page has a token; null (none needed) otherwise.
      ticket: () => eventTicket(id),
    });
    if (!initialStatus) {
      getJob(id).then((s) => gen === this.generation && !this.status && this.onStatus(s)).catch((e) => {
        if (gen === this.generation) this.setActionMessage(e instanceof ApiError ? e.describe() : e.message);
      });
    }
    this.pollLayout(gen);
  }

  close() {
    this.stream?.close();
    this.stream = null;
    this.bitmap?.close();
    this.bitmap = null;
    this.id = null;
    this.generation++;
  }

  dropStream() {
    this.stream?.drop();
  }

  // ---- stream events ----------------------------------------------------

  onStatus(s) {
    // A terminal state is final: an answer that left the daemon before it (the cancel's own
    // response, RUNNING with the cancel requested, read after the stream's CANCELLED) must not
    // put the job back to RUNNING. BrowserTest saw exactly that on a loaded machine.
    if (this.status && TERMINAL_STATES.has(this.status.state) && !TERMINAL_STATES.has(s.state)) return;
    this.status = s;
    // A status carries the progress fields too; the summary shows the newest.
    this.lastProgress = null;
    if (TERMINAL_STATES.has(s.state)) this.finish();
    this.scheduleRender();
  }

  onProgress(p) {
    this.progressEvents++;
    this.lastProgress = p;
    this.chart.add(num(p.elapsed_s, NaN), num(p.residual, 0));
    this.scheduleRender();
  }

  /** From the job-list poll: used only when the stream cannot tell us. */
  onPolledStatus(job) {
    if (!job || job.id !== this.id) return;
    if (this.streamState === 'open' || this.streamState === 'ended') return;
    this.onStatus(job);
  }

  onPreview(frame) {
    this.framesReceived++;
    if (this.finalApplied) return; // the converged lightmap is already shown
    if (frame.format !== PREVIEW_FORMAT_PNG) return; // we asked for PNG; half floats are not drawn
    // Decode one frame at a time and keep only the newest waiting one: if
    // decoding falls behind, intermediate frames are worthless anyway.
    this.pendingFrame = frame;
    if (!this.decoding) this.decodeLoop(this.generation);
  }

  async decodeLoop(gen) {
    this.decoding = true;
    try {
      while (this.pendingFrame && gen === this.generation) {
        const frame = this.pendingFrame;
        this.pendingFrame = null;
        let bitmap;
        try {
          bitmap = await decodePng(new Blob([frame.payload], { type: 'image/png' }));
        } catch (e) {
          console.warn('radbake: bad preview frame', e);
          continue;
        }
        if (gen !== this.generation || this.finalApplied) {
          bitmap.close();
          break;
        }
        this.applyAtlas(bitmap, 'frame', frame);
      }
    } finally {
      if (gen === this.generation) this.decoding = false;
    }
  }

  /** Shows an atlas image on the 2D canvas and as the 3D view's lightmap. */
  applyAtlas(bitmap, source, frame) {
    const c = this.atlasCanvas;
    if (c.width !== bitmap.width || c.height !== bitmap.height) {
      c.width = bitmap.width;
      c.height = bitmap.height;
    }
    const ctx = c.getContext('2d');
    ctx.imageSmoothingEnabled = false;
    ctx.clearRect(0, 0, c.width, c.height);
    ctx.drawImage(bitmap, 0, 0);
    this.viewer.setLightmap(bitmap, source);
    this.bitmap?.close(); // the texture now holds the new image; free the old one
    this.bitmap = bitmap;
    if (source === 'frame') {
      this.framesApplied++;
      this.lastFrame = { iteration: frame.iteration, residual: frame.residual, exposure: frame.exposure };
      this.atlasInfo.textContent = `${bitmap.width}×${bitmap.height}, iteration ${fmtInt(frame.iteration)}, ` +
        `residual ${fmtResidual(frame.residual)}, exposure ${frame.exposure.toPrecision(3)}`;
    } else {
      this.atlasInfo.textContent = `${bitmap.width}×${bitmap.height}, final (result/preview.png)`;
    }
  }

  // ---- geometry and results ---------------------------------------------

  /**
   * layout.glb exists once the bake has built its atlas (404 before), so it
   * is polled. A finished job whose daemon predates layout.glb (or lost it)
   * falls back to result/scene.glb, which has the same geometry.
   */
  async pollLayout(gen) {
    while (gen === this.generation && !this.layoutLoaded) {
      try {
        let resp = await fetchOptional(layoutUrl(this.id));
        let source = 'layout.glb';
        const s = this.status;
        if (!resp && s && TERMINAL_STATES.has(s.state)) {
          if (!hasResults(s)) return; // failed or cancelled before results: nothing to show
          resp = await fetchOptional(resultUrl(this.id, 'scene.glb'));
          source = 'result/scene.glb';
          if (!resp) return;
        }
        if (resp) {
          const buf = await resp.arrayBuffer();
          if (gen !== this.generation) return;
          await this.viewer.loadGlb(buf);
          if (gen !== this.generation) return;
          this.layoutLoaded = true;
          this.layoutSource = source;
          // A frame that came before the geometry is already the texture.
          this.scheduleRender();
          return;
        }
      } catch (e) {
        console.warn('radbake: layout', e);
      }
      await sleep(LAYOUT_POLL_MS);
    }
  }

  /** The job reached a terminal state: fetch the converged atlas and the report. */
  async finish() {
    if (this.finishing) return;
    this.finishing = true;
    const gen = this.generation;
    const s = this.status;
    this.onChanged?.();
    if (!hasResults(s)) {
      this.finished = true;
      this.scheduleRender();
      return;
    }
    try {
      const png = await fetchOptional(resultUrl(this.id, 'preview.png'));
      if (png && gen === this.generation) {
        const bitmap = await decodePng(await png.blob());
        if (gen === this.generation) {
          this.finalApplied = true;
          this.pendingFrame = null;
          this.applyAtlas(bitmap, 'final');
        } else bitmap.close();
      }
    } catch (e) {
      console.warn('radbake: preview.png', e);
    }
    try {
      const rep = await fetchOptional(resultUrl(this.id, 'report.json'));
      if (rep && gen === this.generation) {
        this.report = await rep.json();
        this.renderReport();
        // The report's history is the whole curve; the live chart may have
        // joined late or missed points during a drop.
        const hist = Array.isArray(this.report.history) ? this.report.history : [];
        if (hist.length > this.chart.count) {
          this.chart.setAll(hist.map((h) => [num(h.elapsed_ms, NaN) / 1000, num(h.residual, 0)]));
        }
      }
    } catch (e) {
      console.warn('radbake: report.json', e);
    }
    if (gen === this.generation) {
      this.finished = true;
      this.scheduleRender();
    }
  }

  async cancel() {
    if (!this.id) return;
    const id = this.id;
    const gen = this.generation;
    this.$('#cancel-btn').disabled = true;
    try {
      const s = await cancelJob(id);
      if (gen !== this.generation) return;
      this.setActionMessage(s.state === 'CANCELLED' ? 'cancelled' : 'cancel requested: the bake stops after its current iteration');
      // The stream reports the state change; for a queued job (no bake to
      // stop) it may already be final, so take the answer as well.
      this.onStatus(s);
    } catch (e) {
      if (gen === this.generation) this.setActionMessage(`Cancel refused: ${e instanceof ApiError ? e.describe() : e.message}`);
    }
    this.onChanged?.();
    this.scheduleRender();
  }

  setActionMessage(text) {
    this.actionMessage = text;
    this.scheduleRender();
  }

  // ---- rendering ----------------------------------------------------------

  /** Coalesces the many per-iteration updates into one DOM update per frame. */
  scheduleRender() {
    if (this.renderQueued) return;
    this.renderQueued = true;
    requestAnimationFrame(() => {
      this.renderQueued = false;
      this.render();
    });
  }

  render() {
    const s = this.status || {};
    const p = this.lastProgress || s;
    this.$('#job-title').textContent = s.spec?.name ? `${s.spec.name} (${this.id})` : (this.id || '');
    const stateEl = this.$('#job-state');
    stateEl.textContent = s.state || '…';
    stateEl.className = `badge state-${s.state || 'UNKNOWN'}`;
    this.$('#job-iteration').textContent = fmtInt(p.iteration);
    this.$('#job-residual').textContent = fmtResidual(p.residual);
    this.$('#job-elapsed').textContent = fmtSeconds(p.elapsed_s);
    this.$('#job-eta').textContent = num(p.eta_s, -1) >= 0 && !TERMINAL_STATES.has(s.state) ? fmtSeconds(p.eta_s) : '–';
    this.$('#job-texels').textContent = s.texels ? fmtInt(s.texels) : '–';
    this.$('#job-shots').textContent = fmtInt(p.shots);
    this.$('#cancel-btn').disabled = !(s.state === 'QUEUED' || s.state === 'RUNNING');
    this.$('#stream-state').textContent = this.streamState;
    this.$('#viewer-info').textContent = this.layoutLoaded
      ? `${this.viewer.meshes} meshes from ${this.layoutSource}, looking in from ${this.viewer.openSide}` +
        (this.viewer.lightmapSource ? `, lightmap: ${this.viewer.lightmapSource === 'final' ? 'final' : 'live preview'}` : ', waiting for a preview frame') +
        (this.viewer.meshesWithoutUv1 ? ` (${this.viewer.meshesWithoutUv1} without TEXCOORD_1)` : '')
      : (TERMINAL_STATES.has(s.state) && !hasResults(s) ? 'no geometry: the job ended without an atlas' : 'waiting for layout.glb (built with the atlas)…');
    this.renderBanners(s);
    this.renderResults(s);
    this.renderEffects(s.effects || []);
  }

  renderBanners(s) {
    const banners = this.banners(s);
    const box = this.$('#job-banner');
    const key = JSON.stringify(banners);
    if (box.dataset.key === key) return;
    box.dataset.key = key;
    box.replaceChildren(...banners.map(([kind, text]) => el('div', { class: `banner ${kind}`, role: kind === 'error' ? 'alert' : 'status' }, text)));
  }

  /** The messages above the view, as [kind, text] pairs, newest state first. */
  banners(s) {
    const banners = [];
    if (this.streamState === 'reconnecting') {
      const i = this.streamInfo || {};
      const why = i.code !== undefined ? ` (close code ${i.code}${i.reason ? `: ${i.reason}` : ''})` : (i.reason ? ` (${i.reason})` : '');
      const when = i.delayMs !== undefined ? `, retrying in ${(i.delayMs / 1000).toFixed(1)} s` : '';
      banners.push(['warn', `stream dropped, reconnecting…${why}${when}`]);
    }
    if (s.state === 'FAILED' || s.state === 'CORRUPT') {
      const e = s.error || {};
      const what = s.state === 'FAILED' ? 'Bake failed' : 'Job damaged on the daemon\'s disk';
      banners.push(['error', `${what}: ${e.message || 'no message'}${e.code ? ` [${e.code}]` : ''}`]);
    } else if (s.state === 'CANCELLED') {
      banners.push(['info', s.partial ? 'Cancelled: the partial results below are what the bake had reached.' : 'Cancelled before it produced results.']);
    } else if (s.state === 'STOPPED') {
      banners.push(['warn', `Stopped before converging${s.stop_reason ? `: ${s.stop_reason}` : ''}.`]);
    } else if (s.state === 'CONVERGED') {
      banners.push(['ok', `Converged${s.stop_reason ? ` (${s.stop_reason})` : ''}.`]);
    }
    for (const w of s.warnings || []) banners.push(['warn', `Warning: ${w}`]);
    if (this.actionMessage) banners.push(['info', this.actionMessage]);
    return banners;
  }

  renderResults(s) {
    const box = this.$('#results-links');
    const key = `${this.id}|${hasResults(s)}`;
    if (box.dataset.key === key) return;
    box.dataset.key = key;
    if (!hasResults(s)) {
      box.replaceChildren(el('span', { class: 'muted' }, TERMINAL_STATES.has(s.state) ? 'no results' : 'results when the bake finishes'));
      return;
    }
    box.replaceChildren(...resultNames(s).map((n) =>
      el('a', { href: resultUrl(this.id, n), download: `${this.id}-${n}`, class: 'result-link', dataset: { result: n } }, n)));
  }

  renderEffects(effects) {
    const tbody = this.$('#effects-table tbody');
    const key = JSON.stringify(effects);
    if (tbody.dataset.key === key) return;
    tbody.dataset.key = key;
    if (!effects.length) {
      tbody.replaceChildren(el('tr', {}, el('td', { colspan: 3, class: 'muted' }, 'set once the bake has built its elements')));
      return;
    }
    tbody.replaceChildren(...effects.map((e) => el('tr', {},
      el('td', {}, e.effect || ''),
      // `simulated: false` is the default value, so it is omitted from the JSON.
      el('td', { class: e.simulated ? 'yes' : 'no' }, e.simulated ? 'yes' : 'no'),
      el('td', {}, e.reason || ''))));
  }

  /** A summary table of report.json's main numbers, and the whole file below it. */
  renderReport() {
    const r = this.report;
    const rows = [];
    const add = (label, v, fmt = (x) => String(x)) => {
      if (v !== undefined && v !== null) rows.push(el('tr', {}, el('th', {}, label), el('td', {}, fmt(v))));
    };
    const ms = (x) => `${(num(x) / 1000).toFixed(2)} s`;
    const w = (x) => `${num(x).toPrecision(4)} W`;
    add('bake time', r.elapsed_ms, ms);
    add('iterations', r.history?.length);
    add('atlas', r.atlas && `${r.atlas.resolution}², ${r.atlas.charts} charts, ${(num(r.atlas.used_fraction) * 100).toFixed(1)}% used, ${num(r.atlas.texels_per_meter).toFixed(1)} texels/m`);
    if (r.energy_w) for (const k of Object.keys(r.energy_w)) add(`energy: ${k}`, r.energy_w[k], w);
    add('error estimate', r.error_estimate?.estimate, (x) => `${(num(x) * 100).toFixed(2)}% (floor ${(num(r.error_estimate.floor) * 100).toFixed(2)}%)`);
    if (r.gpu_pass_ms) for (const k of Object.keys(r.gpu_pass_ms)) if (k !== 'batches' && k !== 'batch_shooters') add(`gpu: ${k}`, r.gpu_pass_ms[k], ms);
    // The full file, with the long per-iteration history shortened.
    const shown = { ...r };
    if (Array.isArray(shown.history)) shown.history = `[${shown.history.length} entries: see the chart]`;
    this.$('#report').replaceChildren(
      el('table', { class: 'kv', id: 'report-summary' }, el('tbody', {}, ...rows)),
      el('details', {}, el('summary', {}, 'report.json'), el('pre', { id: 'report-json' }, JSON.stringify(shown, null, 2))));
  }

  /** What the test hook reports about this view. */
  snapshot() {
    const s = this.status || {};
    const p = this.lastProgress || s;
    return {
      selectedJobId: this.id,
      jobState: s.state || null,
      partial: !!s.partial,
      progressEvents: this.progressEvents,
      chartPoints: this.chart.count,
      lastResidual: num(p.residual, 0),
      lastIteration: num(p.iteration, 0),
      lastElapsed: num(p.elapsed_s, 0),
      framesReceived: this.framesReceived,
      framesApplied: this.framesApplied,
      lastFrame: this.lastFrame,
      streamState: this.streamState,
      streamConnects: this.stream?.connects ?? 0,
      streamTicketed: this.stream?.ticketed ?? 0,
      streamDrops: this.stream?.drops ?? 0,
      // From the model, not the DOM: the DOM follows on the next animation frame.
      banners: this.banners(s).map(([, text]) => text),
      layoutLoaded: this.layoutLoaded,
      layoutSource: this.layoutSource,
      meshes: this.viewer.meshes,
      meshesWithoutUv1: this.viewer.meshesWithoutUv1,
      openSide: this.viewer.openSide,
      lightmapSource: this.viewer.lightmapSource,
      viewerRenders: this.viewer.renderCount,
      finished: this.finished,
      reportLoaded: !!this.report,
      effects: (s.effects || []).length,
    };
  }
}

/**
 * Decodes a PNG without colour management or premultiplication: the atlas
 * values are data (already sRGB) and must reach the texture unchanged.
 */
function decodePng(blob) {
  return createImageBitmap(blob, { premultiplyAlpha: 'none', colorSpaceConversion: 'none' });
}

function sleep(ms) {
  return new Promise((r) => setTimeout(r, ms));
}
