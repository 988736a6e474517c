#!/usr/bin/python3
"""Tests of tools/mirrorcal_import_rosbag.py on bags the tests write themselves.

Run from CTest (tests/CMakeLists.txt) as `import_rosbag_test.py [pytest args]` with
MIRRORCAL_IMPORTER (the importer script), MIRRORCAL_TEST_TMP (a scratch directory) and, for the
end-to-end case, MIRRORCAL_BIN (the mirrorcal binary) in the environment. Exits 77 (CTest's skip
code) with a message when python3-rosbag, python3-sensor-msgs or python3-pytest is missing.

  unit:  cloud layouts (float32/float64, big-endian, row padding, extra fields, organised NaN,
         unorganised NaN, zeros, mm), time matching (interpolation, nearest within tolerance),
         the refusal rule (tilt moving by position and by velocity, robot moving, no sample),
         bad input (missing topic, existing output, millimetres without the flag).
  heavy: `mirrorcal simulate` -> bag (clouds, a PTU with another sign and zero, robot joints,
         a cloud taken while the tilt moved) -> import -> `mirrorcal calibrate`; H_m against the
         simulator's truth.
"""
import json
import math
import os
import subprocess
import sys

REQUIRED = ("rosbag", "genpy", "sensor_msgs.msg", "yaml", "numpy", "pytest")
if __name__ == "__main__":
    import importlib

    for mod in REQUIRED:
        try:
            importlib.import_module(mod)
        except ImportError:
            print(f"SKIP: {mod} is not importable by {sys.executable} "
                  "(Debian: python3-rosbag python3-sensor-msgs python3-yaml python3-pytest)")
            sys.exit(77)
    import pytest

    sys.exit(pytest.main([__file__, "-q", "-p", "no:cacheprovider"] + sys.argv[1:]))

import genpy  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import rosbag  # noqa: E402
import yaml  # noqa: E402
from sensor_msgs.msg import JointState, PointCloud2, PointField  # noqa: E402

IMPORTER = os.environ.get("MIRRORCAL_IMPORTER", os.path.join(
    os.path.dirname(__file__), "..", "..", "tools", "mirrorcal_import_rosbag.py"))
T0 = 1633046400.0
COBOTTA = [f"joint_{i}" for i in range(1, 7)]


@pytest.fixture
def work(tmp_path_factory):
    base = os.environ.get("MIRRORCAL_TEST_TMP")
    if base:
        os.makedirs(base, exist_ok=True)
        import tempfile

        d = tempfile.mkdtemp(prefix="import_rosbag_", dir=base)
        yield d
        import shutil

        shutil.rmtree(d, ignore_errors=True)
    else:
        yield str(tmp_path_factory.mktemp("import_rosbag"))


# ---------------------------------------------------------------- writing bags


def make_cloud(xyz, stamp, dtype="<f4", extra_rgb=False, row_pad=0,
               frame_id="camera_depth_optical_frame"):
    """sensor_msgs/PointCloud2 from an (H, W, 3) array; optional rgb field between y and z,
    row padding bytes and big-endian data."""
    h, w, _ = xyz.shape
    size = np.dtype(dtype).itemsize
    datatype = 7 if size == 4 else 8
    names, formats, offsets = ["x", "y"], [dtype, dtype], [0, size]
    fields = [PointField("x", 0, datatype, 1), PointField("y", size, datatype, 1)]
    off = 2 * size
    if extra_rgb:
        names.append("rgb")
        formats.append(dtype[0] + "u4")
        offsets.append(off)
        fields.append(PointField("rgb", off, 6, 1))
        off += 4
    names.append("z")
    formats.append(dtype)
    offsets.append(off)
    fields.append(PointField("z", off, datatype, 1))
    step = off + size + 4  # trailing padding inside each point, as PCL's PointXYZ has
    rec = np.zeros((h, w), dtype=np.dtype({"names": names, "formats": formats,
                                           "offsets": offsets, "itemsize": step}))
    rec["x"], rec["y"], rec["z"] = xyz[..., 0], xyz[..., 1], xyz[..., 2]
    if extra_rgb:
        rec["rgb"] = 0x00FF8040
    rows = rec.view(np.uint8).reshape(h, w * step)
    if row_pad:
        rows = np.concatenate([rows, np.full((h, row_pad), 0xAB, np.uint8)], axis=1)
    m = PointCloud2()
    m.header.stamp = genpy.Time.from_sec(stamp)
    m.header.frame_id = frame_id
    m.height, m.width = h, w
    m.fields = fields
    m.is_bigendian = dtype.startswith(">")
    m.point_step, m.row_step = step, w * step + row_pad
    m.data = rows.tobytes()
    m.is_dense = bool(np.isfinite(xyz).all())
    return m


