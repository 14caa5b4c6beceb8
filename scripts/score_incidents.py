#!/usr/bin/env python3
"""Score a replay's incidents (OUT/incidents.jsonl) against `haulmon synth`'s ground truth (DIR/truth),
per cause, with the matching rules of docs/INCIDENTS.md ("Scoring against the truth"):

- road: per segment and local day. A segment-day is rough when its planted G(n0) reached --rough-g
  (default 2048e-6, segments.grading_g_n0_m3) at some hour of that day; a road incident covers the days
  from its first to its last evidence.
- load: per haul cycle. A cycle is a load fault when its planted payload ratio is above --over (1.10) or
  its truck loads off-centre; found when a load incident lists a cycle of that truck starting within
  --cycle-tol-s (60 s) of it.
- truck: per planted truck fault (truth/trucks.csv `truck_fault`, from `fault_from` to the end); found by a
  truck incident of that truck that overlaps the window; an incident is right when its truck has a
  planted fault it overlaps.
- sensor: per planted fault window (truth/faults.csv) +/- --sensor-tol-s (300 s); found by a sensor incident
  finding of the same truck and kind in that window; a finding is right when it matches a planted fault.
- items: incidents opened at warning or above, or raised to it from info, per hour of the logs.

Usage: score_incidents.py DIR OUT [--json]
"""
import argparse
import csv
import datetime as dt
import json
import os
import sys
import tomllib
from collections import defaultdict

try:
    from zoneinfo import ZoneInfo
except ImportError:  # pragma: no cover
    sys.exit("python 3.9 or later is needed (zoneinfo)")

KIND_OF_TRUTH = {
    "stuck_strut": "stuck_strut",
    "dropout": "dropout",
    "clock_jump_back_5min": "clock_jump",
    "spike": "spike",
}


