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
  "sweep --set sensor.fov_x_deg=40,50 --planners robust,ours --runs 2 --steps 5"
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
  if diff -r "$work/old-$i" "$work/new-$i" > /dev/null && diff "$work/old-$i.stdout" "$work/new-$i.stdout" > /dev/null; then
    echo "same bytes: occtrack $c"
  else
    echo "DIFFERENT: occtrack $c"
    diff -rq "$work/old-$i" "$work/new-$i" || true
    status=1
  fi
done
exit $status
