#!/usr/bin/env python3
"""Draws docs/figures/ptu_convention.png: the tilt unit's frames and angle sign (docs/real-cell.md).

Side view in the x-z plane of the base frame B (x right, z down toward the floor, y into the
page): the tilt axis is parallel to y, a distance r behind the optical centre; a positive
commanded tilt theta turns the optical axis toward -x, toward the mirror.
Usage: python3 tools/draw_ptu_convention.py OUT.png
"""
import math
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main(out):
    r = 0.25  # drawn larger than the real 0.06 m so that it can be seen
    theta = math.radians(52)
    fig, ax = plt.subplots(figsize=(7.2, 5.4), dpi=110)
    ax.set_aspect("equal")
    ax.invert_yaxis()  # z down, as in B
    # Floor and mirror.
    ax.plot([-2.2, 1.2], [2.1, 2.1], color="0.4", lw=3)
    ax.text(0.55, 2.03, "floor", color="0.3")
    ax.plot([-1.9, -1.9], [0.4, 1.6], color="tab:blue", lw=5)
    ax.text(-2.15, 0.32, "mirror", color="tab:blue")
    # Tilt axis (a point: y into the page) and the optical centre.
    ax.plot(0, -r, marker="o", mfc="white", mec="k", ms=11)
    ax.plot(0, -r, marker="x", color="k", ms=7)
    ax.annotate("tilt axis (parallel to y,\ninto the page), at z_B = -r", (0, -r), (0.12, -0.6),
                arrowprops=dict(arrowstyle="->"), fontsize=9)
    ax.plot(0, 0, marker="o", color="k", ms=6)
    ax.annotate("optical centre = origin of B", (0, 0), (0.3, 0.25),
                arrowprops=dict(arrowstyle="->"), fontsize=9)
    ax.annotate("", (0, -r), (0, 0), arrowprops=dict(arrowstyle="<->", color="0.3"))
    ax.text(-0.13, -0.11, "r", fontsize=11, color="0.3")
    # Axes of B.
    ax.annotate("", (0.45, 0), (0, 0), arrowprops=dict(arrowstyle="-|>", color="tab:red", lw=1.5))
    ax.text(0.48, 0.04, "x_B", color="tab:red")
    ax.annotate("", (0, 0.45), (0, 0), arrowprops=dict(arrowstyle="-|>", color="tab:green", lw=1.5))
    ax.text(0.04, 0.55, "z_B (theta = 0: the direct view,\nstraight down)", color="tab:green",
            fontsize=9)
    # Optical axis at theta > 0: (-sin t, 0, cos t) from the tilted optical centre.
    cx, cz = -r * math.sin(theta), -r * (1 - math.cos(theta))
    L = (1.9 + cx) / math.sin(theta)  # to the mirror plane x = -1.9
    ax.plot(cx, cz, marker="o", mfc="tab:orange", mec="tab:orange", ms=5)
    ax.annotate("", (cx - L * math.sin(theta), cz + L * math.cos(theta)), (cx, cz),
                arrowprops=dict(arrowstyle="-|>", color="tab:orange", lw=1.5))
    ax.text(-1.45, 1.55, "optical axis at theta > 0\n(turned toward -x, the mirror)",
            color="tab:orange", fontsize=9)
    arc = [math.radians(a) for a in range(0, 53, 2)]
    ax.plot([-0.75 * math.sin(a) for a in arc], [0.75 * math.cos(a) for a in arc], color="k", lw=1)
    ax.text(-0.42, 0.88, "+theta", fontsize=11)
    ax.set_xlim(-2.3, 1.6)
    ax.set_ylim(2.3, -0.8)
    ax.set_xlabel("x_B (m)")
    ax.set_ylabel("z_B (m), down")
    ax.set_title("Tilt unit convention (side view, y_B into the page)\n"
                 "H_S(theta, r): S(theta) -> B; a positive tilt looks toward -x", fontsize=10)
    ax.grid(alpha=0.2)
    fig.tight_layout()
    fig.savefig(out)


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "ptu_convention.png")
