"""The parts of docs/MODEL.md that the independent checks (replay_filterpy.py, check_pcrb.py)
rebuild from an `occtrack run` output folder: the motion model, the measurement Jacobian, and the
folder's tables. Needs numpy.
"""

import csv
import json
from collections import defaultdict

import numpy as np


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


def pixel_measurement(settings, x, observer, observed, n):
    """h(x) and its Jacobian H = J_π H_pos of a pixel camera (docs/MODEL.md §3.1), linearised
    at the state x: Δ = observed − camera, depth d = −Δz floored at d_min = max(near/2, 0.05),
    (u, v) = f (Δx, Δy) / d̄, and with `pixel-depth` the depth d̄ as a third component."""
    s = settings["sensor"]
    f = s["focal_px"]
    h_pos = jacobian(observer, observed, n)
    off, k = entity(observed, n)
    point = np.zeros(3)
    point[:k] = x[off : off + k, 0]
    kind, i = observer.split(":")
    cam = np.array(settings["cameras"][int(i)]["position"]) if kind == "camera" else x[3 * int(i) : 3 * int(i) + 3, 0]
    rel = point - cam
    d_min = max(0.5 * s["near"], 0.05)
    floor = -rel[2] <= d_min
    d = d_min if floor else -rel[2]
    a, b = (0.0, 0.0) if floor else (rel[0] / d, rel[1] / d)
    jpi = np.array([[f / d, 0.0, f / d * a], [0.0, f / d, f / d * b], [0.0, 0.0, 0.0 if floor else -1.0]])
    z = np.array([f * rel[0] / d, f * rel[1] / d, d])
    rows = 3 if s["model"] == "pixel-depth" else 2
    return z[:rows].reshape(rows, 1), (jpi @ h_pos)[:rows, :]


def motion_model(settings, n):
    """F and Q of docs/MODEL.md §2 for n quadrotors: quadrotors move by their controls with
    noise σ_v Δt per axis; the target is constant velocity with white-noise acceleration,
    V = [Δt²/2; Δt], Q = σ_a² V Vᵀ per axis."""
    dt, sv, sa = settings["world"]["dt"], settings["quadrotor"]["sigma_v"], settings["target"]["sigma_a"]
    dim, t = 3 * n + 4, 3 * n
    f = np.eye(dim)
    f[t, t + 2] = f[t + 1, t + 3] = dt
    q = np.zeros((dim, dim))
    q[:t, :t] = np.eye(t) * (sv * dt) ** 2
    for a in range(2):
        q[t + a, t + a] = 0.25 * dt**4 * sa**2
        q[t + a, t + 2 + a] = q[t + 2 + a, t + a] = 0.5 * dt**3 * sa**2
        q[t + 2 + a, t + 2 + a] = dt**2 * sa**2
    return f, q


def read_run(run_dir):
    """summary.json, the rows of steps.csv, and the rows of measurements.csv by step."""
    summary = json.loads((run_dir / "summary.json").read_text())
    with open(run_dir / "steps.csv", newline="") as fh:
        steps = list(csv.DictReader(fh))
    by_step = defaultdict(list)
    with open(run_dir / "measurements.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            by_step[int(row["step"])].append(row)
    return summary, steps, by_step
