#!/usr/bin/env bash
# End-to-end checks of `mirrorcal occlusion` through the real binary, on small (decimated)
# simulated scenes:
#  1. a recorded capture (simulate + calibrate first): the outputs exist, occlusions.json is
#     valid JSON with one region whose target lies in the arm's shadow (the direct view's pixel
#     toward the target shows a robot link in the simulator's truth labels); the boxes the
#     detector reports are the cell's four (3-5 of them: one may hide under the arm, one false
#     positive at most), with tops within the cell's box heights, and detections.json is a COCO
#     results list on the reported grid;
#  2. --simulated on the two-robot cell: two regions, both targets reachable, reflection scans
#     rendered at the planned tilts, and the reflection data observe the shadows;
#  3. bad input exits 2 and writes nothing: a calibration of another mirror index, one of a plane
#     far from the cell's mirror, an output directory that is the capture, existing outputs
#     without --force (left byte-identical), --capture with --simulated.
# Usage: occlusion_cli_test.sh MIRRORCAL_BINARY WORK_DIR SOURCE_DIR
set -euo pipefail
bin=$1
work=$2/occlusion_cli_$$
src=$3
rm -rf "$work" && mkdir -p "$work"
trap 'rm -rf "$work"' EXIT
py="/usr/bin/env python3"  # the standard library only

"$bin" simulate --out "$work/cap" --seed 3 --tilts auto --decimation 2 > /dev/null
"$bin" calibrate --cell "$work/cap/cell.yaml" --capture "$work/cap" --out "$work/calib.yaml" > /dev/null

# 1. Recorded capture.
"$bin" occlusion --cell "$work/cap/cell.yaml" --calibration "$work/calib.yaml" \
  --capture "$work/cap" --out "$work/out1" > "$work/out1.txt"
for f in fused.ply occlusions.json bev.png detections.json boxes.png; do
  [ -s "$work/out1/$f" ] || { echo "missing $f"; exit 1; }
done
grep -q "boxes detected: " "$work/out1.txt"
$py - "$work/out1/occlusions.json" "$work/cap/scan_000.truth.pcd" "$work/out1/detections.json" <<'PY'
import json, math, struct, sys
doc = json.load(open(sys.argv[1]))
assert doc["success"] is True, doc
assert doc["schema"] == "mirrorcal-occlusions", doc["schema"]
det = doc["detections"]
boxes = det["boxes"]
print(f"{len(boxes)} boxes: " + ", ".join(f"top {b['top_height_m']:.3f} m score {b['score']:.2f}" for b in boxes))
assert 3 <= len(boxes) <= 5, len(boxes)
for b in boxes:
    assert 0.09 <= b["top_height_m"] <= 0.26, b  # the default cell's boxes are 0.10-0.25 m tall
    assert 0.0 < b["score"] <= 1.0, b
coco = json.load(open(sys.argv[3]))
assert isinstance(coco, list) and len(coco) == len(boxes), len(coco)
for c in coco:
    assert c["image_id"] == 1 and c["category_id"] == 1, c
    assert c["segmentation"]["size"] == [det["grid"]["height_px"], det["grid"]["width_px"]], c
    assert isinstance(c["segmentation"]["counts"], str)
regions = doc["regions"]
assert len(regions) == 1, len(regions)
# Truth labels of the direct scan (PCD binary: int32 label, uint8 via_mirror, int16 mirror).
raw = open(sys.argv[2], "rb").read()
end = raw.index(b"DATA binary\n") + len(b"DATA binary\n")
header = dict(l.split(" ", 1) for l in raw[:end].decode().splitlines() if l and not l.startswith("#"))
w, h = int(header["WIDTH"]), int(header["HEIGHT"])
labels = [struct.unpack_from("<i", raw, end + 7 * i)[0] for i in range(w * h)]
fx = 0.5 * w / math.tan(math.radians(30.0))  # default cell: 60 x 50 deg
fy = 0.5 * h / math.tan(math.radians(25.0))
for r in regions:
    x, y, z = r["target_B"]
    u, v = int(fx * x / z + 0.5 * w), int(fy * y / z + 0.5 * h)
    label = labels[v * w + u]
    print(f"target B ({x:.3f}, {y:.3f}, {z:.3f}) -> pixel ({u}, {v}), truth label {label}, "
          f"shadow {r['shadow_area_m2']:.4f} m^2, reachable {r['reachable']}")
    assert 1 <= label <= 7, f"the target's pixel shows label {label}, not the robot (1..7)"
    assert r["reachable"], r["reason"]
    assert r["shadow_area_m2"] > 0.005
