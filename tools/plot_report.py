#!/usr/bin/env python3
"""Figures of a `mirrorcal report` directory (docs/report.md).

    /usr/bin/python3 tools/plot_report.py DIR [--dpi 110]

Reads DIR/report.json, residuals.csv, fused.csv and uncertainty.csv (written by
`mirrorcal report`) and writes into DIR:

  residual_histogram.png  signed point-to-plane residuals of the virtual points, one
                          histogram per tilt (calibrated mirror), the nominal mirror's in grey
  residual_map.png        the residuals on a bird's-eye map of the cell (W x/y), coloured by
                          signed residual, over the direct scan
  fused_top.png           the virtual points unreflected with the nominal mirror (left) and the
                          calibrated one (right), over the direct scan, seen from above
  fused_side.png          the same from the side (x_W against height z_W)
  uncertainty_map.png     1-sigma displacement of a floor point seen through the mirror, across
                          the working area (from the calibration's covariance)

Needs matplotlib and numpy (Debian: python3-matplotlib, python3-numpy, under /usr/bin/python3).
"""
import argparse
import csv
import json
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

DIRECT_COLOUR = "#5a6570"
FLOOR_BAND_M = 0.015  # the top view leaves out the floor: points up to this height (m)
TILT_COLOURS = ["#e07020", "#2a7fd4", "#2ca02c", "#9467bd", "#d62728", "#8c564b", "#e377c2"]


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def fnum(s):
    try:
        return float(s)
    except (TypeError, ValueError):
        return math.nan


def tilt_colour(i):
    return TILT_COLOURS[i % len(TILT_COLOURS)]


def residual_histogram(rep, rows, out, dpi):
    """Left: the calibrated mirror's residuals per tilt, zoomed on their spread. Right: all tilts,
    calibrated against nominal, over the whole gate (log counts: the nominal mirror's residuals
    spread over the gate and lose most of their pairs)."""
    gate = rep["options"]["gate_mm"]
    cal = [r for r in rows if r["calibration"] == "calibrated" and r["via_mirror"] == "1"]
    nom = [r for r in rows if r["calibration"] == "nominal" and r["via_mirror"] == "1"]
    tilts = sorted({fnum(r["tilt_deg"]) for r in cal})
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(11.0, 4.2), gridspec_kw={"width_ratios": [1.25, 1]})
    p99 = np.percentile(np.abs([fnum(r["residual_mm"]) for r in cal]), 99.5) if cal else gate
    lim = min(gate, max(1.0, 1.2 * p99))
    bins = np.linspace(-lim, lim, 71)
    per_tilt = rep["residuals"]["calibrated"]["per_tilt"]
    for i, t in enumerate(tilts):
        v = np.array([fnum(r["residual_mm"]) for r in cal if fnum(r["tilt_deg"]) == t])
        st = min(per_tilt, key=lambda s: abs(s["tilt_deg"] - t)) if per_tilt else {}
        ax.hist(v, bins=bins, histtype="step", linewidth=1.8, color=tilt_colour(i),
                label="tilt %.1f deg: n=%d, rms %.2f, mean %+.2f mm"
                % (t, len(v), st.get("rms_mm") or 0.0, st.get("mean_mm") or 0.0))
    ax.axvline(0.0, color="k", linewidth=0.8)
    ax.set_xlim(-lim, lim)
    ax.set_xlabel("signed point-to-plane residual [mm] (+ toward the sensor)")
    ax.set_ylabel("virtual points per bin")
    r = rep["residuals"]["calibrated"]
    ax.set_title("Calibrated mirror, per tilt: rms %.2f mm, %d of %d paired"
                 % (r["rms_mm"] or 0.0, r["matched"], r["selected"]), fontsize=10)
    ax.legend(fontsize=7.5, loc="upper left")
    ax.grid(alpha=0.3)

    wide = np.linspace(-gate, gate, 61)
    rn = rep["residuals"]["nominal"]
    ax2.hist([fnum(x["residual_mm"]) for x in nom], bins=wide, color="#bbbbbb",
             label="nominal: rms %.1f mm, %d of %d paired" % (rn["rms_mm"] or 0.0, rn["matched"],
                                                               rn["selected"]))
    ax2.hist([fnum(x["residual_mm"]) for x in cal], bins=wide, histtype="step", linewidth=1.8,
             color="#1f4e79", label="calibrated: rms %.2f mm" % (r["rms_mm"] or 0.0))
    ax2.set_yscale("log")
    ax2.set_xlim(-gate, gate)
    ax2.set_xlabel("signed residual [mm], whole %.0f mm gate" % gate)
    ax2.set_ylabel("virtual points per bin (log)")
    ax2.set_title("All tilts: nominal mirror vs calibrated", fontsize=10)
    ax2.legend(fontsize=7.5, loc="upper left")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)


