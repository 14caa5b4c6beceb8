#!/usr/bin/env bash
# Restart soak for acknowledged delivery (docs/LIVE.md, "Delivery"; issue #14): a synthetic fleet log is
# published into `haulmon run` while the daemon is killed with -9 at seeded random points and restarted,
# and the publisher is killed twice and restarted with --resume. At the end the daemon's alerts and
# segment report must equal a plain replay's, with no alert id twice, no sample lost and none rejected.
#
#   scripts/restart_soak.sh [BIN] (env: SEED=7 KILLS=6 DAYS=1 TRUCKS=15 RATE=30000/s)
#
# BIN defaults to target/release/haulmon. Prints the seed, each kill, each daemon start's time to ready
# (its metrics address written: warm-up + journal rebuild) and the comparison. Exits 1 on a mismatch.
set -euo pipefail
B=${1:-target/release/haulmon}
SEED=${SEED:-7} KILLS=${KILLS:-6} DAYS=${DAYS:-1} TRUCKS=${TRUCKS:-15} RATE=${RATE:-30000/s}
W=$(mktemp -d /tmp/haulmon-soak.XXXXXX)
echo "seed $SEED, $KILLS daemon kills, 2 publisher kills; haulmon synth --trucks $TRUCKS --days $DAYS --seed 1; folder $W"
"$B" synth --trucks "$TRUCKS" --days "$DAYS" --seed 1 --out "$W/log" > /dev/null
cat > "$W/live.toml" <<T
[live]
service_prefix = "hmsoak$$"
metrics_addr = "127.0.0.1:0"
[feed]
bind = ""
T
"$B" replay "$W"/log/*.csv --out "$W/replay" > /dev/null
mkdir -p "$W/out"
D=
start_daemon() {
    rm -f "$W/out/metrics.addr"
    local t0; t0=$(date +%s%N)
    "$B" run --config "$W/live.toml" --out "$W/out" > /dev/null 2>> "$W/daemon.err" &
    D=$!
    while [ ! -s "$W/out/metrics.addr" ]; do sleep 0.01; done
    echo "daemon ready in $(( ($(date +%s%N) - t0) / 1000000 )) ms"
}
P=
start_publisher() {
    "$B" publish "$W"/log/*.csv --rate "$RATE" --publisher-id soak "$@" --wait-s 60 \
        --config "$W/live.toml" > "$W/pub.json" 2>> "$W/pub.err" &
    P=$!
}
start_daemon
start_publisher
RANDOM=$SEED
for i in $(seq "$KILLS"); do
    sleep "$(( 1 + RANDOM % 3 )).$(( RANDOM % 10 ))"
    kill -9 "$D"; wait "$D" 2> /dev/null || true
    echo "daemon kill $i"
    start_daemon
    if [ "$i" -eq 2 ] || [ "$i" -eq 4 ]; then
        kill -9 "$P"; wait "$P" 2> /dev/null || true
        echo "publisher kill; restarted with --resume"
        start_publisher --resume
    fi
done
wait "$P"
kill -TERM "$D"; wait "$D"
python3 - "$W" <<'PY'
import json, sys
w = sys.argv[1]
def ids(p):
    return [json.loads(l)["id"] for l in open(p)]
live, rep = ids(f"{w}/out/alerts.jsonl"), ids(f"{w}/replay/alerts.jsonl")
lines = lambda p: set(open(p).read().splitlines())
seg = lambda p: json.load(open(p))
run = json.load(open(f"{w}/out/run.json"))
pub = json.load(open(f"{w}/pub.json"))
ok = (len(set(live)) == len(live) and lines(f"{w}/out/alerts.jsonl") == lines(f"{w}/replay/alerts.jsonl")
      and seg(f"{w}/out/segments.json") == seg(f"{w}/replay/segments.json")
      and run["dropped_samples"] == 0 and run["rejected_samples"] == 0)
print(f"alerts: {len(live)} live ({len(set(live))} ids), {len(rep)} replay; lines equal: "
      f"{lines(f'{w}/out/alerts.jsonl') == lines(f'{w}/replay/alerts.jsonl')}; segments equal: "
      f"{seg(f'{w}/out/segments.json') == seg(f'{w}/replay/segments.json')}")
print("daemon, last run:", {k: run[k] for k in ["journal_replayed_samples", "accepted_samples", "rejected_samples", "dropped_samples"]})
print("publisher, last run:", {k: pub[k] for k in ["samples_skipped_as_confirmed", "samples_sent", "samples_confirmed", "resends", "samples_resent", "spool_peak_samples", "spool_dropped_samples"]})
print("OK" if ok else "MISMATCH")
sys.exit(0 if ok else 1)
PY
