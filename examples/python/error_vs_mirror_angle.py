#!/usr/bin/env python3
"""The error-vs-mirror-angle figure, computed and drawn from Python with the mirrorcal package.

Runs the mirror-angle study (docs/studies.md) on the simulated default cell: for each true
rotation of the mirror about its horizontal axis, simulate a calibration capture, calibrate it
from the nominal mirror, and compare the estimate with the simulator's truth. Then plots the
rotational and translational error of H_m (E = H_est^-1 H_true) against the mirror angle, per
method (median over the runs, min-max band), and marks runs that did not converge.

    PYTHONPATH=build/release/python /usr/bin/python3 examples/python/error_vs_mirror_angle.py \
        --range 5 --step 1 --runs 3 --out error_vs_mirror_angle.png

CI runs a short sweep (three angles, one run, every 4th pixel). Needs numpy and matplotlib
(Debian: python3-numpy, python3-matplotlib, under /usr/bin/python3).
"""
import argparse
import os
import sys

import numpy as np

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import mirrorcal as mc  # noqa: E402

COLOURS = {"rigid": "#c44e52", "constrained-robot": "#4c72b0", "constrained": "#55a868"}


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--angles-deg", help="explicit mirror angles, comma-separated (deg)")
    p.add_argument("--range", type=float, default=5.0, help="sweep -R..+R (deg) [5]")
    p.add_argument("--step", type=float, default=1.0, help="sweep step (deg) [1]")
    p.add_argument("--runs", type=int, default=3, help="repetitions (noise seeds) per angle [3]")
    p.add_argument("--decimation", type=int, default=2, help="render every n-th pixel [2]")
    p.add_argument("--methods", default="constrained,constrained-robot",
                   help="comma-separated: constrained, constrained-robot, rigid")
    p.add_argument("--pose", default="pose1", help="robot pose (pose1..pose5, alg1) [pose1]")
    p.add_argument("--cell", help="cell file (default: the built-in default cell)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--jobs", type=int, default=1, help="captures calibrated concurrently")
    p.add_argument("--min-converged", type=int, default=0,
                   help="exit 1 when fewer runs converged (a check for CI) [0]")
    a = p.parse_args(argv)
    if a.angles_deg:
        a.angles = [float(x) for x in a.angles_deg.split(",")]
    else:
        if not (a.range >= 0 and a.step > 0):
            p.error("--range must be >= 0 and --step > 0")
        n = int(round(a.range / a.step))
        a.angles = [round(-a.range + i * a.step, 9) for i in range(2 * n + 1)]
    a.method_list = [m for m in a.methods.split(",") if m]
    out_dir = os.path.dirname(os.path.abspath(a.out))
    if not os.path.isdir(out_dir):
        p.error(f"--out: directory {out_dir} does not exist")
    return a


def main(argv):
    a = parse_args(argv)
    cell = mc.load_cell(a.cell) if a.cell else mc.default_cell()

    def progress(done, total, what):
        if done >= 0:
            print(f"  run {done}/{total}: {what}", file=sys.stderr, flush=True)

    result = mc.mirror_angle_study(a.angles, cell=cell, poses=[a.pose], methods=a.method_list,
                                   runs=a.runs, decimation=a.decimation, seed=a.seed,
                                   jobs=a.jobs, progress=progress)
    rec = result.records()  # dict of numpy arrays, one entry per results.csv column

    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    panels = [("rotation_deg", "rotational error of $H_m$ (deg)"),
              ("translation_mm", "translational error of $H_m$ (mm)")]
    angles = np.array(sorted(set(rec["mirror_deg"].tolist())))
    for method in a.method_list:
        colour = COLOURS.get(method, None)
        sel = rec["method"] == method
        for ax, (key, label) in zip(axes, panels):
            med, lo, hi = [], [], []
            for ang in angles:
                ok = sel & (rec["mirror_deg"] == ang) & rec["success"]
                v = rec[key][ok]
                med.append(np.median(v) if len(v) else np.nan)
                lo.append(v.min() if len(v) else np.nan)
                hi.append(v.max() if len(v) else np.nan)
            ax.plot(angles, med, "o-", color=colour, label=method)
            ax.fill_between(angles, lo, hi, color=colour, alpha=0.2, linewidth=0)
            failed = sel & ~rec["converged"]
            if failed.any():
                ax.plot(rec["mirror_deg"][failed], np.zeros(failed.sum()), "x", color=colour,
                        markersize=9, label=f"{method}: not converged ({failed.sum()})")
            ax.set_xlabel("true mirror rotation about its horizontal axis (deg)")
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
            ax.set_ylim(bottom=0)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Calibration error vs mirror angle ({cell_label(result)}, {a.pose}, "
                 f"{a.runs} run(s) per angle, decimation {a.decimation}; median, min-max band)",
                 fontsize=10)
    fig.savefig(a.out, dpi=110)
    print(result.summary_table())
    if not os.path.getsize(a.out) > 0:
        print(f"error_vs_mirror_angle: {a.out} was not written", file=sys.stderr)
        return 1
    print(f"figure: {a.out}")
    converged = int(rec["converged"].sum())
    print(f"{converged} of {len(rec['converged'])} runs converged")
    if converged < a.min_converged:
        print(f"error_vs_mirror_angle: fewer than --min-converged {a.min_converged}",
              file=sys.stderr)
        return 1
    return 0


def cell_label(result):
    return f"cell '{result.cell_name}'"


if __name__ == "__main__":
    try:
        sys.exit(main(sys.argv[1:]))
    except mc.InputError as e:
        print(f"error_vs_mirror_angle: {e}", file=sys.stderr)
        sys.exit(2)
