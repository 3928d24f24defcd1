#!/usr/bin/env python3
"""Re-run an `occtrack run` episode's estimate with FilterPy, independently of occtrack's EKF.

Usage: replay_filterpy.py RUN_DIR [--tolerance METRES]

Reads, from the output folder of `occtrack run`:
  summary.json      the settings (Δt, σ_v, σ_a, cameras) and the filter's initial belief;
  steps.csv         the executed controls (q{i}_u_*; with robots that lag, MODEL.md §2.1, the
                    velocities flown, q{i}_flown_*) and occtrack's estimates (estimate_*, q{i}_est_*);
  measurements.csv  every fused measurement in order, with the variance the filter used.

With unlabelled detections (`sensor.labelled = false`) the run must associate them by nearest
neighbour (`sensor.association = "gnn"`): each detection the filter assigned to the target is
replayed as that target's measurement and those it took for clutter (`observed = none`) are
skipped, so the replay checks the filter, not the association. A JPDA run is refused. A
detection logged with `update = targets` (its track being re-acquired) is fused by the Schmidt
update that leaves the quadrotors' estimates alone (the gain's quadrotor rows zero, Joseph
form), computed with numpy. After a
step's updates, the replay applies the track-quality test's outcome as `steps.csv` records it
(`track_resets`: the target's correlations dropped, its variances raised to the workspace's
uniform spread and the initial velocity prior's) and caps the target position's variance per
axis at that spread, as the filter does with unlabelled detections (MODEL.md §5.1).

and rebuilds the filter from docs/MODEL.md §2–3 and §5 with FilterPy's KalmanFilter (its
`update` is the Joseph form): per step, predict with F, B·u and Q, then one update per
measurement with H, z and R = r·I₃ (pixel cameras, `sensor.model = "pixel"` or
`"pixel-depth"`, §3.1: the extended Kalman filter's update, linearised at the estimate by
`run_model.pixel_measurement`, H = J_π H_pos, the innovation z − h(x̂), and R = diag(σ_px²,
σ_px²[, r]) with the logged depth variance r); with `target.within_workspace`, after the prediction and
after the step's updates a target mean outside the workspace is moved to the Gaussian's
conditional mean on the nearest (Mahalanobis) point of the workspace rectangle (§5). It
prints the largest difference between its estimates and occtrack's (target and quadrotor
positions) and exits 1 if it exceeds the tolerance (default 1e-9 m). Needs numpy and filterpy (`pip install numpy filterpy`).
"""

import argparse
import sys
from pathlib import Path

import numpy as np
from filterpy.kalman import KalmanFilter

from run_model import jacobian, motion_model, pixel_measurement, read_run


def project(kf, t, region):
    """The estimate projection of docs/MODEL.md §5: the point of the rectangle `region`
    ((x_min, x_max), (y_min, y_max)) nearest to the target mean in the Mahalanobis distance of
    its 2×2 covariance P, searched over the rectangle's four edges (each a 1D quadratic whose
    minimiser is clipped to the edge), and the whole state moved by Σ_{·,p} P⁻¹ (p − p̂)."""
    p0 = kf.x[t : t + 2, 0].copy()
    (x0, x1), (y0, y1) = region
    if x0 <= p0[0] <= x1 and y0 <= p0[1] <= y1:
        return
    pc = kf.P[t : t + 2, t : t + 2]
    pinv = np.linalg.inv(pc)
    best, best_d = None, np.inf
    for a, bounds, other in ((0, (x0, x1), (y0, y1)), (1, (y0, y1), (x0, x1))):
        b = 1 - a
        for v in bounds:
            # On the edge p_a = v, the distance is a quadratic in p_b: minimise, then clip.
            pb = np.clip(p0[b] + pc[b, a] / pc[a, a] * (v - p0[a]), *other)
            p = np.empty(2)
            p[a], p[b] = v, pb
            d = (p - p0) @ pinv @ (p - p0)
            if d < best_d:
                best, best_d = p, d
    kf.x = kf.x + kf.P[:, t : t + 2] @ (pinv @ (best - p0)).reshape(2, 1)
    kf.x[t : t + 2, 0] = best


def targets_only_update(kf, z, h, r, t):
    """The Schmidt ("consider") update of a detection whose track is being re-acquired
    (MODEL.md §5.1): the optimal gain with its quadrotor rows (the first t states) set to zero,
    in Joseph form."""
    p = kf.P
    s = h @ p @ h.T + r
    k = p @ h.T @ np.linalg.inv(s)
    k[:t, :] = 0.0
    kf.x = kf.x + k @ (z - h @ kf.x)
    a = np.eye(p.shape[0]) - k @ h
    kf.P = a @ p @ a.T + k @ r @ k.T


def forget_target(kf, t, prior):
    """A lost track (MODEL.md §5.1): the target block's correlations dropped, each variance
    raised to at least the prior's."""
    var = [max(kf.P[t + a, t + a], prior[a]) for a in range(4)]
    kf.P[t:t + 4, :] = 0.0
    kf.P[:, t:t + 4] = 0.0
    for a in range(4):
        kf.P[t + a, t + a] = var[a]


