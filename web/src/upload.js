// The upload form: a drop zone around a plain <input type=file>, a quality
// preset and free-form extra settings, sent as POST /v1/jobs multipart.
//
// The daemon loads the scene and parses the settings before accepting a job,
// so a refusal comes back at once (422 bad_scene / bad_settings, with the
// offending glTF element or setting named). Its message is shown verbatim:
// it is more precise than anything the page could say.

import { submitJob, parseSettingsText, ApiError } from './api.js';

export class UploadForm {
  constructor(root, { onSubmitted }) {
    this.form = root;
    this.fileInput = root.querySelector('#scene-file');
    this.dropZone = root.querySelector('#drop-zone');
    this.fileLabel = root.querySelector('#file-name');
    this.quality = root.querySelector('#quality');
    this.extra = root.querySelector('#extra-settings');
    this.name = root.querySelector('#job-name');
    this.priority = root.querySelector('#priority');
    this.submit = root.querySelector('#submit-btn');
    this.message = root.querySelector('#upload-message');
    this.onSubmitted = onSubmitted;
    this.file = null;
    this.lastError = null;
    this.busy = false;

    this.fileInput.addEventListener('change', () => this.setFile(this.fileInput.files[0] || null));
    for (const type of ['dragenter', 'dragover']) {
      this.dropZone.addEventListener(type, (ev) => {
        ev.preventDefault(); // without this the browser opens the dropped file
        this.dropZone.classList.add('dragging');
      });
    }
    for (const type of ['dragleave', 'drop']) {
      this.dropZone.addEventListener(type, () => this.dropZone.classList.remove('dragging'));
    }
    this.dropZone.addEventListener('drop', (ev) => {
      ev.preventDefault();
      const f = ev.dataTransfer?.files?.[0];
      if (f) this.setFile(f);
    });
    this.form.addEventListener('submit', (ev) => {
      ev.preventDefault();
      this.send();
    });
  }

  setFile(f) {
    this.file = f;
    this.fileLabel.textContent = f ? `${f.name} (${(f.size / 1024).toFixed(1)} KiB)` : 'no file chosen';
    this.submit.disabled = !f || this.busy;
  }

  show(kind, text) {
    this.message.className = `message ${kind}`;
    this.message.textContent = text;
    this.message.hidden = !text;
  }

  /** Builds the JobSpec from the form; throws on a malformed settings line. */
  spec() {
    const settings = parseSettingsText(this.extra.value);
    // The preset unless the extra settings name one; "custom" too, since a job that names no
    // accuracy key would get the daemon's default preset (preview, docs/settings.md).
    if (!('quality' in settings)) settings.quality = this.quality.value;
    const spec = { settings };
    const name = this.name.value.trim();
    if (name) spec.name = name;
    const prio = Number(this.priority.value);
    if (Number.isInteger(prio) && prio !== 0) spec.priority = prio;
    return spec;
  }

  async send() {
    if (!this.file || this.busy) return;
    let spec;
    try {
      spec = this.spec();
    } catch (e) {
      this.lastError = e.message;
      this.show('error', e.message);
      return;
    }
    this.busy = true;
    this.submit.disabled = true;
    this.show('info', `uploading ${this.file.name}…`);
    try {
      const job = await submitJob(this.file, spec);
      this.lastError = null;
      this.show('ok', `accepted as ${job.id} (${job.state})`);
      this.onSubmitted(job);
    } catch (e) {
      const text = e instanceof ApiError ? `Refused: ${e.describe()}` : `Upload failed: ${e.message}`;
      this.lastError = text;
      this.show('error', text);
    } finally {
      this.busy = false;
      this.submit.disabled = !this.file;
    }
  }
}
