#!/usr/bin/env python3
"""Figures of a `mirrorcal study` result directory (docs/studies.md).

    /usr/bin/python3 tools/plot_study.py DIR [--out FIGDIR] [--formats png,svg] [--dpi 110]

Reads DIR/config.txt, poses.csv, results.csv and summary.csv (written by `mirrorcal study`) and
writes into FIGDIR (default DIR/figures):

  poses study:         poses_npoints.{png,svg}  pose vs N_points (direct + alpha * reflected)
                       poses_error.{png,svg}    pose vs translational / rotational error
  mirror-angle study:  mirror_angle_error.{png,svg}        mirror angle vs error per pose/method
                       mirror_angle_convergence.{png,svg}  mirror angle vs convergence rate
  table1 study:        table1.{png,svg}   mAP@50 / mAP@75 / target coverage per column, ours
                                          beside the paper's (averaged over easy and hard)
                       table1_displacement.{png,svg}  mAP@75 against the true mirror
                                          displacement, nominal plane vs recalibrated

Errors are over the successful runs of each cell (mean bar or median line; whiskers/band from
min to max); failed runs are counted in the labels. Needs matplotlib (Debian:
python3-matplotlib, under /usr/bin/python3).
"""
import argparse
import csv
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

# Reproducible SVGs: no timestamps, fixed ids.
matplotlib.rcParams["svg.hashsalt"] = "mirrorcal"
matplotlib.rcParams["svg.fonttype"] = "none"

POSE_LABELS = {"alg1": "Alg. 1", "nlopt-points": "NLopt\nN_points", "nlopt-info": "NLopt\ninfo"}
METHOD_COLOURS = {"rigid": "#c44e52", "constrained-robot": "#4c72b0", "constrained": "#55a868"}


def fnum(s):
    try:
        v = float(s)
    except (TypeError, ValueError):
        return math.nan
    return v


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def read_config(path):
    cfg = {}
    with open(path) as f:
        for line in f:
            if "=" in line:
                k, v = line.rstrip("\n").split("=", 1)
                cfg[k] = v
    return cfg


def pose_label(name):
    if name in POSE_LABELS:
        return POSE_LABELS[name]
    if name.startswith("pose"):
        return "Pose " + name[4:]
    return name


def save(fig, out_dir, stem, formats, dpi):
    paths = []
    for ext in formats:
        p = os.path.join(out_dir, f"{stem}.{ext}")
        meta = {"Date": None} if ext == "svg" else {}
        fig.savefig(p, dpi=dpi, bbox_inches="tight", metadata=meta)
        paths.append(p)
    plt.close(fig)
    return paths


def successful_errors(results, pose, method, angle=None):
    rot, tr = [], []
    for r in results:
        if r["pose"] != pose or r["method"] != method or r["success"] != "true":
            continue
        if angle is not None and abs(fnum(r["mirror_deg"]) - angle) > 5e-4:
            continue
        rot.append(fnum(r["rotation_deg"]))
        tr.append(fnum(r["translation_mm"]))
    return rot, tr