def joint_state(stamp, names, positions, velocities=None):
    m = JointState()
    m.header.stamp = genpy.Time.from_sec(stamp)
    m.name = list(names)
    m.position = [float(p) for p in positions]
    m.velocity = [] if velocities is None else [float(v) for v in velocities]
    return m


def write_bag(path, clouds, tilt_samples, robot_samples=(), cloud_topic="/camera/depth/points",
              tilt_topic="/ptu/joint_states", robot_topic="/joint_states", compression="none"):
    """clouds: PointCloud2 messages; tilt_samples: JointState messages; likewise robots.
    Messages are written at their stamp + 30 ms (the receive delay a bag records)."""
    with rosbag.Bag(path, "w", compression=compression) as bag:
        msgs = [(cloud_topic, m) for m in clouds] + [(tilt_topic, m) for m in tilt_samples] + \
               [(robot_topic, m) for m in robot_samples]
        for topic, m in sorted(msgs, key=lambda tm: tm[1].header.stamp.to_sec()):
            bag.write(topic, m, t=genpy.Time.from_sec(m.header.stamp.to_sec() + 0.03))


def ptu_series(profile, t_start, t_end, rate_hz=20.0, names=("ptu_pan", "ptu_tilt"),
               velocity=None, noise_deg=0.0, seed=0):
    """JointState messages of a pan-tilt unit: tilt(t) in radians from profile(t)."""
    rng = np.random.default_rng(seed)
    out = []
    n = int(round((t_end - t_start) * rate_hz)) + 1
    for i in range(n):
        t = t_start + i / rate_hz
        q = profile(t) + math.radians(noise_deg) * rng.uniform(-1, 1)
        v = None if velocity is None else [0.0, velocity(t)]
        out.append(joint_state(t, names, [0.0, q], v))
    return out


def robot_series(joints_deg, t_start, t_end, rate_hz=50.0, moving=None):
    """JointState messages of a COBOTTA with a gripper joint, names in a shuffled order."""
    order = ["joint_3", "gripper", "joint_1", "joint_6", "joint_2", "joint_5", "joint_4"]
    out = []
    n = int(round((t_end - t_start) * rate_hz)) + 1
    for i in range(n):
        t = t_start + i / rate_hz
        deg = dict(zip(COBOTTA, joints_deg))
        if moving is not None:
            deg["joint_2"] += moving(t)
        deg["gripper"] = 0.01
        out.append(joint_state(t, order, [math.radians(deg[k]) if k != "gripper" else deg[k]
                                          for k in order]))
    return out


class Result:
    def __init__(self, returncode, stdout, stderr):
        self.returncode, self.stdout, self.stderr = returncode, stdout, stderr


_IMPORTER_MODULE = None


def run_importer(*args):
    """The importer's main() in this process (a subprocess per call costs ~1-2 s of rosbag
    imports on a loaded machine); stdout, stderr and the exit status as a subprocess's."""
    global _IMPORTER_MODULE
    import contextlib
    import importlib.machinery
    import importlib.util
    import io

    if _IMPORTER_MODULE is None:
        loader = importlib.machinery.SourceFileLoader("mirrorcal_import_rosbag", IMPORTER)
        spec = importlib.util.spec_from_loader(loader.name, loader)
        _IMPORTER_MODULE = importlib.util.module_from_spec(spec)
        loader.exec_module(_IMPORTER_MODULE)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = _IMPORTER_MODULE.main([str(a) for a in args])
        except SystemExit as e:  # argparse's usage errors
            rc = e.code if isinstance(e.code, int) else 2
    return Result(rc, out.getvalue(), err.getvalue())


