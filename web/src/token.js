// The page's side of API tokens (docs/web.md, "Signing in"): the dialog that
// asks for a token when the daemon answers 401, the "forget token" control,
// and result downloads that carry the token.
//
// api.js owns the token itself (sessionStorage, the Authorization header, one
// shared prompt for concurrent 401s); this module is only the DOM around it.

import { currentToken, downloadWithToken, forgetToken, onTokenChange, ApiError } from './api.js';

// What an HTTP header value may hold; anything else makes fetch() throw before
// the daemon could say what is wrong, so the dialog says it instead.
const TOKEN_CHARS = /^[\x21-\x7e]+$/;

export class TokenPrompt {
  /**
   * dialog: the <dialog> holding #token-form, #token-message, #token-lead and
   * #token-input. forgetBox: the element shown while a token is known, with
   * the #forget-token button in it. onForget: called after the token was dropped.
   */
  constructor(dialog, forgetBox, { onForget } = {}) {
    this.dialog = dialog;
    this.form = dialog.querySelector('#token-form');
    this.lead = dialog.querySelector('#token-lead');
    this.message = dialog.querySelector('#token-message');
    this.input = dialog.querySelector('#token-input');
    this.forgetBox = forgetBox;
    this.resolve = null;
    this.prompts = 0; // how many times the dialog was opened (the test hook reports it)

    this.form.addEventListener('submit', (ev) => {
      ev.preventDefault();
      this.submit();
    });
    // Escape would close a modal dialog and leave every request waiting: the
    // page can do nothing without the token, so the dialog stays.
    dialog.addEventListener('cancel', (ev) => ev.preventDefault());

    forgetBox.querySelector('#forget-token').addEventListener('click', () => {
      forgetToken();
      onForget?.();
    });
    onTokenChange(() => this.renderForget());
    this.renderForget();
  }

  renderForget() {
    this.forgetBox.hidden = !currentToken();
  }

  /**
   * Asks for a token: `err` is the daemon's 401 (its message says why),
   * `refused` whether it refused a token the page sent. Resolves to the token.
   */
  ask(err, { refused = false } = {}) {
    this.prompts++;
    this.lead.textContent = refused
      ? 'The daemon refused that token. Enter another one:'
      : 'This daemon needs an API token for its job API. Enter one of the tokens it was started with (--auth-token-file):';
    this.message.textContent = err instanceof ApiError ? err.describe() : String(err?.message || err);
    this.input.value = '';
    if (!this.dialog.open) this.dialog.showModal();
    this.input.focus();
    return new Promise((resolve) => {
      this.resolve = resolve;
    });
  }

  submit() {
    const token = this.input.value.trim();
    if (!token || !TOKEN_CHARS.test(token)) {
      this.message.textContent = 'A token is printable ASCII without spaces.';
      this.input.focus();
      return;
    }
    const resolve = this.resolve;
    this.resolve = null;
    this.input.value = '';
    this.dialog.close();
    resolve?.(token);
  }

  /** What the test hook reports. */
  snapshot() {
    return {
      tokenKnown: !!currentToken(),
      tokenPrompts: this.prompts,
      tokenPromptOpen: this.dialog.open,
      tokenMessage: this.dialog.open ? this.message.textContent : '',
    };
  }
}

/**
 * Result links are plain `<a href download>` (class result-link), which the
 * browser follows without any header: right for a daemon without tokens. With
 * a token known, a click fetches the file with the header instead and hands
 * it over as a download under the same name. onError(text) reports a failure.
 */
export function interceptResultDownloads(root, onError) {
  root.addEventListener('click', (ev) => {
    const a = ev.target.closest?.('a.result-link[download]');
    if (!a || !currentToken()) return;
    ev.preventDefault();
    downloadWithToken(a.href, a.getAttribute('download')).catch((e) => {
      onError(`Download of ${a.dataset.result || a.href} failed: ${e instanceof ApiError ? e.describe() : e.message}`);
    });
  });
}
