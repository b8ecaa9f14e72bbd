#!/usr/bin/env bash
# Deterministic cost of one step, in instructions (valgrind callgrind), for each component.
# Usage: benches/callgrind.sh [--check]   (--check compares with benches/callgrind_baseline.txt
# and fails when a count grew more than 10 %).
# Method: each component is called out of line (through a black_boxed function pointer) N1 and
# N2 times; callgrind collects only inside it (--toggle-collect), and the script reports
# (Ir(N2) - Ir(N1)) / (N2 - N1): set-up and warm-up cancel out, the harness loop is not counted.
set -euo pipefail
cd "$(dirname "$0")/.."
command -v valgrind >/dev/null || { echo "valgrind is required (apt-get install valgrind)" >&2; exit 1; }
cargo bench --bench step_cost --no-run -q 2>/dev/null
bin=$(ls -t target/release/deps/step_cost-* | grep -v '\.d$' | head -n 1)
N1=2000
N2=12000
ir() { # component n fn-pattern
    local out
    out=$(mktemp)
    valgrind --tool=callgrind --callgrind-out-file="$out" --toggle-collect="$3" "$bin" "$1" "$2" >/dev/null 2>&1
    callgrind_annotate "$out" 2>/dev/null | awk '/PROGRAM TOTALS/ {gsub(",", "", $1); print $1; exit}'
    rm -f "$out"
}
declare -A FN=(
    [controller-hac-lac]='*ArmController::step*'
    [controller-rst]='*ArmController::step*'
    [controller-open-loop]='*ArmController::step*'
    [plant-arm]='*arm_plant_tick*'
    [plant-gripper]='*gripper_plant_tick*'
    [full-tick]='*daemon_tick*'
)
status=0
for c in controller-hac-lac controller-rst controller-open-loop plant-arm plant-gripper full-tick; do
    a=$(ir "$c" "$N1" "${FN[$c]}")
    b=$(ir "$c" "$N2" "${FN[$c]}")
    per=$(( (b - a) / (N2 - N1) ))
    line="$c $per"
    if [ "${1:-}" = "--check" ]; then
        base=$(awk -v c="$c" '$1 == c {print $2}' benches/callgrind_baseline.txt)
        if [ -n "$base" ] && [ "$per" -gt $(( base * 110 / 100 )) ]; then
            line="$line  FAIL: baseline $base (+10 % = $(( base * 110 / 100 )))"
            status=1
        else
            line="$line  (baseline ${base:-none})"
        fi
    fi
    echo "$line"
done
exit $status
