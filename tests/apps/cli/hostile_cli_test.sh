#!/usr/bin/env bash
# Issue 12's hostile command lines through the real binary (docs/fuzzing.md, the findings
# table). Each case must exit with the documented code (2: bad input, named) quickly, and leave
# every input byte-identical. No case renders or calibrates: all are refused before any work.
# Usage: hostile_cli_test.sh MIRRORCAL_BINARY WORK_DIR SOURCE_DIR
set -uo pipefail
bin=$1
work=$2/hostile_cli_$$
src=$3
rm -rf "$work" && mkdir -p "$work"
trap 'rm -rf "$work"' EXIT
fail=0

# expect CODE NAME COMMAND...: runs the command (10 s limit: a hang is a failure) and checks
# its exit code.
expect() {
  local want=$1 name=$2
  shift 2
  timeout 10 "$@" > "$work/out.log" 2> "$work/err.log" < /dev/null
  local got=$?
  if [ "$got" != "$want" ]; then
    echo "FAIL $name: exit $got, expected $want: $*"
    sed 's/^/  | /' "$work/err.log" | head -5
    fail=1
  else
    echo "ok   $name (exit $got): $(head -c 160 "$work/err.log" | tr '\n' ' ')"
  fi
}

cp -r "$src/datasets/testdata/sample_capture" "$work/cap"
cp "$src/datasets/cells/default.yaml" "$work/cell.yaml"
before=$(cd "$work" && find cap cell.yaml -type f -exec md5sum {} + | sort)

# Wrong exit codes: CLI11's own (104-114) are now 2; help and version stay 0.
expect 0 version "$bin" --version
expect 0 help "$bin" calibrate --help
expect 2 unknown-flag "$bin" calibrate --cell "$work/cell.yaml" --capture "$work/cap" --out "$work/o.yaml" --no-such-flag
expect 2 missing-required "$bin" calibrate --cell "$work/cell.yaml"
expect 2 not-a-number "$bin" calibrate --cell "$work/cell.yaml" --capture "$work/cap" --out "$work/o.yaml" --threads abc
expect 2 no-subcommand "$bin"
# Thread counts.
expect 2 threads-100000 "$bin" calibrate --cell "$work/cell.yaml" --capture "$work/cap" --out "$work/o.yaml" --threads 100000
expect 2 threads-0 "$bin" calibrate --cell "$work/cell.yaml" --capture "$work/cap" --out "$work/o.yaml" --threads 0
expect 2 eval-threads "$bin" dataset eval --out "$work/eval" --threads 100000
expect 2 study-threads "$bin" study table1 --out "$work/study" --threads 100000
# Seeds: -1 and 2^64 are not silently 2^64 - 1.
expect 2 seed-minus-1 "$bin" demo --out-dir "$work/demo" --seed -1
expect 2 seed-2-64 "$bin" demo --out-dir "$work/demo" --seed 18446744073709551616
expect 2 seed-text "$bin" simulate --out "$work/sim" --seed 1e3
# --out naming an input.
expect 2 out-is-manifest "$bin" calibrate --cell "$work/cell.yaml" --capture "$work/cap" --out "$work/cap/capture.yaml"
expect 2 out-is-cloud "$bin" calibrate --cell "$work/cell.yaml" --capture "$work/cap" --out "$work/cap/scan_000.pcd"
expect 2 out-is-cell "$bin" calibrate --cell "$work/cell.yaml" --capture "$work/cap" --out "$work/cell.yaml"
# Non-regular cell files: refused, never read (a FIFO would block, /dev/zero never ends).
mkfifo "$work/fifo.yaml"
expect 2 cell-fifo "$bin" calibrate --cell "$work/fifo.yaml" --capture "$work/cap" --out "$work/o.yaml"
expect 2 cell-dev-zero "$bin" calibrate --cell /dev/zero --capture "$work/cap" --out "$work/o.yaml"
mkdir -p "$work/celldir"
expect 2 cell-directory "$bin" calibrate --cell "$work/celldir" --capture "$work/cap" --out "$work/o.yaml"
# Duplicate and non-scalar keys in the cell file.
{ cat "$work/cell.yaml"; echo "name: duplicate"; } > "$work/dup.yaml"
expect 2 cell-duplicate-key "$bin" calibrate --cell "$work/dup.yaml" --capture "$work/cap" --out "$work/o.yaml"
{ cat "$work/cell.yaml"; printf '? [a, b]\n: c\n'; } > "$work/nonscalar.yaml"
expect 2 cell-nonscalar-key "$bin" calibrate --cell "$work/nonscalar.yaml" --capture "$work/cap" --out "$work/o.yaml"
# simulate with a huge resolution: refused by the cell check, not by the allocator.
sed 's/^\(  resolution_px:\).*/\1 [1000000000, 1000000000]/' "$work/cell.yaml" > "$work/huge.yaml"
expect 2 simulate-huge-resolution "$bin" simulate --cell "$work/huge.yaml" --out "$work/sim"
grep -q "resolution_px" "$work/err.log" || { echo "FAIL simulate-huge-resolution: no field named"; fail=1; }
[ ! -e "$work/sim" ] || { echo "FAIL simulate-huge-resolution: output written"; fail=1; }
[ ! -e "$work/o.yaml" ] || { echo "FAIL: an output was written"; fail=1; }

after=$(cd "$work" && find cap cell.yaml -type f -exec md5sum {} + | sort)
[ "$before" = "$after" ] || { echo "FAIL: an input changed"; fail=1; }
exit $fail
