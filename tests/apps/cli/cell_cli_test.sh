#!/usr/bin/env bash
# `mirrorcal cell init`, `plan-tilts` and `geometry --cell` through the real binary:
#  1. the template of 1 or 2 mirrors is written, loads as it is (plan-tilts and geometry run on it,
#     exit 0), and every mirror gets reflection tilts through its rectangle;
#  2. an existing file is not replaced without --force;
#  3. bad input exits 2 naming the file and field (also as a JSON error object), a parse error
#     (unknown flag) exits 2 too.
# Usage: cell_cli_test.sh MIRRORCAL_BINARY WORK_DIR SOURCE_DIR
set -euo pipefail
bin=$1
work=$2/cell_cli_$$
src=$3
rm -rf "$work" && mkdir -p "$work"
trap 'rm -rf "$work"' EXIT

expect_exit() {  # expect_exit CODE command...
  local want=$1; shift
  set +e; "$@" > "$work/out.txt" 2> "$work/err.txt"; local got=$?; set -e
  if [[ $got != "$want" ]]; then
    echo "expected exit $want, got $got: $*"; cat "$work/out.txt" "$work/err.txt"; exit 1
  fi
}

for n in 1 2; do
  "$bin" cell init --out "$work/cell$n.yaml" --mirrors $n > /dev/null
  grep -q "MEASURE" "$work/cell$n.yaml"
  ! grep -q "sigma_2m_mm\|noise_model\|seed" "$work/cell$n.yaml"
  "$bin" plan-tilts --cell "$work/cell$n.yaml" --json > "$work/plan$n.json"
  /usr/bin/env python3 - "$work/plan$n.json" $n <<'PY'
import json, sys
plan = json.load(open(sys.argv[1]))
n = int(sys.argv[2])
assert len(plan["mirrors"]) == n, plan
assert plan["success"] is True, plan
for m in plan["mirrors"]:
    assert m["ok"], m
    assert len(m["tilts_deg"]) == 2, m
    assert abs(m["tilts_deg"][0] - m["aim_tilt_deg"]) <= 0.01286 / 2 + 1e-9, m
assert plan["command_tilts_deg"][0] == 0 and len(plan["command_tilts_deg"]) == 1 + 2 * n
PY
done
"$bin" plan-tilts --cell "$work/cell1.yaml" > "$work/plan.txt"
grep -q "command tilts (deg): 0" "$work/plan.txt"
"$bin" geometry --cell "$work/cell1.yaml" > "$work/geom.txt"
grep -q "cell 'my_cell'" "$work/geom.txt"
# The built-in default and the shipped default cell file give the same numbers.
"$bin" geometry > "$work/geom_default.txt"
"$bin" geometry --cell "$src/datasets/cells/default.yaml" > "$work/geom_file.txt"
diff <(grep "reflection tilt" "$work/geom_default.txt") <(grep "reflection tilt" "$work/geom_file.txt")

# 2. No silent overwrite.
cp "$work/cell1.yaml" "$work/keep.yaml"
expect_exit 2 "$bin" cell init --out "$work/cell1.yaml" --mirrors 2
grep -q -- "--out" "$work/err.txt"
cmp "$work/cell1.yaml" "$work/keep.yaml"
"$bin" cell init --out "$work/cell1.yaml" --mirrors 2 --force > /dev/null
expect_exit 2 "$bin" cell init --out "$work/x.yaml" --mirrors 3
grep -q -- "--mirrors" "$work/err.txt"

# 3. Bad input: exit 2 naming file and field.
sed 's/^  r_m: 0.06.*$//' "$work/keep.yaml" > "$work/bad.yaml"
expect_exit 2 "$bin" plan-tilts --cell "$work/bad.yaml"
grep -q "bad.yaml: field 'tilt.r_m'" "$work/err.txt"
expect_exit 2 "$bin" plan-tilts --cell "$work/bad.yaml" --json
/usr/bin/env python3 -c "
import json, sys
e = json.load(open('$work/out.txt'))['error']
assert e['file'].endswith('bad.yaml') and e['field'] == 'tilt.r_m', e
"
expect_exit 2 "$bin" geometry --cell "$work/bad.yaml"
grep -q "tilt.r_m" "$work/err.txt"
expect_exit 2 "$bin" plan-tilts --cell "$work/missing.yaml"
grep -q "missing.yaml" "$work/err.txt"
expect_exit 2 "$bin" plan-tilts --cell "$work/keep.yaml" --no-such-flag
expect_exit 2 "$bin" plan-tilts --cell "$work/keep.yaml" --count 0
echo "cell CLI: ok"
