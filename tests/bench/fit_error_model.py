#!/usr/bin/env python3
"""Fits quality.target_error's model (server/engine/error_model.h) to convergence runs:

    error^2 = e0^2 + (c_e q / resolution)^2 + (c p / resolution)^2 + (k r)^2

e0 the error no patch size or convergence removes (radbake's approximations against the
reference, and the reference's own noise), c_e q / resolution the floor of q x q emitter
patches, c p / resolution that of the other p x p patch shooters, r the chart residual, k its
gain with the extrapolated tail. The CSV is radbake_converge's (label pPeQ, ..., chart_residual,
rms, rms_with_tail), as tests/bench/run_target_fit.sh writes it.
The fit is a non-negative least squares in e0^2, c_e^2, c^2 and k^2 on the squared errors, each row
weighted by 1 / error^2 so that every row counts by its relative miss. It prints the fit, the
largest true / estimate, and each patch size's time to each error level.
    /usr/bin/python3 tests/bench/fit_error_model.py docs/accuracy/target_fit.csv --resolution 256
"""
import argparse
import csv
import itertools
import math

import numpy as np


def nnls(a, b):
    """Least squares with x >= 0, by trying every set of free variables (a few unknowns)."""
    best = None
    n = a.shape[1]
    for size in range(1, n + 1):
        for free in itertools.combinations(range(n), size):
            x_free, *_ = np.linalg.lstsq(a[:, free], b, rcond=None)
            if np.any(x_free < 0):
                continue
            x = np.zeros(n)
            x[list(free)] = x_free
            cost = float(np.sum((a @ x - b) ** 2))
            if best is None or cost < best[0]:
                best = (cost, x)
    return best[1]


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("csv")
    parser.add_argument("--resolution", type=int, required=True)
    parser.add_argument("--levels", default="0.10,0.05,0.03,0.02,0.015")
    args = parser.parse_args()
    rows = []
    with open(args.csv) as f:
        for row in csv.DictReader(f):
            if not row["label"].startswith("p") or not row["chart_residual"]:
                continue
            p, _, q = row["label"][1:].partition("e")
            rows.append({"p": int(p), "q": int(q or p), "seconds": float(row["seconds"]),
                         "r": float(row["chart_residual"]), "error": float(row["rms_with_tail"])})
    # Early readbacks, where every chart still holds what it received, saturate the measure
    # (docs/accuracy.md): the model is fitted where target mode may stop, r <= 0.7.
    fitted = [r for r in rows if r["r"] <= 0.7]
    a = np.array([[1.0, (r["q"] / args.resolution) ** 2, (r["p"] / args.resolution) ** 2, r["r"] ** 2] for r in fitted])
    b = np.array([r["error"] ** 2 for r in fitted])
    w = 1.0 / b
    x = nnls(a * w[:, None], b * w)
    e0, c_e, c, k = (math.sqrt(v) for v in x)
    print(f"fit over {len(fitted)} readbacks (chart residual <= 0.7): e0 = {e0:.4f}, c_e = {c_e:.3f}, c = {c:.3f}, k = {k:.4f}")
    ratios = [r["error"] / math.sqrt(row @ x) for r, row in zip(fitted, a)]
    worst = fitted[int(np.argmax(ratios))]
    print(f"true / estimate: {min(ratios):.3f} to {max(ratios):.3f} (largest at p {worst['p']}, emitters {worst['q']}, r {worst['r']:.3f})")
    levels = [float(v) for v in args.levels.split(",")]
    print("seconds to each error (first readback at or below it):")
    print("| patch | emitter patch | " + " | ".join(f"{100 * v:g}%" for v in levels) + " |")
    print("|---|---|" + "---|" * len(levels))
    for p, q in sorted({(r["p"], r["q"]) for r in rows}, reverse=True):
        mine = [r for r in rows if (r["p"], r["q"]) == (p, q)]
        cells = []
        for level in levels:
            hit = next((r for r in mine if r["error"] <= level), None)
            cells.append(f"{hit['seconds']:.1f} (r {hit['r']:.2f})" if hit else f"> {mine[-1]['seconds']:.0f}, best {100 * min(r['error'] for r in mine):.2f}%")
        print(f"| {p} | {q} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
