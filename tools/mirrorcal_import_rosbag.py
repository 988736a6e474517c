#!/usr/bin/python3
"""Turn a ROS 1 bag into a mirrorcal capture directory (docs/rosbag.md, docs/formats.md).

    mirrorcal-import-rosbag BAG --out DIR [--cloud-topic T] [--tilt-topic T --tilt-joint J]
        [--robot ID:TOPIC[:J1,J2,...] ...] [--cloud-units m|mm] [--json] ...

Each sensor_msgs/PointCloud2 on the cloud topic becomes one scan. Its tilt is the tilt unit's
joint (sensor_msgs/JointState) at the cloud's stamp, converted to mirrorcal's convention
(docs/conventions.md: degrees, positive turns the optical axis toward -x of B,
theta = sign * (q - zero)); the robots' joints are taken at the same stamp. A cloud is refused,
with a message naming it, when the tilt (or a robot) moved during its acquisition window, or when
no joint sample is close enough to its stamp. Tilts within --direct-tol-deg of 0 are written as
exactly 0: that is the direct scan.

Needs Debian's python3-rosbag and python3-numpy (both under /usr/bin/python3); no ROS install.
Exit status: 0 capture written (refused clouds are listed), 1 no cloud could be used,
2 bad input (missing bag or topic, bad flag, bad cloud fields, existing output).
"""
import argparse
import bisect
import json
import math
import os
import shutil
import sys
import tempfile

import numpy as np

PROG = "mirrorcal-import-rosbag"

# sensor_msgs/PointField datatypes that may carry x, y, z (FLOAT32, FLOAT64).
POINTFIELD_FLOAT = {7: 4, 8: 8}
POINTFIELD_SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 8: 8}

DEFAULT_ROBOT = "robot0:/joint_states:joint_1,joint_2,joint_3,joint_4,joint_5,joint_6"


class InputError(Exception):
    """Bad input: names what (file, topic, message index) and which field."""

    def __init__(self, where, field, reason):
        super().__init__(f"{where}: {field}: {reason}")


# ---------------------------------------------------------------- joint-state time series


class JointSeries:
    """One joint's samples (stamp, position, velocity or None), sorted by stamp."""

    def __init__(self, topic, joint):
        self.topic, self.joint = topic, joint
        self.t, self.q, self.v = [], [], []

    def add(self, t, q, v):
        self.t.append(t)
        self.q.append(q)
        self.v.append(v)

    def finish(self):
        order = sorted(range(len(self.t)), key=lambda i: self.t[i])
        self.t = [self.t[i] for i in order]
        self.q = [self.q[i] for i in order]
        self.v = [self.v[i] for i in order]

    def at(self, t, tolerance_s, max_gap_s):
        """Position at t and the sample indices it came from, or (None, reason).

        Linear interpolation between the samples bracketing t when they are at most max_gap_s
        apart; otherwise the nearest sample if it lies within tolerance_s of t."""
        if not self.t:
            return None, f"no samples of joint '{self.joint}' on {self.topic}"
        i = bisect.bisect_left(self.t, t)
        if i < len(self.t) and self.t[i] == t:
            return (self.q[i], (i, i)), None
        if 0 < i < len(self.t) and self.t[i] - self.t[i - 1] <= max_gap_s:
            t0, t1 = self.t[i - 1], self.t[i]
            w = (t - t0) / (t1 - t0)
            return ((1 - w) * self.q[i - 1] + w * self.q[i], (i - 1, i)), None
        near = [j for j in (i - 1, i) if 0 <= j < len(self.t)]
        j = min(near, key=lambda k: abs(self.t[k] - t))
        if abs(self.t[j] - t) <= tolerance_s:
            return (self.q[j], (j, j)), None
        return None, (f"joint '{self.joint}' on {self.topic}: nearest sample is "
                      f"{abs(self.t[j] - t):.3f} s from the stamp (tolerance {tolerance_s} s, "
                      f"samples to interpolate more than {max_gap_s} s apart)")

    def motion(self, a, b, tolerance_s, max_gap_s):
        """(change, max |velocity|, reason) of the joint over the window [a, b].

        change = max - min of every sample that defines the position anywhere in the window:
        the samples inside it plus those interpolated from at its ends (the last one before a and
        the first one after b). A tilt unit that was still stopping just before the window is
        therefore refused too: the interpolated position would be wrong."""
        lo, reason = self.at(a, tolerance_s, max_gap_s)
        if lo is None:
            return None, None, reason
        hi, reason = self.at(b, tolerance_s, max_gap_s)
        if hi is None:
            return None, None, reason
        i0, i1 = min(lo[1]), max(hi[1])
        qs = self.q[i0:i1 + 1] + [lo[0], hi[0]]
        vs = [abs(v) for v in self.v[i0:i1 + 1] if v is not None]
        return max(qs) - min(qs), (max(vs) if vs else None), None


