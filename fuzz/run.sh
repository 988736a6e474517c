#!/usr/bin/env bash
# Builds the fuzz preset and runs every libFuzzer target for SECONDS each (default 60), up to
# JOBS targets at a time (default: the number of cores). Used by `make fuzz` and by the CI
# (.ci/run); docs/fuzzing.md describes longer runs and how a crash becomes a regression test.
#
# Each target starts from its committed seed corpus fuzz/corpus/<target>/ (read only here);
# new interesting inputs go to build/fuzz/corpus/<target>/, crash inputs to
# build/fuzz/artifacts/<target>/, the log to build/fuzz/logs/<target>.log.
# Allocation bombs are findings: a single allocation above MALLOC_MB (default 64 MB; the
# inputs are at most a few kB) or a resident size above RSS_MB (default 1024 MB) is a crash.
# FUZZ_RUNS=ci (the CI's `make fuzz-ci`) replaces the time limit by a fixed number of inputs per
# target from a fixed seed (-seed=1, one process per target): the same commit explores the same
# inputs on every machine, so a CI result is reproducible and a finding is never luck of the
# clock. Open-ended exploration is `make fuzz` (time-limited, random seed) or a longer run.
# Exit status: 0 when no target found anything, 1 otherwise.
set -euo pipefail
cd "$(dirname "$0")/.."
SECONDS_PER_TARGET=${1:-${FUZZ_SECONDS:-60}}
JOBS=${JOBS:-$(nproc)}
MALLOC_MB=${MALLOC_MB:-64}
RSS_MB=${RSS_MB:-1024}
TARGETS=(pcd ply manifest cell calibration)

cmake --preset fuzz > /dev/null
cmake --build --preset fuzz -j "$JOBS"

out=build/fuzz
mkdir -p "$out/logs"
# The targets write each input to a file (the loaders take paths): keep that off the disk.
if [ -z "${TMPDIR:-}" ] && [ -w /dev/shm ]; then export TMPDIR=/dev/shm; fi
# Inputs per target in the deterministic mode: about 30 s each on one core of the CI machine
# (the targets differ 20x in speed: the YAML ones parse through yaml-cpp, the clouds do not).
declare -A CI_RUNS=([pcd]=150000 [ply]=150000 [manifest]=15000 [cell]=8000 [calibration]=16000)
# run_one TARGET [RUNS]: with RUNS, that many inputs from seed 1; without, SECONDS_PER_TARGET.
run_one() {
  local t=$1
  local limit=(-max_total_time="$SECONDS_PER_TARGET")
  if [ -n "${2:-}" ]; then limit=(-runs="$2" -seed=1); fi
  mkdir -p "$out/corpus/$t" "$out/artifacts/$t"
  if "$out/fuzz/fuzz_$t" "${limit[@]}" -rss_limit_mb="$RSS_MB" \
      -malloc_limit_mb="$MALLOC_MB" -timeout=10 -print_final_stats=1 \
      -artifact_prefix="$out/artifacts/$t/" "$out/corpus/$t" "fuzz/corpus/$t" \
      > "$out/logs/$t.log" 2>&1; then
    echo "fuzz_$t: ok, $(grep -m1 -o 'stat::number_of_executed_units: *[0-9]*' "$out/logs/$t.log" | grep -o '[0-9]*$') runs"\
"$([ -n "${2:-}" ] && echo " (seed 1)" || echo " in ${SECONDS_PER_TARGET} s")"
  else
    echo "fuzz_$t: FAILED (log $out/logs/$t.log, input in $out/artifacts/$t/):"
    grep -m3 -E "ERROR|SUMMARY|terminate|what\(\)" "$out/logs/$t.log" | sed 's/^/  /'
    return 1
  fi
}
export -f run_one
export out SECONDS_PER_TARGET RSS_MB MALLOC_MB
start=$(date +%s)
status=0
for t in "${TARGETS[@]}"; do
  if [ "${FUZZ_RUNS:-}" = ci ]; then echo "$t ${CI_RUNS[$t]}"; else echo "$t"; fi
done | xargs -P "$JOBS" -I{} bash -c 'run_one {}' || status=1
if [ "${FUZZ_RUNS:-}" = ci ]; then what="fixed inputs from seed 1"; else what="${SECONDS_PER_TARGET} s"; fi
echo "fuzz: ${#TARGETS[@]} targets x $what, $JOBS at a time: $(( $(date +%s) - start )) s"
exit $status
