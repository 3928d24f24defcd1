#!/usr/bin/env python3
"""A bag written by another tool replays to the run's estimates (docs/MODEL.md §18.1).

From a run's `steps.csv` (the executed commands) and `measurements.csv` (every fused
measurement), `rosbags` (an independent rosbag2 writer and CDR encoder) writes a bag with the
topics of MODEL.md §18 and no truth: `cmd_vel` at k·Δt, one `PointStamped` per measurement at
(k+1)·Δt in its observer's frame (a fixed camera's fix minus the camera's position). Then
`occtrack replay --bag` runs the filter on it, and its estimates must equal the run's to
1e-9 m.

Usage: python3 tools/bag_roundtrip.py RUN WORKDIR [OCCTRACK_BINARY] [-- SCENARIO FLAGS...]
(the flags, e.g. `--set sensor.model=pixel`, are passed to `occtrack replay`).
"""

import csv
import json
import subprocess
import sys
from pathlib import Path

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore


def main():
    args = sys.argv[1:]
    flags = []
    if "--" in args:
        flags = args[args.index("--") + 1 :]
        args = args[: args.index("--")]
    if len(args) not in (2, 3):
        print(__doc__)
        sys.exit(2)
    run, work = Path(args[0]), Path(args[1])
    binary = args[2] if len(args) == 3 else "target/release/occtrack"
    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Vec3, Twist, TwistStamped = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Twist"], T["geometry_msgs/msg/TwistStamped"]
    Point, PointStamped = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/PointStamped"]

    summary = json.loads((run / "summary.json").read_text())
    settings = summary["settings"]
    dt = settings["world"]["dt"]
    cameras = [c["position"] for c in settings["cameras"]]
    model = settings["sensor"].get("model", "position")
    n = summary["quadrotors"]
    targets = summary.get("targets")
    m = len(targets) if targets else 1
    steps = list(csv.DictReader(open(run / "steps.csv")))
    rows = [r for r in csv.DictReader(open(run / "measurements.csv")) if r["observed"] != "none"]

    def stamp(k):
        ns = round(k * dt * 1e9)
        return ns, Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id="world")

    def name(entity):
        kind, _, idx = entity.partition(":")
        return ("target" if m == 1 else f"target{idx}") if kind == "target" else f"{kind}{idx}"

    work.mkdir(parents=True, exist_ok=True)
    bag = work / "written-by-rosbags"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        cmd = [w.add_connection(f"/occtrack/quadrotor{i}/cmd_vel", TwistStamped.__msgtype__, typestore=ts) for i in range(n)]
        sees = {}
        by_step = {}
        for r in rows:
            by_step.setdefault(int(r["step"]), []).append(r)
        for row in steps:
            k = int(row["step"])
            ns, header = stamp(k)
            for i in range(n):
                u = Vec3(x=float(row[f"q{i}_u_x_mps"]), y=float(row[f"q{i}_u_y_mps"]), z=float(row[f"q{i}_u_z_mps"]))
                msg = TwistStamped(header=header, twist=Twist(linear=u, angular=Vec3(x=0.0, y=0.0, z=0.0)))
                w.write(cmd[i], ns, ts.serialize_cdr(msg, TwistStamped.__msgtype__))
            ns, _ = stamp(k + 1)
            for r in by_step.get(k, []):
                observer = name(r["observer"])
                topic = f"/occtrack/{observer}/sees/{name(r['observed'])}"
                if topic not in sees:
                    sees[topic] = w.add_connection(topic, PointStamped.__msgtype__, typestore=ts)
                if model == "position":
                    z = [float(r[f"z_{a}_m"]) for a in "xyz"]
                    if r["observer"].startswith("camera:"):
                        c = cameras[int(r["observer"].split(":")[1])]
                        z = [z[a] - c[a] for a in range(3)]
                    frame = observer
                else:
                    z = [float(r["u_px"]), float(r["v_px"]), float(r["depth_m"]) if model == "pixel-depth" else 0.0]
                    frame = f"{observer}/image"
                h = Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=frame)
                msg = PointStamped(header=h, point=Point(x=z[0], y=z[1], z=z[2]))
                w.write(sees[topic], ns, ts.serialize_cdr(msg, PointStamped.__msgtype__))

    out = work / "replay"
    # The flight's seed (a random walk's initial velocity depends on it) and team.
    flags = ["--set", f"simulation.seed={summary['seed']}", "--quadrotors", str(n), *flags]
    if m > 1:
        flags += ["--targets", str(m)]
    subprocess.run([binary, "replay", "--bag", str(bag), "--out", str(out), "--force", *flags], check=True)
    replay_summary = json.loads((out / "summary.json").read_text())
    if replay_summary["unused_measurements"] != 0 or replay_summary["fused_measurements"] != len(rows):
        print(f"bag_roundtrip: FAIL: the replay fused {replay_summary['fused_measurements']} of {len(rows)} measurements")
        sys.exit(1)
    replayed = list(csv.DictReader(open(out / "steps.csv")))
    if len(replayed) != len(steps):
        print(f"bag_roundtrip: FAIL: {len(replayed)} replayed steps, the run has {len(steps)}")
        sys.exit(1)
    cols = [f"q{i}_est_{a}_m" for i in range(n) for a in "xyz"]
    cols += ["estimate_x_m", "estimate_y_m"] if m == 1 else [f"target{j}_est_{a}_m" for j in range(m) for a in "xy"]
    gaps = [abs(float(a[c]) - float(b[c])) for a, b in zip(steps, replayed) for c in cols]
    worst = max(gaps)
    if not all(g <= 1e-9 for g in gaps):  # NaN fails too
        print(f"bag_roundtrip: FAIL: the replay of the rosbags bag is off the run by {worst:.3e} m")
        sys.exit(1)
    if any(r["error_m" if m == 1 else "target0_error_m"] != "" for r in replayed):
        print("bag_roundtrip: FAIL: error cells filled although the bag has no truth")
        sys.exit(1)
    print(
        f"bag_roundtrip: the rosbags bag ({len(steps)} steps, {len(rows)} measurements) replays to the run's "
        f"estimates within {worst:.1e} m"
    )


if __name__ == "__main__":
    main()