def ms(text):
    """A UTC time as incidents.jsonl writes it, to Unix ms."""
    t = dt.datetime.strptime(text, "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=dt.timezone.utc)
    return int(round(t.timestamp() * 1000))


def local_ms(text, tz):
    """A local time as the truth files write it, to Unix ms."""
    t = dt.datetime.strptime(text, "%Y-%m-%d %H:%M:%S.%f").replace(tzinfo=tz)
    return int(round(t.timestamp() * 1000))


def local_day(t_ms, tz):
    return dt.datetime.fromtimestamp(t_ms / 1000, tz).date()


def ratio(a, b):
    return None if b == 0 else a / b


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir")
    ap.add_argument("out")
    ap.add_argument("--rough-g", type=float, default=2048e-6)
    ap.add_argument("--over", type=float, default=1.10)
    ap.add_argument("--cycle-tol-s", type=float, default=60.0)
    ap.add_argument("--sensor-tol-s", type=float, default=300.0)
    ap.add_argument("--time-zone", help="the logs' zone (default: config/default.toml's time_zone)")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()

    zone = a.time_zone
    if zone is None:
        here = os.path.dirname(os.path.abspath(__file__))
        with open(os.path.join(here, "..", "config", "default.toml"), "rb") as f:
            zone = tomllib.load(f)["time_zone"]
    tz = ZoneInfo(zone)
    truth = os.path.join(a.dir, "truth")

    # Incidents: their last state, and evidence gathered over all their records.
    incidents = {}
    evidence = defaultdict(lambda: {"cycles": [], "spans": []})
    items = 0
    severity = {}
    first_ms, last_ms = None, None
    with open(os.path.join(a.out, "incidents.jsonl")) as f:
        for line in f:
            r = json.loads(line)
            incidents[r["id"]] = r
            evidence[r["id"]]["cycles"] += r["evidence"].get("cycles", [])
            evidence[r["id"]]["spans"] += r["evidence"].get("spans", [])
            before = severity.get(r["id"])
            now = r["severity"]
            if now != "info" and (before is None or before == "info") and r["change"] != "closed":
                items += 1
            severity[r["id"]] = now

    # The logs' span from the truth's cycles (first start to last end).
    with open(os.path.join(truth, "cycles.csv")) as f:
        cycles = list(csv.DictReader(f))
    for c in cycles:
        s, e = local_ms(c["start"], tz), local_ms(c["end"], tz)
        first_ms = s if first_ms is None else min(first_ms, s)
        last_ms = e if last_ms is None else max(last_ms, e)
    hours = max((last_ms - first_ms) / 3_600_000.0, 1e-9)

    with open(os.path.join(truth, "trucks.csv")) as f:
        trucks = {r["truck"]: r for r in csv.DictReader(f)}

    result = {}

    def scored(unit, planted, flagged, right, found, **extra):
        """One cause's row: precision = right / flagged, recall = found / planted."""
        return {
            "unit": unit,
            "planted": planted,
            "flagged": flagged,
            "true_positive": right,
            "precision": ratio(right, flagged),
            "recall": ratio(found, planted),
            **extra,
        }

    # Road: segment-days.
    rough = set()
    with open(os.path.join(truth, "roughness.csv")) as f:
        for r in csv.DictReader(f):
            if float(r["g_n0_m3"]) >= a.rough_g:
                rough.add((int(r["segment"]), local_day(local_ms(r["hour"], tz), tz)))
    flagged = set()
    for r in incidents.values():
        if r["cause"] != "road":
            continue
        d0, d1 = local_day(ms(r["start"]), tz), local_day(ms(r["last"]), tz)
        d = d0
        while d <= d1:
            flagged.add((r["segment"], d))
            d += dt.timedelta(days=1)
    tp = len(flagged & rough)
    result["road"] = scored("segment-day", len(rough), len(flagged), tp, tp)

    # Load: haul cycles.
    planted = []
    for c in cycles:
        t = trucks.get(c["truck"], {})
        off_centre = t.get("imbalanced") == "true"
        if float(c["payload_ratio"]) > a.over or off_centre:
            planted.append((c["truck"], local_ms(c["start"], tz)))
    found_cycles = []
    for iid, r in incidents.items():
        if r["cause"] == "load":
            for c in evidence[iid]["cycles"]:
                found_cycles.append((r["truck"], ms(c["start"])))
    tol = a.cycle_tol_s * 1000
    by_truck = defaultdict(list)
    for t, s in planted:
        by_truck[t].append(s)

    def near(t, s, table):
        return any(abs(s - x) <= tol for x in table.get(t, ()))

    found_by_truck = defaultdict(list)
    for t, s in found_cycles:
        found_by_truck[t].append(s)
    tp_found = sum(1 for t, s in found_cycles if near(t, s, by_truck))
    tp_planted = sum(1 for t, s in planted if near(t, s, found_by_truck))
    result["load"] = scored("haul cycle", len(planted), len(found_cycles), tp_found, tp_planted)

    # Truck: planted strut faults.
    faults = []
    for name, t in trucks.items():
        if t.get("truck_fault", ""):
            start = local_ms(t["fault_from"], tz) if t.get("fault_from") else first_ms
            faults.append((name, start, last_ms))
    truck_incidents = [
        (r["truck"], ms(r["start"]), ms(r["closed"]) if r.get("closed") else ms(r["last"]))
        for r in incidents.values()
        if r["cause"] == "truck"
    ]

    def overlaps(a0, a1, b0, b1):
        return a0 <= b1 and b0 <= a1

    right = sum(
        1 for t, s, e in truck_incidents if any(f[0] == t and overlaps(s, e, f[1], f[2]) for f in faults)
    )
    found = sum(
        1 for f in faults if any(t == f[0] and overlaps(s, e, f[1], f[2]) for t, s, e in truck_incidents)
    )
    result["truck"] = scored("planted truck fault", len(faults), len(truck_incidents), right, found)

    # Sensor: planted fault windows.
    planted_sensor = []
    with open(os.path.join(truth, "faults.csv")) as f:
        for r in csv.DictReader(f):
            kind = KIND_OF_TRUTH.get(r["kind"])
            if kind is None:
                continue
            planted_sensor.append((r["truck"], kind, local_ms(r["start"], tz), local_ms(r["end"], tz)))
    findings = []
    for iid, r in incidents.items():
        if r["cause"] == "sensor":
            for sp in evidence[iid]["spans"]:
                findings.append((r["truck"], r["kind"], ms(sp["start"]), ms(sp["end"])))
    stol = a.sensor_tol_s * 1000

    def matches(p, q):
        return p[0] == q[0] and p[1] == q[1] and overlaps(p[2] - stol, p[3] + stol, q[2], q[3])

    right = sum(1 for q in findings if any(matches(p, q) for p in planted_sensor))
    found = sum(1 for p in planted_sensor if any(matches(p, q) for q in findings))
    by_kind = {}
    for kind in sorted({p[1] for p in planted_sensor} | {q[1] for q in findings}):
        pk = [p for p in planted_sensor if p[1] == kind]
        qk = [q for q in findings if q[1] == kind]
        by_kind[kind] = {
            "planted": len(pk),
            "found": sum(1 for p in pk if any(matches(p, q) for q in qk)),
            "flagged": len(qk),
            "right": sum(1 for q in qk if any(matches(p, q) for p in pk)),
        }
    result["sensor"] = scored(
        "planted fault window", len(planted_sensor), len(findings), right, found, by_kind=by_kind
    )
    result["items"] = {"count": items, "hours": round(hours, 1), "per_hour": items / hours}

    if a.json:
        print(json.dumps(result, indent=2))
        return
    fmt = lambda v: "-" if v is None else f"{v:.3f}"
    print(f"{'cause':<8} {'unit':<22} {'planted':>8} {'flagged':>8} {'precision':>10} {'recall':>8}")
    for cause in ["road", "load", "truck", "sensor"]:
        r = result[cause]
        print(
            f"{cause:<8} {r['unit']:<22} {r['planted']:>8} {r['flagged']:>8} "
            f"{fmt(r['precision']):>10} {fmt(r['recall']):>8}"
        )
    for kind, k in result["sensor"]["by_kind"].items():
        print(f"  sensor {kind:<14} planted {k['planted']:>5} found {k['found']:>5} flagged {k['flagged']:>5} right {k['right']:>5}")
    i = result["items"]
    print(f"items a dispatcher sees: {i['count']} in {i['hours']} h = {i['per_hour']:.2f} per hour")


if __name__ == "__main__":
    main()
