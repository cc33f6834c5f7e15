// Entry point: wires the upload form, the job list and the job view
// together, keeps the selected job in the URL (#job=ID, so a reload or a
// shared link shows the same job), and exposes window.radbake, a small
// read-mostly hook for the browser test and for debugging from the console.

import { cancelJob, setTokenPrompt, ApiError } from './api.js';
import { JobList } from './jobs.js';
import { JobView } from './jobview.js';
import { TokenPrompt, interceptResultDownloads } from './token.js';
import { UploadForm } from './upload.js';

// First, before anything asks the daemon: a 401 from any request opens this
// dialog (once for all of them) and the request is retried with the token.
const tokenPrompt = new TokenPrompt(document.querySelector('#token-dialog'), document.querySelector('#token-box'), {
  onForget: () => jobList.refresh(), // asks again at once rather than at the next poll
});
setTokenPrompt((err, how) => tokenPrompt.ask(err, how));
interceptResultDownloads(document, (text) => showGlobal(text));

const jobView = new JobView(document.querySelector('#job-view'), {
  onChanged: () => jobList.refresh(),
});

const jobList = new JobList(document.querySelector('#job-list tbody'), {
  onSelect: (id) => select(id),
  onCancel: async (id) => {
    if (id === jobView.id) return jobView.cancel();
    try {
      await cancelJob(id);
    } catch (e) {
      showGlobal(`Cancel refused: ${e instanceof ApiError ? e.describe() : e.message}`);
    }
    jobList.refresh();
  },
  onJobs: (jobs) => jobView.onPolledStatus(jobs.find((j) => j.id === jobView.id)),
  onError: (e) => showGlobal(e ? `Cannot reach the daemon: ${e.message}` : ''),
});

const upload = new UploadForm(document.querySelector('#upload-form'), {
  onSubmitted: (job) => {
    select(job.id, job);
    jobList.refresh();
  },
});

function showGlobal(text) {
  const box = document.querySelector('#global-message');
  box.textContent = text;
  box.hidden = !text;
}

function select(id, initialStatus) {
  if (!id) return;
  if (location.hash !== `#job=${id}`) history.replaceState(null, '', `#job=${encodeURIComponent(id)}`);
  jobList.setSelected(id);
  jobView.show(id, initialStatus);
}

function fromHash() {
  const m = /^#job=(.+)$/.exec(location.hash);
  if (m) select(decodeURIComponent(m[1]));
}

window.addEventListener('hashchange', fromHash);
fromHash();
jobList.start(1000);

window.radbake = {
  /** Everything the page shows about the selected job, plus form and list state. */
  state() {
    return {
      ...jobView.snapshot(),
      ...tokenPrompt.snapshot(),
      uploadError: upload.lastError,
      uploadMessage: document.querySelector('#upload-message').textContent,
      jobsPolls: jobList.polls,
      jobs: jobList.jobs.map((j) => ({ id: j.id, state: j.state, partial: !!j.partial })),
    };
  },
  /** Closes the WebSocket as a network drop would; the page must reconnect. */
  dropStream() {
    jobView.dropStream();
  },
  /** Drawing-buffer pixel coordinates of a world point in the 3D view. */
  project(x, y, z) {
    return jobView.viewer.project(x, y, z);
  },
  /** The 3D view's canvas size in drawing-buffer pixels. */
  viewerSize() {
    const c = jobView.viewer.canvas;
    return { width: c.width, height: c.height };
  },
  select,
};
