#!/usr/bin/env bash
# Deterministic cost of one step, in instructions (valgrind callgrind), for each component.
# Usage: benches/callgrind.sh [--check]   (--check compares with benches/callgrind_baseline.txt
# and fails when a count grew more than 10 %).
# Method: each component is called out of line (through a black_boxed function pointer) N1 and
# N2 times; callgrind collects only inside it (--toggle-collect), and the script reports
# (Ir(N2) - Ir(N1)) / (N2 - N1): set-up and warm-up cancel out, the harness loop is not counted.
# The Comedi backend runs on the emulated card (started here) through Debian's libcomedi and the
# interposer: `comedi-exchange` counts the backend's own instructions (its functions' self
# cost), `comedi-exchange-inclusive` everything under one exchange, libcomedi and the emulated
# driver included (on a real card the driver runs in the kernel, which callgrind cannot see).
set -euo pipefail
cd "$(dirname "$0")/.."
command -v valgrind >/dev/null || { echo "valgrind is required (apt-get install valgrind)" >&2; exit 1; }
cargo bench --bench step_cost --no-run -q 2>/dev/null
cargo build --release -q -p microgrip-comedi-preload -p microgrip-plant-sim --lib --bin microgrip-card
bin=$(ls -t target/release/deps/step_cost-* | grep -v '\.d$' | head -n 1)
N1=2000
N2=12000
# The emulated card for the Comedi components.
device=/dev/comedi-callgrind-$$
cfg=$(mktemp --suffix=.ron)
sed "s|\"/dev/comedi0\"|\"$device\"|" config/hil.ron > "$cfg"
target/release/microgrip-card --config config/card.ron --device "$device" 2>/dev/null &
card=$!
trap 'kill $card 2>/dev/null; rm -f "$cfg" /dev/shm/microgrip-card${device//\//_} /dev/shm/microgrip-card${device//\//_}.card' EXIT
sleep 0.5
preload="LD_PRELOAD=$PWD/target/release/libmicrogrip_comedi_preload.so MICROGRIP_CARD_DEVICE=$device"
# ir COMPONENT N TOGGLE [FUNCTION-REGEX]: the collected total, or the self cost of the
# functions whose name matches FUNCTION-REGEX.
ir() {
    local out
    out=$(mktemp)
    env $preload valgrind --tool=callgrind --callgrind-out-file="$out" --toggle-collect="$3" "$bin" "$1" "$2" "$cfg" >/dev/null 2>&1
    if [ -n "${4:-}" ]; then
        callgrind_annotate --inclusive=no --auto=no --threshold=100 "$out" 2>/dev/null \
            | awk -v re="$4" '$0 ~ re { gsub(",", "", $1); s += $1 } END { print s + 0 }'
    else
        callgrind_annotate "$out" 2>/dev/null | awk '/PROGRAM TOTALS/ {gsub(",", "", $1); print $1; exit}'
    fi
    rm -f "$out"
}
declare -A FN=(
    [controller-hac-lac]='*ArmController::step*'
    [controller-rst]='*ArmController::step*'
    [controller-open-loop]='*ArmController::step*'
    [controller-hac-lac-ff]='*ArmController::step*'
    [controller-rst-ff]='*ArmController::step*'
    [arm-loops-hac-lac]='*arm_loops_step*'
    [arm-loops-hac-lac-ff]='*arm_loops_step*'
    [arm-loops-rst]='*arm_loops_step*'
    [arm-loops-rst-ff]='*arm_loops_step*'
    [plant-arm]='*arm_plant_tick*'
    [plant-gripper]='*gripper_plant_tick*'
    [full-tick]='*daemon_tick*'
    [comedi-exchange]='*comedi_exchange*'
    [comedi-exchange-inclusive]='*comedi_exchange*'
)
declare -A OWN=(
    [comedi-exchange]='ComediBackend|step_cost::comedi_exchange'
)
status=0
for c in controller-hac-lac controller-rst controller-open-loop controller-hac-lac-ff controller-rst-ff arm-loops-hac-lac arm-loops-hac-lac-ff arm-loops-rst arm-loops-rst-ff plant-arm plant-gripper full-tick comedi-exchange comedi-exchange-inclusive; do
    run=${c%-inclusive}
    a=$(ir "$run" "$N1" "${FN[$c]}" "${OWN[$c]:-}")
    b=$(ir "$run" "$N2" "${FN[$c]}" "${OWN[$c]:-}")
    per=$(( (b - a) / (N2 - N1) ))
    line="$c $per"
    if [ "${1:-}" = "--check" ]; then
        base=$(awk -v c="$c" '$1 == c {print $2}' benches/callgrind_baseline.txt)
        if [ -z "$base" ]; then
            line="$line  FAIL: no baseline"
            status=1
        elif [ "$per" -gt $(( base * 110 / 100 )) ]; then
            line="$line  FAIL: baseline $base (+10 % = $(( base * 110 / 100 )))"
            status=1
        else
            line="$line  (baseline $base)"
        fi
    fi
    echo "$line"
done
exit $status
