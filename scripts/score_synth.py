#!/usr/bin/env python3
"""Score `haulmon replay` alerts against `haulmon synth` ground truth (docs/SYNTH.md).

Usage: python3 scripts/score_synth.py SYNTH_DIR REPLAY_OUT_DIR [--rough-g 2048e-6]

Prints, as JSON:
- imbalance: truck-level precision/recall against truth/trucks.csv `imbalanced`, a truck being flagged when
  more than 5 % of its judged haul cycles were unbalanced (summary.json `payload.imbalanced_cycles`);
- overload: truck-level precision/recall against `overloader`, a truck being flagged when it breaks the
  10/10/20 policy (summary.json `payload.policy_ok` false);
- cycle counts behind both (single overload warnings are expected on every truck: 10/10/20 allows 10 %);
- rough_road: alert-level precision (share of rough_road alerts whose position falls on a segment whose G(n0)
  at that hour is >= --rough-g, default the class E lower limit) and recall (share of rough segment-hours
  with loaded or empty traffic that got at least one rough_road alert);
- segment_roughness: the per-segment window estimates (segments.json `windows[].g_n0_est_m3`, windows with
  at least --min-passes passes, default 20) against the planted G(n0) averaged over the window's hours:
  correlation of the logs, mean estimate / truth, mean and spread of log(estimate / truth), and precision /
  recall of flagging windows at --rough-g.
Standard library only.
"""
import csv
import json
import math
import sys


def pr(predicted, actual):
    tp = len(predicted & actual)
    precision = tp / len(predicted) if predicted else None
    recall = tp / len(actual) if actual else None
    return {"precision": precision, "recall": recall, "true_positive": tp, "predicted": len(predicted), "actual": len(actual)}


def main():
    synth, out = sys.argv[1], sys.argv[2]
    rough_g = float(sys.argv[sys.argv.index("--rough-g") + 1]) if "--rough-g" in sys.argv else 2048e-6
    trucks = list(csv.DictReader(open(f"{synth}/truth/trucks.csv")))
    alerts = [json.loads(l) for l in open(f"{out}/alerts.jsonl")]
    summary = json.load(open(f"{out}/summary.json"))
    flagged_imb, flagged_over, cycles = set(), set(), {}
    for t in summary["trucks"]:
        p = t["payload"]
        if p["cycles"] and p["imbalanced_cycles"] / p["cycles"] > 0.05:
            flagged_imb.add(t["truck"])
        if p["policy_ok"] is False:
            flagged_over.add(t["truck"])
        cycles[t["truck"]] = {"cycles": p["cycles"], "imbalanced": p["imbalanced_cycles"], "over_110": p["over_110"]}
    result = {
        "imbalance": pr(flagged_imb, {t["truck"] for t in trucks if t["imbalanced"] == "true"}),
        "overload": pr(flagged_over, {t["truck"] for t in trucks if t["overloader"] == "true"}),
        "cycles_by_truck": cycles,
    }
    segs = list(csv.DictReader(open(f"{synth}/truth/segments.csv")))
    mids = [((float(s["x0"]) + float(s["x1"])) / 2, (float(s["y0"]) + float(s["y1"])) / 2) for s in segs]
    g = {}
    for r in csv.DictReader(open(f"{synth}/truth/roughness.csv")):
        g[(r["hour"][:13], int(r["segment"]))] = float(r["g_n0_m3"])
    rough = [a for a in alerts if a["kind"] == "rough_road" and a.get("position")]
    hits, alerted = 0, set()
    for a in rough:
        x, y = a["position"]["x_m"], a["position"]["y_m"]
        k = min(range(len(mids)), key=lambda i: math.hypot(mids[i][0] - x, mids[i][1] - y))
        # Alert times are UTC; truth hours are local (site time zone, -6 h for America/Denver in July).
        hour = a["start"][:13].replace("T", " ")
        local = local_hour(hour, -6)
        if g.get((local, k), 0.0) >= rough_g:
            hits += 1
        alerted.add((local, k))
    rough_hours = {key for key, v in g.items() if v >= rough_g}
    result["rough_road"] = {
        "alerts": len(rough),
        "precision": hits / len(rough) if rough else None,
        "rough_segment_hours": len(rough_hours),
        "recall": len(rough_hours & alerted) / len(rough_hours) if rough_hours else None,
    }
    min_passes = int(sys.argv[sys.argv.index("--min-passes") + 1]) if "--min-passes" in sys.argv else 20
    result["segment_roughness"] = segment_roughness(out, g, rough_g, min_passes)
    print(json.dumps(result, indent=1))


def segment_roughness(out, truth, rough_g, min_passes):
    """Window estimates against the truth's mean over the window (truth hours are local, -6 h)."""
    from datetime import datetime, timedelta, timezone
    by_segment = {}
    for (hour, seg), v in truth.items():
        by_segment.setdefault(seg, {})[hour] = v
    pairs = []
    for s in json.load(open(f"{out}/segments.json")):
        hours = by_segment.get(s["segment"])
        if not hours:
            continue
        for w in s.get("windows", []):
            est = w.get("g_n0_est_m3")
            if est is None or w["passes"] < min_passes:
                continue
            start = datetime.fromtimestamp(w["window_start_ms"] / 1000, timezone.utc) - timedelta(hours=6)
            vals = [hours[k] for k in ((start + timedelta(hours=h)).strftime("%Y-%m-%d %H") for h in range(24)) if k in hours]
            if vals:
                pairs.append((est, sum(vals) / len(vals)))
    if len(pairs) < 2:
        return {"windows": len(pairs)}
    le = [math.log(e) for e, _ in pairs]
    lt = [math.log(t) for _, t in pairs]
    n = len(pairs)
    me, mt = sum(le) / n, sum(lt) / n
    cov = sum((a - me) * (b - mt) for a, b in zip(le, lt))
    corr = cov / math.sqrt(sum((a - me) ** 2 for a in le) * sum((b - mt) ** 2 for b in lt))
    lr = [a - b for a, b in zip(le, lt)]
    mlr = sum(lr) / n
    flagged = {i for i, (e, _) in enumerate(pairs) if e >= rough_g}
    actual = {i for i, (_, t) in enumerate(pairs) if t >= rough_g}
    p = pr(flagged, actual)
    return {
        "windows": n,
        "log_correlation": round(corr, 4),
        "mean_ratio": round(sum(e / t for e, t in pairs) / n, 4),
        "mean_log_ratio": round(mlr, 4),
        "sd_log_ratio": round(math.sqrt(sum((x - mlr) ** 2 for x in lr) / (n - 1)), 4),
        "flag_precision": p["precision"],
        "flag_recall": p["recall"],
        "flagged": p["predicted"],
        "rough_windows": p["actual"],
    }


def local_hour(utc_hour, offset_h):
    from datetime import datetime, timedelta
    t = datetime.strptime(utc_hour, "%Y-%m-%d %H") + timedelta(hours=offset_h)
    return t.strftime("%Y-%m-%d %H")


if __name__ == "__main__":
    main()
