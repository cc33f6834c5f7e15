// The job list: GET /v1/jobs polled about once a second. Rows are kept and
// updated in place, keyed by job id, so a click on a row or its cancel
// button is never lost to the table being rebuilt under the pointer.

import { listJobs, hasResults, num, resultUrl, resultNames, TERMINAL_STATES } from './api.js';
import { el, fmtResidual, fmtSeconds, fmtInt } from './format.js';

export class JobList {
  /**
   * tbody: the table body to fill. onSelect(id), onCancel(id) handle clicks.
   * onJobs(jobs) sees every successful poll (the job view uses it as a
   * fallback source of status when its stream is down).
   */
  constructor(tbody, { onSelect, onCancel, onJobs, onError }) {
    this.tbody = tbody;
    this.onSelect = onSelect;
    this.onCancel = onCancel;
    this.onJobs = onJobs;
    this.onError = onError;
    this.rows = new Map(); // id -> {tr, cells, key}
    this.selectedId = null;
    this.jobs = [];
    this.polls = 0;
    this.timer = null;
    this.inFlight = false;

    // One delegated listener for the whole table.
    tbody.addEventListener('click', (ev) => {
      const tr = ev.target.closest('tr[data-job-id]');
      if (!tr) return;
      const id = tr.dataset.jobId;
      if (ev.target.closest('button.cancel')) {
        ev.stopPropagation();
        this.onCancel(id);
      } else if (!ev.target.closest('a')) {
        this.onSelect(id);
      }
    });
  }

  start(intervalMs = 1000) {
    const tick = async () => {
      await this.refresh();
      this.timer = setTimeout(tick, intervalMs);
    };
    tick();
  }

  /** Polls now; overlapping polls are skipped, not queued. */
  async refresh() {
    if (this.inFlight) return;
    this.inFlight = true;
    try {
      this.jobs = await listJobs(50);
      this.polls++;
      this.render();
      this.onJobs?.(this.jobs);
      this.onError?.(null);
    } catch (e) {
      this.onError?.(e);
    } finally {
      this.inFlight = false;
    }
  }

  setSelected(id) {
    this.selectedId = id;
    for (const [rid, row] of this.rows) {
      row.tr.classList.toggle('selected', rid === id);
      row.sub.classList.toggle('selected', rid === id);
    }
  }

  render() {
    const seen = new Set();
    let prev = null;
    for (const job of this.jobs) {
      seen.add(job.id);
      let row = this.rows.get(job.id);
      if (!row) {
        row = this.makeRow(job.id);
        this.rows.set(job.id, row);
      }
      this.updateRow(row, job);
      // Keep DOM order equal to the API's (newest first); each job is its
      // main row followed by its downloads row.
      const want = prev ? prev.nextSibling : this.tbody.firstChild;
      if (want !== row.tr) this.tbody.insertBefore(row.tr, want);
      if (row.tr.nextSibling !== row.sub) this.tbody.insertBefore(row.sub, row.tr.nextSibling);
      prev = row.sub;
    }
    for (const [id, row] of this.rows) {
      if (!seen.has(id)) {
        row.tr.remove();
        row.sub.remove();
        this.rows.delete(id);
      }
    }
    this.tbody.closest('table')?.classList.toggle('empty', this.jobs.length === 0);
  }

  makeRow(id) {
    const cells = {
      name: el('td', { class: 'name' }),
      state: el('td', { class: 'state' }),
      progress: el('td', { class: 'progress' }),
      elapsed: el('td', { class: 'elapsed' }),
      actions: el('td', { class: 'actions' }),
    };
    const tr = el('tr', { dataset: { jobId: id }, tabindex: 0 },
      cells.name, cells.state, cells.progress, cells.elapsed, cells.actions);
    tr.addEventListener('keydown', (ev) => {
      if (ev.key === 'Enter') this.onSelect(id);
    });
    // Download links get a line of their own: five links do not fit the
    // sidebar's width next to the numbers.
    cells.downloads = el('td', { class: 'downloads', colspan: 5 });
    const sub = el('tr', { class: 'sub', dataset: { jobId: id }, hidden: true }, cells.downloads);
    tr.classList.toggle('selected', id === this.selectedId);
    sub.classList.toggle('selected', id === this.selectedId);
    return { tr, sub, cells, key: '' };
  }

  updateRow(row, job) {
    // Skip DOM work when nothing shown has changed.
    const key = [job.state, job.iteration, job.residual, job.elapsed_s, job.queue_position, job.partial, job.spec?.name].join('|');
    if (key === row.key) return;
    row.key = key;
    const { cells } = row;
    row.tr.dataset.state = job.state;
    cells.name.textContent = job.spec?.name || job.id;
    cells.name.title = job.id;
    cells.state.replaceChildren(el('span', { class: `badge state-${job.state}` }, job.state));
    if (job.state === 'QUEUED') {
      cells.progress.textContent = `queue #${num(job.queue_position, 0) || '?'}`;
    } else if (num(job.iteration, 0) === 0) {
      cells.progress.textContent = '–'; // never ran (cancelled while queued, or failed at once)
    } else {
      cells.progress.textContent = `${fmtResidual(job.residual)} @ it ${fmtInt(job.iteration)}`;
    }
    cells.elapsed.textContent = fmtSeconds(job.elapsed_s);

    const actions = [];
    if (!TERMINAL_STATES.has(job.state)) {
      actions.push(el('button', { type: 'button', class: 'cancel', title: 'Cancel this job' }, 'cancel'));
    }
    cells.actions.replaceChildren(...actions);
    const results = hasResults(job);
    row.sub.hidden = !results;
    row.tr.classList.toggle('has-sub', results);
    cells.downloads.replaceChildren(...(results ? [el('span', { class: 'muted' }, 'results:'), ...resultNames(job).map((n) =>
      el('a', { href: resultUrl(job.id, n), download: `${job.id}-${n}`, class: 'result-link', dataset: { result: n } }, n))] : []));
  }
}
