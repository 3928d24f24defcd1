"""Time target of sweeps on Dask (docs/MODEL.md §16, README "Parameter sweeps"): the 100-cell
grid of ``crates/occtrack-experiments/examples/sweep_throughput.rs`` run locally
(``occtrack.sweep``, one thread per core) and on a 2-worker loopback ``LocalCluster`` (one
thread per worker, one shard per worker), with the same bytes of ``sweep.csv`` and ``cells.csv``.

    python3 python/benches/dask_sweep.py [--runs 10] [--steps 400] [--out DIR]

The cluster's start-up is timed apart from the sweep.
"""

import argparse
import os
import shutil
import tempfile
import time

import occtrack

GRID = [("team.count", [1, 2, 3, 4]), ("planner.horizon", [1, 2, 3, 4, 5])]
PLANNERS = ["hausman2016", "no-occlusion", "robust", "random", "lattice"]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--out", default=os.path.join(tempfile.gettempdir(), "occtrack-dask-bench"))
    args = ap.parse_args()
    from dask.distributed import Client, LocalCluster

    s = occtrack.Scenario()
    # Fixed sample counts, as in the Rust example: nothing calibrates.
    for k, v in [("simulation.steps", args.steps), ("baselines.random_samples", 150),
                 ("baselines.lattice_samples", 150)]:
        s = s.with_setting(k, v)
    shutil.rmtree(args.out, ignore_errors=True)
    local, dist = os.path.join(args.out, "local"), os.path.join(args.out, "dask")
    cells = len(PLANNERS) * len(GRID[0][1]) * len(GRID[1][1])
    print(f"{cells} cells x {args.runs} seeds x {args.steps} steps")

    t = time.perf_counter()
    occtrack.sweep(s, local, settings=GRID, planners=PLANNERS, runs=args.runs)
    t_local = time.perf_counter() - t
    print(f"local sweep (both cores): {t_local:.1f} s")

    t = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                      processes=True) as cluster, Client(cluster) as client:
        t_start = time.perf_counter() - t
        t = time.perf_counter()
        occtrack.dask_sweep(client, s, dist, settings=GRID, planners=PLANNERS, runs=args.runs)
        t_dask = time.perf_counter() - t
    print(f"dask cluster start: {t_start:.1f} s; dask sweep (2 workers x 1 thread): {t_dask:.1f} s")
    for name in ["sweep.csv", "cells.csv"]:
        with open(os.path.join(local, name), "rb") as a, open(os.path.join(dist, name), "rb") as b:
            same = a.read() == b.read()
        print(f"{name}: {'same bytes' if same else 'DIFFERENT'}")
        if not same:
            raise SystemExit(1)
    print(f"dask / local = {t_dask / t_local:.3f} (target <= 1.2); with the start-up "
          f"{(t_dask + t_start) / t_local:.3f}")


if __name__ == "__main__":
    main()
