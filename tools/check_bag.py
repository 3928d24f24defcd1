#!/usr/bin/env python3
"""Check a bag of `occtrack run --bag BAG --out RUN` with an independent ROS 2 implementation.

`rosbags` (rosbag2 reader, CDR decoder, Jazzy's type store and RIHS01 hashes) and `mcap` (the
MCAP reference reader) read what occtrack wrote, and the script checks, against the run's own
`steps.csv`, `measurements.csv` and `summary.json` (docs/MODEL.md §18):

- metadata.yaml: every topic's type, message count and type hash; the hash is Jazzy's
  (`typestore.hash_rihs01`), and so is the hash of the schema the MCAP file carries, parsed
  from its text into a fresh type store;
- every message decodes as its type; stamps: a command at k·Δt, everything else at (k+1)·Δt,
  and at one instant the measurements, truth and estimates come before the command;
- truth, estimates and commands equal steps.csv's columns to the bit; every fused measurement
  is in the bag, in order, as measurements.csv has it (a fixed camera's fix minus its
  position, within 1e-12 m); covariances are symmetric positive semi-definite with the
  orientation's rows and columns zero.

Usage: python3 tools/check_bag.py BAG RUN
"""

import csv
import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from ruamel.yaml import YAML

SEPARATOR = "=" * 80


def fail(msg):
    print(f"check_bag: FAIL: {msg}")
    sys.exit(1)


def schema_hash(name, text):
    """RIHS01 of a ros2msg schema (definition, then MSG: sections), from a fresh type store."""
    store = get_typestore(Stores.EMPTY)
    parts = text.split(SEPARATOR + "\n")
    types = get_types_from_msg(parts[0], name)
    for part in parts[1:]:
        first, _, body = part.partition("\n")
        if not first.startswith("MSG: "):
            fail(f"schema of {name}: section without its MSG: line: {first!r}")
        pkg, _, leaf = first[5:].strip().partition("/")
        types.update(get_types_from_msg(body, f"{pkg}/msg/{leaf}"))
    store.register(types)
    return store.hash_rihs01(name)


