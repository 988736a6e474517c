#!/usr/bin/env bash
# Every command that writes next to its inputs refuses an output that names an input (issue 12,
# "Data loss"; apps/cli_common.cpp, CheckOutputNotInput): for each command, the output path is
# an input file, a directory holding one, or a path inside an input directory. Each case must
# exit 2, name the flag and the input file in the message, and leave the input byte-identical
# (sha256 before and after). All refused before anything is loaded, so a unit test.
# Usage: out_is_input_cli_test.sh MIRRORCAL_BINARY WORK_DIR
set -euo pipefail
bin=$1
work=$2/out_is_input_cli_$$
rm -rf "$work" && mkdir -p "$work"
trap 'rm -rf "$work"' EXIT

# refused NAME FLAG INPUT command...: exit 2, FLAG and INPUT in stderr, INPUT unchanged.
# MENTION (default: INPUT's file name) is what the message must name when the input is a
# directory (its file is hashed).
refused() {
  local name=$1 flag=$2 input=$3; shift 3
  local mention=${MENTION:-$(basename "$input")}
  local before after got
  before=$(sha256sum "$input" | cut -d' ' -f1)
  set +e; "$@" > "$work/out.txt" 2> "$work/err.txt"; got=$?; set -e
  after=$(sha256sum "$input" | cut -d' ' -f1)
  if [[ $got != 2 ]]; then
    echo "$name: expected exit 2, got $got: $*"; cat "$work/out.txt" "$work/err.txt"; exit 1
  fi
  if ! grep -qF -- "$flag" "$work/err.txt" || ! grep -qF -- "$mention" "$work/err.txt"; then
    echo "$name: the message does not name $flag and $input:"; cat "$work/err.txt"; exit 1
  fi
  if [[ $before != "$after" ]]; then echo "$name: $input changed"; exit 1; fi
  echo "ok: $name: $(head -c 200 "$work/err.txt" | tr '\n' ' ')"
}

# Inputs: a cell file in a directory of its own, a calibration-like file and a capture
# directory with a cloud (their contents are never read: the check comes first).
d="$work/inputs"
mkdir -p "$d/cap"
"$bin" cell init --out "$d/cell.yaml" > /dev/null
printf 'schema: mirrorcal-calibration\n' > "$d/calib.yaml"
printf 'not a real cloud\n' > "$d/cap/scan_000.pcd"
printf 'scans: []\n' > "$d/cap/capture.yaml"

refused calibrate --out "$d/cell.yaml" \
  "$bin" calibrate --cell "$d/cell.yaml" --capture "$d/cap" --out "$d/cell.yaml"
refused calibrate-in-capture --out "$d/cap/scan_000.pcd" \
  "$bin" calibrate --cell "$d/cell.yaml" --capture "$d/cap" --out "$d/cap/scan_000.pcd"
refused simulate --out "$d/cell.yaml" \
  "$bin" simulate --cell "$d/cell.yaml" --out "$d" --overwrite
refused occlusion --out "$d/cell.yaml" \
  "$bin" occlusion --cell "$d/cell.yaml" --calibration "$d/calib.yaml" --simulated --out "$d"
refused study-poses --out "$d/cell.yaml" \
  "$bin" study poses --cell "$d/cell.yaml" --out "$d"
refused study-table1 --out "$d/cell.yaml" \
  "$bin" study table1 --cell "$d/cell.yaml" --out "$d"
MENTION="$d/cap" refused study-merge --out "$d/cap/capture.yaml" \
  "$bin" study merge --out "$d/cap" "$d/cap"
refused apply --out "$d/cap/scan_000.pcd" \
  "$bin" apply --calibration "$d/calib.yaml" --capture "$d/cap" --cell "$d/cell.yaml" --out "$d/cap/scan_000.pcd" --force
MENTION="$d/cap" refused report --out "$d/cap/capture.yaml" \
  "$bin" report --calibration "$d/calib.yaml" --capture "$d/cap" --cell "$d/cell.yaml" --out "$d/cap"
refused recalibrate --state-dir "$d/cell.yaml" \
  "$bin" recalibrate --cell "$d/cell.yaml" --state-dir "$d"
refused dataset-eval --out "$d/cell.yaml" \
  "$bin" dataset eval --cell "$d/cell.yaml" --out "$d" --force
echo "all refused"