def read_joint_series(bag, topic, joints, stamp_source):
    """{joint: JointSeries} from the sensor_msgs/JointState messages on topic."""
    series = {j: JointSeries(topic, j) for j in joints}
    for k, (_, msg, t_bag) in enumerate(bag.read_messages(topics=[topic])):
        if not hasattr(msg, "name") or not hasattr(msg, "position"):
            raise InputError(topic, f"message {k}", "not a sensor_msgs/JointState")
        if len(msg.position) != len(msg.name):
            raise InputError(topic, f"message {k}.position",
                             f"{len(msg.position)} positions for {len(msg.name)} names")
        vel = list(msg.velocity) if len(msg.velocity) == len(msg.name) else None
        t = stamp_of(msg, t_bag, stamp_source)
        for n, name in enumerate(msg.name):
            if name in series:
                q = float(msg.position[n])
                if not math.isfinite(q):
                    raise InputError(topic, f"message {k}.position[{n}] ({name})", "not finite")
                v = float(vel[n]) if vel is not None and math.isfinite(vel[n]) else None
                series[name].add(t, q, v)
    for s in series.values():
        s.finish()
    return series


def all_joint_names(bag, topic, exclude):
    for _, msg, _ in bag.read_messages(topics=[topic]):
        return [n for n in msg.name if n not in exclude]
    return []


def stamp_of(msg, t_bag, stamp_source):
    """Header stamp in seconds (the acquisition time by ROS convention), or the bag's receive time
    with --stamp bag or when the header stamp is zero."""
    if stamp_source == "header" and msg.header.stamp.to_sec() > 0:
        return msg.header.stamp.to_sec()
    return t_bag.to_sec()


# ---------------------------------------------------------------- PointCloud2 decoding


def decode_cloud(msg, where):
    """(H, W, 3) float64 array of x, y, z from a sensor_msgs/PointCloud2 (any field layout,
    float32/float64, either endianness, row padding)."""
    h, w, step, row_step = int(msg.height), int(msg.width), int(msg.point_step), int(msg.row_step)
    if h < 1 or w < 1:
        raise InputError(where, "height/width", f"empty cloud ({w} x {h})")
    fields = {f.name: f for f in msg.fields}
    endian = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for axis in ("x", "y", "z"):
        f = fields.get(axis)
        if f is None:
            raise InputError(where, "fields", f"no field '{axis}' (fields: "
                             f"{' '.join(fields) or 'none'})")
        if f.datatype not in POINTFIELD_FLOAT:
            raise InputError(where, f"fields.{axis}.datatype",
                             f"{f.datatype} (only FLOAT32 = 7 and FLOAT64 = 8 are supported)")
        if f.count != 1:
            raise InputError(where, f"fields.{axis}.count", f"{f.count} (must be 1)")
        if f.offset + POINTFIELD_FLOAT[f.datatype] > step:
            raise InputError(where, f"fields.{axis}.offset",
                             f"{f.offset} does not fit in point_step {step}")
        names.append(axis)
        formats.append(endian + ("f4" if f.datatype == 7 else "f8"))
        offsets.append(f.offset)
    if row_step < w * step:
        raise InputError(where, "row_step", f"{row_step} < width * point_step = {w * step}")
    data = bytes(msg.data)
    if len(data) < h * row_step:
        raise InputError(where, "data", f"{len(data)} bytes, expected height * row_step = "
                         f"{h * row_step}")
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": step})
    rows = np.frombuffer(data, dtype=np.uint8, count=h * row_step).reshape(h, row_step)
    pts = np.ascontiguousarray(rows[:, :w * step]).view(dtype).reshape(h, w)
    return np.stack([pts["x"].astype(np.float64), pts["y"].astype(np.float64),
                     pts["z"].astype(np.float64)], axis=-1)