def run_importer_process(*args):
    """The importer as installed: its own executable (shebang), a separate process."""
    return subprocess.run([IMPORTER, *map(str, args)], capture_output=True, text=True)


# ---------------------------------------------------------------- reading what it wrote


def read_pcd(path):
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"DATA binary\n") + len(b"DATA binary\n")
    hdr = dict(line.split(" ", 1) for line in data[:end].decode().splitlines()
               if line and not line.startswith("#"))
    w, h = int(hdr["WIDTH"]), int(hdr["HEIGHT"])
    assert hdr["FIELDS"] == "x y z"
    dt = "<f4" if hdr["SIZE"] == "4 4 4" else "<f8"
    return np.frombuffer(data[end:], dtype=dt, count=w * h * 3).reshape(h, w, 3)


def load_manifest(out):
    with open(os.path.join(out, "capture.yaml")) as f:
        return yaml.safe_load(f)


def grid(h=6, w=8, z=1.5):
    """An organised cloud in metres with a NaN hole, like a depth image."""
    v, u = np.mgrid[0:h, 0:w]
    xyz = np.stack([(u - w / 2) * 0.01 * z, (v - h / 2) * 0.01 * z, z + 0.001 * u], -1)
    xyz[1, 2] = np.nan
    xyz[3, 5] = 0.0  # a driver's "no return" marker
    return xyz.astype(np.float64)


STILL = lambda t: 0.0  # noqa: E731


# ---------------------------------------------------------------- unit tests


def test_cloud_layouts_and_units(work):
    base = grid()
    unorg = base.reshape(1, -1, 3).copy()
    clouds = [
        make_cloud(base, T0 + 1.0),                                       # float32 organised
        make_cloud(base, T0 + 2.0, dtype="<f8", extra_rgb=True, row_pad=6),  # float64, padding
        make_cloud(base, T0 + 3.0, dtype=">f4", extra_rgb=True),           # big-endian
        make_cloud(unorg, T0 + 4.0, dtype=">f8"),                          # unorganised
    ]
    # The same clouds in millimetres, for --cloud-units mm.
    clouds_mm = [make_cloud(base * 1000.0, T0 + 1.0), make_cloud(unorg * 1000.0, T0 + 4.0)]
    bag, bag_mm = os.path.join(work, "layouts.bag"), os.path.join(work, "mm.bag")
    ptu = ptu_series(STILL, T0, T0 + 5)
    write_bag(bag, clouds, ptu)
    write_bag(bag_mm, clouds_mm, ptu)

    out = os.path.join(work, "cap")
    r = run_importer(bag, "--out", out, "--no-robots")
    assert r.returncode == 0, r.stderr
    m = load_manifest(out)
    assert [s["tilt_deg"] for s in m["scans"]] == [0.0] * 4
    assert [s["timestamp"] for s in m["scans"]] == [T0 + 1, T0 + 2, T0 + 3, T0 + 4]
    expect = base.copy()
    expect[3, 5] = np.nan
    for s in m["scans"][:3]:
        assert (s["width"], s["height"]) == (8, 6)
        got = read_pcd(os.path.join(out, s["cloud"]))
        np.testing.assert_array_equal(np.isnan(got), np.isnan(expect))
        np.testing.assert_allclose(got, expect, atol=1e-6, equal_nan=True)  # float32 storage
    s = m["scans"][3]
    assert (s["width"], s["height"]) == (46, 1)  # 48 points, NaN and zero dropped
    assert s["x_source"]["dropped_nonfinite"] == 2
    got = read_pcd(os.path.join(out, s["cloud"]))
    keep = np.isfinite(expect.reshape(-1, 3)).all(axis=1)
    np.testing.assert_allclose(got[0], expect.reshape(-1, 3)[keep], atol=1e-6)

    # Millimetres: refused without the flag (nothing written), scaled with it.
    out_mm = os.path.join(work, "cap_mm")
    r = run_importer(bag_mm, "--out", out_mm, "--no-robots")
    assert r.returncode == 2 and "--cloud-units mm" in r.stderr, r.stderr
    assert not os.path.exists(out_mm)
    r = run_importer(bag_mm, "--out", out_mm, "--no-robots", "--cloud-units", "mm")
    assert r.returncode == 0, r.stderr
    m = load_manifest(out_mm)
    np.testing.assert_allclose(read_pcd(os.path.join(out_mm, m["scans"][0]["cloud"])), expect,
                               atol=1e-6, equal_nan=True)
    assert m["scans"][1]["width"] == 46
    assert not [f for f in os.listdir(work) if f.startswith(".import_rosbag_")]


