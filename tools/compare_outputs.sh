#!/usr/bin/env bash
# Runs every study command at a small size with --no-timing on two occtrack binaries and
# compares their output folders byte for byte (a refactoring that changes no result leaves them
# identical). Usage: tools/compare_outputs.sh OLD_BINARY NEW_BINARY [WORK_DIR]
set -euo pipefail
old="$1"
new="$2"
work="${3:-$(mktemp -d)}"
mkdir -p "$work"
commands=(
  "paper --runs 1 --steps 3"
  "stress --runs 1 --steps 3"
  "scaling --runs 1 --steps 3 --sizes 1,3"
  "comm --runs 1 --steps 6 --sizes 3 --drops 0,0.5 --delays 0,3"
  "sweep --set sensor.fov_x_deg=40,50 --planners robust,hausman2016 --runs 2 --steps 5"
  "run --steps 60 --seed 3"
  "run --steps 60 --planner lattice --quadrotors 4"
  "run --decentralized --transport memory --steps 40 --drop 0.3 --delay 1"
)
status=0
for i in "${!commands[@]}"; do
  c="${commands[$i]}"
  for side in old new; do
    bin="$old"; [ "$side" = new ] && bin="$new"
    rm -rf "$work/$side-$i"
    # shellcheck disable=SC2086
    "$bin" $c --no-timing --out "$work/$side-$i" > "$work/$side-$i.stdout" 2> "$work/$side-$i.stderr"
    # The wall time of the whole command and the folder's name are all that may differ.
    sed -i -E -e 's/in [0-9]+\.[0-9] s/in … s/' -e "s|$work/$side-$i|OUT|g" "$work/$side-$i.stdout"
    # A sweep's journal lists runs in the order they ended (its tables are sorted).
    if [ -f "$work/$side-$i/sweep.json" ]; then
      j="$work/$side-$i/runs.csv"
      { head -1 "$j"; tail -n +2 "$j" | sort -n; } > "$j.sorted" && mv "$j.sorted" "$j"
    fi
  done
  same_summary=true
  if [[ "$c" == *--decentralized* ]]; then
    # The intended differences: a decentralized summary.json has its metrics at the top level
    # (they were under "metrics"), and --no-timing leaves its planner times out (the binary of
    # 7591328 recorded them); the same values otherwise.
    python3 - "$work/old-$i/summary.json" "$work/new-$i/summary.json" <<'PY' || same_summary=false
import json, sys
old, new = (json.load(open(p)) for p in sys.argv[1:3])
old.update(old.pop("metrics", {}))
if new.get("plan_time_ms") is None:
    old["plan_time_ms"] = None
sys.exit(0 if old == new else 1)
PY
    for side in old new; do
      sed -i -E 's/, per-agent planner p50 [0-9.]+ ms \(p95 [0-9.]+\)//' "$work/$side-$i.stdout"
    done
    excluded=(-x summary.json)
  else
    excluded=()
  fi
  if $same_summary && diff -r "${excluded[@]}" "$work/old-$i" "$work/new-$i" > /dev/null \
    && diff "$work/old-$i.stdout" "$work/new-$i.stdout" > /dev/null; then
    echo "same bytes: occtrack $c"
  else
    echo "DIFFERENT: occtrack $c"
    diff -rq "$work/old-$i" "$work/new-$i" || true
    status=1
  fi
done
exit $status
