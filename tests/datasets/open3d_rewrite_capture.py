"""Rewrites a mirrorcal capture as Open3D would hand it over: every scan read with Open3D and
written back as an unorganised binary_compressed PCD without NaN handling (the NaN no-return
pixels stay in, WIDTH = all pixels, HEIGHT 1), the manifest edited to match, truth files left
out. For the end-to-end check of tests/apps/cli/open3d_capture_cli_test.sh.

Usage: open3d_rewrite_capture.py IN_CAPTURE OUT_CAPTURE. Exits 77 when open3d is missing.
"""
import os
import re
import sys

try:
    import numpy as np
    import open3d as o3d
except ImportError as e:  # pragma: no cover - depends on the machine
    print(f"open3d not importable: {e}", file=sys.stderr)
    sys.exit(77)

src, dst = sys.argv[1], sys.argv[2]
os.makedirs(dst)
manifest = open(os.path.join(src, "capture.yaml")).read()
out_lines, nan_total = [], 0
scan = None
for line in manifest.splitlines():
    m = re.match(r"^(\s*-?\s*)cloud: (\S+)$", line)
    if m:
        scan = m.group(2)
        pc = o3d.io.read_point_cloud(os.path.join(src, scan), remove_nan_points=False,
                                     remove_infinite_points=False)
        n = len(pc.points)
        nan_total += int(np.isnan(np.asarray(pc.points)).any(axis=1).sum())
        ok = o3d.io.write_point_cloud(os.path.join(dst, scan), pc, compressed=True)
        if not ok:
            sys.exit(f"open3d failed to write {scan}")
    if re.match(r"^\s*truth:", line):
        continue
    line = re.sub(r"^(\s*)width: \d+$", lambda g: f"{g.group(1)}width: {n}", line)
    line = re.sub(r"^(\s*)height: \d+$", lambda g: f"{g.group(1)}height: 1", line)
    out_lines.append(line)
with open(os.path.join(dst, "capture.yaml"), "w") as f:
    f.write("\n".join(out_lines) + "\n")
print(f"open3d {o3d.__version__}: rewrote {src} -> {dst} (binary_compressed, unorganised, "
      f"{nan_total} NaN points kept)")