def clean_cloud(xyz, scale):
    """Scale to metres; a point with any non-finite coordinate, or exactly at the optical centre
    (how many drivers mark no return), becomes NaN. Organised clouds (H > 1) keep every pixel;
    unorganised ones (H == 1) keep only finite points, as docs/formats.md requires.
    Returns (points (H', W', 3), finite count, dropped count)."""
    xyz = xyz * scale
    bad = ~np.isfinite(xyz).all(axis=-1) | (xyz == 0).all(axis=-1)
    xyz[bad] = np.nan
    finite = int((~bad).sum())
    if xyz.shape[0] == 1:
        kept = xyz[0][~bad[0]]
        return kept.reshape(1, -1, 3), finite, int(bad.sum())
    return xyz, finite, 0


def write_pcd(path, xyz, float64):
    h, w, _ = xyz.shape
    size, dt = (8, "<f8") if float64 else (4, "<f4")
    header = (f"# .PCD v0.7 - Point Cloud Data file format (written by {PROG})\n"
              f"VERSION 0.7\nFIELDS x y z\nSIZE {size} {size} {size}\nTYPE F F F\n"
              f"COUNT 1 1 1\nWIDTH {w}\nHEIGHT {h}\nVIEWPOINT 0 0 0 1 0 0 0\n"
              f"POINTS {w * h}\nDATA binary\n")
    with open(path, "wb") as f:
        f.write(header.encode("ascii"))
        f.write(np.ascontiguousarray(xyz, dtype=dt).tobytes())


def yaml_str(s):
    return json.dumps(str(s))  # a JSON string is a YAML 1.2 double-quoted scalar


def fmt_num(x):
    return repr(float(x))  # shortest round-trip form


# ---------------------------------------------------------------- the import


def parse_robot(spec):
    parts = spec.split(":")
    if len(parts) not in (2, 3) or not parts[0] or not parts[1].startswith("/"):
        raise InputError("--robot", spec, "expected ID:/TOPIC or ID:/TOPIC:J1,J2,... "
                         "(e.g. " + DEFAULT_ROBOT + ")")
    joints = None
    if len(parts) == 3 and parts[2] != "*":
        joints = [j for j in parts[2].split(",") if j]
        if not joints or len(set(joints)) != len(joints):
            raise InputError("--robot", spec, "joint names must be non-empty and unique")
    return parts[0], parts[1], joints


class HelpFormatter(argparse.HelpFormatter):
    """Shows a flag's default only where there is one worth reading."""

    def _get_help_string(self, action):
        h = action.help or ""
        if action.default not in (None, False, argparse.SUPPRESS) and "default" not in h:
            h += " (default: %(default)s)"
        return h


