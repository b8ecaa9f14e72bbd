#!/usr/bin/env bash
# Wake-up lateness of microgrip's control loop against cyclictest, alternating A/B over several
# rounds at the same period, priority and CPU (host steal changes from minute to minute, so
# only figures from the same run are compared).
#
# Usage: benches/compare_cyclictest.sh [ROUNDS] [TICKS] [CPU] [PRIORITY] [PERIOD_US] [SPIN_US]
# Defaults: 5 rounds of 200000 ticks (10 s each) on CPU 1, priority 80, 50 us, spin 25 us (sim.ron).
# Each round runs: cyclictest (sleep only), our loop with spin 0 (sleep only: the
# like-for-like comparison), our loop with the spin margin (what the daemon does).
# Needs root (SCHED_FIFO, mlockall) and rt-tests (apt-get install rt-tests).
set -euo pipefail
cd "$(dirname "$0")/.."
ROUNDS=${1:-5}; TICKS=${2:-200000}; CPU=${3:-1}; PRIO=${4:-80}; PERIOD=${5:-50}; SPIN=${6:-25}
command -v cyclictest >/dev/null || { echo "cyclictest not found: apt-get install rt-tests" >&2; exit 1; }
cargo bench --bench jitter --no-run -q 2>/dev/null
bin=$(ls -t target/release/deps/jitter-* | grep -v '\.d$' | head -n 1)
out=$(mktemp -d)
echo "machine: $(nproc) CPUs, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), kernel $(uname -r), $(date -u +%Y-%m-%dT%H:%MZ)"
echo "steal before: $(awk '/^cpu /{print $9}' /proc/stat) jiffies"
for r in $(seq 1 "$ROUNDS"); do
    cyclictest -m -p"$PRIO" -a"$CPU" -i"$PERIOD" -l"$TICKS" -h 20000 -q > "$out/cyc.$r" 2>/dev/null
    "$bin" --ticks "$TICKS" --cpu "$CPU" --priority "$PRIO" --period-us "$PERIOD" --spin-us 0 > "$out/sleep.$r"
    "$bin" --ticks "$TICKS" --cpu "$CPU" --priority "$PRIO" --period-us "$PERIOD" --spin-us "$SPIN" > "$out/spin.$r"
done
echo "steal after:  $(awk '/^cpu /{print $9}' /proc/stat) jiffies"
python3 - "$out" "$ROUNDS" "$SPIN" <<'PY'
import json, sys, statistics
out, rounds, spin = sys.argv[1], int(sys.argv[2]), sys.argv[3]
def cyclic(path):
    counts, overflow, mx = {}, 0, 0
    for line in open(path):
        if line.startswith("# Max Latencies:"):
            mx = int(line.split(":")[1].split()[0])
        elif line.startswith("# Histogram Overflows:"):
            overflow = int(line.split(":")[1].split()[0])
        elif line[:1].isdigit():
            us, c = line.split()[:2]
            counts[int(us)] = counts.get(int(us), 0) + int(c)
    total = sum(counts.values()) + overflow
    def q(p):
        rank, seen = max(1, int(-(-p * total // 1))), 0
        for us in sorted(counts):
            seen += counts[us]
            if seen >= rank:
                return float(us)
        return float(mx)
    return {"p50": q(0.5), "p99": q(0.99), "p999": q(0.999), "max": float(mx)}
rows = []
print(f"{'round':<6}{'variant':<22}{'p50 us':>9}{'p99 us':>9}{'p99.9 us':>10}{'max us':>10}{'missed':>8}")
for r in range(1, rounds + 1):
    c = cyclic(f"{out}/cyc.{r}")
    s = json.load(open(f"{out}/sleep.{r}"))
    p = json.load(open(f"{out}/spin.{r}"))
    for name, d, missed in [("cyclictest", c, "-"), ("loop, sleep only", s["lateness_us"], s["missed_periods"]), (f"loop, spin {spin} us", p["lateness_us"], p["missed_periods"])]:
        print(f"{r:<6}{name:<22}{d['p50']:>9.2f}{d['p99']:>9.2f}{d['p999']:>10.2f}{d['max']:>10.1f}{missed!s:>8}")
    rows.append((c, s["lateness_us"], p["lateness_us"]))
print()
print("ratios loop/cyclictest, median over rounds (cyclictest has 1 us resolution; the loop 0.1 us):")
for k in ["p50", "p99", "p999", "max"]:
    rs = [s[k] / max(c[k], 1.0) for c, s, _ in rows]
    rp = [p[k] / max(c[k], 1.0) for c, _, p in rows]
    print(f"  {k:<5} sleep only {statistics.median(rs):5.2f}x   with spin {statistics.median(rp):5.2f}x")
PY
rm -rf "$out"
