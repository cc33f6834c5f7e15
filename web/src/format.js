// Small display helpers shared by the job list and the job view.

import { num } from './api.js';

export function fmtSeconds(v) {
  const s = num(v, NaN);
  if (!Number.isFinite(s) || s < 0) return '–';
  if (s < 60) return `${s.toFixed(1)} s`;
  const m = Math.floor(s / 60);
  return `${m} min ${Math.round(s - m * 60)} s`;
}

export function fmtResidual(v) {
  // The residual starts at 1 and omitted means 0 (a finished bake rarely has exactly 0).
  const r = num(v, 0);
  return r > 0 ? r.toExponential(2) : '0';
}

export function fmtInt(v) {
  return num(v, 0).toLocaleString('en-US');
}

/** Builds an element: el('td', {class: 'x'}, 'text', child...). */
export function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === 'class') e.className = v;
    else if (k === 'dataset') Object.assign(e.dataset, v);
    else if (k.startsWith('on')) e.addEventListener(k.slice(2), v);
    else e.setAttribute(k, v === true ? '' : v);
  }
  for (const c of children) {
    if (c === undefined || c === null || c === false) continue;
    e.append(c instanceof Node ? c : String(c));
  }
  return e;
}