def build_parser():
    ap = argparse.ArgumentParser(
        prog=PROG, description=__doc__.split("\n")[0], formatter_class=HelpFormatter,
        epilog="Exit status: 0 capture written (refused clouds listed on stderr), 1 no cloud "
               "usable, 2 bad input. See docs/rosbag.md.")
    ap.add_argument("bag", help="ROS 1 bag file (.bag)")
    ap.add_argument("--out", required=True, metavar="DIR", help="capture directory to write (must not exist)")
    g = ap.add_argument_group("topics and joints")
    g.add_argument("--cloud-topic", metavar="TOPIC", default="/camera/depth/points",
                   help="sensor_msgs/PointCloud2 topic of the depth sensor")
    g.add_argument("--tilt-topic", metavar="TOPIC", default="/ptu/joint_states",
                   help="sensor_msgs/JointState topic of the tilt unit")
    g.add_argument("--tilt-joint", metavar="NAME", default="ptu_tilt", help="the tilt joint's name")
    g.add_argument("--tilt-units", choices=("rad", "deg"), default="rad",
                   help="unit of the tilt joint's position (ROS: rad)")
    g.add_argument("--tilt-sign", type=int, choices=(1, -1), default=1,
                   help="theta = sign * (q - zero): -1 when the unit's positive direction turns "
                        "the optical axis toward +x of the sensor (docs/conventions.md)")
    g.add_argument("--tilt-zero-deg", metavar="DEG", type=float, default=0.0,
                   help="joint reading (deg) at which the sensor looks straight (theta = 0)")
    g.add_argument("--robot", action="append", metavar="ID:TOPIC[:J1,...]",
                   help="a robot's id (as in the cell file), its JointState topic and joint names "
                        "in order joint 1 first ('*' or none: every joint of its first message "
                        f"but the tilt joint); repeatable (default: {DEFAULT_ROBOT})")
    g.add_argument("--no-robots", action="store_true", help="write no robot joints")
    g.add_argument("--robot-units", choices=("rad", "deg"), default="rad",
                   help="unit of the robots' joint positions (ROS: rad)")
    g = ap.add_argument_group("time matching and the refusal rule")
    g.add_argument("--stamp", choices=("header", "bag"), default="header",
                   help="time of a message: its header stamp or the bag's receive time")
    g.add_argument("--exposure-s", metavar="S", type=float, default=0.2,
                   help="length of a cloud's acquisition window (s)")
    g.add_argument("--stamp-at", choices=("start", "middle", "end"), default="start",
                   help="where in the window the cloud's stamp lies")
    g.add_argument("--tolerance-s", metavar="S", type=float, default=0.1,
                   help="nearest joint sample accepted this far from a time when no two samples "
                        "bracket it (s)")
    g.add_argument("--max-gap-s", metavar="S", type=float, default=1.0,
                   help="bracketing joint samples at most this far apart are interpolated (s)")
    g.add_argument("--max-tilt-change-deg", metavar="DEG", type=float, default=0.05,
                   help="refuse a cloud whose tilt changed more over its window (deg)")
    g.add_argument("--max-tilt-speed-deg-s", metavar="DEG_S", type=float, default=0.5,
                   help="refuse a cloud whose tilt joint reported a faster velocity in its "
                        "window (deg/s; only when the messages carry velocities)")
    g.add_argument("--max-joint-change-deg", metavar="DEG", type=float, default=0.1,
                   help="refuse a cloud during which a robot joint changed more (deg)")
    g.add_argument("--direct-tol-deg", metavar="DEG", type=float, default=0.05,
                   help="tilts within this of 0 are written as 0, the direct scan (deg)")
    g = ap.add_argument_group("output")
    g.add_argument("--cloud-units", choices=("m", "mm"), default="m",
                   help="unit of the cloud's coordinates (mm is divided by 1000)")
    g.add_argument("--cell", metavar="NAME", default=None,
                   help="cell name for the manifest (informational; default: the bag's name)")
    g.add_argument("--sensor-id", metavar="ID", default="main", help="sensor id as in the cell file")
    g.add_argument("--float64", action="store_true", help="write float64 PCD (default float32)")
    g.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    return ap


def check_options(a):
    for name in ("exposure_s", "tolerance_s", "max_gap_s", "max_tilt_change_deg",
                 "max_tilt_speed_deg_s", "max_joint_change_deg", "direct_tol_deg"):
        v = getattr(a, name)
        if not math.isfinite(v) or v < 0:
            raise InputError("<options>", "--" + name.replace("_", "-"), f"{v}: must be >= 0")
    if not math.isfinite(a.tilt_zero_deg):
        raise InputError("<options>", "--tilt-zero-deg", "must be finite")
    if not os.path.isfile(a.bag):
        raise InputError(a.bag, "<file>", "no such bag file")
    out = os.path.abspath(a.out)
    if os.path.lexists(out):
        raise InputError(a.out, "--out", "exists; choose a new directory (nothing is overwritten)")
    if not os.path.isdir(os.path.dirname(out)):
        raise InputError(a.out, "--out", "parent directory does not exist")
    if os.path.abspath(a.bag).startswith(out + os.sep):
        raise InputError(a.out, "--out", "the bag lies inside the output directory")


