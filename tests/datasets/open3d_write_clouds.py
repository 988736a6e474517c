"""Writes one small cloud in every format Open3D writes, for cloud_formats_test.cpp.

Usage: open3d_write_clouds.py OUT_DIR. Exits 77 when `import open3d` fails (the test is then
skipped). The points follow the formula of OpenThreeDPoint() in the test: point i is
(0.01 i - 0.2, 0.5 - 0.003 i, 1.25 + 0.002 i) for i = 0..N-1, with point 5 NaN (an unfiltered
no-return), coloured and with normals so that extra fields are present.
"""
import os
import sys

try:
    import numpy as np
    import open3d as o3d
except ImportError as e:  # pragma: no cover - depends on the machine
    print(f"open3d not importable: {e}", file=sys.stderr)
    sys.exit(77)

N = 64
i = np.arange(N, dtype=np.float64)
xyz = np.stack([0.01 * i - 0.2, 0.5 - 0.003 * i, 1.25 + 0.002 * i], axis=1)
xyz[5] = np.nan
pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
pc.colors = o3d.utility.Vector3dVector(np.tile([0.2, 0.4, 0.6], (N, 1)))
pc.normals = o3d.utility.Vector3dVector(np.tile([0.0, 0.0, -1.0], (N, 1)))

out = sys.argv[1]
os.makedirs(out, exist_ok=True)
for name, kw in [("ascii.pcd", dict(write_ascii=True)),
                 ("binary.pcd", dict()),
                 ("binary_compressed.pcd", dict(compressed=True)),
                 ("ascii.ply", dict(write_ascii=True)),
                 ("binary.ply", dict())]:
    if not o3d.io.write_point_cloud(os.path.join(out, name), pc, **kw):
        print(f"open3d failed to write {name}", file=sys.stderr)
        sys.exit(1)
print(f"open3d {o3d.__version__}: wrote {N} points in 5 files to {out}")
