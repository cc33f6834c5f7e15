# run_peer.sh's results: prints the medians per configuration as the markdown table
# docs/performance.md quotes, then (with matplotlib) plots true RMS error against time, Cycles'
# sample counts as one line, radbake's targets and presets as points and its convergence curve
# as another line.
#   /usr/bin/python3 tests/bench/plot_peer.py peer.csv curve.csv out.png
import csv
import statistics
import sys

runs_path, curve_path, out_path = sys.argv[1:4]
rows = list(csv.DictReader(open(runs_path)))
configs = list(dict.fromkeys((r["baker"], r["config"]) for r in rows))
median, runs = {}, {}
for key in configs:
    mine = [r for r in rows if (r["baker"], r["config"]) == key]
    runs[key] = len(mine)
    median[key] = (statistics.median(float(r["seconds"]) for r in mine), statistics.median(float(r["rms"]) for r in mine))
print("| baker | settings | runs | median time (s) | RMS error |\n|---|---|---|---|---|")
for (baker, config), (t, e) in median.items():
    print(f"| {baker} | {config} | {runs[(baker, config)]} | {t:.1f} | {100 * e:.2f}% |")

try:
    import matplotlib
except ImportError:
    sys.exit(0)  # the table is printed; the plot needs python3-matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

fig, ax = plt.subplots(figsize=(7, 4.5))
cycles = sorted((median[k] + (k[1],) for k in configs if k[0] == "cycles"), key=lambda v: v[0])
ax.plot([c[0] for c in cycles], [100 * c[1] for c in cycles], "o-", color="tab:orange", label="Blender Cycles (samples per texel)")
for t, e, label in cycles:
    ax.annotate(label.replace(" spp", ""), (t, 100 * e), textcoords="offset points", xytext=(4, 4), fontsize=8, color="tab:orange")
curve = [r for r in csv.DictReader(open(curve_path)) if r["iteration"] != "final"]
if curve:
    ax.plot([float(r["seconds"]) for r in curve], [100 * float(r["rms_with_tail"]) for r in curve], "-", color="tab:blue", alpha=0.5,
            label="radbake, target 2% settings as they converge (solve time)")
# Configurations that bake the same (a preset is a target: the same error to four digits) share
# one point and one label; labels of points close together are stacked rather than overprinted.
points = {}
for (baker, config), (t, e) in median.items():
    if baker == "radbake":
        points.setdefault(round(e, 4), []).append((t, e, config))
placed = []
for group in sorted(points.values(), key=lambda g: g[0][0]):
    t, e = group[0][0], group[0][1]
    ax.plot([t], [100 * e], "s", color="tab:blue", zorder=5)
    near = sum(1 for pt, pe in placed if abs(pt / t - 1) < 0.5 and abs(pe / e - 1) < 0.5)
    ax.annotate(", ".join(c for _, _, c in group), (t, 100 * e), textcoords="offset points", xytext=(6, -10 - 10 * near), fontsize=8,
                color="tab:blue", bbox={"boxstyle": "round,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.8})
    placed.append((t, e))
ax.plot([], [], "s", color="tab:blue", label="radbake, whole bakes")
ax.set_xscale("log")
ax.set_yscale("log")
ax.set_xlabel("seconds, whole process (2 cores)")
ax.set_ylabel("relative RMS irradiance error, %")
ax.set_title("Cornell box, 256 x 256 atlas: error against a 16,384-sample Cycles reference")
ax.grid(True, which="both", alpha=0.3)
ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(out_path, dpi=110)
