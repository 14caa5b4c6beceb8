#!/usr/bin/env bash
# Restart soak for acknowledged delivery (docs/LIVE.md, "Delivery"; issue #14): a synthetic fleet log is
# published into `haulmon run` while the daemon is killed with -9 at seeded random points and restarted,
# and the publisher is killed twice and restarted with --resume. At the end the daemon's alerts and
# segment report must equal a plain replay's, with no alert id twice, no sample lost and none rejected.
#
#   scripts/restart_soak.sh [BIN] (env: SEED=7 KILLS=6 DAYS=1 TRUCKS=15 RATE=30000/s GAP_S=3 LOG_MB=8)
#
# BIN defaults to target/release/haulmon. The daemon is killed every 1 to GAP_S seconds. Prints the seed,
# each kill (with the samples journaled by then, the daemon's peak RSS and the folder's journal and
# snapshot bytes), each daemon start's time to ready (its metrics address written), split into the
# snapshot load, the models' warm-up and the journal replay from its log, and the comparison. Exits 1 on
# a mismatch. alerts.jsonl and rejected.csv rotate every LOG_MB (docs/LIVE.md, "Rotated logs"), and the
# comparison reads the parts as one log.
set -euo pipefail
B=${1:-target/release/haulmon}
SEED=${SEED:-7} KILLS=${KILLS:-6} DAYS=${DAYS:-1} TRUCKS=${TRUCKS:-15} RATE=${RATE:-30000/s} GAP_S=${GAP_S:-3}
LOG_MB=${LOG_MB:-8}
W=$(mktemp -d /tmp/haulmon-soak.XXXXXX)
echo "seed $SEED, $KILLS daemon kills, 2 publisher kills; haulmon synth --trucks $TRUCKS --days $DAYS --seed 1; folder $W"
"$B" synth --trucks "$TRUCKS" --days "$DAYS" --seed 1 --out "$W/log" > /dev/null
cat > "$W/live.toml" <<T
[live]
service_prefix = "hmsoak$$"
metrics_addr = "127.0.0.1:0"
journal_keep_days = 0
log_rotate_mb = $LOG_MB
[feed]
bind = ""
T
"$B" replay "$W"/log/*.csv --out "$W/replay" > /dev/null
mkdir -p "$W/out"
D=
start_daemon() {
    rm -f "$W/out/metrics.addr"
    local t0; t0=$(date +%s%N)
    HAULMON_LOG=info "$B" run --config "$W/live.toml" --out "$W/out" > /dev/null 2>> "$W/daemon.err" &
    D=$!
    while [ ! -s "$W/out/metrics.addr" ]; do sleep 0.01; done
    local ready=$(( ($(date +%s%N) - t0) / 1000000 ))
    # The start's own log lines (this start's are the last of each kind).
    local load warm replay
    local log; log=$(sed 's/\x1b\[[0-9;]*m//g' "$W/daemon.err")
    load=$(grep -a "loaded from its snapshot" <<< "$log" | tail -1 | grep -o 'seconds=[0-9.]*' || true)
    warm=$(grep -a "analyzers prepared" <<< "$log" | tail -1 | grep -o 'seconds=[0-9.]*' || true)
    replay=$(grep -a "state rebuilt from the journal" <<< "$log" | tail -1 | grep -o 'seconds=[0-9.]*' || true)
    echo "daemon ready in $ready ms (snapshot load ${load:-none}, warm-up ${warm:-?}, journal replay ${replay:-none}; the last start's lines)"
}
metric() {
    curl -s "http://$(cat "$W/out/metrics.addr")/metrics" | awk -v k="haulmon_$1_total" '$1 == k {print $2}'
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
    sleep "$(( 1 + RANDOM % GAP_S )).$(( RANDOM % 10 ))"
    journaled=$(metric journal_samples)
    rss=$(awk '/VmHWM/ {print $2}' "/proc/$D/status")
    disk=$( (du -cb "$W"/out/journal*.bin "$W"/out/snapshot*.bin 2> /dev/null || true) | tail -1 | cut -f1)
    kill -9 "$D"; wait "$D" 2> /dev/null || true
    echo "daemon kill $i at $journaled samples journaled; peak RSS ${rss} kB; journal + snapshots $disk bytes"
    start_daemon
    if [ "$i" -eq 2 ] || [ "$i" -eq 4 ]; then
        kill -9 "$P"; wait "$P" 2> /dev/null || true
        echo "publisher kill; restarted with --resume"
        start_publisher --resume
    fi
done
wait "$P"
echo "publisher done at $(metric journal_samples) samples journaled; daemon peak RSS $(awk '/VmHWM/ {print $2}' "/proc/$D/status") kB"
kill -TERM "$D"; wait "$D"
echo "stopped; journal + snapshots $( (du -cb "$W"/out/journal*.bin "$W"/out/snapshot*.bin || true) | tail -1 | cut -f1) bytes: $(cd "$W/out" && ls journal*.bin snapshot*.bin | tr "\n" " ")"
python3 - "$W" <<'PY'
import glob, json, sys
w = sys.argv[1]
def text(p):
    # A daemon's log is its numbered parts in order, then the plain file.
    parts = sorted(glob.glob(p.replace(".jsonl", ".[0-9]*.jsonl"))) + [p]
    return "".join(open(f).read() for f in parts)
def ids(p):
    return [json.loads(l)["id"] for l in text(p).splitlines()]
live, rep = ids(f"{w}/out/alerts.jsonl"), ids(f"{w}/replay/alerts.jsonl")
lines = lambda p: set(text(p).splitlines())
print(f"alerts.jsonl parts in the daemon's folder: {len(glob.glob(f'{w}/out/alerts.[0-9]*.jsonl'))} + the active file")
seg = lambda p: json.load(open(p))
def summary(folder):
    # The publisher rejects a log's bad rows before sending (its report counts them), so the daemon's
    # rows read and rejected are the replay's less those; everything else must be equal.
    v = json.load(open(f"{folder}/summary.json"))
    v["inputs"] = None
    for k in ["read", "rejected", "rejected_by_reason"]:
        v["rows"][k] = None
    return v
run = json.load(open(f"{w}/out/run.json"))
pub = json.load(open(f"{w}/pub.json"))
ok = (len(set(live)) == len(live) and lines(f"{w}/out/alerts.jsonl") == lines(f"{w}/replay/alerts.jsonl")
      and seg(f"{w}/out/segments.json") == seg(f"{w}/replay/segments.json")
      and summary(f"{w}/out") == summary(f"{w}/replay")
      and run["dropped_samples"] == 0 and run["rejected_samples"] == 0)
print(f"alerts: {len(live)} live ({len(set(live))} ids), {len(rep)} replay; lines equal: "
      f"{lines(f'{w}/out/alerts.jsonl') == lines(f'{w}/replay/alerts.jsonl')}; segments equal: "
      f"{seg(f'{w}/out/segments.json') == seg(f'{w}/replay/segments.json')}; summary equal: "
      f"{summary(f'{w}/out') == summary(f'{w}/replay')}")
print("daemon, last run:", {k: run[k] for k in ["snapshot_restored_samples", "journal_replayed_samples", "accepted_samples", "rejected_samples", "dropped_samples"]})
print("publisher, last run:", {k: pub[k] for k in ["samples_skipped_as_confirmed", "samples_sent", "samples_confirmed", "resends", "samples_resent", "spool_peak_samples", "spool_dropped_samples"]})
rep_rows = json.load(open(f"{w}/replay/summary.json"))["rows"]
print(f"replay rejected {rep_rows['rejected']} rows {rep_rows['rejected_by_reason']}; the publisher rejected them before sending")
print("OK" if ok else "MISMATCH")
sys.exit(0 if ok else 1)
PY
