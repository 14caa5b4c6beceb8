#!/usr/bin/env python3
"""Compare the segment results of two replays of the same logs on two site files, e.g. a learned road
network (`haulmon site learn`) against the true one (docs/ROADS.md, "Segment results").

Usage: python3 scripts/compare_sites.py REFERENCE_OUT REFERENCE_ORDERS.sqlite OTHER_OUT OTHER_ORDERS.sqlite

Segments are paired by place: each reference segment with the other replay's segment whose midpoint is
nearest, within half a segment length and running the same way (within 30 degrees, either direction); the
segments at a road's ends, shorter than the rest or cut at different places, pair less well. Prints, as
JSON: how many pair; the pass-count ratio other / reference over the pairs with 20 or more passes (median,
the share within 5 %); the Spearman rank correlation of the G(n0) estimates over the pairs where both have
one; and the work orders each replay opened, paired by place within one segment length (the overlap).
Standard library only.
"""
import json
import math
import sqlite3
import sys


def load(out):
    with open(f"{out}/segments.json") as f:
        segments = json.load(f)
    for s in segments:
        (x0, y0), (x1, y1) = s["start"], s["end"]
        s["mid"] = ((x0 + x1) / 2, (y0 + y1) / 2)
        s["dir"] = math.atan2(y1 - y0, x1 - x0)
    return segments


def ranks(values):
    order = sorted(range(len(values)), key=lambda i: values[i])
    r = [0.0] * len(values)
    i = 0
    while i < len(order):
        j = i
        while j + 1 < len(order) and values[order[j + 1]] == values[order[i]]:
            j += 1
        for k in range(i, j + 1):
            r[order[k]] = (i + j) / 2
        i = j + 1
    return r


def spearman(a, b):
    ra, rb = ranks(a), ranks(b)
    ma, mb = sum(ra) / len(ra), sum(rb) / len(rb)
    cov = sum((x - ma) * (y - mb) for x, y in zip(ra, rb))
    va = math.sqrt(sum((x - ma) ** 2 for x in ra))
    vb = math.sqrt(sum((y - mb) ** 2 for y in rb))
    return cov / (va * vb) if va and vb else None


def same_way(a, b):
    d = abs(a - b) % math.pi
    return min(d, math.pi - d) <= math.radians(30)


def pair(reference, other, within):
    pairs = []
    for s in reference:
        best = None
        for o in other:
            d = math.dist(s["mid"], o["mid"])
            if d <= within and same_way(s["dir"], o["dir"]) and (best is None or d < best[0]):
                best = (d, o)
        if best:
            pairs.append((s, best[1]))
    return pairs


def orders(db, segments):
    by_id = {s["segment"]: s for s in segments}
    rows = sqlite3.connect(db).execute("SELECT DISTINCT segment FROM work_orders").fetchall()
    return [by_id[r[0]] for r in rows if r[0] in by_id]


def main():
    if len(sys.argv) != 5:
        sys.exit(__doc__)
    ref_out, ref_db, other_out, other_db = sys.argv[1:]
    reference, other = load(ref_out), load(other_out)
    length = sorted(s["length_m"] for s in reference)[len(reference) // 2]
    pairs = pair(reference, other, length / 2)
    busy = [(s, o) for s, o in pairs if s["passes"] >= 20]
    ratios = sorted(o["passes"] / s["passes"] for s, o in busy)
    rough = [(s, o) for s, o in pairs if s.get("g_n0_est_m3") and o.get("g_n0_est_m3")]
    ref_orders, other_orders = orders(ref_db, reference), orders(other_db, other)
    matched = [s for s in ref_orders if any(math.dist(s["mid"], o["mid"]) <= length for o in other_orders)]
    print(json.dumps({
        "segments": {"reference": len(reference), "other": len(other), "paired": len(pairs)},
        "passes": {
            "pairs_with_20_or_more": len(busy),
            "median_ratio": ratios[len(ratios) // 2] if ratios else None,
            "share_within_5_percent": sum(abs(r - 1) <= 0.05 for r in ratios) / len(ratios) if ratios else None,
            "min_ratio": ratios[0] if ratios else None,
            "max_ratio": ratios[-1] if ratios else None,
        },
        "roughness_spearman": spearman([s["g_n0_est_m3"] for s, _ in rough], [o["g_n0_est_m3"] for _, o in rough]) if len(rough) > 2 else None,
        "roughness_pairs": len(rough),
        "work_orders": {
            "reference": len(ref_orders),
            "other": len(other_orders),
            "reference_matched_by_other": len(matched),
        },
    }, indent=2))


if __name__ == "__main__":
    main()
