#!/usr/bin/env bash
# The daemon's tick (wake to hand-off) and wake-up lateness on the in-process simulation and on
# the emulated card (HIL: Comedi backend, libcomedi, the interposer, microgrip-card on CPU 0),
# alternating over several rounds in the same conditions.
# Usage: benches/compare_hil.sh [ROUNDS] [TICKS]   (defaults 3 rounds of 200000 ticks = 10 s)
# Needs root (SCHED_FIFO, mlockall), libcomedi0 (.ci/setup).
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS=${1:-3}; TICKS=${2:-200000}
cargo build --release -q --workspace
dev=/dev/comedi-bench-$$
cfg=$(mktemp --suffix=.ron)
sed "s|\"/dev/comedi0\"|\"$dev\"|" config/hil.ron > "$cfg"
trap 'rm -f "$cfg" /dev/shm/microgrip-card${dev//\//_} /dev/shm/microgrip-card${dev//\//_}.card' EXIT
echo "machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), kernel $(uname -r), $(date -u +%Y-%m-%dT%H:%MZ)"
summary() { grep "stopped after" | sed 's/.*stopped after/stopped after/'; }
for r in $(seq 1 "$ROUNDS"); do
    echo "round $r sim: $(target/release/microgripd --name bench-sim-$$ --run-ticks "$TICKS" --status-interval-s 3600 2>&1 | summary)"
    target/release/microgrip-card --config config/card.ron --device "$dev" --cpu 0 --priority 70 2>/dev/null &
    card=$!
    sleep 0.5
    echo "round $r hil: $(LD_PRELOAD=$PWD/target/release/libmicrogrip_comedi_preload.so MICROGRIP_CARD_DEVICE=$dev \
        target/release/microgripd --config "$cfg" --name bench-hil-$$ --run-ticks "$TICKS" --status-interval-s 3600 2>&1 | summary)"
    kill $card; wait $card 2>/dev/null || true
done