def plot_poses(d, out_dir, formats, dpi):
    poses = read_csv(os.path.join(d, "poses.csv"))
    summary = read_csv(os.path.join(d, "summary.csv"))
    results = read_csv(os.path.join(d, "results.csv"))
    methods = []
    for s in summary:
        if s["method"] not in methods:
            methods.append(s["method"])
    names = [p["pose"] for p in poses]
    labels = [pose_label(n) for n in names]
    written = []

    fig, ax = plt.subplots(figsize=(1.1 * len(names) + 2, 3.4))
    direct = [fnum(p["n_direct"]) for p in poses]
    npts = [fnum(p["n_points"]) for p in poses]
    refl = [n - dd for n, dd in zip(npts, direct)]
    x = range(len(names))
    ax.bar(x, direct, color="#8c8c8c", label="N_direct")
    ax.bar(x, refl, bottom=direct, color="#4c72b0", label="alpha N_reflect")
    for i, v in enumerate(npts):
        ax.text(i, v, f"{v:.0f}", ha="center", va="bottom", fontsize=8)
    ax.set_xticks(list(x))
    ax.set_xticklabels(labels, fontsize=8)
    dec = poses[0]["search_decimation"] if poses else "?"
    ax.set_ylabel(f"N_points (decimation {dec})")
    ax.set_title("Robot points per calibration pose")
    ax.legend(fontsize=8, loc="lower right")
    written += save(fig, out_dir, "poses_npoints", formats, dpi)

    fig, axes = plt.subplots(1, 2, figsize=(2 * (0.9 * len(names) + 1.5), 3.6))
    width = 0.8 / max(1, len(methods))
    for k, m in enumerate(methods):
        for panel, (ax, key, unit) in enumerate(
            zip(axes, ("translation", "rotation"), ("mm", "deg"))
        ):
            means, lo, hi, xs = [], [], [], []
            for i, n in enumerate(names):
                rot, tr = successful_errors(results, n, m)
                vals = tr if key == "translation" else rot
                xs.append(i - 0.4 + width * (k + 0.5))
                if vals:
                    mu = sum(vals) / len(vals)
                    means.append(mu)
                    lo.append(mu - min(vals))
                    hi.append(max(vals) - mu)
                else:
                    means.append(0.0)
                    lo.append(0.0)
                    hi.append(0.0)
            ax.bar(xs, means, width, yerr=[lo, hi], capsize=2,
                   color=METHOD_COLOURS.get(m, None), label=m if panel == 0 else None)
            for i, n in enumerate(names):
                runs = [r for r in results if r["pose"] == n and r["method"] == m]
                failed = sum(1 for r in runs if r["success"] != "true")
                if failed:
                    ax.annotate(f"{failed}/{len(runs)}\nfailed", (xs[i], means[i] + hi[i]),
                                xytext=(0, 2), textcoords="offset points", ha="center",
                                va="bottom", fontsize=6)
    for ax, key, unit in zip(axes, ("translational", "rotational"), ("mm", "deg")):
        ax.set_xticks(range(len(names)))
        ax.set_xticklabels(labels, fontsize=8)
        ax.set_ylabel(f"mean {key} error ({unit})")
        ax.set_title(f"{key.capitalize()} error (min-max whiskers)")
    fig.legend(loc="upper center", ncol=len(methods), fontsize=8, bbox_to_anchor=(0.5, 1.06))
    written += save(fig, out_dir, "poses_error", formats, dpi)
    return written


