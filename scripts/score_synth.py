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
  with loaded or empty traffic that got at least one rough_road alert).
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
    print(json.dumps(result, indent=1))


def local_hour(utc_hour, offset_h):
    from datetime import datetime, timedelta
    t = datetime.strptime(utc_hour, "%Y-%m-%d %H") + timedelta(hours=offset_h)
    return t.strftime("%Y-%m-%d %H")


if __name__ == "__main__":
    main()
