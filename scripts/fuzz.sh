#!/usr/bin/env bash
# Run the fuzz targets with libFuzzer (cargo-fuzz, nightly toolchain): docs/FUZZING.md.
#
#   scripts/fuzz.sh [TARGET|all|readers] [SECONDS per target, default 600]
#
# `all` and a single target build with the `commands` feature: `config` then also replays what it
# accepted, and `arguments` (the commands' numeric arguments) exists. `readers` is the four readers'
# targets without it (`config` checks the loader alone), which builds in a fraction of the time: CI's
# bounded pass.
#
# Each target starts from its committed seeds in fuzz/corpus/TARGET (new inputs found are kept there,
# git-ignored) and stops after SECONDS; a crash stops it with a non-zero status and the input in
# fuzz/artifacts/TARGET. libFuzzer's last lines give the executions (`stat::number_of_executed_units`)
# and the coverage (`cov:` edges, `ft:` features).
set -euo pipefail
cd "$(dirname "$0")/../fuzz"
TARGET=${1:-all}
SECONDS_EACH=${2:-600}
FEATURES=(--features commands)
case "$TARGET" in
    all) TARGETS=$(cargo +nightly fuzz list) ;;
    readers) TARGETS="records log_rows config site_and_predictors"; FEATURES=() ;;
    *) TARGETS=$TARGET ;;
esac
mkdir -p artifacts
for t in $TARGETS; do
    echo "== fuzz $t for ${SECONDS_EACH} s (log: fuzz/artifacts/$t.log)"
    # Per target: the longest one input may take and the memory it may use. `config` replays a slice of
    # the sample with each accepted config, and a config that changes a truck's dynamics or the road is
    # calibrated first (up to about 25 s in a release build, some 3x that under AddressSanitizer);
    # `arguments` runs the commands (their output on stdout is closed: it is not what is checked).
    case "$t" in
        config) limits=(-timeout=300 -rss_limit_mb=4096) ;;
        arguments) limits=(-timeout=120 -rss_limit_mb=4096 -close_fd_mask=1) ;;
        *) limits=(-timeout=10 -rss_limit_mb=2048) ;;
    esac
    mkdir -p "corpus/$t"
    status=0
    cargo +nightly fuzz run "${FEATURES[@]}" "$t" "corpus/$t" -- \
        -max_total_time="$SECONDS_EACH" -max_len=65536 "${limits[@]}" \
        -print_final_stats=1 > "artifacts/$t.log" 2>&1 || status=$?
    if [ "$status" -ne 0 ]; then
        tail -n 40 "artifacts/$t.log" >&2
        echo "fuzz $t failed ($status): the input is in fuzz/artifacts/$t" >&2
        exit "$status"
    fi
    grep -aE "^#[0-9]+[[:space:]]+DONE" "artifacts/$t.log" | tail -n 1 || true
    grep -aE "^stat::(number_of_executed_units|peak_rss_mb)" "artifacts/$t.log" || true
done