def cap_position_variance(kf, t, cap):
    """Scales the row and column of each target position axis whose variance exceeds its cap."""
    for a in range(2):
        v = kf.P[t + a, t + a]
        if v > cap[a]:
            scale = np.sqrt(cap[a] / v)
            kf.P[t + a, :] *= scale
            kf.P[:, t + a] *= scale
            kf.P[t + a, t + a] = cap[a]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--tolerance", type=float, default=1e-9)
    args = ap.parse_args()
    summary, steps, by_step = read_run(args.run_dir)
    s = summary["settings"]
    n = summary["quadrotors"]
    if not s["sensor"].get("labelled", True) and s["sensor"].get("association") != "gnn":
        print(
            "a run with unlabelled detections replays only with sensor.association = \"gnn\" "
            f"(this one has {s['sensor'].get('association')!r}: its updates weigh several detections)",
            file=sys.stderr,
        )
        return 2
    dt = s["world"]["dt"]
    dim = 3 * n + 4
    t = 3 * n

    sensor = s["sensor"].get("model", "position")
    rows = 2 if sensor == "pixel" else 3
    kf = KalmanFilter(dim_x=dim, dim_z=rows, dim_u=3 * n)
    kf.x = np.array(summary["initial_belief"]["mean"], dtype=float).reshape(dim, 1)
    kf.P = np.array(summary["initial_belief"]["covariance"], dtype=float)
    f, q = motion_model(s, n)
    b = np.zeros((dim, 3 * n))
    b[:t, :] = np.eye(3 * n) * dt

    ws = s["workspace"]
    region = (tuple(ws["x"]), tuple(ws["y"])) if s["target"].get("within_workspace", False) else None
    unlabelled = not s["sensor"].get("labelled", True)
    spread = [(ws["x"][1] - ws["x"][0]) ** 2 / 12.0, (ws["y"][1] - ws["y"][0]) ** 2 / 12.0]
    lost_prior = spread + [s["target"]["velocity_std"] ** 2] * 2

    worst_target, worst_quad, fused, resets, considered = 0.0, 0.0, 0, 0, 0
    for row in steps:
        k = int(row["step"])
        # The velocity each quadrotor flew: its command, or with robots that lag the response
        # the run records (the prediction's input either way, MODEL.md §2.1).
        moved = "flown" if "q0_flown_x_mps" in row else "u"
        u = np.array([float(row[f"q{i}_{moved}_{a}_mps"]) for i in range(n) for a in "xyz"]).reshape(3 * n, 1)
        kf.predict(u=u, B=b, F=f, Q=q)
        if region:
            project(kf, t, region)
        for m in by_step.get(k, []):
            if m["observed"] == "none":
                continue
            if sensor != "position":
                # The EKF update as a linear one: z − h(x̂) = (z − h(x̂) + H x̂) − H x̂.
                cols = ["u_px", "v_px", "depth_m"][:rows]
                z = np.array([float(m[c]) for c in cols]).reshape(rows, 1)
                zh, h = pixel_measurement(s, kf.x, m["observer"], m["observed"], n)
                px2 = s["sensor"]["pixel_sigma"] ** 2
                var = [px2, px2] + ([float(m["filter_variance_m2"])] if rows == 3 else [])
                if m.get("update") == "targets":
                    targets_only_update(kf, z - zh + h @ kf.x, h, np.diag(var), t)
                    considered += 1
                else:
                    kf.update(z - zh + h @ kf.x, R=np.diag(var), H=h)
                fused += 1
                continue
            z = np.array([float(m["z_x_m"]), float(m["z_y_m"]), float(m["z_z_m"])]).reshape(3, 1)
            r = float(m["filter_variance_m2"])
            h = jacobian(m["observer"], m["observed"], n)
            if m.get("update") == "targets":
                targets_only_update(kf, z, h, np.eye(3) * r, t)
                considered += 1
            else:
                kf.update(z, R=np.eye(3) * r, H=h)
            fused += 1
        if unlabelled:
            if int(row["track_resets"]) > 0:
                forget_target(kf, t, lost_prior)
                resets += 1
            cap_position_variance(kf, t, spread)
        if region:
            project(kf, t, region)
        est = (float(row["estimate_x_m"]), float(row["estimate_y_m"]))
        worst_target = max(worst_target, abs(kf.x[t, 0] - est[0]), abs(kf.x[t + 1, 0] - est[1]))
        for i in range(n):
            for a, axis in enumerate("xyz"):
                worst_quad = max(worst_quad, abs(kf.x[3 * i + a, 0] - float(row[f"q{i}_est_{axis}_m"])))

    worst = max(worst_target, worst_quad)
    # The targets-only updates and the widened tracks exist with unlabelled detections only.
    detail = f" ({considered} by the targets-only update), {resets} lost tracks widened" if unlabelled else ""
    print(
        f"FilterPy replay of {len(steps)} steps, {fused} measurements{detail}: "
        f"largest difference from occtrack's "
        f"estimates {worst:.3e} m (target {worst_target:.3e} m, quadrotors {worst_quad:.3e} m); "
        f"tolerance {args.tolerance:.1e} m"
    )
    if fused == 0:
        print("no measurements were fused: nothing was checked", file=sys.stderr)
        return 1
    return 0 if worst <= args.tolerance else 1


if __name__ == "__main__":
    sys.exit(main())