def mirror_line(ax, rep, key, **kw):
    c = np.array(rep["mirror_w"][key] + [rep["mirror_w"][key][0]])
    ax.plot(c[:, 0], c[:, 1], **kw)


def working_area_box(ax, rep):
    lo, hi = rep["working_area_w"]["min"], rep["working_area_w"]["max"]
    ax.add_patch(plt.Rectangle((lo[0], lo[1]), hi[0] - lo[0], hi[1] - lo[1], fill=False,
                               linestyle="--", edgecolor="k", linewidth=0.8,
                               label="working area"))


def residual_map(rep, rows, fused, out, dpi):
    cal = [r for r in rows if r["calibration"] == "calibrated" and r["via_mirror"] == "1"]
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    d = np.array([[fnum(r["x_w"]), fnum(r["y_w"])] for r in fused
                  if r["view"] == "calibrated" and r["source"] == "direct"]).reshape(-1, 2)
    ax.scatter(d[::2, 0], d[::2, 1], s=0.3, c="#d0d0d0", rasterized=True, label="direct scan")
    if cal:
        # The mean signed residual per 4 cm cell: the sensor's noise averages out, what the
        # plane gets wrong (a tilt of it: a gradient; a shift: one colour) stays.
        x = np.array([fnum(r["x_w"]) for r in cal])
        y = np.array([fnum(r["y_w"]) for r in cal])
        v = np.array([fnum(r["residual_mm"]) for r in cal])
        lim = max(0.5, float(np.percentile(np.abs(v), 80)))
        hb = ax.hexbin(x, y, C=v, reduce_C_function=np.mean, gridsize=int(
            max(10, (x.max() - x.min()) / 0.04)), mincnt=3, cmap="RdBu_r", vmin=-lim, vmax=lim,
            linewidths=0.0)
        cells = np.asarray(hb.get_array())
        if cells.size:
            lim = max(0.3, float(np.percentile(np.abs(cells), 95)))
            hb.set_clim(-lim, lim)
        cb = fig.colorbar(hb, ax=ax, shrink=0.85, extend="both")
        cb.set_label("mean signed residual per cell [mm] (+ toward the sensor)")
    mirror_line(ax, rep, "calibrated_corners", color="#444444", linewidth=2.5, label="mirror")
    working_area_box(ax, rep)
    ax.set_aspect("equal")
    ax.set_xlabel("x_W [m]")
    ax.set_ylabel("y_W [m]")
    ax.set_title("Residuals of the virtual points, bird's-eye view (calibrated mirror)\n"
                 "mean per 4 cm cell (at least 3 points), over the direct scan", fontsize=10)
    ax.legend(fontsize=7.5, loc="lower right", markerscale=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)


def fused_view(rep, fused, out, dpi, side):
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.6 if side else 5.2), sharex=True, sharey=True)
    tilts = sorted({fnum(r["tilt_deg"]) for r in fused if r["source"] == "via_mirror"})
    j = 2 if side else 1
    res = rep["residuals"]
    for ax, view in zip(axes, ["nominal", "calibrated"]):
        d = np.array([[fnum(r["x_w"]), fnum(r["y_w"]), fnum(r["z_w"])] for r in fused
                      if r["view"] == view and r["source"] == "direct"]).reshape(-1, 3)
        if not side:  # from above, the floor hides everything: only what stands on it
            d = d[d[:, 2] > FLOOR_BAND_M]
        ax.scatter(d[:, 0], d[:, j], s=0.4, c=DIRECT_COLOUR, rasterized=True,
                   label="direct scan (n=%d)" % len(d))
        for i, t in enumerate(tilts):
            p = np.array([[fnum(r["x_w"]), fnum(r["y_w"]), fnum(r["z_w"])] for r in fused
                          if r["view"] == view and r["source"] == "via_mirror"
                          and fnum(r["tilt_deg"]) == t]).reshape(-1, 3)
            if not side:
                p = p[p[:, 2] > FLOOR_BAND_M]
            ax.scatter(p[:, 0], p[:, j], s=0.4, c=tilt_colour(i), rasterized=True, alpha=0.6,
                       label="via mirror, tilt %.1f deg (n=%d)" % (t, len(p)))
        if not side:
            mirror_line(ax, rep, "nominal_corners" if view == "nominal" else "calibrated_corners",
                        color="#222222", linewidth=2.0, label="mirror (%s)" % view)
        ax.set_xlabel("x_W [m]")
        ax.set_ylabel("height z_W [m]" if side else "y_W [m]")
        r = res[view]
        ax.set_title("%s mirror: residual rms %.2f mm, %d of %d paired"
                     % (view, r["rms_mm"] or 0.0, r["matched"], r["selected"]), fontsize=10)
        ax.grid(alpha=0.3)
        if not side:
            ax.set_aspect("equal")
        ax.legend(fontsize=7, loc="upper right", markerscale=10)
    lo, hi = rep["working_area_w"]["min"], rep["working_area_w"]["max"]
    mirror_x = min(c[0] for c in rep["mirror_w"]["nominal_corners"] + rep["mirror_w"]["calibrated_corners"])
    axes[0].set_xlim(min(lo[0] - 0.6, mirror_x - 0.05), hi[0] + 0.4)
    if side:
        z = np.array([fnum(r["z_w"]) for r in fused])
        axes[0].set_ylim(min(-0.03, np.nanpercentile(z, 0.5) - 0.01),
                         max(0.3, np.nanpercentile(z, 99.9) + 0.05))
    else:
        axes[0].set_ylim(lo[1] - 0.4, hi[1] + 0.4)
    fig.suptitle("Fused view %s: points seen through the mirror, unreflected, over the direct scan"
                 % ("from the side" if side else "from above (points more than %.0f mm above the "
                    "floor)" % (FLOOR_BAND_M * 1e3)), fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)


