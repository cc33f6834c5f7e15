// Convergence chart: residual (unshot / injected power, log scale) against
// the bake's elapsed seconds, one point per progress event.
//
// A bake can send hundreds of progress events a second, so: every point is
// kept (the count is what the page reports), but drawing is batched to one
// update per animation frame with animations off, and chart.js's decimation
// plugin thins what is drawn once there are many points.

import {
  Chart, LineController, LineElement, PointElement, LinearScale, LogarithmicScale,
  Tooltip, Decimation,
} from 'chart.js';

Chart.register(LineController, LineElement, PointElement, LinearScale, LogarithmicScale, Tooltip, Decimation);

export class ResidualChart {
  constructor(canvas) {
    this.points = [];
    this.pending = false;
    this.chart = new Chart(canvas, {
      type: 'line',
      data: {
        datasets: [{
          label: 'residual',
          data: this.points,
          borderColor: '#f0a030',
          backgroundColor: '#f0a030',
          borderWidth: 1.5,
          pointRadius: 0,
          // Decimation needs unparsed {x, y} data on a linear x axis.
          parsing: false,
          normalized: true,
        }],
      },
      options: {
        animation: false,
        responsive: true,
        maintainAspectRatio: false,
        parsing: false,
        interaction: { mode: 'nearest', axis: 'x', intersect: false },
        plugins: {
          legend: { display: false },
          decimation: { enabled: true, algorithm: 'lttb', samples: 400, threshold: 800 },
          tooltip: {
            callbacks: {
              label: (ctx) => `residual ${ctx.parsed.y.toExponential(3)} at ${ctx.parsed.x.toFixed(1)} s`,
            },
          },
        },
        scales: {
          x: {
            type: 'linear',
            title: { display: true, text: 'elapsed (s)', color: '#aaa' },
            ticks: { color: '#aaa' },
            grid: { color: '#333' },
          },
          y: {
            type: 'logarithmic',
            title: { display: true, text: 'residual', color: '#aaa' },
            // Label only 1, 2 and 5 times a power of ten: chart.js puts a tick
            // on every integer mantissa, which would print the same rounded
            // label several times.
            ticks: { color: '#aaa', callback: logTickLabel },
            grid: { color: '#333' },
          },
        },
      },
    });
  }

  /**
   * Adds one point. Points must go forward in time: after a reconnect the
   * first events may repeat what we already have, and those are skipped.
   * A zero residual (omitted field) has no place on a log axis.
   */
  add(elapsedS, residual) {
    if (!(residual > 0) || !Number.isFinite(elapsedS)) return false;
    const last = this.points[this.points.length - 1];
    if (last && elapsedS <= last.x) return false;
    this.points.push({ x: elapsedS, y: residual });
    this.scheduleUpdate();
    return true;
  }

  /** Replaces the curve, e.g. with report.json's history for a finished job. */
  setAll(pairs) {
    this.points.length = 0;
    for (const [x, y] of pairs) {
      if (y > 0 && Number.isFinite(x)) this.points.push({ x, y });
    }
    this.scheduleUpdate();
  }

  clear() {
    this.points.length = 0;
    this.scheduleUpdate();
  }

  get count() {
    return this.points.length;
  }

  scheduleUpdate() {
    if (this.pending) return;
    this.pending = true;
    requestAnimationFrame(() => {
      this.pending = false;
      // The decimation plugin swaps in its own array while drawing; handing
      // chart.js our array again makes it notice the new points.
      this.chart.data.datasets[0].data = this.points;
      this.chart.update('none');
    });
  }
}

function logTickLabel(v) {
  const x = Number(v);
  if (!(x > 0)) return '';
  const m = x / 10 ** Math.floor(Math.log10(x) + 1e-9);
  return [1, 2, 5].some((k) => Math.abs(m - k) < 1e-6) ? x.toExponential(0) : '';
}