assert len(doc["scans"]) == 1 and doc["scans"][0]["tilt_used_deg"] is not None
assert doc["fused"]["via_mirror"] > 1000
PY

# 2. Simulated two-robot cell (same mirror: the calibration applies).
"$bin" occlusion --cell "$src/datasets/cells/two_robots.yaml" --calibration "$work/calib.yaml" \
  --simulated --decimation 2 --out "$work/out2" --json > "$work/out2.json"
cmp "$work/out2.json" "$work/out2/occlusions.json"  # stdout has the same document
$py - "$work/out2.json" <<'PY'
import json, sys
doc = json.load(open(sys.argv[1]))
regions = doc["regions"]
assert len(regions) == 2, len(regions)
for r in regions:
    print(f"target W {r['target_W'][:2]}, shadow {r['shadow_area_m2']:.4f} m^2, scan {r['scan']}, "
          f"observed {r['observed_shadow_share']:.2f}")
    assert r["reachable"], r["reason"]
    assert r["observed_shadow_share"] > 0.3, r["observed_shadow_share"]
tilts = [r["per_mirror"][0]["tilt_cmd_deg"] for r in regions]
assert abs(tilts[0] - tilts[1]) > 2.0, tilts
for s in doc["scans"]:
    assert s["origin"] == "rendered" and abs(s["differs_deg"]) < 1e-9, s
PY

# 3. Bad input: exit 2, nothing written.
expect_refused() {  # expect_refused NAME PATTERN ARGS...
  local name=$1 pattern=$2
  shift 2
  set +e
  "$bin" occlusion "$@" > "$work/$name.out" 2> "$work/$name.err"
  local rc=$?
  set -e
  [ "$rc" -eq 2 ] || { echo "$name: expected exit 2, got $rc"; cat "$work/$name.err"; exit 1; }
  grep -q -- "$pattern" "$work/$name.err" || { echo "$name: no '$pattern' in:"; cat "$work/$name.err"; exit 1; }
}
sed 's/^  mirror_index: 0$/  mirror_index: 1/' "$work/calib.yaml" > "$work/calib_m1.yaml"
expect_refused mirror1 "inputs.mirror_index" --cell "$work/cap/cell.yaml" \
  --calibration "$work/calib_m1.yaml" --capture "$work/cap" --out "$work/bad1"
[ ! -e "$work/bad1" ]
$py - "$work/calib.yaml" "$work/calib_far.yaml" <<'PY'
import re, sys
text = open(sys.argv[1]).read()
# A plane of another cell: n = (0, 1, 0), d = 1.2, with its H_real_virtual.
text = re.sub(r"normal: \[[^\]]*\]", "normal: [0, 1, 0]", text, count=1)
text = re.sub(r"offset_m: [-0-9.e+]+", "offset_m: 1.2", text, count=1)
H = [[1, 0, 0, 0], [0, -1, 0, -2.4], [0, 0, 1, 0], [0, 0, 0, 1]]
block = "".join("    - [" + ", ".join(str(v) for v in row) + "]\n" for row in H)
text = re.sub(r"(H_real_virtual:\n)((?:    - \[[^\n]*\]\n){4})", lambda m: m.group(1) + block, text, count=1)
open(sys.argv[2], "w").write(text)
PY
expect_refused far "another cell" --cell "$work/cap/cell.yaml" \
  --calibration "$work/calib_far.yaml" --capture "$work/cap" --out "$work/bad2"
ls "$work/cap" > "$work/cap_before.txt"
expect_refused overlap "write the output elsewhere" --cell "$work/cap/cell.yaml" --calibration "$work/calib.yaml" \
  --capture "$work/cap" --out "$work/cap"
ls "$work/cap" | cmp - "$work/cap_before.txt"
cp "$work/out1/occlusions.json" "$work/before.json"
expect_refused exists "pass --force" --cell "$work/cap/cell.yaml" --calibration "$work/calib.yaml" \
  --capture "$work/cap" --out "$work/out1"
cmp "$work/out1/occlusions.json" "$work/before.json"
expect_refused both "exactly one" --cell "$work/cap/cell.yaml" --calibration "$work/calib.yaml" \
  --capture "$work/cap" --simulated --out "$work/bad3"
echo "occlusion CLI checks passed"
