#!/usr/bin/env bash
# Runs the fuzz targets for a bounded time each (nightly and cargo-fuzz; .ci/setup installs
# cargo-fuzz). Usage: fuzz/run.sh [SECONDS] [TARGET...]; default 60 s each, all targets.
# The working corpus lives in target/fuzz-corpus/<target> (seeded from fuzz/seeds/<target>
# and, for `config`, every RON file of the repository); a crash stops the run with its input
# in fuzz/artifacts/<target>/: copy it to fuzz/regressions/<target>/ and it is replayed by
# tests/fuzz_regressions.rs in every test run.
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=${1:-60}
shift || true
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(command config wire)
# Every target built first (one cargo, its jobs in parallel), then all of them fuzzed at once:
# each libFuzzer process is one thread, and CI's 2 cores would otherwise sit half idle for
# the whole run.
(cd fuzz && cargo +nightly fuzz build) \
    >target/fuzz-build.log 2>&1 || { echo "fuzz: the build failed:" >&2; tail -40 target/fuzz-build.log >&2; exit 1; }
pids=()
for t in "${targets[@]}"; do
    corpus=target/fuzz-corpus/$t
    mkdir -p "$corpus"
    cp -n fuzz/seeds/"$t"/* "$corpus"/ 2>/dev/null || true
    max_len=4096
    if [ "$t" = config ]; then
        find config -name '*.ron' -exec cp -n {} "$corpus"/ \;
        max_len=16384
    fi
    echo "fuzz: $t for ${seconds} s"
    (cd fuzz && cargo +nightly fuzz run "$t" "../$corpus" ../fuzz/regressions/"$t" -- \
        -max_total_time="$seconds" -max_len="$max_len" -print_final_stats=1) >target/fuzz-$t.log 2>&1 &
    pids+=($!)
done
failed=0
for i in "${!targets[@]}"; do
    t=${targets[$i]}
    log=target/fuzz-$t.log
    status=0
    wait "${pids[$i]}" || status=$?
    echo "fuzz: $t"
    grep -E "^stat::(number_of_executed_units|peak_rss_mb)" "$log" || true
    if [ "$status" != 0 ]; then
        echo "fuzz: $t FAILED (exit $status); the end of $log:" >&2
        grep -E "panicked|^==[0-9]+==|SUMMARY|Test unit written" "$log" >&2 || tail -40 "$log" >&2
        failed=$status
    fi
done
exit "$failed"
