#!/usr/bin/env bash
# End-to-end checks of `mirrorcal recalibrate` and `mirrorcal calibration ...` through the real
# binary on the simulated default cell (decimation 4), each asserting its exit code and, where
# nothing may change, that current.yaml and history/ are byte-identical (sha256):
#  1. an empty state directory without --init is bad input (2); --init installs (10);
#  2. an unchanged night exits 0 and leaves current.yaml and history/ as they were, --json parses;
#  3. a second job while the lock is held exits 5 at once;
#  4. a 5 deg drift is rejected by gate 5 (25); a small drift is installed (10);
#  5. history lists both installs and the runs; show and diff print figures; rollback to the
#     previous calibration restores its bytes, rollback to the recalibrated one restores those;
#  6. kill -9 (simulated by the crash hook) at every write of an install, half-way and after;
#  7. a read-only state directory exits 6 (skipped as root: root writes anyway).
# Usage: recalibrate_cli_test.sh MIRRORCAL_BINARY WORK_DIR SOURCE_DIR
set -euo pipefail
bin=$1
work=$2/recalibrate_cli_$$
cell=$3/datasets/cells/default.yaml
rm -rf "$work" && mkdir -p "$work/state"
trap 'rm -rf "$work"' EXIT
state=$work/state

state_hash() { (cat "$state/current.yaml"; for f in "$state"/history/*; do echo "$f"; cat "$f"; done) | sha256sum; }
expect() {  # expect CODE command...
  local want=$1; shift
  set +e; "$@" > "$work/out" 2> "$work/err"; local rc=$?; set -e
  if [ "$rc" -ne "$want" ]; then
    echo "expected exit $want, got $rc: $*"; cat "$work/out" "$work/err"; exit 1
  fi
}

# 1.
expect 2 "$bin" recalibrate --cell "$cell" --state-dir "$state"
grep -q -- "--init" "$work/err"
[ ! -e "$state/current.yaml" ]
expect 10 "$bin" recalibrate --cell "$cell" --state-dir "$state" --init
grep -q "installed" "$work/out"
grep -q "stage timings" "$work/err"
grep -q '^schema: mirrorcal-calibration' "$state/current.yaml"

# 2.
before=$(state_hash)
expect 0 "$bin" recalibrate --cell "$cell" --state-dir "$state" --json
/usr/bin/env python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); assert d["outcome"]=="unchanged" and d["exit_code"]==0 and d["success"] is True, d' "$work/out"
[ "$(state_hash)" = "$before" ]

# 3. Another job holds the lock (flock(1) from util-linux, in a subshell that holds it for up to
#    60 s). The second job must give up at once: it exits 5 while the holder still holds the
#    lock (no wall-clock bound, which a loaded machine would break).
if command -v flock > /dev/null; then
  ( flock -n 9 && sleep 60 ) 9> "$state/lock" &
  holder=$!
  held=0
  for _ in $(seq 600); do  # until the holder has the lock (up to 60 s on a loaded machine)
    flock -n "$state/lock" true 2> /dev/null || { held=1; break; }
    sleep 0.1
  done
  [ "$held" -eq 1 ] || { echo "the lock holder did not take the lock within 60 s"; exit 1; }
  expect 5 "$bin" recalibrate --cell "$cell" --state-dir "$state" --simulate-drift-deg 0.3
  kill -0 "$holder" 2> /dev/null || { echo "the second job waited for the lock to be released"; exit 1; }
  pkill -P "$holder" 2> /dev/null || true  # the sleep, if the subshell did not exec it
  kill "$holder" 2> /dev/null || true
  wait "$holder" 2> /dev/null || true
  [ "$(state_hash)" = "$before" ]
fi

# 4.
expect 25 "$bin" recalibrate --cell "$cell" --state-dir "$state" --simulate-drift-deg 5
grep -q "gate 5" "$work/out"
[ "$(state_hash)" = "$before" ]
cp "$state/current.yaml" "$work/initial.yaml"
expect 10 "$bin" recalibrate --cell "$cell" --state-dir "$state" --simulate-drift-deg 0.3 --simulate-drift-mm 2
cp "$state/current.yaml" "$work/recalibrated.yaml"
! cmp -s "$work/initial.yaml" "$work/recalibrated.yaml"

# 5.
expect 0 "$bin" calibration history --state-dir "$state"
grep -q "initial" "$work/out"
grep -q "\* 000002" "$work/out"
[ "$(grep -c "exit" "$work/out")" -ge 4 ]
expect 0 "$bin" calibration show --state-dir "$state" --id previous
grep -q "mirror plane" "$work/out"
expect 0 "$bin" calibration diff --state-dir "$state" --cell "$cell" previous current
grep -q "working area" "$work/out"
expect 0 "$bin" calibration rollback --state-dir "$state" --to previous
cmp "$state/current.yaml" "$work/initial.yaml"
expect 0 "$bin" calibration rollback --state-dir "$state" --to 2
cmp "$state/current.yaml" "$work/recalibrated.yaml"
h=$(state_hash)
expect 2 "$bin" calibration rollback --state-dir "$state" --to 99
[ "$(state_hash)" = "$h" ]

# 6. kill -9 at every step of an install (the crash hook of cmd_recalibrate.cpp): writes are
#    1 probe, 2 history entry, 3 current.yaml, 4 journal. After each crash current.yaml is the old
#    or the new calibration, complete, and matches a history entry; the next night removes the
#    temporaries, and a night after a crash that left the old calibration installs again.
valid_current() {
  "$bin" calibration show --state-dir "$state" > /dev/null 2>&1 || { echo "current.yaml not valid after a crash"; exit 1; }
}
for k in 1 2 3 4; do
  for mode in AT AFTER; do
    cp "$state/current.yaml" "$work/pre_crash.yaml"
    set +e
    env "MIRRORCAL_CRASH_${mode}_WRITE=$k" "$bin" recalibrate --cell "$cell" --state-dir "$state" \
      --simulate-drift-deg 0.2 --simulate-seed $((k + 10)) > /dev/null 2>&1
    rc=$?
    set -e
    [ "$rc" -eq 137 ] || { echo "crash $mode write $k: expected exit 137, got $rc"; exit 1; }
    valid_current
    if [ "$k" -ge 3 ] && [ "$mode" = AFTER ] || [ "$k" -eq 4 ]; then
      ! cmp -s "$state/current.yaml" "$work/pre_crash.yaml" || { echo "crash $mode $k: not installed"; exit 1; }
    else
      cmp "$state/current.yaml" "$work/pre_crash.yaml"
    fi
    # The next night (no crash) starts clean: no temporaries remain afterwards.
    set +e
    "$bin" recalibrate --cell "$cell" --state-dir "$state" > /dev/null 2>&1
    rc=$?
    set -e
    [ "$rc" -eq 0 ] || [ "$rc" -eq 10 ] || { echo "night after crash $mode $k: exit $rc"; exit 1; }
    [ -z "$(find "$state" -name '.*.tmp-*')" ] || { echo "temporaries left after crash $mode $k"; exit 1; }
    valid_current
  done
done
h=$(state_hash)

# 7.
if [ "$(id -u)" -ne 0 ]; then
  chmod a-w "$state" "$state/history" "$state/journal"
  expect 6 "$bin" recalibrate --cell "$cell" --state-dir "$state" --simulate-drift-deg 0.3
  chmod u+w "$state" "$state/history" "$state/journal"
  [ "$(state_hash)" = "$h" ]
fi
echo "recalibrate CLI checks passed"