def main():
    if len(sys.argv) != 3:
        print(__doc__)
        sys.exit(2)
    bag, run = Path(sys.argv[1]), Path(sys.argv[2])
    jazzy = get_typestore(Stores.ROS2_JAZZY)
    summary = json.loads((run / "summary.json").read_text())
    settings = summary["settings"]
    dt = settings["world"]["dt"]

    def at(k):
        """Whether a stamp (ns) is k·Δt rounded to the nanosecond."""
        return lambda ns: abs(ns - k * dt * 1e9) <= 0.5
    cameras = [c["position"] for c in settings["cameras"]]
    model = settings["sensor"].get("model", "position")
    n = summary["quadrotors"]

    meta = YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    if meta["version"] != 9 or meta["storage_identifier"] != "mcap":
        fail(f"metadata.yaml: version {meta['version']}, storage {meta['storage_identifier']}")
    declared = {}
    for t in meta["topics_with_message_count"]:
        tm = t["topic_metadata"]
        expected = jazzy.hash_rihs01(tm["type"])
        if tm["type_description_hash"] != expected:
            fail(f"{tm['name']}: type hash {tm['type_description_hash']}, Jazzy's is {expected}")
        declared[tm["name"]] = (tm["type"], t["message_count"])

    # The MCAP file as the reference reader sees it: schemas, and the messages in file order.
    (mcap_file,) = [bag / p for p in meta["relative_file_paths"]]
    with open(mcap_file, "rb") as f:
        reader = make_reader(f)
        if reader.get_header().profile != "ros2":
            fail(f"MCAP profile {reader.get_header().profile!r}, not ros2")
        s = reader.get_summary()
        for schema in s.schemas.values():
            if schema.encoding != "ros2msg":
                fail(f"schema {schema.name}: encoding {schema.encoding}")
            got, want = schema_hash(schema.name, schema.data.decode()), jazzy.hash_rihs01(schema.name)
            if got != want:
                fail(f"schema {schema.name}: its text hashes to {got}, Jazzy's definition to {want}")
        order = [(ch.topic, m.log_time) for _, ch, m in reader.iter_messages(log_time_order=False)]
    print(f"check_bag: {len(s.schemas)} schemas and {len(declared)} topic types hash as Jazzy's")

    # File order: stamps never decrease, and at one stamp every command comes last.
    for (ta, a), (tb, b) in zip(order, order[1:]):
        if b < a or (a == b and ta.endswith("/cmd_vel") and not tb.endswith("/cmd_vel")):
            fail(f"{tb} at {b} ns follows {ta} at {a} ns")

    msgs = defaultdict(list)
    with Reader(bag) as r:
        for c, t, raw in r.messages():
            m = jazzy.deserialize_cdr(raw, c.msgtype)
            # A MarkerArray has no header of its own: its markers carry the stamp.
            header = m.header if hasattr(m, "header") else m.markers[0].header
            stamp = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
            if stamp != t:
                fail(f"{c.topic}: header stamp {stamp} ns, log time {t} ns")
            msgs[c.topic].append(m)
    for topic, (ty, count) in declared.items():
        if len(msgs[topic]) != count:
            fail(f"{topic}: metadata says {count} messages, the file has {len(msgs[topic])}")

    steps = list(csv.DictReader(open(run / "steps.csv")))
    k = len(steps)

    def stamp(m):
        return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec

    def same(a, b, what):
        if not a == float(b):  # NaN never equals
            fail(f"{what}: bag {a!r}, csv {b}")

    def check_cov(c, dims, what):
        for i in range(6):
            for j in range(6):
                if c[6 * i + j] != c[6 * j + i]:
                    fail(f"{what}: covariance not symmetric at ({i}, {j})")
                if (i >= dims or j >= dims) and c[6 * i + j] != 0.0:
                    fail(f"{what}: covariance ({i}, {j}) = {c[6 * i + j]}, expected 0")
        # Positive semi-definite: the position block's eigenvalues (numpy), none below
        # rounding of its largest.
        eig = numpy.linalg.eigvalsh(numpy.array([[c[6 * i + j] for j in range(dims)] for i in range(dims)]))
        if not (numpy.all(numpy.isfinite(eig)) and eig.min() >= -1e-12 * max(1.0, abs(eig).max())):
            fail(f"{what}: covariance not positive semi-definite (eigenvalues {eig})")

    for i in range(n):
        truth, est, cmd = (msgs[f"/occtrack/quadrotor{i}/{x}"] for x in ("truth", "estimate", "cmd_vel"))
        if not (len(truth) == len(est) == len(cmd) == k):
            fail(f"quadrotor{i}: {len(truth)} / {len(est)} / {len(cmd)} messages for {k} steps")
        for row, t, e, u in zip(steps, truth, est, cmd):
            step = int(row["step"])
            if not (at(step)(stamp(u)) and at(step + 1)(stamp(t)) and at(step + 1)(stamp(e))):
                fail(f"quadrotor{i} step {step}: stamps {stamp(u)}, {stamp(t)}, {stamp(e)}")
            for a, axis in enumerate("xyz"):
                same(getattr(t.pose.position, axis), row[f"q{i}_true_{axis}_m"], f"quadrotor{i} truth {axis}, step {step}")
                same(getattr(e.pose.pose.position, axis), row[f"q{i}_est_{axis}_m"], f"quadrotor{i} estimate {axis}, step {step}")
                same(getattr(u.twist.linear, axis), row[f"q{i}_u_{axis}_mps"], f"quadrotor{i} command {axis}, step {step}")
            check_cov(e.pose.covariance, 3, f"quadrotor{i} step {step}")

    targets = summary.get("targets")
    m = len(targets) if targets else 1
    for j in range(m):
        name, col = ("target", ("target_x_m", "target_y_m", "estimate_x_m", "estimate_y_m")) if m == 1 else (
            f"target{j}",
            (f"target{j}_x_m", f"target{j}_y_m", f"target{j}_est_x_m", f"target{j}_est_y_m"),
        )
        truth, est = msgs[f"/occtrack/{name}/truth"], msgs[f"/occtrack/{name}/estimate"]
        if not (len(truth) == len(est) == k):
            fail(f"{name}: {len(truth)} / {len(est)} messages for {k} steps")
        for row, t, e in zip(steps, truth, est):
            step = int(row["step"])
            same(t.pose.position.x, row[col[0]], f"{name} truth x, step {step}")
            same(t.pose.position.y, row[col[1]], f"{name} truth y, step {step}")
            same(e.pose.pose.position.x, row[col[2]], f"{name} estimate x, step {step}")
            same(e.pose.pose.position.y, row[col[3]], f"{name} estimate y, step {step}")
            if t.pose.position.z != 0.0 or e.pose.pose.position.z != 0.0:
                fail(f"{name} step {step}: z is not 0")
            check_cov(e.pose.covariance, 2, f"{name} step {step}")

    # The 3D scene: one MarkerArray per step, bodies at the truth, the targets at theirs.
    scenes = msgs["/occtrack/markers"]
    if len(scenes) != k:
        fail(f"/occtrack/markers: {len(scenes)} messages for {k} steps")
    for row, scene in zip(steps, scenes):
        step = int(row["step"])
        if not all(at(step + 1)(stamp(mk)) for mk in scene.markers):
            fail(f"/occtrack/markers step {step}: a marker is not stamped at the step's end")
        by_ns = defaultdict(list)
        for mk in scene.markers:
            by_ns[mk.ns].append(mk)
        counts = {ns: len(by_ns[ns]) for ns in ("bodies", "estimates", "quadrotor_cameras", "cameras", "targets", "target_estimates")}
        if counts != {"bodies": n, "estimates": n, "quadrotor_cameras": n, "cameras": len(cameras), "targets": m, "target_estimates": m}:
            fail(f"/occtrack/markers step {step}: markers per namespace {counts}")
        for i, body in enumerate(by_ns["bodies"]):
            for axis in "xyz":
                same(getattr(body.pose.position, axis), row[f"q{i}_true_{axis}_m"], f"marker of quadrotor{i}'s body, step {step}")
        tx = "target_x_m" if m == 1 else "target0_x_m"
        same(by_ns["targets"][0].pose.position.x, row[tx], f"marker of the target, step {step}")

    # Measurements: every fused row of measurements.csv, in order per topic.
    def name_of(entity):
        kind, _, idx = entity.partition(":")
        if kind == "target":
            return "target" if m == 1 else f"target{idx}"
        return f"{kind}{idx}"

    rows = list(csv.DictReader(open(run / "measurements.csv")))
    expected = defaultdict(list)
    for row in rows:
        if row["observed"] == "none":  # an unlabelled detection taken for clutter: not fused
            continue
        expected[f"/occtrack/{name_of(row['observer'])}/sees/{name_of(row['observed'])}"].append(row)
    seen = sum(len(v) for t, v in msgs.items() if "/sees/" in t)
    want = sum(len(v) for v in expected.values())
    if seen != want:
        fail(f"{seen} measurements in the bag, {want} fused in measurements.csv")
    worst = 0.0
    for topic, exp in expected.items():
        got = msgs[topic]
        if len(got) != len(exp):
            fail(f"{topic}: {len(got)} messages, measurements.csv has {len(exp)}")
        for g, row in zip(got, exp):
            step = int(row["step"])
            if not at(step + 1)(stamp(g)):
                fail(f"{topic} step {step}: stamp {stamp(g)}")
            observer = row["observer"]
            if model == "position":
                z = [float(row[f"z_{a}_m"]) for a in "xyz"]
                if observer.startswith("camera:"):
                    c = cameras[int(observer.split(":")[1])]
                    z = [z[a] - c[a] for a in range(3)]
                frame = name_of(observer)
            else:
                z = [float(row["u_px"]), float(row["v_px"]), float(row["depth_m"]) if model == "pixel-depth" else 0.0]
                frame = f"{name_of(observer)}/image"
            if g.header.frame_id != frame:
                fail(f"{topic} step {step}: frame {g.header.frame_id!r}, expected {frame!r}")
            p = (g.point.x, g.point.y, g.point.z)
            for a, b in zip(p, z):
                if not abs(a - b) <= 1e-12:  # NaN fails too
                    fail(f"{topic} step {step}: point {p}, measurements.csv {z}")
                worst = max(worst, abs(a - b))
    if not worst <= 1e-12:
        fail(f"measurements differ from measurements.csv by up to {worst:.3e}")
    print(
        f"check_bag: {sum(len(v) for v in msgs.values())} messages on {len(msgs)} topics match the run "
        f"({k} steps, {n} quadrotors, {m} target(s), {want} measurements, largest difference {worst:.1e})"
    )


if __name__ == "__main__":
    main()
