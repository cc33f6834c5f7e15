// The job's live event stream: GET /v1/jobs/{id}/events over WebSocket.
//
// Text frames are JSON Events ({status} or {progress}); binary frames are
// preview images behind a 32-byte "RBPV" header. The server ends a stream by
// sending the job's final status and closing with 1000. Any other close is a
// drop: we reconnect with exponential backoff, and because the server's first
// message on every connection is the job's current status (followed by the
// latest preview frame), a reconnect needs no resume token: that first status
// resyncs us.
//
// A daemon with API tokens wants a ticket on the events URL instead of the
// Authorization header a browser cannot put on a WebSocket: with
// options.ticket, every connection, first or re-, first asks it for a fresh
// one (tickets are single-use) and adds `&ticket=...` to the query.

import { TERMINAL_STATES, onTokenChange } from './api.js';

const PREVIEW_MAGIC = 0x56504252; // "RBPV" read as a little-endian u32
const HEADER_BYTES = 32;
export const PREVIEW_FORMAT_PNG = 1;
export const PREVIEW_FORMAT_HALF = 2;

/**
 * Splits a binary preview frame into its header fields and payload.
 * Returns null for a frame that is not a preview (wrong magic or too short)
 * so a future frame kind cannot break the page.
 */
export function parsePreviewFrame(buffer) {
  if (buffer.byteLength < HEADER_BYTES) return null;
  const dv = new DataView(buffer);
  if (dv.getUint32(0, true) !== PREVIEW_MAGIC) return null;
  return {
    version: dv.getUint16(4, true),
    format: dv.getUint16(6, true),
    width: dv.getUint32(8, true),
    height: dv.getUint32(12, true),
    // u64: a Number is exact up to 2^53 iterations, far beyond any bake.
    iteration: Number(dv.getBigUint64(16, true)),
    residual: dv.getFloat32(24, true),
    exposure: dv.getFloat32(28, true),
    payload: new Uint8Array(buffer, HEADER_BYTES),
  };
}

/**
 * One job's stream, kept alive across drops until the job ends or close().
 *
 * Callbacks: onStatus(JobStatus, {first}), onProgress(Progress),
 * onPreview(frame), onState(streamState, info) where streamState is
 * 'connecting' | 'open' | 'reconnecting' | 'ended' | 'closed'.
 *
 * options.ticket: async () => ticket string, or null to connect without one
 * (api.js eventTicket: null when the page knows no token).
 */
export class JobStream {
  constructor(eventsPath, handlers, options = {}) {
    this.eventsPath = eventsPath;
    this.handlers = handlers;
    this.query = options.query || 'preview=png&preview_hz=4&preview_size=1024';
    this.minBackoffMs = options.minBackoffMs ?? 500;
    this.maxBackoffMs = options.maxBackoffMs ?? 8000;
    this.ticket = options.ticket || null;
    this.backoffMs = this.minBackoffMs;
    this.ws = null;
    this.timer = null;
    this.closedByUs = false;
    this.sawTerminal = false;
    this.firstOnSocket = true;
    this.streamState = 'closed';
    this.attempt = 0; // numbers connect() calls, so a late ticket for an abandoned one is dropped
    // Counters the test hook reports.
    this.connects = 0;
    this.ticketed = 0; // connections opened with a ticket
    this.drops = 0;
    // A token typed while we wait to reconnect (the first connection of a
    // page that did not know it yet was refused): try again now, not after
    // the backoff.
    this.unsubscribe = onTokenChange((token) => {
      if (token && this.timer && !this.closedByUs) {
        clearTimeout(this.timer);
        this.connect();
      }
    });
    this.connect();
  }

  url(ticket) {
    const proto = location.protocol === 'https:' ? 'wss:' : 'ws:';
    const t = ticket ? `&ticket=${encodeURIComponent(ticket)}` : '';
    return `${proto}//${location.host}${this.eventsPath}?${this.query}${t}`;
  }

  setState(s, info = {}) {
    this.streamState = s;
    this.handlers.onState?.(s, info);
  }

  async connect() {
    this.timer = null;
    this.firstOnSocket = true;
    this.setState(this.connects === 0 ? 'connecting' : 'reconnecting', { attempt: this.connects });
    const attempt = ++this.attempt;
    let ticket = null;
    if (this.ticket) {
      try {
        ticket = await this.ticket();
      } catch (e) {
        if (this.closedByUs || attempt !== this.attempt) return;
        this.retry({ reason: `no ticket: ${e.message}` });
        return;
      }
      // close() or a newer connect() while the ticket was on its way.
      if (this.closedByUs || attempt !== this.attempt) return;
    }
    const ws = new WebSocket(this.url(ticket));
    ws.binaryType = 'arraybuffer';
    this.ws = ws;
    this.connects++;
    if (ticket) this.ticketed++;
    ws.onmessage = (ev) => this.onMessage(ws, ev);
    ws.onclose = (ev) => this.onClose(ws, ev);
    // onerror is always followed by onclose, which does the handling.
  }

  onMessage(ws, ev) {
    if (ws !== this.ws) return; // a socket we already gave up on
    if (typeof ev.data === 'string') {
      let msg;
      try {
        msg = JSON.parse(ev.data);
      } catch {
        return; // not an Event: ignore rather than tear the stream down
      }
      if (msg.status) {
        const first = this.firstOnSocket;
        this.firstOnSocket = false;
        if (TERMINAL_STATES.has(msg.status.state)) this.sawTerminal = true;
        if (first) {
          // A live connection again: reset the backoff for the next drop.
          this.backoffMs = this.minBackoffMs;
          this.setState('open');
        }
        this.handlers.onStatus?.(msg.status, { first });
      } else if (msg.progress) {
        this.handlers.onProgress?.(msg.progress);
      }
    } else {
      const frame = parsePreviewFrame(ev.data);
      if (frame) this.handlers.onPreview?.(frame);
    }
  }

  onClose(ws, ev) {
    if (ws !== this.ws) return;
    this.ws = null;
    if (this.closedByUs) {
      this.setState('closed');
      return;
    }
    if (ev.code === 1000 && this.sawTerminal) {
      // The normal end: the final status came, nothing more will happen.
      this.unsubscribe();
      this.setState('ended');
      return;
    }
    this.retry({ code: ev.code, reason: ev.reason });
  }

  /** A drop, or a connection that could not be made: try again after the backoff. */
  retry(info) {
    this.drops++;
    const delay = this.backoffMs;
    this.backoffMs = Math.min(this.backoffMs * 2, this.maxBackoffMs);
    this.setState('reconnecting', { ...info, delayMs: delay });
    this.timer = setTimeout(() => this.connect(), delay);
  }

  /**
   * Closes the socket as if the network had dropped it (for the test hook
   * and for manual testing): the stream treats it as abnormal and reconnects.
   */
  drop() {
    if (this.ws) this.ws.close(4000, 'dropped by the page');
  }

  /** Ends the stream for good (another job was selected). */
  close() {
    this.closedByUs = true;
    this.unsubscribe();
    if (this.timer) clearTimeout(this.timer);
    this.timer = null;
    if (this.ws) this.ws.close(1000, 'page closed the view');
    else this.setState('closed');
  }
}