def plot_mirror_angle(d, out_dir, formats, dpi, cfg):
    summary = read_csv(os.path.join(d, "summary.csv"))
    results = read_csv(os.path.join(d, "results.csv"))
    keys = []
    for s in summary:
        k = (s["pose"], s["method"])
        if k not in keys:
            keys.append(k)
    styles = ["-o", "--s", ":^", "-.v", "-D", "--x"]
    written = []

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for j, (pose, method) in enumerate(keys):
        rows = [s for s in summary if s["pose"] == pose and s["method"] == method]
        angles = [fnum(s["mirror_deg"]) for s in rows]
        colour = METHOD_COLOURS.get(method, None)
        style = styles[(j // 1) % len(styles)] if colour is None else styles[
            [p for p, _ in keys].index(pose) % len(styles)]
        for ax, key in zip(axes, ("rotation", "translation")):
            unit = "deg" if key == "rotation" else "mm"
            med = [fnum(s[f"{key}_median_{unit}"]) for s in rows]
            lo, hi = [], []
            for a in angles:
                rot, tr = successful_errors(results, pose, method, a)
                vals = rot if key == "rotation" else tr
                lo.append(min(vals) if vals else math.nan)
                hi.append(max(vals) if vals else math.nan)
            ax.plot(angles, med, style, color=colour, ms=4,
                    label=f"{pose_label(pose).replace(chr(10), ' ')}, {method}")
            ax.fill_between(angles, lo, hi, color=colour, alpha=0.12, linewidth=0)
    finite = lambda vals: [v for v in vals if v == v and v > 0]  # noqa: E731
    for ax, key, unit in zip(axes, ("rotational", "translational"), ("deg", "mm")):
        ax.set_xlabel("true mirror angle about the horizontal axis (deg)")
        ax.set_ylabel(f"{key} error ({unit}), median; band min-max")
        col = "rotation_median_deg" if unit == "deg" else "translation_median_mm"
        vals = finite([fnum(s[col]) for s in summary])
        if vals and max(vals) / max(min(vals), 1e-12) > 100:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].set_title("Rotational error vs mirror angle")
    axes[1].set_title("Translational error vs mirror angle")
    axes[1].legend(fontsize=7)
    written += save(fig, out_dir, "mirror_angle_error", formats, dpi)

    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    for j, (pose, method) in enumerate(keys):
        rows = [s for s in summary if s["pose"] == pose and s["method"] == method]
        ax.plot([fnum(s["mirror_deg"]) for s in rows],
                [100 * fnum(s["convergence_rate"]) for s in rows],
                styles[[p for p, _ in keys].index(pose) % len(styles)],
                color=METHOD_COLOURS.get(method, None), ms=4,
                label=f"{pose_label(pose).replace(chr(10), ' ')}, {method}")
    ax.set_ylim(-5, 105)
    ax.set_xlabel("true mirror angle about the horizontal axis (deg)")
    ax.set_ylabel("converged runs (%)")
    ax.set_title("Convergence: success, rot < %s deg, trans < %s mm" % (
        cfg.get("converge_rotation_deg", "?"), cfg.get("converge_translation_mm", "?")),
        fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    written += save(fig, out_dir, "mirror_angle_convergence", formats, dpi)
    return written


TABLE1_LABELS = {"direct": "Direct\nonly", "reflection": "Reflection\nonly",
                 "direct+reflection": "Direct +\nreflection", "two-sensors": "Two\nsensors"}


def table1_label(name):
    if name in TABLE1_LABELS:
        return TABLE1_LABELS[name]
    kind, _, deg = name.partition("@")
    return f"{'Nominal' if kind == 'nominal' else 'Recalib.'}\nmirror\n{float(deg):+g} deg"


def plot_table1(d, out_dir, formats, dpi):
    rows = read_csv(os.path.join(d, "table1.csv"))
    written = []
    # Table I: the four strategies and the displaced-mirror columns at the study's displacement.
    cfg = read_config(os.path.join(d, "config.txt"))
    disp = fnum(cfg.get("displacement_deg"))
    shown = [r for r in rows if fnum(r["mirror_deg"]) == 0.0 or abs(fnum(r["mirror_deg"]) - disp) < 5e-4]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2), sharey=True)
    metrics = [("map50_avg", "paper_map50_avg", "mAP@50 (%)"), ("map75_avg", "paper_map75_avg", "mAP@75 (%)"),
               ("coverage_relative", "paper_coverage", "target coverage rel. to two sensors (%)")]
    x = list(range(len(shown)))
    for ax, (key, paper_key, title) in zip(axes, metrics):
        ours = [fnum(r[key]) for r in shown]
        paper = [fnum(r[paper_key]) for r in shown]
        ax.bar([i - 0.2 for i in x], ours, width=0.4, color="#4c72b0", label="mirrorcal (simulated)")
        ax.bar([i + 0.2 for i in x], [0 if math.isnan(p) else p for p in paper], width=0.4, color="#bbbbbb",
               label="paper (Table I)")
        for i, v in enumerate(ours):
            if not math.isnan(v):
                ax.text(i - 0.2, v + 1, f"{v:.1f}", ha="center", va="bottom", fontsize=7)
        for i, v in enumerate(paper):
            if not math.isnan(v):
                ax.text(i + 0.2, v + 1, f"{v:.1f}", ha="center", va="bottom", fontsize=7, color="#555555")
        ax.set_xticks(x)
        ax.set_xticklabels([table1_label(r["column"]) for r in shown], fontsize=7)
        ax.set_title(title, fontsize=9)
        ax.set_ylim(0, 115)
        ax.grid(axis="y", alpha=0.3)
    axes[0].legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.22), ncol=2)
    fig.suptitle(f"Table I: {rows[0]['images_easy']} easy + {rows[0]['images_hard']} hard frames "
                 f"(averaged = mean of easy and hard)", fontsize=10)
    written += save(fig, out_dir, "table1", formats, dpi)

    sweep = read_csv(os.path.join(d, "sweep.csv"))
    if len({r["mirror_deg"] for r in sweep}) > 1:
        fig, ax = plt.subplots(figsize=(6, 4))
        lows = [fnum(r["map75_avg"]) for r in sweep] + [fnum(r["map75_avg"]) for r in rows]
        lows = [v for v in lows if not math.isnan(v)]
        for plane, colour, label in (("nominal", "#c44e52", "nominal mirror (not recalibrated)"),
                                     ("calibrated", "#4c72b0", "recalibrated mirror")):
            pts = sorted((fnum(r["mirror_deg"]), fnum(r["map75_avg"])) for r in sweep if r["plane"] == plane)
            ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", color=colour, label=label)
        for name, style, label in (("two-sensors", "--", "two sensors"), ("direct", ":", "direct only")):
            ref = [fnum(r["map75_avg"]) for r in rows if r["column"] == name]
            if ref:
                ax.axhline(ref[0], color="#555555", ls=style, lw=1, label=label)
        ax.set_xlabel("true mirror rotation about its horizontal axis (deg)")
        ax.set_ylabel("mAP@75, direct + reflection (%)")
        ax.set_ylim(max(0.0, min(lows) - 10.0) if lows else 0.0, 101)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        written += save(fig, out_dir, "table1_displacement", formats, dpi)
    return written


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dir", help="study result directory (mirrorcal study --out)")
    ap.add_argument("--out", help="figure directory (default DIR/figures)")
    ap.add_argument("--formats", default="png,svg", help="comma-separated (png,svg)")
    ap.add_argument("--dpi", type=int, default=110)
    a = ap.parse_args(argv)
    if not os.path.isfile(os.path.join(a.dir, "config.txt")):
        sys.exit(f"plot_study.py: {a.dir}: missing config.txt (not a mirrorcal study directory)")
    cfg = read_config(os.path.join(a.dir, "config.txt"))
    needed = ("table1.csv", "sweep.csv") if cfg.get("study") == "table1" else \
        ("poses.csv", "results.csv", "summary.csv")
    for f in needed:
        if not os.path.isfile(os.path.join(a.dir, f)):
            sys.exit(f"plot_study.py: {a.dir}: missing {f} (not a complete mirrorcal study directory)")
    out_dir = a.out or os.path.join(a.dir, "figures")
    os.makedirs(out_dir, exist_ok=True)
    formats = [f for f in a.formats.split(",") if f]
    if cfg.get("study") == "poses":
        written = plot_poses(a.dir, out_dir, formats, a.dpi)
    elif cfg.get("study") == "mirror-angle":
        written = plot_mirror_angle(a.dir, out_dir, formats, a.dpi, cfg)
    elif cfg.get("study") == "table1":
        written = plot_table1(a.dir, out_dir, formats, a.dpi)
    else:
        sys.exit(f"plot_study.py: {a.dir}/config.txt: unknown study '{cfg.get('study')}'")
    for p in written:
        print(p)


if __name__ == "__main__":
    main()
