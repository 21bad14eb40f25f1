#!/usr/bin/env bash
# Reproduces the fuzz runs of docs/BENCHMARKS.md ("Fuzzing"): each target for RUNS
# executions (default 10 000 000), one target at a time, at the lowest priority, then
# minimises its corpus (fuzz/corpus/<target>, committed).
#
#   fuzz/run.sh [RUNS] [TARGET...]      # targets: wire_decode dsl_verify (default: both)
#   FUZZ_CMIN=0 fuzz/run.sh 100000      # a short smoke run, corpus left as it grew
#
# cargo-fuzz needs nightly flags; the stable toolchain takes them with RUSTC_BOOTSTRAP=1.
# The build is release with debug assertions and overflow checks (an overflow is a crash)
# and no sanitizer: the code under test is safe Rust (unsafe_code = "forbid"), so ASan
# would only halve the rate. A unit over FUZZ_TIMEOUT seconds is a hang, over 1 s a slow
# unit, over FUZZ_RSS_MB a blow-up; libFuzzer saves each under fuzz/artifacts/<target>/ and
# this script fails if any is there. Logs: fuzz/artifacts/<target>/run.log.
set -euo pipefail

cd "$(dirname "$0")/.."
RUNS=${1:-10000000}
shift || true
TARGETS=("$@")
[ ${#TARGETS[@]} -gt 0 ] || TARGETS=(wire_decode dsl_verify)
TIMEOUT=${FUZZ_TIMEOUT:-5}
RSS_MB=${FUZZ_RSS_MB:-2048}
export RUSTC_BOOTSTRAP=1

command -v cargo-fuzz >/dev/null || cargo install cargo-fuzz --locked

BUILD=(-O -a -s none)
status=0
for t in "${TARGETS[@]}"; do
    case "$t" in
        # Messages are capped at MAX_MESSAGE_BYTES (64 KiB); a little over tests the cap.
        wire_decode) max_len=70000 ;;
        # A program is at most 64 lines of 256 characters; 4 KiB is most of that.
        dsl_verify) max_len=4096 ;;
        *) echo "unknown target $t" >&2; exit 2 ;;
    esac
    art="fuzz/artifacts/$t"
    mkdir -p "$art" "fuzz/corpus/$t"
    find "$art" -maxdepth 1 -type f \( -name 'crash-*' -o -name 'timeout-*' -o -name 'oom-*' \
        -o -name 'slow-unit-*' -o -name 'leak-*' \) -delete
    nice -n 19 cargo fuzz build "${BUILD[@]}" "$t"
    echo "== $t: $RUNS runs ($(date))"
    start=$(date +%s)
    set +e
    nice -n 19 cargo fuzz run "${BUILD[@]}" "$t" "fuzz/corpus/$t" -- \
        -runs="$RUNS" -max_len="$max_len" -timeout="$TIMEOUT" -rss_limit_mb="$RSS_MB" \
        -report_slow_units=1 -dict="fuzz/$(echo "$t" | cut -d_ -f1).dict" \
        -print_final_stats=1 -artifact_prefix="$art/" 2>&1 | tee "$art/run.log" \
        | grep -E '^#[0-9]+\s+(pulse|DONE)|^stat::|ERROR|Slowest|panicked|SUMMARY'
    rc=${PIPESTATUS[0]}
    set -e
    secs=$(( $(date +%s) - start ))
    found=$(find "$art" -maxdepth 1 -type f ! -name run.log | wc -l)
    echo "== $t: exit $rc after ${secs}s; $found artifact(s) in $art"
    if [ "$rc" -ne 0 ] || [ "$found" -ne 0 ]; then
        status=1
        continue
    fi
    if [ "${FUZZ_CMIN:-1}" != 0 ]; then
        nice -n 19 cargo fuzz cmin "${BUILD[@]}" "$t" "fuzz/corpus/$t" -- \
            -max_len="$max_len" -timeout="$TIMEOUT" -rss_limit_mb="$RSS_MB" 2>&1 \
            | grep -E 'MERGE-OUTER: [0-9]+ new files' || true
        echo "== $t: corpus $(find "fuzz/corpus/$t" -type f | wc -l) files," \
            "$(( $(cat "fuzz/corpus/$t"/* | wc -c) / 1024 )) KiB"
    fi
done
exit $status