def test_tilt_and_joints_matched_at_the_stamp(work):
    # An lz4-compressed bag. A tilt that is held at 30 deg (PTU sign -1, zero at 5 deg: q = -(theta) + 5 deg), sampled
    # at 2 Hz; robot joints at 50 Hz. A cloud between two held samples interpolates exactly.
    theta = 30.0
    ptu = ptu_series(lambda t: math.radians(-theta + 5.0), T0, T0 + 4, rate_hz=2.0)
    joints = [10.0, -20.0, 95.0, 1.5, 45.0, -3.0]
    robots = robot_series(joints, T0, T0 + 4)
    bag = os.path.join(work, "match.bag")
    write_bag(bag, [make_cloud(grid(), T0 + 1.25), make_cloud(grid(), T0 + 2.0)], ptu, robots,
              compression="lz4")
    out = os.path.join(work, "cap")
    r = run_importer(bag, "--out", out, "--tilt-sign", "-1", "--tilt-zero-deg", "5",
                     "--cell", "my_cell", "--sensor-id", "ensenso", "--json")
    assert r.returncode == 0, r.stderr
    m = load_manifest(out)
    assert m["cell"] == "my_cell" and m["units"] == "m" and m["frame"] == "tilted_sensor"
    assert len(m["scans"]) == 2
    for s in m["scans"]:
        assert s["tilt_deg"] == pytest.approx(theta, abs=1e-9)
        assert s["sensor_id"] == "ensenso"
        assert [r["id"] for r in s["robots"]] == ["robot0"]
        assert s["robots"][0]["joints_deg"] == pytest.approx(joints, abs=1e-9)
    assert '"success": true' in r.stdout


def test_robot_specs(work):
    # Two robots on one merged topic that carries the tilt too: an explicit joint list, and '*'
    # (every joint of the first message but the tilt joint, in message order).
    names = ["joint_2", "ptu_tilt", "joint_1", "gripper"]
    js = [joint_state(T0 + 0.1 * i, names, [math.radians(20), math.radians(-35), math.radians(-5),
                                            math.radians(1)]) for i in range(30)]
    bag = os.path.join(work, "merged.bag")
    write_bag(bag, [make_cloud(grid(), T0 + 1.0)], js, tilt_topic="/joint_states")
    out = os.path.join(work, "cap")
    r = run_importer(bag, "--out", out, "--tilt-topic", "/joint_states",
                     "--robot", "left:/joint_states:joint_1,joint_2", "--robot", "right:/joint_states:*")
    assert r.returncode == 0, r.stderr
    s = load_manifest(out)["scans"][0]
    assert s["tilt_deg"] == pytest.approx(-35.0)
    assert [(x["id"], x["joints_deg"]) for x in s["robots"]] == [
        ("left", pytest.approx([-5.0, 20.0])), ("right", pytest.approx([20.0, -5.0, 1.0]))]
    for bad in (["--robot", "left:/joint_states", "--robot", "left:/joint_states"],
                ["--robot", "left"], ["--robot", "left:/joint_states:joint_9"]):
        r = run_importer(bag, "--out", os.path.join(work, "bad"), "--tilt-topic", "/joint_states",
                         *bad)
        assert r.returncode == 2 and "--robot" in r.stderr, (bad, r.stderr)


