#!/usr/bin/env python3
"""Recompute an `occtrack run` episode's posterior Cramér–Rao bound independently.

Usage: check_pcrb.py RUN_DIR [--tolerance RELATIVE]

Reads, from the output folder of `occtrack run`:
  summary.json      the settings (Δt, σ_v, σ_a, σ₀, k, cameras) and the prior covariance P₀;
  steps.csv         the true positions after every step and occtrack's bound (target_bound_m2);
  measurements.csv  every measurement that arrived, with the variance it was drawn with.

and rebuilds the bound of docs/MODEL.md §11.8 in information form with dense numpy inverses
(occtrack carries it in covariance form with rank-3 and rank-1 updates): per step
J ← (F J⁻¹ Fᵀ + Q)⁻¹, then for every measurement J += Hᵀ H / r(d) + (3/2)(r'(d)/r(d))² ∇d ∇dᵀ
with d the true distance (pixel cameras, §3.1: J += Hᵀ R⁻¹ H with H = J_π H_pos and R = diag(σ_px²,
σ_px²[, r(d)]) at the true state, plus ½(r'(d)/r(d))² ∇d ∇dᵀ for a depth reading). It also checks
that each logged noise variance is the one at the true state (r(d), σ_px², or the depth's r(d)). It prints the largest relative difference of tr of the target position block and exits
1 if it exceeds the tolerance (default 1e-6). Needs numpy.
"""

import argparse
import sys
from pathlib import Path

import numpy as np

from run_model import jacobian, motion_model, pixel_measurement, read_run


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--tolerance", type=float, default=1e-6)
    args = ap.parse_args()
    summary, steps, by_step = read_run(args.run_dir)
    s = summary["settings"]
    n = summary["quadrotors"]
    s0, k = s["sensor"]["sigma0"], s["sensor"]["noise_k"]
    cameras = [np.array(c["position"], dtype=float) for c in s["cameras"]]
    dim = 3 * n + 4
    t = 3 * n
    f, q = motion_model(s, n)
    p = np.array(summary["initial_belief"]["covariance"], dtype=float)

    worst, worst_noise, fused = 0.0, 0.0, 0
    for row in steps:
        step = int(row["step"])
        quads = [np.array([float(row[f"q{i}_true_{a}_m"]) for a in "xyz"]) for i in range(n)]
        target = np.array([float(row["target_x_m"]), float(row["target_y_m"]), 0.0])
        info = np.linalg.inv(f @ p @ f.T + q)
        sensor = s["sensor"].get("model", "position")
        if sensor != "position":
            x = np.zeros((dim, 1))
            for i in range(n):
                x[3 * i : 3 * i + 3, 0] = quads[i]
            x[t : t + 2, 0] = target[:2]
        for m in by_step.get(step, []):
            if sensor != "position":
                _, h = pixel_measurement(s, x, m["observer"], m["observed"], n)
                px2 = s["sensor"]["pixel_sigma"] ** 2
                if sensor == "pixel":
                    info += h.T @ h / px2
                    logged = px2
                else:
                    # The depth's gradient is H's third row; r at the true depth (the floor is
                    # never active for a measurement that arrived: it starts at the near plane).
                    point = target if m["observed"] == "target" else quads[int(m["observed"].split(":")[1])]
                    kind, i = m["observer"].split(":")
                    origin = cameras[int(i)] if kind == "camera" else quads[int(i)]
                    d = origin[2] - point[2]
                    r = s0**2 * (1.0 + k**2 * d**4)
                    c = 0.5 * (4.0 * s0**2 * k**2 * d**3 / r) ** 2
                    info += h[:2].T @ h[:2] / px2 + np.outer(h[2], h[2]) / r + c * np.outer(h[2], h[2])
                    logged = r
                column = "noise_variance_m2" if sensor == "pixel-depth" else "noise_variance_px2"
                worst_noise = max(worst_noise, abs(logged - float(m[column])) / logged)
                fused += 1
                continue
            h = jacobian(m["observer"], m["observed"], n)
            grad = np.zeros(dim)
            point = target if m["observed"] == "target" else quads[int(m["observed"].split(":")[1])]
            kind, i = m["observer"].split(":")
            origin = cameras[int(i)] if kind == "camera" else quads[int(i)]
            rel = point - origin
            d = np.linalg.norm(rel)
            r = s0**2 * (1.0 + k**2 * d**4)
            worst_noise = max(worst_noise, abs(r - float(m["noise_variance_m2"])) / r)
            # ∇d: +rel/d on the observed point's entries, −rel/d on an observing quadrotor's.
            grad[:dim] = h.T @ (rel / d)
            c = 1.5 * (4.0 * s0**2 * k**2 * d**3 / r) ** 2
            info += h.T @ h / r + c * np.outer(grad, grad)
            fused += 1
        p = np.linalg.inv(info)
        p = 0.5 * (p + p.T)
        bound = p[t, t] + p[t + 1, t + 1]
        theirs = float(row["target_bound_m2"])
        worst = max(worst, abs(bound - theirs) / bound)

    print(
        f"independent PCRB over {len(steps)} steps, {fused} measurements: largest relative difference of the "
        f"target position bound {worst:.3e} (tolerance {args.tolerance:.1e}); logged noise variances agree "
        f"with the true state's to {worst_noise:.1e}"
    )
    if fused == 0:
        print("no measurements: nothing was checked", file=sys.stderr)
        return 1
    return 0 if worst <= args.tolerance and worst_noise <= 1e-9 else 1


if __name__ == "__main__":
    sys.exit(main())