def window_of(t, a):
    e = a.exposure_s
    start = {"start": t, "middle": t - e / 2, "end": t - e}[a.stamp_at]
    return start, start + e


def import_bag(a):
    import rosbag  # Debian: python3-rosbag

    check_options(a)
    robots = [] if a.no_robots else [parse_robot(s) for s in (a.robot or [DEFAULT_ROBOT])]
    if len({r[0] for r in robots}) != len(robots):
        raise InputError("--robot", "id", "robot ids must be unique")
    try:
        bag = rosbag.Bag(a.bag, "r")
    except Exception as e:  # rosbag raises ROSBagException, ROSBagFormatException, OSError
        raise InputError(a.bag, "<file>", f"not a readable ROS 1 bag ({e})")
    with bag:
        topics = bag.get_type_and_topic_info().topics

        def need(topic, msg_type, flag):
            if topic not in topics:
                raise InputError(a.bag, flag, f"no topic {topic} in the bag (topics: "
                                 f"{', '.join(sorted(topics)) or 'none'})")
            if topics[topic].msg_type != msg_type:
                raise InputError(a.bag, flag, f"{topic} carries {topics[topic].msg_type}, "
                                 f"expected {msg_type}")

        need(a.cloud_topic, "sensor_msgs/PointCloud2", "--cloud-topic")
        need(a.tilt_topic, "sensor_msgs/JointState", "--tilt-topic")
        tilt = read_joint_series(bag, a.tilt_topic, [a.tilt_joint], a.stamp)[a.tilt_joint]
        if not tilt.t:
            raise InputError(a.bag, "--tilt-joint", f"no joint '{a.tilt_joint}' in the messages "
                             f"on {a.tilt_topic} (names: "
                             f"{', '.join(all_joint_names(bag, a.tilt_topic, ())) or 'none'})")
        robot_series = []
        for rid, topic, joints in robots:
            need(topic, "sensor_msgs/JointState", f"--robot {rid}")
            if joints is None:
                joints = all_joint_names(bag, topic, {a.tilt_joint})
                if not joints:
                    raise InputError(a.bag, f"--robot {rid}", f"no joints on {topic}")
            series = read_joint_series(bag, topic, joints, a.stamp)
            missing = [j for j in joints if not series[j].t]
            if missing:
                raise InputError(a.bag, f"--robot {rid}", f"joints {', '.join(missing)} never "
                                 f"appear on {topic} (names: "
                                 f"{', '.join(all_joint_names(bag, topic, ()))})")
            robot_series.append((rid, topic, joints, series))

        tilt_to_deg = 1.0 if a.tilt_units == "deg" else 180.0 / math.pi
        robot_to_deg = 1.0 if a.robot_units == "deg" else 180.0 / math.pi
        scale = 1e-3 if a.cloud_units == "mm" else 1.0
        parent = os.path.dirname(os.path.abspath(a.out))
        tmp = tempfile.mkdtemp(prefix=".import_rosbag_", dir=parent)
        scans, refused = [], []
        try:
            for k, (_, msg, t_bag) in enumerate(bag.read_messages(topics=[a.cloud_topic])):
                t = stamp_of(msg, t_bag, a.stamp)
                where = f"{a.bag}: {a.cloud_topic} message {k} (stamp {t:.6f})"
                w0, w1 = window_of(t, a)

                def refuse(reason):
                    refused.append({"index": k, "stamp": t, "reason": reason})

                # The tilt at the stamp, and whether it was still over the window.
                at, reason = tilt.at(t, a.tolerance_s, a.max_gap_s)
                if at is None:
                    refuse(f"no tilt: {reason}")
                    continue
                change, speed, reason = tilt.motion(w0, w1, a.tolerance_s, a.max_gap_s)
                if change is None:
                    refuse(f"tilt over the window [{w0:.3f}, {w1:.3f}] unknown: {reason}")
                    continue
                change_deg = change * tilt_to_deg
                if change_deg > a.max_tilt_change_deg:
                    refuse(f"the tilt moved during the cloud's acquisition window "
                           f"[{w0:.3f}, {w1:.3f}] s: it changed by {change_deg:.4f} deg "
                           f"(limit --max-tilt-change-deg {a.max_tilt_change_deg})")
                    continue
                if speed is not None and speed * tilt_to_deg > a.max_tilt_speed_deg_s:
                    refuse(f"the tilt moved during the cloud's acquisition window "
                           f"[{w0:.3f}, {w1:.3f}] s: joint velocity {speed * tilt_to_deg:.4f} "
                           f"deg/s (limit --max-tilt-speed-deg-s {a.max_tilt_speed_deg_s})")
                    continue
                tilt_deg = a.tilt_sign * (at[0] * tilt_to_deg - a.tilt_zero_deg)
                if abs(tilt_deg) <= a.direct_tol_deg:
                    tilt_deg = 0.0
                if not -90.0 <= tilt_deg <= 90.0:
                    refuse(f"tilt {tilt_deg:.3f} deg outside [-90, 90] (check --tilt-units, "
                           f"--tilt-zero-deg)")
                    continue

                # The robots' joints at the stamp; the scene must be static too.
                robot_entries, bad = [], None
                for rid, topic, joints, series in robot_series:
                    values = []
                    for j in joints:
                        q, reason = series[j].at(t, a.tolerance_s, a.max_gap_s)
                        if q is None:
                            bad = f"robot {rid}: {reason}"
                            break
                        dq, _, reason = series[j].motion(w0, w1, a.tolerance_s, a.max_gap_s)
                        if dq is None:
                            bad = f"robot {rid} over the window: {reason}"
                            break
                        if dq * robot_to_deg > a.max_joint_change_deg:
                            bad = (f"robot {rid} moved during the cloud's acquisition window: "
                                   f"joint '{j}' changed by {dq * robot_to_deg:.4f} deg "
                                   f"(limit --max-joint-change-deg {a.max_joint_change_deg})")
                            break
                        values.append(q[0] * robot_to_deg)
                    if bad:
                        break
                    robot_entries.append((rid, values))
                if bad:
                    refuse(bad)
                    continue

                xyz, finite, dropped = clean_cloud(decode_cloud(msg, where), scale)
                if finite == 0:
                    refuse("no finite point")
                    continue
                med = float(np.median(np.linalg.norm(xyz.reshape(-1, 3)[
                    np.isfinite(xyz.reshape(-1, 3)).all(axis=1)], axis=1)))
                if med > 50.0:
                    raise InputError(where, "points", f"median range {med:.1f} m: the cloud is "
                                     "probably in millimetres; pass --cloud-units mm")
                name = f"scan_{len(scans):03d}.pcd"
                write_pcd(os.path.join(tmp, name), xyz, a.float64)
                scans.append({"cloud": name, "index": k, "stamp": t, "tilt_deg": tilt_deg,
                              "tilt_change_deg": change_deg, "width": xyz.shape[1],
                              "height": xyz.shape[0], "finite": finite,
                              "dropped_nonfinite": dropped, "robots": robot_entries,
                              "frame_id": msg.header.frame_id})
            if not scans:
                shutil.rmtree(tmp)
                return scans, refused, None
            write_manifest(os.path.join(tmp, "capture.yaml"), a, scans, refused)
            os.rename(tmp, a.out)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
    return scans, refused, a.out


