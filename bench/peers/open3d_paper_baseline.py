#!/usr/bin/env python3
"""The paper's mirror calibration (Yoshioka et al., IROS 2021, Sec. III-D) in Open3D 0.16.

An independent implementation of what calib/src/rigid.cpp does, to check it against: it reads
mirrorcal captures from disk in the documented capture format (docs/formats.md: capture.yaml
and PCD/PLY clouds in the tilted sensor frame S(theta)), and beside each capture the small
paper_baseline.json that bench/bench_paper_baseline writes (the cell's nominal mirror, tilt
radius, floor height and height threshold, and the method's parameters). Per capture:

  1. split each reflection scan at the nominal mirror rectangle (shrunk by the split margin):
     a point is virtual when the ray from the tilted optical centre to it crosses the
     rectangle;
  2. robot points by the height threshold, in both views: direct points p (tilt 0, frame B),
     virtual points pre-reflected with the NOMINAL mirror, X = H_m H_S(theta, r) v;
  3. voxel downsample, normals (hybrid radius search) oriented toward the (virtual) sensor,
     FPFH (o3d.pipelines.registration.compute_fpfh_feature);
  4. RANSAC on mutual feature matches of the voxel clouds (edge-length and distance checkers);
  5. point-to-plane ICP from the RANSAC transform on the full robot clouds (Open3D's
     global-registration tutorial: 0.4 voxel);
  6. T H_m projected to the nearest pure reflection (a reflection is an improper isometry: the
     rigid correction only corrects the pre-reflected cloud);
  7. the same acceptance gates as rigid.cpp: enough robot points, the discarded rotation and
     translation of the projection, the fitness of the reported reflection (the virtual points
     above the threshold under the reported plane, their share on the direct robot), its
     residual.

Writes <capture>/open3d_plane.json ({"success", "plane": [a, b, c, d], "reason", ...}; the
plane a x + b y + c z + d = 0 in the base frame B, d >= 0) and, with --tsv FILE, one line per
capture "<dir>\t<0|1>\t<a b c d>\t<reason>" for the benchmark. Uses only numpy, PyYAML and
Open3D; run with the interpreter that has python3-open3d (Debian: /usr/bin/python3).
"""

import argparse
import json
import math
import os
import sys
import time

import numpy as np
import yaml

try:
    import open3d as o3d
except ImportError:  # pragma: no cover - reported to the caller
    sys.stderr.write("open3d_paper_baseline: open3d is not importable (apt-get install python3-open3d)\n")
    sys.exit(3)

reg = o3d.pipelines.registration

# ---------------------------------------------------------------------------------------------
# Capture reading (docs/formats.md)

_PCD_TYPES = {("F", 4): "<f4", ("F", 8): "<f8", ("I", 1): "<i1", ("I", 2): "<i2", ("I", 4): "<i4",
              ("I", 8): "<i8", ("U", 1): "<u1", ("U", 2): "<u2", ("U", 4): "<u4", ("U", 8): "<u8"}


def read_pcd(path):
    """x, y, z of a PCD v0.7 file (DATA ascii or binary) as an N x 3 float64 array."""
    with open(path, "rb") as f:
        raw = f.read()
    header = {}
    pos = 0
    while True:
        end = raw.index(b"\n", pos)
        line = raw[pos:end].decode("ascii").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, _, rest = line.partition(" ")
        header[key.upper()] = rest.split()
        if key.upper() == "DATA":
            break
    fields = header["FIELDS"]
    sizes = [int(s) for s in header["SIZE"]]
    types = header["TYPE"]
    counts = [int(c) for c in header.get("COUNT", ["1"] * len(fields))]
    n = int(header["WIDTH"][0]) * int(header["HEIGHT"][0])
    mode = header["DATA"][0]
    if mode == "binary":
        dtype = np.dtype([(f if f != "_" else f"_pad{i}", _PCD_TYPES[(t, s)], (c,) if c > 1 else ())
                          for i, (f, s, t, c) in enumerate(zip(fields, sizes, types, counts))])
        rec = np.frombuffer(raw, dtype=dtype, count=n, offset=pos)
        return np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(np.float64)
    if mode == "ascii":
        cols = np.loadtxt(raw[pos:].decode("ascii").splitlines(), ndmin=2)
        offsets = np.cumsum([0] + counts[:-1])
        return cols[:, [offsets[fields.index(a)] for a in "xyz"]].astype(np.float64)
    raise ValueError(f"{path}: DATA {mode} is not supported")


