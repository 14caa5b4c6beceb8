#!/usr/bin/env bash
# The learned road network against the true one on the network test mine's month (docs/ROADS.md,
# "Checked against the truth"): synthesises the month, learns the network once from the month, once from
# each period (days 1-7, 8-14, 15-31) and weekly inside replay, replays each period on its learned network
# and on config/mines/network_truth.toml (recording off), and prints scripts/compare_sites.py's figures
# for each row.
#
# Usage: scripts/network_check.sh WORK_DIR [HAULMON]
#   WORK_DIR  a folder for the logs (2.3 GB) and the replays; reused: logs already there are kept
#   HAULMON   the binary (default target/release/haulmon; build it with `cargo build --release`)
# Takes about five minutes on a 2-core machine.
set -euo pipefail

here="$(cd "$(dirname "$0")/.." && pwd)"
work="${1:?usage: scripts/network_check.sh WORK_DIR [HAULMON]}"
haulmon="${2:-$here/target/release/haulmon}"
truth="$here/config/mines/network_truth.toml"
mkdir -p "$work"
logs="$work/logs"
if [ ! -d "$logs" ]; then
    "$haulmon" synth --site "$here/config/mines/network.toml" --out "$logs"
fi

days() { for d in "$@"; do printf '%s\n' "$logs"/HT*_2019-07-"$d".csv; done; }
mapfile -t month < <(printf '%s\n' "$logs"/HT*.csv)
mapfile -t week1 < <(days 01 02 03 04 05 06 07)
mapfile -t week2 < <(days 08 09 10 11 12 13 14)
mapfile -t rest < <(days $(seq 15 31))

# replay NAME SITE LOGS...: a replay with the recording off on SITE (a file or "learn"), orders kept.
replay() {
    local name="$1" site="$2"
    shift 2
    rm -rf "$work/$name" "$work/$name.sqlite"
    printf '[recording]\nenabled = false\n[segments]\nsite = "%s"\n' "$site" > "$work/$name.toml"
    "$haulmon" replay --config "$work/$name.toml" --out "$work/$name" --orders "$work/$name.sqlite" \
        "$@" > "$work/$name.log" 2>&1
}

# learn NAME LOGS...: a fresh network learned from LOGS.
learn() {
    local name="$1"
    shift
    "$haulmon" site learn --fresh --out "$work/$name.site.toml" "$@" > "$work/$name.learn.log" 2>&1
}

replay true-month "$truth" "${month[@]}"
replay true-1-7 "$truth" "${week1[@]}"
replay true-8-14 "$truth" "${week2[@]}"
replay true-15-31 "$truth" "${rest[@]}"
learn month "${month[@]}"
learn 1-7 "${week1[@]}"
learn 8-14 "${week2[@]}"
learn 15-31 "${rest[@]}"
replay learned-month "$work/month.site.toml" "${month[@]}"
replay learned-weekly learn "${month[@]}"
replay learned-1-7 "$work/1-7.site.toml" "${week1[@]}"
replay learned-8-14 "$work/8-14.site.toml" "${week2[@]}"
replay learned-15-31 "$work/15-31.site.toml" "${rest[@]}"

for row in "month:month" "weekly:month" "1-7:1-7" "8-14:8-14" "15-31:15-31"; do
    learned="${row%%:*}"
    reference="${row##*:}"
    echo "== learned $learned against the true site"
    python3 "$here/scripts/compare_sites.py" "$work/true-$reference" "$work/true-$reference.sqlite" \
        "$work/learned-$learned" "$work/learned-$learned.sqlite"
done