def write_manifest(path, a, scans, refused):
    cell = a.cell if a.cell else os.path.splitext(os.path.basename(a.bag))[0]
    lines = [f"# mirrorcal capture manifest (docs/formats.md), written by {PROG} from",
             f"# {os.path.basename(a.bag)}. Points: frame S(theta), metres.",
             "format: mirrorcal-capture", "version: 1", f"cell: {yaml_str(cell)}",
             "units: m", "frame: tilted_sensor", "scans:"]
    for s in scans:
        lines += [f"  - cloud: {s['cloud']}",
                  f"    tilt_deg: {fmt_num(s['tilt_deg'])}",
                  f"    timestamp: {fmt_num(s['stamp'])}",
                  f"    sensor_id: {yaml_str(a.sensor_id)}",
                  f"    width: {s['width']}", f"    height: {s['height']}",
                  "    robots:" + ("" if s["robots"] else " []")]
        for rid, joints in s["robots"]:
            lines += [f"      - id: {yaml_str(rid)}",
                      f"        joints_deg: [{', '.join(fmt_num(j) for j in joints)}]"]
        lines += [f"    x_source: {{message: {s['index']}, frame_id: {yaml_str(s['frame_id'])}, "
                  f"dropped_nonfinite: {s['dropped_nonfinite']}}}"]
    lines += ["x_import:", f"  bag: {yaml_str(os.path.basename(a.bag))}",
              f"  cloud_topic: {yaml_str(a.cloud_topic)}",
              f"  tilt: {{topic: {yaml_str(a.tilt_topic)}, joint: {yaml_str(a.tilt_joint)}, "
              f"sign: {a.tilt_sign}, zero_deg: {fmt_num(a.tilt_zero_deg)}}}",
              f"  cloud_units: {a.cloud_units}",
              "  refused:" + ("" if refused else " []")]
    for r in refused:
        lines += [f"    - {{message: {r['index']}, stamp: {fmt_num(r['stamp'])}, "
                  f"reason: {yaml_str(r['reason'])}}}"]
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")


