#!/usr/bin/env python3
"""Check an `occtrack run --rerun FILE` recording with rerun's own tooling (rerun-sdk 0.36.3).

Usage: check_rrd.py FILE --steps S --quadrotors N [--cameras C]

Runs `rerun rrd verify FILE` (the recording loads), then `rerun rrd print -vv FILE` and sums
the rows of every entity path's chunks. Every entity path of
crates/occtrack-report/src/replay.rs must be present; each per-step entity must have exactly
S rows (one per step of the `step` timeline), each static one at least 1. Exits 1 on any
mismatch. Needs `pip install rerun-sdk==0.36.3` (the `rerun` command).
"""

import argparse
import re
import subprocess
import sys
from collections import Counter


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("rrd")
    ap.add_argument("--steps", type=int, required=True)
    ap.add_argument("--quadrotors", type=int, required=True)
    ap.add_argument("--cameras", type=int, default=1)
    args = ap.parse_args()

    verify = subprocess.run(["rerun", "rrd", "verify", args.rrd], capture_output=True, text=True)
    if verify.returncode != 0:
        print(f"rerun rrd verify failed:\n{verify.stdout}\n{verify.stderr}", file=sys.stderr)
        return 1
    printed = subprocess.run(["rerun", "rrd", "print", "-vv", args.rrd], capture_output=True, text=True, check=True)
    rows = Counter()
    for m in re.finditer(r"^Chunk\(\S+\) with (\d+) rows? .*? - (/\S+) - ", printed.stdout, re.MULTILINE):
        rows[m.group(2)] += int(m.group(1))

    static = ["/world", "/world/target/path"]
    for c in range(args.cameras):
        static += [f"/world/cameras/{c}", f"/world/cameras/{c}/frustum"]
    per_step = [
        "/world/target/true",
        "/world/target/estimate",
        "/world/target/ellipse",
        "/world/rays/visible",
        "/world/rays/occluded",
        "/world/rays/outside",
        "/world/shadows",
        "/plots/error_m",
        "/plots/target_trace",
        "/plots/target_nees",
        "/plots/plan_time_ms",
    ]
    for i in range(args.quadrotors):
        per_step += [f"/world/quadrotors/{i}/{p}" for p in ("body", "estimate", "frustum", "plan")]

    problems = [f"{p}: missing" for p in static if rows[p] < 1]
    problems += [f"{p}: {rows[p]} rows, expected {args.steps}" for p in per_step if rows[p] != args.steps]
    if problems:
        print("recording check failed:\n  " + "\n  ".join(problems), file=sys.stderr)
        return 1
    print(
        f"{args.rrd}: verified by rerun; {len(static)} static and {len(per_step)} per-step entity paths, "
        f"{args.steps} steps each"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
