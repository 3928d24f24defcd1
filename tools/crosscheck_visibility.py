#!/usr/bin/env python3
"""Independent re-implementation of `occtrack visibility` (MODEL.md §4, default settings) with
shapely, and a cross-check of the binary against it on hand-made and random scenes.

Not part of CI (it needs Python packages): `pip install shapely numpy`, build the binary
(`cargo build --release`), then

    python tools/crosscheck_visibility.py [N_RANDOM] [SEED]

`OCCTRACK` overrides the binary's path. It prints the largest differences and every pair
beyond 1e-6 m (signed distances) or 1e-9 (availability); exit status 1 if there is one.
"""
import json
import math
import os
import random
import subprocess
import sys
import tempfile

from shapely.geometry import Point, Polygon, box
from shapely.ops import unary_union

TOOL = os.environ.get("OCCTRACK", os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "target", "release", "occtrack"))
CAMERAS = [(0.0, 0.0, 4.0)]
TAN_X = math.tan(math.radians(25.0))
TAN_Y = math.tan(math.radians(20.0))
NEAR, FAR = 0.3, 3.0
HALF = 0.15
SLOPE = 20.0

TOL_SD = 1e-6
TOL_AV = 1e-9


def availability(sd):
    x = SLOPE * sd
    if x > 700:
        return 0.0
    if x < -700:
        return 1.0
    return 1.0 / (1.0 + math.exp(x))


