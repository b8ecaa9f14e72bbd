#!/usr/bin/env bash
# The daemon's lateness and missed periods with and without viewers (issue #20), in one run.
# Each round runs every variant, one after the other, each on a fresh daemon (its lateness
# percentiles count from its start) on the simulated plant, real time as deployed:
#   none       the daemon alone
#   server     `gripctl view` with no page open (its hub reads every tick)
#   pages3     `gripctl view` and three headless Chromium pages on it (three browsers)
#   pages3-cpu0  the same with the browsers kept on CPU 0 (taskset), off the loop's CPU 1
#   foxglove   `gripctl view` and one Foxglove client (tests/view/foxglove_client.py)
#   recorder   `gripctl record` writing MCAP
# The viewers start, then 5 s pass, then the window of SECONDS: the missed periods are those
# of the window (a counter's difference); the percentiles are the daemon's, from its start,
# so they include the viewers' start. The viewers' CPU is the user+system time in the window
# of every process of theirs (Chromium's whole tree, found by its profile directory) over the
# window's length (100 % = one CPU).
# usage: bash benches/view_load.sh [ROUNDS=3] [SECONDS=30]     (root, for SCHED_FIFO)
set -euo pipefail
cd "$(dirname "$0")/.."
rounds=${1:-3}
secs=${2:-30}
cargo build --release -q -p microgripd -p microgrip-client
bin=target/release
chromium=$(command -v chromium || true)
[ -n "$chromium" ] || { echo "view_load: no chromium (apt-get install --no-install-recommends chromium)" >&2; exit 1; }
others=$(ps -eLo rtprio=,pid=,comm= | awk '$1 != "-" && $1 > 0 && $3 !~ /^(migration|watchdog|rcu|irq|idle_inject|cpuhp|ksoftirqd|kworker|posixcputmr)/ && $3 !~ /^irq\//' || true)
[ -z "$others" ] || { echo "view_load: real-time threads already running (they would skew the figures):"; echo "$others"; }

cpu_ticks() { # utime+stime of every pid given, in clock ticks
    local t=0
    for p in "$@"; do
        [ -r /proc/$p/stat ] || continue
        t=$(( t + $(awk '{print $14 + $15}' /proc/$p/stat) ))
    done
    echo $t
}
state() { $bin/gripctl --gripper "$1" status --json; }
field() { python3 -c "import json,sys; print(json.loads(sys.argv[1])[sys.argv[2]])" "$1" "$2"; }

printf '| round | variant | p50 us | p99 us | p99.9 us | max us | missed in window | viewers CPU |\n|---|---|---|---|---|---|---|---|\n'
for r in $(seq 1 "$rounds"); do
    for v in none server pages3 pages3-cpu0 foxglove recorder; do
        name="vl-$$-$r-$v"
        $bin/microgripd --name "$name" --status-interval-s 600 >/dev/null 2>&1 &
        d=$!
        until $bin/gripctl --gripper "$name" status >/dev/null 2>&1; do sleep 0.1; done
        pids=()
        profiles=()
        case $v in
        server|pages3|pages3-cpu0|foxglove)
            $bin/gripctl --gripper "$name" view --bind 127.0.0.1:0 > /tmp/$name.view 2>/dev/null &
            pids+=($!)
            until grep -q '^view: http' /tmp/$name.view 2>/dev/null; do sleep 0.1; done
            url=$(sed -n 's/^view: \(http[^ ]*\).*/\1/p' /tmp/$name.view)
            if [ $v = pages3 ] || [ $v = pages3-cpu0 ]; then
                pin=()
                [ $v = pages3-cpu0 ] && pin=(taskset -c 0)
                for i in 1 2 3; do
                    prof=/tmp/$name-chromium-$i
                    profiles+=("$prof")
                    "${pin[@]}" "$chromium" --headless=new --no-sandbox --disable-gpu --no-first-run \
                        --window-size=1400,1100 --user-data-dir="$prof" "$url" >/dev/null 2>&1 &
                    pids+=($!)
                done
            elif [ $v = foxglove ]; then
                python3 tests/view/foxglove_client.py "ws://${url#http://}" $((secs + 10)) >/dev/null &
                pids+=($!)
            fi ;;
        recorder)
            $bin/gripctl --gripper "$name" record --seconds $((secs + 10)) --out /tmp/$name.mcap >/dev/null 2>&1 &
            pids+=($!) ;;
        esac
        sleep 5
        all() { # the viewers, their children, and every Chromium process of this variant
            for p in "${pids[@]}"; do echo $p; pgrep -P $p 2>/dev/null || true; done
            pgrep -f -- "$name-chromium" 2>/dev/null || true
        }
        t0=$(cpu_ticks $(all | sort -u)); a=$(state "$name")
        sleep "$secs"
        t1=$(cpu_ticks $(all | sort -u)); b=$(state "$name")
        hz=$(getconf CLK_TCK)
        missed=$(( $(field "$b" missed_periods) - $(field "$a" missed_periods) ))
        cpu=$(python3 -c "print(f'{($t1 - $t0) / $hz / $secs * 100:.1f} %')")
        [ $v = none ] && cpu=-
        printf '| %s | %s | %s | %s | %s | %s | %s | %s |\n' "$r" "$v" \
            "$(field "$b" lateness_p50_us)" "$(field "$b" lateness_p99_us)" \
            "$(field "$b" lateness_p999_us)" "$(field "$b" lateness_max_us)" "$missed" "$cpu"
        for p in "${pids[@]}"; do pkill -P $p 2>/dev/null || true; kill $p 2>/dev/null || true; done
        pkill -f -- "$name-chromium" 2>/dev/null || true
        [ ${#pids[@]} -eq 0 ] || wait "${pids[@]}" 2>/dev/null || true
        kill $d; wait $d 2>/dev/null || true
        rm -rf "${profiles[@]}" /tmp/"$name".view /tmp/"$name".mcap
    done
done
