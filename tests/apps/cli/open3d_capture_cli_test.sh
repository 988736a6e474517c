#!/usr/bin/env bash
# A capture as Open3D hands it over calibrates (issue "Done when"): a simulated capture (mirror
# displaced) is rewritten by Open3D into unorganised binary_compressed PCD files with the NaN
# no-return pixels left in (tests/datasets/open3d_rewrite_capture.py). `mirrorcal calibrate`
# must load it (dropping and reporting the NaN points) and give the same H_real_virtual as on
# the original capture, within 1e-4 per entry (0.006 deg, 0.1 mm). Then `mirrorcal apply`
# fuses the Open3D capture. Exit 77 (skipped) when python3-open3d is not installed.
# Usage: open3d_capture_cli_test.sh MIRRORCAL_BINARY WORK_DIR SOURCE_DIR PYTHON
set -euo pipefail
bin=$1
work=$2/open3d_capture_cli_$$
src=$3
py=${4:-/usr/bin/python3}
if ! "$py" -c "import open3d" > /dev/null 2>&1; then
  echo "SKIPPED: $py cannot import open3d (apt-get install python3-open3d)"
  exit 77
fi
rm -rf "$work" && mkdir -p "$work"
trap 'rm -rf "$work"' EXIT

"$bin" simulate --out "$work/sim" --seed 5 --mirror-rot-h-deg 1.5 --mirror-shift-mm 10,0,0 \
  --decimation 2 > "$work/sim.log"
"$py" "$src/tests/datasets/open3d_rewrite_capture.py" "$work/sim" "$work/o3d"
grep -q "DATA binary_compressed" "$work/o3d/scan_000.pcd"
grep -q "height: 1" "$work/o3d/capture.yaml"

"$bin" calibrate --cell "$work/sim/cell.yaml" --capture "$work/sim" --out "$work/sim.yaml" \
  --json > "$work/sim.json"
"$bin" calibrate --cell "$work/sim/cell.yaml" --capture "$work/o3d" --out "$work/o3d.yaml" \
  > "$work/o3d.txt"
cat "$work/o3d.txt"
grep -q "NaN points dropped from unorganised clouds" "$work/o3d.txt"

"$py" - "$work/sim.yaml" "$work/o3d.yaml" <<'PY'
import re, sys
def H(path):
    text = open(path).read()
    block = re.search(r"H_real_virtual:\s*\n((?:\s*- \[[^\]]+\]\s*\n){4})", text).group(1)
    return [[float(v) for v in row.split(",")] for row in re.findall(r"\[([^\]]+)\]", block)]
a, b = H(sys.argv[1]), H(sys.argv[2])
worst = max(abs(x - y) for ra, rb in zip(a, b) for x, y in zip(ra, rb))
print(f"H_real_virtual: original vs Open3D-written capture, largest entry difference {worst:.3g}")
assert worst < 1e-4, worst
PY

"$bin" apply --calibration "$work/o3d.yaml" --capture "$work/o3d" --out "$work/fused.pcd" \
  --json > "$work/apply.json"
grep -q '"via_mirror": [1-9]' "$work/apply.json"
echo "open3d capture: calibrated and applied"