def read_cloud(path):
    if path.lower().endswith(".pcd"):
        return read_pcd(path)
    pcd = o3d.io.read_point_cloud(path, remove_nan_points=False, remove_infinite_points=False)
    return np.asarray(pcd.points, dtype=np.float64)


def read_capture(directory, sensor_id):
    """[(tilt_rad, N x 3 points in S(theta))] of one sensor, manifest order."""
    with open(os.path.join(directory, "capture.yaml")) as f:
        manifest = yaml.safe_load(f)
    if manifest.get("format") != "mirrorcal-capture" or manifest.get("units") != "m":
        raise ValueError(f"{directory}: not a mirrorcal capture in metres")
    scans = []
    for s in manifest["scans"]:
        if s.get("sensor_id", "main") != sensor_id:
            continue
        scans.append((math.radians(float(s["tilt_deg"])), read_cloud(os.path.join(directory, s["cloud"]))))
    return scans


# ---------------------------------------------------------------------------------------------
# Geometry (docs/conventions.md)

def tilt_transform(theta, r):
    """The paper's H_S(theta, r): T_base_tilted, tilt axis parallel to y at z_B = -r."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, -s, -r * s], [0.0, 1.0, 0.0, 0.0], [s, 0.0, c, -r * (1.0 - c)],
                     [0.0, 0.0, 0.0, 1.0]])


def reflection(n, d):
    """Householder reflection of the plane n.x + d = 0: [[I - 2 n n^T, -2 d n], [0, 1]]."""
    n = np.asarray(n, dtype=np.float64)
    H = np.eye(4)
    H[:3, :3] -= 2.0 * np.outer(n, n)
    H[:3, 3] = -2.0 * d * n
    return H


def apply(T, P):
    return P @ T[:3, :3].T + T[:3, 3]


def nearest_reflection(M):
    """Nearest pure reflection to the improper isometry M: n = eigenvector of the eigenvalue
    closest to -1 of the symmetric part of its linear part, d = -n.t / 2; and what it discards
    (geodesic angle of R to the reflection's linear part, translation left over)."""
    R, t = M[:3, :3], M[:3, 3]
    w, V = np.linalg.eigh(0.5 * (R + R.T))
    n = V[:, int(np.argmin(np.abs(w + 1.0)))]
    d = -0.5 * float(n @ t)
    if d < 0.0:
        n, d = -n, -d
    H = reflection(n, d)
    E = H[:3, :3].T @ R
    angle = math.acos(max(-1.0, min(1.0, 0.5 * (np.trace(E) - 1.0))))
    return n, d, angle, float(np.linalg.norm(t - H[:3, 3]))


# ---------------------------------------------------------------------------------------------
# The paper's method

def virtual_mask(X, C, mirror, margin):
    """Points whose ray from the optical centre C crosses the mirror rectangle shrunk by margin
    before reaching them (geometry::RayClassifier's kViaMirror)."""
    n = np.asarray(mirror["normal"])
    u = np.asarray(mirror["u"])
    v = np.cross(n, u)
    centre = np.asarray(mirror["center_m"])
    ray = X - C
    length = np.linalg.norm(ray, axis=1)
    direction = ray / length[:, None]
    denom = direction @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        s = float(n @ (centre - C)) / denom
    q = C + s[:, None] * direction - centre
    inside = (np.abs(q @ u) <= mirror["half_width_m"] - margin) & \
             (np.abs(q @ v) <= mirror["half_height_m"] - margin)
    return (np.abs(denom) >= 1e-15) & (s > 0.0) & (s < length) & inside


def with_normals(pcd, viewpoint, p):
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=p["normal_radius_m"],
                                                              max_nn=p["normal_max_neighbours"]))
    pcd.orient_normals_towards_camera_location(np.asarray(viewpoint, dtype=np.float64))
    return pcd