def test_nearest_sample_within_tolerance(work):
    # One tilt sample 60 ms before the cloud and none after: nearest within 0.1 s accepted;
    # with --tolerance-s 0.05 the cloud is refused and nothing is written (exit 1).
    ptu = [joint_state(T0 + 0.94, ["ptu_tilt"], [math.radians(-40.0)])]
    bag = os.path.join(work, "sparse.bag")
    write_bag(bag, [make_cloud(grid(), T0 + 1.0)], ptu)
    out = os.path.join(work, "cap")
    r = run_importer(bag, "--out", out, "--no-robots", "--exposure-s", "0")
    assert r.returncode == 0, r.stderr
    assert load_manifest(out)["scans"][0]["tilt_deg"] == pytest.approx(-40.0)
    out2 = os.path.join(work, "cap2")
    r = run_importer(bag, "--out", out2, "--no-robots", "--exposure-s", "0", "--tolerance-s",
                     "0.05")
    assert r.returncode == 1, r.stderr
    assert "refused cloud 0" in r.stderr and "no tilt" in r.stderr
    assert not os.path.exists(out2)


def test_refusals(work):
    # Cloud 0: still. Cloud 1: the tilt ramps 10 deg/s through its window. Cloud 2: positions
    # still but the PTU reports a velocity (it is starting to move). Cloud 3: the robot moves.
    def tilt(t):
        return math.radians(20.0) if t < T0 + 2 else math.radians(20.0 + 10.0 * min(t - T0 - 2, 1))

    def vel(t):
        return math.radians(5.0) if abs(t - (T0 + 5.05)) < 0.12 else 0.0

    ptu = ptu_series(tilt, T0, T0 + 8, velocity=vel)
    robots = robot_series([0, 20, 100, 0, 60, 0], T0, T0 + 8,
                          moving=lambda t: 2.0 * max(0.0, t - (T0 + 7)))
    clouds = [make_cloud(grid(), T0 + s) for s in (1.0, 2.4, 5.0, 7.2)]
    bag = os.path.join(work, "refuse.bag")
    write_bag(bag, clouds, ptu, robots)
    out = os.path.join(work, "cap")
    r = run_importer(bag, "--out", out)
    assert r.returncode == 0, r.stderr
    m = load_manifest(out)
    assert len(m["scans"]) == 1 and m["scans"][0]["timestamp"] == T0 + 1.0
    assert m["scans"][0]["tilt_deg"] == pytest.approx(20.0)
    refused = {x["message"]: x["reason"] for x in m["x_import"]["refused"]}
    assert sorted(refused) == [1, 2, 3]
    assert "tilt moved" in refused[1] and "changed by" in refused[1]
    assert "tilt moved" in refused[2] and "velocity" in refused[2]
    assert "robot robot0 moved" in refused[3] and "joint_2" in refused[3]
    for k in (1, 2, 3):
        assert f"refused cloud {k}" in r.stderr
    # Raising the limits accepts them (the rule is the thresholds, nothing else).
    out2 = os.path.join(work, "cap2")
    r = run_importer(bag, "--out", out2, "--max-tilt-change-deg", "100", "--max-tilt-speed-deg-s",
                     "100", "--max-joint-change-deg", "100")
    assert r.returncode == 0, r.stderr
    assert len(load_manifest(out2)["scans"]) == 4


def test_bad_input(work):
    bag = os.path.join(work, "in.bag")
    write_bag(bag, [make_cloud(grid(), T0 + 1.0)], ptu_series(STILL, T0, T0 + 2))
    out = os.path.join(work, "cap")
    r = run_importer(bag, "--out", out)  # default robot topic /joint_states is absent
    assert r.returncode == 2 and "/joint_states" in r.stderr and "--robot robot0" in r.stderr
    r = run_importer(bag, "--out", out, "--no-robots", "--cloud-topic", "/points")
    assert r.returncode == 2 and "no topic /points" in r.stderr and "/camera/depth/points" in r.stderr
    r = run_importer(bag, "--out", out, "--no-robots", "--tilt-joint", "tilt")
    assert r.returncode == 2 and "ptu_tilt" in r.stderr
    r = run_importer(bag, "--out", out, "--no-robots", "--tilt-topic", "/camera/depth/points")
    assert r.returncode == 2 and "expected sensor_msgs/JointState" in r.stderr
    r = run_importer_process(os.path.join(work, "missing.bag"), "--out", out, "--no-robots")
    assert r.returncode == 2 and "missing.bag" in r.stderr
    r = run_importer(bag, "--out", out, "--no-robots", "--exposure-s", "-1")
    assert r.returncode == 2 and "--exposure-s" in r.stderr
    assert not os.path.exists(out)
    os.makedirs(out)
    r = run_importer(bag, "--out", out, "--no-robots")
    assert r.returncode == 2 and "exists" in r.stderr
    assert os.listdir(out) == []


