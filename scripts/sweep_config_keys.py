#!/usr/bin/env python3
"""Sweep every numeric key of the default config through hostile values (#37 item 2).

For each numeric leaf of `haulmon config print-default` (the [fleet] table aside) and each of 0, -1,
1e-300, 1e300, NaN, inf, 5e-324 (integers: 0, -1, 2^63-1, 2^32), write a one-key config, run `config
check`; if it is accepted, replay a slice of the sample with it under a 2 GiB address-space cap and a
60 s limit. Prints the cases that fail: REPLAY-FAIL (a panic or an abort), TIMEOUT, and refusals that
do not name the key (refused-unnamed). A clean run prints only the key count and replay-refused lines.

Usage: scripts/sweep_config_keys.py HAULMON_BINARY LOG_SLICE [KEY_SUBSTRING]
  e.g. head -400 replay-data/HT101_2019-07-01.csv > /tmp/slice.csv
       scripts/sweep_config_keys.py target/release/haulmon /tmp/slice.csv
"""
import json
import os
import subprocess
import sys
import tempfile
import tomllib

BIN = sys.argv[1]
SLICE = sys.argv[2]
default = tomllib.loads(subprocess.run([BIN, "config", "print-default"], capture_output=True, text=True).stdout)
keys = []
def walk(t, path):
    for k, v in t.items():
        if isinstance(v, dict):
            walk(v, path + [k])
        elif isinstance(v, bool):
            continue
        elif isinstance(v, (int, float)):
            keys.append((path, k, type(v)))
walk(default, [])
vals_f = ["0.0", "-1.0", "1e-300", "1e300", "nan", "inf", "5e-324"]
vals_i = ["0", "-1", "9223372036854775807", "4294967296"]
def tkey(k):
    return k if k.replace("_","").isalnum() else json.dumps(k)
results = []
tmp = tempfile.mkdtemp(prefix="haulmon-sweep-")
out = os.path.join(tmp, "out")
only = sys.argv[3] if len(sys.argv) > 3 else None
for path, k, ty in keys:
    dotted = ".".join(path + [k])
    if only and only not in dotted: continue
    if path and path[0] == "fleet":
        continue  # the fleet table replaces whole; tested separately
    for v in (vals_i if ty is int else vals_f):
        head = ("[" + ".".join(tkey(p) for p in path) + "]\n") if path else ""
        cfg = f"{head}{tkey(k)} = {v}\n"
        p = os.path.join(tmp, "c.toml")
        open(p, "w").write(cfg)
        chk = subprocess.run([BIN, "config", "check", p], capture_output=True, text=True)
        if chk.returncode != 0:
            named = dotted in chk.stderr
            if not named: results.append(("refused-unnamed", dotted, v, chk.stderr.strip()[:200]))
            continue
        try:
            r = subprocess.run(["bash", "-c", f"ulimit -v 2097152; exec {BIN} replay --config {p} --out {out} {SLICE}"], capture_output=True, text=True, timeout=60)
            bad = r.returncode not in (0, 1) or "panicked" in r.stderr
            if bad: results.append(("REPLAY-FAIL rc=%d" % r.returncode, dotted, v, r.stderr.strip()[-300:]))
            elif r.returncode == 1: results.append(("replay-refused", dotted, v, r.stderr.strip()[:200]))
        except subprocess.TimeoutExpired:
            results.append(("TIMEOUT", dotted, v, ""))
print(len(keys), "numeric keys")
for r in results: print(*r, sep=" | ")