def feature_cloud(points, viewpoint, p):
    """The full cloud with normals, and its voxel cloud with normals and FPFH."""
    full = with_normals(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)), viewpoint, p)
    down = with_normals(full.voxel_down_sample(p["voxel_m"]), viewpoint, p)
    fpfh = reg.compute_fpfh_feature(down, o3d.geometry.KDTreeSearchParamHybrid(radius=p["fpfh_radius_m"],
                                                                               max_nn=100))
    return full, down, fpfh


def point_to_plane(src, tgt, T, max_distance):
    """Pairs of Open3D's evaluation (nearest target within max_distance), fitness and the RMS
    of their point-to-plane residuals."""
    if len(src.points) == 0:
        return 0.0, 0, 0.0
    ev = reg.evaluate_registration(src, tgt, max_distance, T)
    corr = np.asarray(ev.correspondence_set)
    if len(corr) == 0:
        return ev.fitness, 0, 0.0
    X = apply(T, np.asarray(src.points)[corr[:, 0]])
    Q = np.asarray(tgt.points)[corr[:, 1]]
    N = np.asarray(tgt.normals)[corr[:, 1]]
    r = np.sum((X - Q) * N, axis=1)
    return ev.fitness, len(corr), float(np.sqrt(np.mean(r * r)))


