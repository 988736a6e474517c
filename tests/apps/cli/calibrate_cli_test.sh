#!/usr/bin/env bash
# End-to-end checks of `mirrorcal simulate` + `mirrorcal calibrate` through the real binary:
#  1. a good capture calibrates (exit 0), writes a calibration file that names its inputs, and
#     the estimate is within 0.05 deg of the simulator's truth;
#  2. a capture whose reflection scan does not see the mirror fails (exit 1) with a reason, and
#     an existing output file is left byte-identical;
#  3. a missing capture is an input error (exit 2) naming the file, output untouched;
#  4. the output contract: with --json a bad input prints an error object on stdout naming the
#     file and the field; an unknown flag exits 2 (not CLI11's own codes); the YAML file and the
#     JSON carry the same keys, and the numbers are in their shortest round-trip form;
#  5. the model check (on by default): the good capture's file says it fits; a capture whose
#     tilt axis is off y (0.3 deg about x, 0.2 deg about z) is written with verdict misfit and
#     exits 3; --no-model-check exits 0 with no model_check block.
# Usage: calibrate_cli_test.sh MIRRORCAL_BINARY WORK_DIR
set -euo pipefail
bin=$1
work=$2/calibrate_cli_$$
rm -rf "$work" && mkdir -p "$work"
trap 'rm -rf "$work"' EXIT

"$bin" simulate --out "$work/good" --seed 3 --mirror-rot-h-deg 2 --mirror-rot-v-deg -1 \
  --tilts auto --decimation 2 > "$work/sim.log"
"$bin" calibrate --cell "$work/good/cell.yaml" --capture "$work/good" --out "$work/calib.yaml" \
  --json > "$work/good.json"
grep -q '"success": true' "$work/good.json"
grep -q '^schema: mirrorcal-calibration' "$work/calib.yaml"
grep -q 'hash: fnv1a64:' "$work/calib.yaml"

# Compare the estimate with the simulator's truth (simulation_truth.yaml).
/usr/bin/env python3 - "$work/calib.yaml" "$work/good/simulation_truth.yaml" <<'PY'
import math, re, sys
def normal_and_offset(path, nkey, dkey):
    text = open(path).read()
    n = [float(v) for v in re.search(nkey + r":\s*\[([^\]]+)\]", text).group(1).split(",")]
    d = float(re.search(dkey + r":\s*([-0-9.e+]+)", text).group(1))
    return n, d
n_est, d_est = normal_and_offset(sys.argv[1], "normal", "offset_m")
# The truth names the plane with the calibration file's keys.
n_true, d_true = normal_and_offset(sys.argv[2], "normal", "offset_m")
dot = sum(a * b for a, b in zip(n_est, n_true))
if dot < 0:
    dot, d_true = -dot, -d_true
angle = math.degrees(math.acos(min(1.0, dot)))
print(f"normal angle error {angle:.4f} deg, offset error {abs(d_est - d_true) * 1e3:.3f} mm")
assert angle < 0.05, angle
assert abs(d_est - d_true) < 0.002, d_est - d_true
PY

# 2. The sensor tilted away from the mirror: no virtual points. The old file must survive.
cp "$work/calib.yaml" "$work/before.yaml"
"$bin" simulate --out "$work/nomirror" --seed 3 --tilts-deg 0,-35 --decimation 2 > /dev/null
set +e
"$bin" calibrate --cell "$work/nomirror/cell.yaml" --capture "$work/nomirror" \
  --out "$work/calib.yaml" > "$work/fail.out" 2> "$work/fail.err"
rc=$?
set -e
[ "$rc" -eq 1 ] || { echo "expected exit 1, got $rc"; cat "$work/fail.err"; exit 1; }
grep -q "FAILED" "$work/fail.out"
grep -q "mirror" "$work/fail.err"
cmp "$work/calib.yaml" "$work/before.yaml"

# 3. A missing capture directory: input error naming it, nothing written.
set +e
"$bin" calibrate --cell "$work/good/cell.yaml" --capture "$work/missing" \
  --out "$work/new.yaml" 2> "$work/missing.err"
rc=$?
set -e
[ "$rc" -eq 2 ] || { echo "expected exit 2, got $rc"; exit 1; }
grep -q "$work/missing" "$work/missing.err"
[ ! -e "$work/new.yaml" ]