def signed_distance(cam, o, bodies, occlusion=True):
    """cam: (x,y,z); o: (x,y,z); bodies: list of (x,y,z) centres that may occlude
    (already excluding observer and observed)."""
    cx, cy, cz = cam
    ox, oy, oz = o
    d = cz - oz
    s_depth = max(NEAR - d, d - FAR)
    if d <= 0:
        return s_depth
    hx, hy = d * TAN_X, d * TAN_Y
    F = box(cx - hx, cy - hy, cx + hx, cy + hy)
    p = Point(ox, oy)
    shadows = []
    if occlusion:
        for (bx, by, bz) in bodies:
            if oz < bz < cz:
                f = (cz - oz) / (cz - bz)
                verts = [(bx + sx * HALF, by + sy * HALF)
                         for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
                shadows.append(Polygon([(cx + (vx - cx) * f, cy + (vy - cy) * f)
                                        for vx, vy in verts]))
    if shadows:
        U = unary_union(shadows)
        V = F.difference(U)
    else:
        U = None
        V = F
    if V.is_empty:
        dF = F.distance(p)
        # distance to R^2 \ U: boundary distance if inside U, else 0
        dC = U.boundary.distance(p) if U.contains(p) else 0.0
        s_plane = max(dF, dC)
    else:
        if V.covers(p):
            s_plane = -V.boundary.distance(p)
        else:
            s_plane = V.distance(p)
    return max(s_plane, s_depth)


def reference(scene):
    quads = [tuple(map(float, q)) for q in scene["quadrotors"]]
    tgt = (float(scene["target"][0]), float(scene["target"][1]), 0.0)
    out = {}
    observers = [("camera:%d" % i, c, None) for i, c in enumerate(CAMERAS)]
    observers += [("quadrotor:%d" % i, q, i) for i, q in enumerate(quads)]
    for oname, cam, oi in observers:
        targets = [("quadrotor:%d" % j, q, j) for j, q in enumerate(quads) if j != oi]
        targets.append(("target", tgt, None))
        for tname, pt, tj in targets:
            bodies = [q for k, q in enumerate(quads) if k != oi and k != tj]
            sd = signed_distance(cam, pt, bodies, True)
            sd0 = signed_distance(cam, pt, bodies, False)
            out[(oname, tname)] = dict(visible=sd < 0, signed_distance_m=sd,
                                       availability=availability(sd),
                                       signed_distance_ignoring_occlusion_m=sd0)
    return out


def run_tool(scene):
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as fh:
        json.dump(scene, fh)
        path = fh.name
    try:
        r = subprocess.run([TOOL, "visibility", "--scene", path], capture_output=True, text=True)
    finally:
        os.unlink(path)
    if r.returncode != 0:
        raise RuntimeError("tool failed: %s %s" % (r.returncode, r.stderr))
    data = json.loads(r.stdout)
    return {(e["observer"], e["observed"]): e for e in data["pairs"]}


def random_scene(rng):
    n = rng.randint(1, 6)
    tgt = [rng.uniform(-1, 1), rng.uniform(-1, 1)]
    mode = rng.random()
    quads = []
    for _ in range(n):
        m = rng.random() if mode > 0.25 else 1.0
        z = rng.uniform(0.2, 3.9)
        if m < 0.35:  # stacked under the fixed camera
            x, y = rng.gauss(0, 0.12), rng.gauss(0, 0.12)
        elif m < 0.7:  # stacked above the target
            x, y = tgt[0] + rng.gauss(0, 0.12), tgt[1] + rng.gauss(0, 0.12)
        else:
            x, y = rng.uniform(-1.5, 1.5), rng.uniform(-1.5, 1.5)
        x = min(1.5, max(-1.5, x))
        y = min(1.5, max(-1.5, y))
        quads.append([x, y, z])
    # sometimes stack exactly on a line / reuse altitudes
    if n >= 2 and rng.random() < 0.15:
        a, b = rng.sample(range(n), 2)
        quads[b][0], quads[b][1] = quads[a][0], quads[a][1]
    if n >= 2 and rng.random() < 0.1:
        a, b = rng.sample(range(n), 2)
        quads[b][2] = quads[a][2]
    return {"quadrotors": quads, "target": tgt}


def edge_scenes():
    S = []
    # body exactly at the observed altitude (same z as observed quadrotor)
    S.append({"quadrotors": [[0.0, 0.0, 2.0], [0.1, 0.0, 2.0], [0.0, 0.0, 3.0]], "target": [0.0, 0.0]})
    S.append({"quadrotors": [[0.3, 0.2, 1.0], [0.3, 0.2, 1.0]], "target": [0.3, 0.2]})
    # body at the camera altitude of a quadrotor observer
    S.append({"quadrotors": [[0.0, 0.0, 3.0], [0.1, 0.0, 3.0], [0.5, 0.0, 1.0]], "target": [0.0, 0.0]})
    # two overlapping shadows (target under both)
    S.append({"quadrotors": [[0.0, 0.0, 2.0], [0.1, 0.0, 2.5]], "target": [0.05, 0.0]})
    S.append({"quadrotors": [[0.0, 0.0, 2.0], [0.0, 0.0, 2.0001], [0.0, 0.0, 3.0]], "target": [0.0, 0.0]})
    S.append({"quadrotors": [[0.0, 0.0, 2.0], [0.0, 0.0, 3.0]], "target": [0.0, 0.0]})
    S.append({"quadrotors": [[-0.1, 0.0, 2.0], [0.1, 0.0, 2.0], [0.0, 0.0, 1.5]], "target": [0.0, 0.0]})
    S.append({"quadrotors": [[-0.1, 0.05, 2.0], [0.1, -0.05, 2.0], [0.0, 0.0, 3.5]], "target": [0.0, 0.0]})
    # point exactly on the axis (observed directly under observer)
    S.append({"quadrotors": [[0.0, 0.0, 3.0]], "target": [0.0, 0.0]})
    S.append({"quadrotors": [[0.0, 0.0, 3.0], [0.0, 0.0, 1.0]], "target": [0.0, 0.0]})
    S.append({"quadrotors": [[0.4, -0.3, 3.0], [0.4, -0.3, 1.5]], "target": [0.4, -0.3]})
    # target far away
    S.append({"quadrotors": [[0.0, 0.0, 2.0]], "target": [100.0, -50.0]})
    S.append({"quadrotors": [[1.0, 1.0, 3.0], [0.5, 0.5, 2.0]], "target": [1e4, 1e4]})
    S.append({"quadrotors": [[0.0, 0.0, 1.0], [0.0, 0.0, 2.0]], "target": [-3.0, 0.0]})
    # shadow covering the whole footprint (V empty)
    S.append({"quadrotors": [[0.0, 0.0, 3.85]], "target": [0.0, 0.0]})
    S.append({"quadrotors": [[0.0, 0.0, 3.0], [0.0, 0.0, 2.95]], "target": [0.0, 0.0]})
    S.append({"quadrotors": [[0.0, 0.0, 3.0], [0.0, 0.0, 2.95]], "target": [0.2, 0.1]})
    S.append({"quadrotors": [[0.0, 0.0, 3.0], [0.0, 0.0, 2.95]], "target": [5.0, 0.1]})
    S.append({"quadrotors": [[0.0, 0.0, 3.0], [0.0, 0.0, 2.95], [0.0, 0.0, 0.5]], "target": [0.0, 0.0]})
    # depth limits exactly
    S.append({"quadrotors": [[0.0, 0.0, 3.0], [0.0, 0.0, 2.7], [0.0, 0.0, 1.0]], "target": [0.0, 0.0]})
    S.append({"quadrotors": [[0.5, 0.0, 1.0], [0.5, 0.0, 3.7]], "target": [0.0, 0.0]})
    # point on the footprint boundary
    S.append({"quadrotors": [[0.0, 0.0, 2.0], [2.0 * math.tan(math.radians(25)), 0.0, 0.0 + 1e-9]], "target": [0.0, 0.0]})
    # shadow edge exactly on the observed point
    S.append({"quadrotors": [[0.0, 0.0, 3.0], [0.15, 0.0, 1.5]], "target": [0.3, 0.0]})
    # observed below, observer lower (negative depth)
    S.append({"quadrotors": [[0.0, 0.0, 0.2], [0.0, 0.0, 3.9]], "target": [0.0, 0.0]})
    # six quadrotors all on the axis
    S.append({"quadrotors": [[0.0, 0.0, z] for z in (0.5, 1.0, 1.5, 2.0, 2.5, 3.0)], "target": [0.0, 0.0]})
    # shadows that touch along an edge
    S.append({"quadrotors": [[-0.15, 0.0, 2.0], [0.15, 0.0, 2.0]], "target": [0.0, 0.0]})
    S.append({"quadrotors": [[-0.15, 0.0, 2.0], [0.15, 0.0, 2.0]], "target": [0.0, 0.1]})
    # ring of shadows around point (point in a hole of union)
    S.append({"quadrotors": [[-0.2, 0.0, 2.0], [0.2, 0.0, 2.0], [0.0, 0.2, 2.0], [0.0, -0.2, 2.0]], "target": [0.0, 0.0]})
    S.append({"quadrotors": [[-0.2, -0.2, 2.0], [0.2, -0.2, 2.0], [-0.2, 0.2, 2.0], [0.2, 0.2, 2.0], [0.0, 0.0, 3.2]], "target": [0.0, 0.0]})
    return S


def compare(scene, label, stats, bad):
    ref = reference(scene)
    got = run_tool(scene)
    if set(ref) != set(got):
        bad.append((label, scene, "pair set differs", sorted(set(ref) ^ set(got))))
        return
    for key, r in ref.items():
        g = got[key]
        stats["pairs"] += 1
        dsd = abs(g["signed_distance_m"] - r["signed_distance_m"])
        dsd0 = abs(g["signed_distance_ignoring_occlusion_m"] - r["signed_distance_ignoring_occlusion_m"])
        dav = abs(g["availability"] - r["availability"])
        stats["sd"] = max(stats["sd"], dsd)
        stats["sd0"] = max(stats["sd0"], dsd0)
        stats["av"] = max(stats["av"], dav)
        vis_bad = bool(g["visible"]) != bool(r["visible"])
        stats["vis"] += int(vis_bad)
        if dsd > TOL_SD or dsd0 > TOL_SD or dav > TOL_AV or vis_bad:
            bad.append((label, scene, key, {"tool": g, "ref": r}))


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 2000
    seed = int(sys.argv[2]) if len(sys.argv) > 2 else 12345
    rng = random.Random(seed)
    stats = dict(scenes=0, pairs=0, sd=0.0, sd0=0.0, av=0.0, vis=0)
    bad = []
    for i, sc in enumerate(edge_scenes()):
        compare(sc, "edge%d" % i, stats, bad)
        stats["scenes"] += 1
    n_edge_pairs = stats["pairs"]
    for i in range(n):
        compare(random_scene(rng), "rand%d" % i, stats, bad)
        stats["scenes"] += 1
    print("scenes=%d pairs=%d (edge pairs %d)" % (stats["scenes"], stats["pairs"], n_edge_pairs))
    print("max|d sd|=%.3e  max|d sd_ignoring_occl|=%.3e  max|d availability|=%.3e  visible mismatches=%d"
          % (stats["sd"], stats["sd0"], stats["av"], stats["vis"]))
    print("disagreements beyond tolerance: %d" % len(bad))
    for b in bad[:40]:
        print(b[0], json.dumps(b[1]), b[2])
        if isinstance(b[3], dict):
            t, r = b[3]["tool"], b[3]["ref"]
            print("   tool sd=%r sd0=%r vis=%r av=%r" % (t["signed_distance_m"], t["signed_distance_ignoring_occlusion_m"], t["visible"], t["availability"]))
            print("   ref  sd=%r sd0=%r vis=%r av=%r" % (r["signed_distance_m"], r["signed_distance_ignoring_occlusion_m"], r["visible"], r["availability"]))
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