def calibrate(directory):
    with open(os.path.join(directory, "paper_baseline.json")) as f:
        cfg = json.load(f)
    p = cfg["rigid"]
    n0 = np.asarray(cfg["nominal_plane"]["n"])
    d0 = float(cfg["nominal_plane"]["d"])
    H0 = reflection(n0, d0)
    r0 = float(cfg["tilt_radius_m"])
    floor_z = float(cfg["floor_z_base_m"])
    threshold = float(cfg["height_threshold_m"])
    max_range = float(cfg["max_range_m"])
    out = {"success": False, "plane": [float(n0[0]), float(n0[1]), float(n0[2]), d0], "reason": ""}

    direct, virtual, virtual_base = [], [], []
    for theta, P in read_capture(directory, cfg["sensor_id"]):
        P = P[np.all(np.isfinite(P), axis=1) & (np.linalg.norm(P, axis=1) <= max_range)]
        T = tilt_transform(theta, r0)
        X = apply(T, P)
        if abs(theta) < 1e-12:
            direct.append(X[floor_z - X[:, 2] > threshold])
            continue
        XV = X[virtual_mask(X, T[:3, 3], cfg["nominal_mirror"], cfg["split_margin_m"])]
        virtual_base.append(XV)
        V = apply(H0, XV)
        virtual.append(V[floor_z - V[:, 2] > threshold])
    direct = np.concatenate(direct) if direct else np.zeros((0, 3))
    virtual = np.concatenate(virtual) if virtual else np.zeros((0, 3))
    out["robot_points"] = [len(direct), len(virtual)]
    if len(direct) < p["min_points"] or len(virtual) < p["min_points"]:
        out["reason"] = f"robot points above the threshold: {len(direct)} direct, {len(virtual)} virtual"
        return out

    src_full, src, src_fpfh = feature_cloud(virtual, apply(H0, np.zeros((1, 3)))[0], p)
    tgt_full, tgt, tgt_fpfh = feature_cloud(direct, np.zeros(3), p)
    dist = p["ransac_inlier_m"]
    ransac = reg.registration_ransac_based_on_feature_matching(
        src, tgt, src_fpfh, tgt_fpfh, True, dist,
        reg.TransformationEstimationPointToPoint(False), 3,
        [reg.CorrespondenceCheckerBasedOnEdgeLength(p["ransac_edge_similarity"]),
         reg.CorrespondenceCheckerBasedOnDistance(dist)],
        reg.RANSACConvergenceCriteria(p["ransac_iterations"], p["ransac_confidence"]))
    out["ransac_fitness"] = ransac.fitness
    if ransac.fitness == 0.0:
        out["reason"] = "RANSAC found no hypothesis with an inlier"
        return out
    icp = reg.registration_icp(src_full, tgt_full, p["icp_max_correspondence_m"], ransac.transformation,
                               reg.TransformationEstimationPointToPlane(),
                               reg.ICPConvergenceCriteria(max_iteration=p["icp_max_iterations"]))
    out["icp_fitness"] = icp.fitness
    if icp.fitness == 0.0:
        out["reason"] = "ICP: no correspondence within the distance"
        return out
    n, d, rot_res, trans_res = nearest_reflection(icp.transformation @ H0)
    out["plane"] = [float(n[0]), float(n[1]), float(n[2]), float(d)]
    out["projection_residual"] = [math.degrees(rot_res), trans_res]
    # Fitness of the reported plane: the virtual points that are robot points under IT (not
    # under the nominal mirror, so that floor leaked into the registration does not count).
    Hr = reflection(n, d)
    R = apply(Hr, np.concatenate(virtual_base))
    R = R[floor_z - R[:, 2] > threshold]
    fitness, pairs, rms = point_to_plane(o3d.geometry.PointCloud(o3d.utility.Vector3dVector(R)), tgt_full,
                                         np.eye(4), p["evaluation_distance_m"])
    out["fitness"], out["pairs"], out["rms_m"] = fitness, pairs, rms
    if rot_res > math.radians(p["max_projection_rotation_deg"]) or trans_res > p["max_projection_translation_m"]:
        out["reason"] = (f"the rigid correction is not a mirror displacement: the projection discards "
                         f"{math.degrees(rot_res):.3f} deg and {trans_res * 1e3:.1f} mm")
    elif fitness < p["min_fitness"]:
        out["reason"] = (f"under the reported plane only {100 * fitness:.1f}% of the robot points seen "
                         f"through the mirror land on the direct robot")
    elif pairs < p["min_points"]:
        out["reason"] = f"only {pairs} point pairs support the result"
    elif rms > p["max_residual_rms_m"]:
        out["reason"] = f"residual RMS {rms * 1e3:.2f} mm"
    else:
        out["success"] = True
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("captures", nargs="+", help="capture directories (with paper_baseline.json)")
    ap.add_argument("--tsv", help="also write one line per capture to this file")
    args = ap.parse_args()
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    lines = []
    for directory in args.captures:
        t0 = time.time()
        with open(os.path.join(directory, "paper_baseline.json")) as f:
            seed = int(json.load(f)["rigid"]["seed"])
        if hasattr(o3d.utility, "random"):  # Open3D >= 0.16: RANSAC's draws are seeded
            o3d.utility.random.seed(seed)
        try:
            out = calibrate(directory)
        except Exception as e:  # a broken capture is a failure of that capture, not of the run
            out = {"success": False, "plane": [float("nan")] * 4, "reason": f"{type(e).__name__}: {e}"}
        out["seconds"] = time.time() - t0
        with open(os.path.join(directory, "open3d_plane.json"), "w") as f:
            json.dump(out, f, indent=2)
        a, b, c, d = out["plane"]
        lines.append(f"{directory}\t{1 if out['success'] else 0}\t{a!r} {b!r} {c!r} {d!r}\t"
                     f"{out['reason'].replace(chr(9), ' ')}\n")
        print(f"{directory}: {'ok' if out['success'] else 'FAILED'} {out['reason']}", flush=True)
    if args.tsv:
        with open(args.tsv, "w") as f:
            f.writelines(lines)


if __name__ == "__main__":
    main()