def uncertainty_map(rep, rows, out, dpi):
    u = rep["uncertainty"]
    g = u["grid"]
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    if not u["computed"] or g["cols"] == 0:
        ax.text(0.5, 0.5, "no uncertainty map:\n" + u["message"], ha="center", va="center",
                transform=ax.transAxes)
        ax.set_axis_off()
    else:
        s = np.array([fnum(r["sigma_mm"]) for r in rows]).reshape(g["rows"], g["cols"])
        h = g["step_m"] / 2
        extent = [g["x0_w"] - h, g["x0_w"] + (g["cols"] - 1) * g["step_m"] + h,
                  g["y0_w"] - h, g["y0_w"] + (g["rows"] - 1) * g["step_m"] + h]
        cmap = plt.get_cmap("viridis").copy()
        cmap.set_bad("#dddddd")
        im = ax.imshow(np.ma.masked_invalid(s), origin="lower", extent=extent, cmap=cmap,
                       vmin=0.0, interpolation="nearest")
        cb = fig.colorbar(im, ax=ax, shrink=0.85)
        cb.set_label("1-sigma displacement of the floor point [mm]")
        if np.isfinite(s).sum() > 4 and np.nanmax(s) > np.nanmin(s):
            xs = g["x0_w"] + g["step_m"] * np.arange(g["cols"])
            ys = g["y0_w"] + g["step_m"] * np.arange(g["rows"])
            cs = ax.contour(xs, ys, np.ma.masked_invalid(s), levels=5, colors="w", linewidths=0.7)
            ax.clabel(cs, fmt="%.2f", fontsize=7)
        working_area_box(ax, rep)
        ax.set_aspect("equal")
        ax.set_xlabel("x_W [m]")
        ax.set_ylabel("y_W [m]")
        ax.legend(fontsize=7.5, loc="lower right")
    ax.set_title("How far a floor point seen through the mirror moves under 1 sigma\n"
                 "max %.3f mm, median %.3f mm (grey: not seen through the mirror)"
                 % (u["max_mm"] or 0.0, u["median_mm"] or 0.0), fontsize=10)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dir")
    ap.add_argument("--dpi", type=int, default=110)
    a = ap.parse_args()
    try:
        with open(os.path.join(a.dir, "report.json")) as f:
            rep = json.load(f)
        residuals = read_csv(os.path.join(a.dir, "residuals.csv"))
        fused = read_csv(os.path.join(a.dir, "fused.csv"))
        unc = read_csv(os.path.join(a.dir, "uncertainty.csv"))
    except (OSError, ValueError) as e:
        print("plot_report.py: %s: %s" % (a.dir, e), file=sys.stderr)
        return 2
    residual_histogram(rep, residuals, os.path.join(a.dir, "residual_histogram.png"), a.dpi)
    residual_map(rep, residuals, fused, os.path.join(a.dir, "residual_map.png"), a.dpi)
    fused_view(rep, fused, os.path.join(a.dir, "fused_top.png"), a.dpi, side=False)
    fused_view(rep, fused, os.path.join(a.dir, "fused_side.png"), a.dpi, side=True)
    uncertainty_map(rep, unc, os.path.join(a.dir, "uncertainty_map.png"), a.dpi)
    return 0


if __name__ == "__main__":
    sys.exit(main())