def main(argv=None):
    a = build_parser().parse_args(argv)
    try:
        scans, refused, out = import_bag(a)
    except InputError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        if a.json:
            print(json.dumps({"success": False, "error": str(e)}))
        return 2
    except ImportError as e:
        print(f"{PROG}: error: {e} (Debian: apt-get install python3-rosbag)", file=sys.stderr)
        return 2
    for r in refused:
        print(f"{PROG}: refused cloud {r['index']} (stamp {r['stamp']:.6f}): {r['reason']}",
              file=sys.stderr)
    frames = sorted({s["frame_id"] for s in scans})
    odd = [f for f in frames if not f.endswith("optical_frame")]
    if odd:
        print(f"{PROG}: warning: frame_id {', '.join(odd)} does not end in 'optical_frame': "
              "points must be in the sensor's optical frame (x right, y down, z forward)",
              file=sys.stderr)
    if scans and not any(s["tilt_deg"] == 0.0 for s in scans):
        print(f"{PROG}: warning: no direct scan (tilt 0); calibrate needs one", file=sys.stderr)
    if a.json:
        print(json.dumps({"success": out is not None, "out": out, "scans": [
            {k: s[k] for k in ("cloud", "index", "stamp", "tilt_deg", "width", "height",
                               "finite", "dropped_nonfinite")} | {
                "robots": [{"id": rid, "joints_deg": j} for rid, j in s["robots"]]}
            for s in scans], "refused": refused}, indent=1))
    else:
        for s in scans:
            kind = "direct" if s["tilt_deg"] == 0.0 else "reflection"
            drop = f", {s['dropped_nonfinite']} non-finite dropped" if s["dropped_nonfinite"] else ""
            print(f"  {s['cloud']}: cloud {s['index']}, stamp {s['stamp']:.6f}, tilt "
                  f"{s['tilt_deg']:.5f} deg ({kind}), {s['width']}x{s['height']}, "
                  f"{s['finite']} finite points{drop}")
        if out is not None:
            print(f"wrote {out}: {len(scans)} scans, {len(refused)} refused")
    if out is None:
        print(f"{PROG}: no cloud could be used ({len(refused)} refused); nothing written",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
