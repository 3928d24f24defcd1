#!/usr/bin/env python3
"""Re-run an `occtrack run` episode's estimate with FilterPy, independently of occtrack's EKF.

Usage: replay_filterpy.py RUN_DIR [--tolerance METRES]

Reads, from the output folder of `occtrack run`:
  summary.json      the settings (Δt, σ_v, σ_a, cameras) and the filter's initial belief;
  steps.csv         the executed controls (q{i}_u_*) and occtrack's estimates (estimate_*, q{i}_est_*);
  measurements.csv  every fused measurement in order, with the variance the filter used.

and rebuilds the filter from docs/MODEL.md §2–3 and §5 with FilterPy's KalmanFilter (its
`update` is the Joseph form): per step, predict with F, B·u and Q, then one update per
measurement with H, z and R = r·I₃. It prints the largest difference between its estimates
and occtrack's (target and quadrotor positions) and exits 1 if it exceeds the tolerance
(default 1e-9 m). Needs numpy and filterpy (`pip install numpy filterpy`).
"""

import argparse
import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
from filterpy.kalman import KalmanFilter


def entity(name, n):
    """State offset and dimension of an observed entity ('quadrotor:i' or 'target')."""
    if name == "target":
        return 3 * n, 2
    kind, i = name.split(":")
    assert kind == "quadrotor", name
    return 3 * int(i), 3


def jacobian(observer, observed, n):
    """H of docs/MODEL.md §3: z = observed point (camera) or observed − observer (quadrotor)."""
    dim = 3 * n + 4
    h = np.zeros((3, dim))
    off, k = entity(observed, n)
    for a in range(k):  # the target's point is (x, y, 0): no z entry
        h[a, off + a] = 1.0
    kind, i = observer.split(":")
    if kind == "quadrotor":
        for a in range(3):
            h[a, 3 * int(i) + a] -= 1.0
    return h


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--tolerance", type=float, default=1e-9)
    args = ap.parse_args()
    summary = json.loads((args.run_dir / "summary.json").read_text())
    s = summary["settings"]
    n = summary["quadrotors"]
    dt, sv, sa = s["world"]["dt"], s["quadrotor"]["sigma_v"], s["target"]["sigma_a"]
    dim = 3 * n + 4
    t = 3 * n

    kf = KalmanFilter(dim_x=dim, dim_z=3, dim_u=3 * n)
    kf.x = np.array(summary["initial_belief"]["mean"], dtype=float).reshape(dim, 1)
    kf.P = np.array(summary["initial_belief"]["covariance"], dtype=float)
    f = np.eye(dim)
    f[t, t + 2] = f[t + 1, t + 3] = dt
    b = np.zeros((dim, 3 * n))
    b[:t, :] = np.eye(3 * n) * dt
    q = np.zeros((dim, dim))
    q[:t, :t] = np.eye(t) * (sv * dt) ** 2
    for a in range(2):  # white-noise acceleration: V = [dt²/2; dt], Q = σ_a² V Vᵀ
        q[t + a, t + a] = 0.25 * dt**4 * sa**2
        q[t + a, t + 2 + a] = q[t + 2 + a, t + a] = 0.5 * dt**3 * sa**2
        q[t + 2 + a, t + 2 + a] = dt**2 * sa**2

    with open(args.run_dir / "steps.csv", newline="") as fh:
        steps = list(csv.DictReader(fh))
    by_step = defaultdict(list)
    with open(args.run_dir / "measurements.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            by_step[int(row["step"])].append(row)

    worst_target, worst_quad, fused = 0.0, 0.0, 0
    for row in steps:
        k = int(row["step"])
        u = np.array([float(row[f"q{i}_u_{a}_mps"]) for i in range(n) for a in "xyz"]).reshape(3 * n, 1)
        kf.predict(u=u, B=b, F=f, Q=q)
        for m in by_step.get(k, []):
            z = np.array([float(m["z_x_m"]), float(m["z_y_m"]), float(m["z_z_m"])]).reshape(3, 1)
            r = float(m["filter_variance_m2"])
            kf.update(z, R=np.eye(3) * r, H=jacobian(m["observer"], m["observed"], n))
            fused += 1
        est = (float(row["estimate_x_m"]), float(row["estimate_y_m"]))
        worst_target = max(worst_target, abs(kf.x[t, 0] - est[0]), abs(kf.x[t + 1, 0] - est[1]))
        for i in range(n):
            for a, axis in enumerate("xyz"):
                worst_quad = max(worst_quad, abs(kf.x[3 * i + a, 0] - float(row[f"q{i}_est_{axis}_m"])))

    worst = max(worst_target, worst_quad)
    print(
        f"FilterPy replay of {len(steps)} steps, {fused} measurements: largest difference from occtrack's "
        f"estimates {worst:.3e} m (target {worst_target:.3e} m, quadrotors {worst_quad:.3e} m); "
        f"tolerance {args.tolerance:.1e} m"
    )
    if fused == 0:
        print("no measurements were fused: nothing was checked", file=sys.stderr)
        return 1
    return 0 if worst <= args.tolerance else 1


if __name__ == "__main__":
    sys.exit(main())
