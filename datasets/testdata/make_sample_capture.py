#!/usr/bin/env python3
"""Writes datasets/testdata/sample_capture/, the small committed capture used by the tests.

Deliberately written without mirrorcal, like a user's recording script would be (docs/formats.md):
numpy only. Scene: a sensor looking at a tilted plane ~2 m away; organised 32 x 24 clouds in the
tilted sensor frame S(theta) (x right, y down, z optical axis), metres, NaN for no return.
Scan 0 is direct sensing (PCD binary), scan 1 a reflection scan (PCD binary), scan 2 the same
kind of data as an ascii PLY whose organisation comes from the manifest's width/height.
Run:  /usr/bin/python3 datasets/testdata/make_sample_capture.py
"""
import os
import numpy as np

W, H = 32, 24
OUT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "sample_capture")


def organised_plane(depth, slope, hole):
    """Back-projects pixels onto the plane z = depth + slope * y (pinhole, f = 40 px)."""
    u, v = np.meshgrid(np.arange(W) - (W - 1) / 2, np.arange(H) - (H - 1) / 2)
    rx, ry = u / 40.0, v / 40.0
    z = depth / (1.0 - slope * ry)
    pts = np.stack([rx * z, ry * z, z], axis=-1).reshape(-1, 3)
    r0, r1, c0, c1 = hole
    mask = np.zeros((H, W), bool)
    mask[r0:r1, c0:c1] = True
    pts[mask.reshape(-1)] = np.nan
    return pts


def write_pcd(path, fields, sizes, types, rows, dtype):
    header = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
              f"FIELDS {' '.join(fields)}\nSIZE {' '.join(map(str, sizes))}\n"
              f"TYPE {' '.join(types)}\nCOUNT {' '.join('1' for _ in fields)}\n"
              f"WIDTH {W}\nHEIGHT {H}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {W * H}\nDATA binary\n")
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(np.ascontiguousarray(rows, dtype=dtype).tobytes())


def write_truth(path, label, via, mirror):
    dt = np.dtype([("label", "<i4"), ("via_mirror", "u1"), ("mirror_index", "<i2")])
    rows = np.zeros(W * H, dt)
    rows["label"], rows["via_mirror"], rows["mirror_index"] = label, via, mirror
    write_pcd(path, ["label", "via_mirror", "mirror_index"], [4, 1, 2], ["I", "U", "I"], rows, dt)


def truth_for(pts, mirrored_rows):
    valid = np.isfinite(pts).all(axis=1)
    row = np.repeat(np.arange(H), W)
    via = (valid & (row < mirrored_rows)).astype(np.uint8)
    label = np.where(valid, np.where(via == 1, 2, 0), -1)
    mirror = np.where(via == 1, 0, -1)
    return label, via, mirror


os.makedirs(OUT, exist_ok=True)
scans = [
    # (file, tilt_deg, timestamp, points, rows seen via the mirror)
    ("scan_000.pcd", 0.0, 1633046400.0, organised_plane(2.0, 0.3, (0, 4, 0, 4)), 0),
    ("scan_001.pcd", 35.0, 1633046401.5, organised_plane(1.6, -0.2, (20, 24, 10, 22)), 12),
    ("scan_002.ply", -20.0, 1633046403.25, organised_plane(2.4, 0.1, (5, 7, 0, 32)), 0),
]
joints = [[0, -90, 90, -90, -90, 0], [10, -80, 85, -95, -90, 5], [20, -70, 80, -100, -90, 10]]
manifest = ["# Sample capture for mirrorcal tests (written by make_sample_capture.py).",
            "format: mirrorcal-capture", "version: 1", "cell: sample_cell", "units: m",
            "frame: tilted_sensor", "scans:"]
for i, (name, tilt, stamp, pts, mirrored_rows) in enumerate(scans):
    path = os.path.join(OUT, name)
    if name.endswith(".pcd"):
        write_pcd(path, ["x", "y", "z"], [4, 4, 4], ["F", "F", "F"], pts, "<f4")
    else:
        with open(path, "w") as f:
            f.write(f"ply\nformat ascii 1.0\ncomment organised {W}x{H}, row-major\n"
                    f"element vertex {W * H}\nproperty float x\nproperty float y\n"
                    "property float z\nend_header\n")
            for p in pts.astype(np.float32):
                f.write(" ".join("nan" if np.isnan(c) else f"{c:.6g}" for c in p) + "\n")
    truth = f"scan_{i:03d}.truth.pcd"
    write_truth(os.path.join(OUT, truth), *truth_for(pts, mirrored_rows))
    manifest += [f"  - cloud: {name}", f"    truth: {truth}", f"    tilt_deg: {tilt}",
                 f"    timestamp: {stamp}", "    sensor_id: ensenso_n35", f"    width: {W}",
                 f"    height: {H}", "    robots:", "      - id: ur5_left",
                 f"        joints_deg: [{', '.join(str(j) for j in joints[i])}]"]
with open(os.path.join(OUT, "capture.yaml"), "w") as f:
    f.write("\n".join(manifest) + "\n")
