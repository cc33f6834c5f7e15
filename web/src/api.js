// Thin wrappers over the daemon's JSON job API (docs/api.md).
//
// The daemon speaks protobuf's canonical JSON mapping, so two things matter
// everywhere in the page:
//   * 64-bit integers (iteration, shots, texels, ...) arrive as strings;
//     `num()` turns them into numbers for display and arithmetic.
//   * fields at their default value are left out: a missing `residual` is 0,
//     a missing `partial` is false. Callers must never assume a field exists.

/** States after which a job never changes again. */
export const TERMINAL_STATES = new Set(['CONVERGED', 'STOPPED', 'CANCELLED', 'FAILED', 'CORRUPT']);

/**
 * The result files a job has, as the daemon lists them (`links.results`: name -> URL), so
 * the page never keeps its own list; images first, then the rest by name.
 */
export function resultNames(job) {
  const names = Object.keys(job?.links?.results ?? {});
  const rank = (n) => (n.endsWith('.png') ? 0 : 1);
  return names.sort((a, b) => rank(a) - rank(b) || a.localeCompare(b));
}

/** An error answer of the API, carrying the ErrorResponse fields. */
export class ApiError extends Error {
  constructor(status, code, message, field) {
    super(message);
    this.name = 'ApiError';
    this.status = status;
    this.code = code;
    this.field = field;
  }

  /** One line for the user: the daemon's message is the useful part, so it leads. */
  describe() {
    let s = this.message || `HTTP ${this.status}`;
    if (this.field) s += ` (field: ${this.field})`;
    if (this.code) s += ` [${this.code}, HTTP ${this.status}]`;
    return s;
  }
}

/** Number from a JSON number, an int64-as-string, or an omitted (default 0) field. */
export function num(v, dflt = 0) {
  if (v === undefined || v === null || v === '') return dflt;
  const n = typeof v === 'number' ? v : Number(v);
  return Number.isFinite(n) ? n : dflt;
}

/** Whether a job in this status has results to download. */
export function hasResults(job) {
  if (!job) return false;
  return job.state === 'CONVERGED' || job.state === 'STOPPED' ||
    (job.state === 'CANCELLED' && job.partial === true);
}

export function jobUrl(id) {
  return `/v1/jobs/${encodeURIComponent(id)}`;
}

export function resultUrl(id, name) {
  return `${jobUrl(id)}/result/${encodeURIComponent(name)}`;
}

export function layoutUrl(id) {
  return `${jobUrl(id)}/layout.glb`;
}

/**
 * Reads an error body. Every 4xx/5xx should be an ErrorResponse, but a proxy
 * in between may answer with HTML or nothing, so fall back to the status text.
 */
async function errorFrom(resp) {
  let body = null;
  try {
    body = await resp.json();
  } catch {
    // not JSON: keep the HTTP status as the message
  }
  const e = body && body.error ? body.error : {};
  return new ApiError(resp.status, e.code || '', e.message || `${resp.status} ${resp.statusText}`, e.field || '');
}

// ---- the API token (docs/web.md, "Signing in") ---------------------------
//
// A daemon started with --auth-token-file wants `Authorization: Bearer TOKEN`
// on every /v1 request. The page asks for the token when the daemon first says
// 401, keeps it in sessionStorage (this tab only, reloads included; never
// localStorage, so it does not outlive the tab or leak into other tabs), and
// sends it on every request from then on. Everything below goes through
// authFetch(), the one place the header is added.

const TOKEN_KEY = 'radbake.token';
// sessionStorage can be missing or throw (storage disabled): the token then
// lasts until a reload, which is still one prompt per page load.
let memoryToken = '';
let tokenPrompt = null; // (ApiError) => Promise<string>, set by the page (token.js)
let pendingPrompt = null; // the one prompt every concurrent 401 waits for
const tokenListeners = new Set();

/** The token this tab knows, or '' for none. */
export function currentToken() {
  try {
    return window.sessionStorage.getItem(TOKEN_KEY) || memoryToken;
  } catch {
    return memoryToken;
  }
}

function storeToken(token) {
  memoryToken = token;
  try {
    if (token) window.sessionStorage.setItem(TOKEN_KEY, token);
    else window.sessionStorage.removeItem(TOKEN_KEY);
  } catch {
    // no sessionStorage: the in-memory copy is all there is
  }
  for (const fn of tokenListeners) fn(token);
}

/** Forgets the token (the "forget token" control): the next /v1 request asks again. */
export function forgetToken() {
  storeToken('');
}

/** Calls fn(token) whenever the token is set or forgotten; returns the unsubscribe function. */
export function onTokenChange(fn) {
  tokenListeners.add(fn);
  return () => tokenListeners.delete(fn);
}

/**
 * Installs the function that asks the user for a token: given the daemon's
 * 401 (an ApiError, whose message says why) and {refused} (whether it refused
 * a token the page sent), it resolves to the token typed.
 */
export function setTokenPrompt(fn) {
  tokenPrompt = fn;
}

/** A copy of `init` with the Authorization header when a token is known. */
function withToken(init, token) {
  if (!token) return init;
  const headers = new Headers(init?.headers);
  headers.set('Authorization', `Bearer ${token}`);
  return { ...init, headers };
}

/**
 * A request answered 401 having sent `sentToken` ('' for none): drops that
 * token if it is still the current one (the daemon refused it) and waits for
 * the user to type one. Every request refused meanwhile shares the same prompt;
 * one whose token was already replaced while it was in flight just retries.
 */
