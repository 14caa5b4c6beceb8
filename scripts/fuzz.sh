#!/usr/bin/env bash
# Run the fuzz targets with libFuzzer (cargo-fuzz, nightly toolchain): docs/FUZZING.md.
#
#   scripts/fuzz.sh [TARGET|all] [SECONDS per target, default 600]
#
# Each target starts from its committed seeds in fuzz/corpus/TARGET (new inputs found are kept there,
# git-ignored) and stops after SECONDS; a crash stops it with a non-zero status and the input in
# fuzz/artifacts/TARGET. libFuzzer's last lines give the executions (`stat::number_of_executed_units`)
# and the coverage (`cov:` edges, `ft:` features).
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
TARGET=${1:-all}
SECONDS_EACH=${2:-600}
if [ "$TARGET" = all ]; then
    TARGETS=$(cargo +nightly fuzz list)
else
    TARGETS=$TARGET
fi
mkdir -p artifacts
for t in $TARGETS; do
    echo "== fuzz $t for ${SECONDS_EACH} s (log: fuzz/artifacts/$t.log)"
    status=0
    cargo +nightly fuzz run "$t" "corpus/$t" -- \
        -max_total_time="$SECONDS_EACH" -max_len=65536 -rss_limit_mb=2048 -timeout=10 \
        -print_final_stats=1 > "artifacts/$t.log" 2>&1 || status=$?
    if [ "$status" -ne 0 ]; then
        tail -n 40 "artifacts/$t.log" >&2
        echo "fuzz $t failed ($status): the input is in fuzz/artifacts/$t" >&2
        exit "$status"
    fi
    grep -aE "^#[0-9]+[[:space:]]+DONE" "artifacts/$t.log" | tail -n 1 || true
    grep -aE "^stat::(number_of_executed_units|peak_rss_mb)" "artifacts/$t.log" || true
done