# 4. The output contract.
set +e
"$bin" calibrate --cell "$work/good/cell.yaml" --capture "$work/missing" \
  --out "$work/new.yaml" --json > "$work/missing.json" 2> /dev/null
rc=$?
"$bin" calibrate --no-such-flag > /dev/null 2> "$work/flag.err"
rc_flag=$?
"$bin" pose-search --method bogus --json > "$work/flag.json" 2> /dev/null
rc_flag_json=$?
set -e
[ "$rc" -eq 2 ] && [ "$rc_flag" -eq 2 ] && [ "$rc_flag_json" -eq 2 ] || {
  echo "expected exit 2, got $rc / $rc_flag / $rc_flag_json"; exit 1; }
/usr/bin/env python3 - "$work/missing.json" "$work/flag.json" "$work/calib.yaml" "$work/good.json" <<'PY'
import json, re, sys
err = json.load(open(sys.argv[1]))
assert err["success"] is False and err["error"]["kind"] == "input", err
assert "missing" in err["error"]["file"], err
assert err["error"]["field"] and err["error"]["message"], err
flag = json.load(open(sys.argv[2]))
assert flag["success"] is False and flag["error"]["kind"] == "input", flag
# Same keys in the file and the JSON (the YAML's key paths, read with a small indentation parser
# so that the test needs no YAML module).
def yaml_paths(text):
    paths, stack = set(), []
    for line in text.splitlines():
        m = re.match(r"^( *)(?:- )?([A-Za-z_][A-Za-z0-9_]*):", line)
        if not m:
            continue
        indent = len(m.group(1)) + (2 if line.lstrip().startswith("- ") else 0)
        while stack and stack[-1][0] >= indent:
            stack.pop()
        stack.append((indent, m.group(2)))
        paths.add(".".join(k for _, k in stack))
    return paths
def json_paths(d, prefix=""):
    out = set()
    for k, v in d.items():
        out.add(prefix + k)
        if isinstance(v, dict):
            out |= json_paths(v, prefix + k + ".")
        elif isinstance(v, list):
            for item in v:
                if isinstance(item, dict):
                    out |= json_paths(item, prefix + k + ".")
    return out
text = open(sys.argv[3]).read()
y, j = yaml_paths(text), json_paths(json.load(open(sys.argv[4])))
assert y == j, ("only in YAML", sorted(y - j), "only in JSON", sorted(j - y))
# Shortest round-trip numbers: no 17-digit tails such as 0.059999999999999998.
for num in re.findall(r"-?\d+\.\d+(?:e[-+]?\d+)?", text):
    assert float(repr(float(num))) == float(num) and len(repr(float(num))) <= len(num), num
    assert repr(float(num)) == num or repr(float(num)).replace("e-0", "e-") == num.replace("e-0", "e-"), num
print(f"contract: {len(y)} keys in both, numbers shortest")
PY
# 5. The model check.
grep -q '^  verdict: fits' "$work/calib.yaml"
sed 's/^  encoder_zero_offset_deg: .*/  encoder_zero_offset_deg: 0.0\n  true_axis_about_x_deg: 0.3\n  true_axis_about_z_deg: 0.2/' \
  "$work/good/cell.yaml" > "$work/axis_cell.yaml"
grep -q 'true_axis_about_x_deg: 0.3' "$work/axis_cell.yaml"
"$bin" simulate --cell "$work/axis_cell.yaml" --out "$work/axis" --seed 3 --decimation 2 > /dev/null
set +e
"$bin" calibrate --cell "$work/good/cell.yaml" --capture "$work/axis" --out "$work/axis.yaml" \
  > "$work/axis.out" 2> "$work/axis.err"
rc=$?
set -e
[ "$rc" -eq 3 ] || { echo "tilt axis off y: expected exit 3, got $rc"; cat "$work/axis.err"; exit 1; }
grep -q '^  verdict: misfit' "$work/axis.yaml"
grep -q 'THE MODEL DOES NOT FIT' "$work/axis.out"
grep -q 'the model does not fit' "$work/axis.err"
"$bin" calibrate --cell "$work/good/cell.yaml" --capture "$work/axis" --out "$work/axis_off.yaml" \
  --no-model-check > /dev/null
if grep -q '^model_check:' "$work/axis_off.yaml"; then echo "--no-model-check wrote a model_check block"; exit 1; fi

echo "calibrate CLI checks passed"
