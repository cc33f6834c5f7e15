"""Turns radbake_accuracy's CSVs into gnuplot data and script, and the tables of docs/accuracy.md.

usage: accuracy_report.py OUT_DIR WORK_DIR MACHINE
"""
import csv
import datetime
import os
import re
import sys

out_dir, work, machine = sys.argv[1], sys.argv[2], sys.argv[3]
rows = list(csv.DictReader(open(os.path.join(out_dir, "accuracy.csv"))))
presets = list(csv.DictReader(open(os.path.join(out_dir, "presets.csv")))) if os.path.exists(os.path.join(out_dir, "presets.csv")) else []
convergence = list(csv.DictReader(open(os.path.join(out_dir, "convergence.csv"))))
scenes = list(dict.fromkeys(r["scene"] for r in rows))


def pareto(points):
    """Indices of the points no other point beats in both time and error."""
    front = []
    for i, p in enumerate(points):
        if not any((q[0] <= p[0] and q[1] <= p[1]) and (q[0] < p[0] or q[1] < p[1]) for q in points):
            front.append(i)
    return sorted(front, key=lambda i: points[i][0])


for r in rows:
    r["time_s"], r["rms"], r["max"] = float(r["time_s"]), float(r["rms"]), float(r["max"])
front_of = {}
for scene in scenes:
    mine = [r for r in rows if r["scene"] == scene]
    idx = pareto([(r["time_s"], r["rms"]) for r in mine])
    front_of[scene] = [mine[i] for i in idx]
    for i, r in enumerate(mine):
        r["pareto"] = i in idx
    groups = list(dict.fromkeys(r["group"] for r in mine))
    for g, group in enumerate(groups):
        with open(os.path.join(work, f"{scene}-{g}.dat"), "w") as f:
            for r in mine:
                if r["group"] == group:
                    f.write(f"{r['time_s']} {r['rms']}\n")
    with open(os.path.join(work, f"{scene}-front.dat"), "w") as f:
        for r in front_of[scene]:
            f.write(f"{r['time_s']} {r['rms']}\n")
    with open(os.path.join(work, f"{scene}-conv.dat"), "w") as f:
        for c in convergence:
            if c["scene"] == scene:
                f.write(f"{c['time_s']} {c['residual']} {c['rms']}\n")

# gnuplot: error against time with the front, and one bake's residual and error against time.
gp = [f"set terminal pngcairo size 1200,900 font \",10\" noenhanced", "set logscale xy", "set grid", "set key top right font ',8'"]
gp.append(f'set output "{out_dir}/error_vs_time.png"')
gp.append('set multiplot layout 2,2 title "Irradiance error (relative RMS) against bake time; line: Pareto front"')
for scene in scenes:
    mine = [r for r in rows if r["scene"] == scene]
    groups = list(dict.fromkeys(r["group"] for r in mine))
    plots = [f'"{work}/{scene}-{g}.dat" using 1:2 with points pt 7 ps 1.2 title "{group}"' for g, group in enumerate(groups)]
    plots.append(f'"{work}/{scene}-front.dat" using 1:2 with lines lw 2 lc rgb "black" title "front"')
    gp += [f'set title "{scene}"', 'set xlabel "time (s)"', 'set ylabel "relative RMS error"', "plot " + ", ".join(plots)]
gp.append("unset multiplot")
gp.append(f'set output "{out_dir}/convergence.png"')
gp.append('set multiplot layout 2,2 title "One bake (base settings): residual and true error against time"')
for scene in scenes:
    gp += [f'set title "{scene}"', 'set xlabel "time (s)"', 'set ylabel "residual, relative RMS error"',
           f'plot "{work}/{scene}-conv.dat" using 1:2 with linespoints title "residual", "" using 1:3 with linespoints title "true error (RMS)"']
gp.append("unset multiplot")
open(os.path.join(work, "plots.gp"), "w").write("\n".join(gp) + "\n")


def fmt_row(r):
    star = "**" if r.get("pareto") else ""
    return (f"| {r['group']} | {r['value'] if r['value'] != '-' else r['parameter']} | {star}{r['time_s']:.2f}{star} | {r['iterations']} | "
            f"{int(r['texels'])} | {float(r['residual']):.1e} | {star}{100 * r['rms']:.2f}{star} | {100 * r['max']:.1f} |")


tables = []
for scene in scenes:
    tables.append(f"\n#### {scene}\n\n| varied | value | time (s) | iterations | texels | residual | RMS error (%) | max error (% of mean) |\n|---|---|---|---|---|---|---|---|")
    tables += [fmt_row(r) for r in rows if r["scene"] == scene]
if presets:
    tables.append("\n#### The presets (`quality=`), Cornell box at 64 x 64 against the 128 x 128 reference\n\n"
                  "| preset | time (s) | iterations | residual | RMS error (%) | max error (% of mean) |\n|---|---|---|---|---|---|")
    for p in presets:
        if p["scene"] == "cornell":
            tables.append(f"| {p['value']} | {float(p['time_s']):.2f} | {p['iterations']} | {float(p['residual']):.1e} | "
                          f"{100 * float(p['rms']):.2f} | {100 * float(p['max']):.1f} |")
targets_path = os.path.join(out_dir, "target.csv")
if os.path.exists(targets_path):
    targets = list(csv.DictReader(open(targets_path)))
    worst = max(float(t["true_over_estimate"]) for t in targets)
    tables.append("\n#### `quality.target_error`: the estimate against the true error\n\n"
                  f"Largest true / estimate: **{worst:.2f}** (above 1: the estimate was optimistic by that factor).\n\n"
                  "| scene | target | p, q | chart residual: stop, reached | tail's term: stop, reached | tail's share, next bounce | time (s) | iterations | residual | floor (%) | estimate (%) | true RMS (%) | without the tail (%) | true / estimate |\n"
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for t in targets:
        tables.append(f"| {t['scene']} | {t['target']} | {t['patch_size']}, {t['emitter_patch_size']} | "
                      f"{float(t['stop_chart_residual']):.3f}, {float(t['chart_residual']):.3f} | "
                      f"{float(t['stop_tail_error']):.4f}, {float(t['tail_term']):.4f} | "
                      f"{float(t['tail_share']):.3f}, {float(t['tail_next_bounce']):.2f} | {float(t['time_s']):.2f} | "
                      f"{t['iterations']} | {float(t['residual']):.1e} | {100 * float(t['floor']):.2f} | {100 * float(t['estimate']):.2f} | "
                      f"{100 * float(t['rms']):.2f} | {100 * float(t['rms_without_tail']):.2f} | {float(t['true_over_estimate']):.2f} |")
block = (f"<!-- BEGIN accuracy tables -->\nMachine: {machine}. Measured {datetime.date.today()} by "
         f"`bash tests/bench/run_accuracy.sh`; bold: on the Pareto front of its scene.\n" + "\n".join(tables) + "\n<!-- END accuracy tables -->")
doc_path = "docs/accuracy.md"
doc = open(doc_path).read() if os.path.exists(doc_path) else "<!-- BEGIN accuracy tables -->\n<!-- END accuracy tables -->\n"
doc = re.sub(r"<!-- BEGIN accuracy tables -->.*<!-- END accuracy tables -->", lambda m: block, doc, flags=re.S)
open(doc_path, "w").write(doc)