async function needToken(err, sentToken) {
  if (currentToken() !== sentToken) return;
  if (sentToken) storeToken('');
  if (!pendingPrompt) {
    pendingPrompt = (async () => {
      try {
        storeToken(await tokenPrompt(err, { refused: !!sentToken }));
      } finally {
        pendingPrompt = null;
      }
    })();
  }
  await pendingPrompt;
}

/**
 * fetch() with the token: adds the Authorization header when a token is known
 * and, on a 401, asks for a token (once, however many requests were refused)
 * and sends the request again. A wrong token comes back as another 401, whose
 * message the prompt shows. Without a prompt installed a 401 is returned as is.
 */
export async function authFetch(url, init = {}) {
  for (;;) {
    const token = currentToken();
    const resp = await fetch(url, withToken(init, token));
    if (resp.status !== 401 || !tokenPrompt) return resp;
    await needToken(await errorFrom(resp), token);
  }
}

async function request(url, init) {
  const resp = await authFetch(url, init);
  if (!resp.ok) throw await errorFrom(resp);
  return resp;
}

/**
 * A ticket for one connection to the job's event stream, or null when no
 * token is known (the stream then needs nothing). Browsers cannot set headers
 * on a WebSocket, so a daemon with tokens lets the page trade its Bearer
 * header for a single-use ticket (POST /v1/jobs/{id}/tickets, good for 60 s)
 * that goes in the events URL's query. 404 (a daemon without tokens) is null
 * too: the stream is then open to all.
 */
export async function eventTicket(id) {
  if (!currentToken()) return null;
  const resp = await authFetch(`${jobUrl(id)}/tickets`, { method: 'POST', cache: 'no-store' });
  if (resp.status === 404) return null;
  if (!resp.ok) throw await errorFrom(resp);
  const body = await resp.json();
  if (!body.ticket) throw new Error('the daemon answered POST tickets without a ticket');
  return body.ticket;
}

/**
 * Downloads a result as a file when a token is known. Without one the page
 * lets the browser follow the plain `<a href download>` link; with one the
 * link cannot carry the header, so the file is fetched with it and handed to
 * the browser as an object URL under the link's download name.
 */
export async function downloadWithToken(url, filename) {
  const resp = await request(url, { cache: 'no-store' });
  const blobUrl = URL.createObjectURL(await resp.blob());
  const a = document.createElement('a');
  a.href = blobUrl;
  a.download = filename;
  a.hidden = true;
  document.body.append(a);
  a.click();
  a.remove();
  // The download reads the blob asynchronously: keep it a while.
  setTimeout(() => URL.revokeObjectURL(blobUrl), 60_000);
}

/** GET /v1/jobs: the newest page of jobs, newest first. */
export async function listJobs(pageSize = 50) {
  const resp = await request(`/v1/jobs?page_size=${pageSize}`, { cache: 'no-store' });
  const body = await resp.json();
  return body.jobs || [];
}

export async function getJob(id) {
  const resp = await request(jobUrl(id), { cache: 'no-store' });
  return resp.json();
}

/** DELETE /v1/jobs/{id}; 409 (already finished) comes back as an ApiError. */
export async function cancelJob(id) {
  const resp = await request(jobUrl(id), { method: 'DELETE' });
  return resp.json();
}

/**
 * A fresh Idempotency-Key for one press of "Bake", as the client sends one per
 * `submit`: pressing it again is a new job, not the same scene's old one (the
 * daemon's content key would hand that back). getRandomValues, not
 * randomUUID: the latter exists only in secure contexts, and a farm's daemon
 * may be reached over plain http on another host.
 */
function freshIdempotencyKey() {
  const bytes = crypto.getRandomValues(new Uint8Array(16));
  return 'web-' + Array.from(bytes, (b) => b.toString(16).padStart(2, '0')).join('');
}

/**
 * POST /v1/jobs as multipart: part `scene` is the GLB, part `spec` the JobSpec
 * JSON. Settings values must all be strings (the proto map is string->string).
 */
export async function submitJob(file, spec) {
  const form = new FormData();
  form.append('scene', file, file.name || 'scene.glb');
  form.append('spec', new Blob([JSON.stringify(spec)], { type: 'application/json' }), 'spec.json');
  const resp = await request('/v1/jobs', { method: 'POST', body: form, headers: { 'Idempotency-Key': freshIdempotencyKey() } });
  return resp.json();
}

/**
 * Fetches a binary resource that may not exist yet. Returns null on 404
 * (layout.glb before the atlas is built, results before the end), throws on
 * anything else so real failures are not mistaken for "not yet".
 */
export async function fetchOptional(url) {
  const resp = await authFetch(url, { cache: 'no-store' });
  if (resp.status === 404) return null;
  if (!resp.ok) throw await errorFrom(resp);
  return resp;
}

/**
 * Parses the free-form settings box: one `key=value` per line, blank lines and
 * `#` comments ignored. Throws with the line number so the user can fix it
 * before the daemon has to refuse it.
 */
export function parseSettingsText(text) {
  const settings = {};
  const lines = text.split(/\r?\n/);
  lines.forEach((raw, i) => {
    const line = raw.trim();
    if (!line || line.startsWith('#')) return;
    const eq = line.indexOf('=');
    if (eq <= 0) throw new Error(`settings line ${i + 1}: expected key=value, got "${line}"`);
    settings[line.slice(0, eq).trim()] = line.slice(eq + 1).trim();
  });
  return settings;
}