# ---------------------------------------------------------------- end to end (heavy)


def reflection_error(H_est, H_true):
    """Geodesic angle (deg) and translation (mm) of E = H_est^-1 H_true (docs/conventions.md)."""
    E = np.linalg.inv(H_est) @ H_true
    c = (np.trace(E[:3, :3]) - 1) / 2
    return math.degrees(math.acos(max(-1.0, min(1.0, c)))), 1e3 * np.linalg.norm(E[:3, 3])


def householder(n, d):
    n = np.asarray(n, float)
    H = np.eye(4)
    H[:3, :3] -= 2 * np.outer(n, n)
    H[:3, 3] = -2 * d * n
    return H


@pytest.mark.skipif(not os.environ.get("MIRRORCAL_BIN"), reason="MIRRORCAL_BIN not set")
def test_imported_capture_calibrates(work):
    binary = os.environ["MIRRORCAL_BIN"]
    sim = os.path.join(work, "sim")
    subprocess.run([binary, "simulate", "--out", sim, "--seed", "3", "--mirror-rot-h-deg", "2",
                    "--mirror-rot-v-deg", "-1", "--decimation", "4"], check=True,
                   capture_output=True)
    sim_m = load_manifest(sim)
    with open(os.path.join(sim, "simulation_truth.yaml")) as f:
        truth = yaml.safe_load(f)
    tilts = [s["tilt_deg"] for s in sim_m["scans"]]
    joints = sim_m["scans"][0]["robots"][0]["joints_deg"]
    assert tilts[0] == 0 and len(tilts) == 3
    clouds_xyz = [read_pcd(os.path.join(sim, s["cloud"])).astype(np.float64)
                  for s in sim_m["scans"]]

    # The PTU: theta = -(q_deg - 1.5), so q_deg = 1.5 - theta; read back with 0.002 deg noise.
    # Held at 0 until 2 s, slews to tilt 1 over 2-4 s, holds, slews to tilt 2 over 6-7 s, holds.
    def theta(t):
        s = t - T0
        if s < 2:
            return 0.0
        if s < 4:
            return tilts[1] * (s - 2) / 2
        if s < 6:
            return tilts[1]
        if s < 7:
            return tilts[1] + (tilts[2] - tilts[1]) * (s - 6)
        return tilts[2]

    ptu = ptu_series(lambda t: math.radians(1.5 - theta(t)), T0 - 1, T0 + 12, noise_deg=0.002,
                     seed=5)
    robots = robot_series(joints, T0 - 1, T0 + 12)
    # Direct scan (float32), reflection scan 1 (float64 with rgb and padding), a cloud taken at
    # 3 s while slewing (refused), reflection scan 2 (unorganised: NaNs dropped), and one whose
    # 0.2 s window ends at 7.05 s, just after the second slew stopped (refused).
    clouds = [make_cloud(clouds_xyz[0], T0 + 1.0),
              make_cloud(clouds_xyz[1], T0 + 5.0, dtype="<f8", extra_rgb=True, row_pad=4),
              make_cloud(clouds_xyz[1], T0 + 3.0),
              make_cloud(clouds_xyz[2].reshape(1, -1, 3), T0 + 9.0),
              make_cloud(clouds_xyz[2], T0 + 6.85)]
    bag = os.path.join(work, "cell.bag")
    write_bag(bag, clouds, ptu, robots)

    cap = os.path.join(work, "imported")
    r = run_importer_process(bag, "--out", cap, "--tilt-sign", "-1", "--tilt-zero-deg", "1.5",
                             "--cell", "default")
    assert r.returncode == 0, r.stderr
    print(r.stdout, r.stderr)
    m = load_manifest(cap)
    assert len(m["scans"]) == 3
    got = [s["tilt_deg"] for s in m["scans"]]
    assert got[0] == 0.0  # the direct scan, snapped within --direct-tol-deg
    assert got[1] == pytest.approx(tilts[1], abs=0.003)
    assert got[2] == pytest.approx(tilts[2], abs=0.003)
    assert [s["timestamp"] for s in m["scans"]] == [T0 + 1, T0 + 5, T0 + 9]
    for s in m["scans"]:
        assert s["robots"][0]["id"] == "robot0"
        assert s["robots"][0]["joints_deg"] == pytest.approx(joints, abs=1e-9)
    assert (m["scans"][2]["height"], m["scans"][2]["width"]) == (
        1, int(np.isfinite(clouds_xyz[2]).all(axis=-1).sum()))
    # Message indices count in bag (stamp) order: 1.0, 3.0, 5.0, 6.85, 9.0 s.
    refused = {x["message"]: x["reason"] for x in m["x_import"]["refused"]}
    assert sorted(refused) == [1, 3] and all("tilt moved" in v for v in refused.values())
    assert "refused cloud 1" in r.stderr and "refused cloud 3" in r.stderr

    def calibrate(capture, out):
        c = subprocess.run([binary, "calibrate", "--cell", os.path.join(sim, "cell.yaml"),
                            "--capture", capture, "--out", out], capture_output=True, text=True)
        assert c.returncode == 0, c.stdout + c.stderr
        with open(out) as f:
            est = yaml.safe_load(f)
        H = np.array(est["mirror"]["H_real_virtual"], float)
        np.testing.assert_allclose(H, householder(est["mirror"]["normal"],
                                                  est["mirror"]["offset_m"]), atol=1e-9)
        return H

    # Against the truth, and against the calibration of the simulator's own capture (which at
    # decimation 4 is itself ~0.05 deg / 1 mm off): the import (tilt read back with noise, one
    # scan unorganised) must not move the estimate by more than a fraction of that.
    H_true = np.array(truth["mirror"]["H_real_virtual"], float)  # the calibration file's keys
    H_imported = calibrate(cap, os.path.join(work, "calib_imported.yaml"))
    H_direct = calibrate(sim, os.path.join(work, "calib_sim.yaml"))
    rot_deg, trans_mm = reflection_error(H_imported, H_true)
    rot0_deg, trans0_mm = reflection_error(H_direct, H_true)
    drot_deg, dtrans_mm = reflection_error(H_imported, H_direct)
    print(f"H_m error: imported capture {rot_deg:.4f} deg, {trans_mm:.3f} mm; simulator's capture "
          f"{rot0_deg:.4f} deg, {trans0_mm:.3f} mm; between them {drot_deg:.4f} deg, "
          f"{dtrans_mm:.3f} mm")
    assert rot_deg < 0.1 and trans_mm < 2.5
    assert drot_deg < 0.03 and dtrans_mm < 0.8

    # And `mirrorcal apply` fuses the imported capture with that calibration: every scan in, the
    # via-mirror points tagged, a PLY with the source field.
    fused = os.path.join(work, "fused.ply")
    a = subprocess.run([binary, "apply", "--calibration", os.path.join(work, "calib_imported.yaml"),
                        "--capture", cap, "--cell", os.path.join(sim, "cell.yaml"), "--out", fused,
                        "--json"], capture_output=True, text=True)
    assert a.returncode == 0, a.stdout + a.stderr
    summary = json.loads(a.stdout)
    print("apply:", summary)
    with open(fused, "rb") as f:
        header = f.read(2048).split(b"end_header")[0].decode("ascii", "replace")
    assert "property uchar source" in header, header
    assert summary["scans"] == 3 and summary["skipped_scans"] == 0, summary
    assert summary["counts"]["via_mirror"] > 1000 and summary["counts"]["direct"] > 1000, summary
