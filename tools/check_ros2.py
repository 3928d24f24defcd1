#!/usr/bin/env python3
"""`occtrack ros2` seen by a client that is not ours (docs/MODEL.md §18.2; run in CI).

Starts the simulator (`occtrack ros2 --sim`, the Zenoh router on a loopback port), subscribes
with eclipse-zenoh to every key of ROS domain 0, starts the tracker, and checks what a ROS 2
node on rmw_zenoh would rely on:

- every data key is `0/<topic>/<pkg>::msg::dds_::<Name>_/<RIHS01 hash>` and the hash is the one
  `rosbags`' Jazzy typestore computes for that type;
- every payload decodes with `rosbags`' CDR deserializer as that type;
- every sample carries rmw_zenoh's 33-byte attachment: sequence numbers 1, 2, 3, … per
  publisher (for `/clock`, consecutive from the first this client heard), a source time of now, and a GID equal to the XXH3-128 of the publisher's liveliness
  token (which must be among the tokens the graph shows);
- the liveliness tokens (`@ros2_lv/…`) of both nodes, of the `/cf0/cmd_vel` publisher and of the
  tracker's subscriptions have rmw_zenoh's format, with ROS 2's default QoS;
- every robot's command, velocity, truth and estimate topic carries one message per step, the
  last step's included;
- the `/cf{i}/cmd_vel` twists received equal the commands in the tracker's steps.csv.

Usage: check_ros2.py OCCTRACK_BINARY WORK_DIR [--steps N] [--port P]
"""

import argparse
import csv
import re
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

import xxhash
import zenoh
from rosbags.typesys import Stores, get_typestore

TOKEN = re.compile(
    r"^@ros2_lv/(?P<domain>\d+)/(?P<zid>[0-9a-f]+)/(?P<nid>\d+)/(?P<eid>\d+)/(?P<kind>NN|MP|MS|SS|SC)"
    r"/(?P<enclave>[^/]+)/(?P<ns>[^/]+)/(?P<node>[A-Za-z_][A-Za-z0-9_]*)"
    r"(?:/(?P<topic>%[^/]+)/(?P<type>[a-z0-9_]+::msg::dds_::[A-Za-z0-9]+_)/(?P<hash>RIHS01_[0-9a-f]{64})"
    r"/(?P<qos>[^/]*))?$"
)
DEFAULT_QOS = "::,10:,:,:,,"


def fail(message: str) -> None:
    print(f"check_ros2: FAIL: {message}", file=sys.stderr)
    sys.exit(1)


def ros_type(dds: str) -> str:
    package, _, rest = dds.partition("::msg::dds_::")
    return f"{package}/msg/{rest.rstrip('_')}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("binary")
    ap.add_argument("work")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--port", type=int, default=7463)
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    endpoint = f"tcp/127.0.0.1:{args.port}"
    store = get_typestore(Stores.ROS2_JAZZY)

    common = ["--steps", str(args.steps), "--domain", "0", "--timeout", "60"]
    sim = subprocess.Popen([args.binary, "ros2", "--sim", "--router", endpoint, *common,
                            "--out", str(work / "sim"), "--force"])
    time.sleep(1.0)

    samples = []  # (key, payload bytes, attachment bytes or None)

    def on_sample(s):
        att = s.attachment
        samples.append((str(s.key_expr), s.payload.to_bytes(), None if att is None else att.to_bytes()))

    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("connect/endpoints", f'["{endpoint}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    sub = session.declare_subscriber("0/**", on_sample)
    tokens = set()
    live = session.liveliness().declare_subscriber("@ros2_lv/**", lambda s: tokens.add(str(s.key_expr)),
                                                   history=True)
    time.sleep(0.5)
    tracker = subprocess.run([args.binary, "ros2", "--connect", endpoint, *common,
                              "--out", str(work / "tracker"), "--force"], check=False)
    if tracker.returncode != 0:
        sim.kill()
        fail(f"the tracker exited with {tracker.returncode}")
    if sim.wait(timeout=120) != 0:
        fail("the simulator failed")
    time.sleep(0.5)
    sub.undeclare()
    live.undeclare()
    session.close()

    # Keys, hashes and payloads.
    by_type = defaultdict(int)
    per_key = defaultdict(list)
    for key, payload, att in samples:
        parts = key.split("/")
        if len(parts) < 4 or parts[0] != "0":
            fail(f"key {key}: not <domain>/<topic>/<type>/<hash>")
        dds, digest = parts[-2], parts[-1]
        name = ros_type(dds)
        want = store.hash_rihs01(name)
        if digest != want:
            fail(f"key {key}: hash {digest}, rosbags computes {want} for {name}")
        store.deserialize_cdr(payload, name)  # raises if the payload is not that type
        by_type[name] += 1
        if att is None or len(att) != 33 or att[16] != 16:
            fail(f"key {key}: no rmw_zenoh attachment (33 bytes, the GID's length 16 at byte 16)")
        seq = int.from_bytes(att[:8], "little", signed=True)
        when = int.from_bytes(att[8:16], "little", signed=True)
        if abs(when - time.time_ns()) > 600 * 10**9:
            fail(f"key {key}: source time {when} ns is not now")
        per_key[key].append((seq, att[17:]))
    for t in ("rosgraph_msgs/msg/Clock", "geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped",
              "geometry_msgs/msg/PointStamped", "geometry_msgs/msg/PoseStamped",
              "geometry_msgs/msg/PoseWithCovarianceStamped", "visualization_msgs/msg/MarkerArray"):
        if by_type[t] == 0:
            fail(f"no {t} message seen")

    for key, seen in per_key.items():
        per_step = ("::TwistStamped_/", "::PoseStamped_/", "::PoseWithCovarianceStamped_/", "::Twist_/",
                    "::MarkerArray_/")
        if any(t in key for t in per_step) and len(seen) != args.steps:
            fail(f"key {key}: {len(seen)} messages, one per step expected ({args.steps})")

    # Tokens.
    parsed = {}
    for t in tokens:
        m = TOKEN.match(t)
        if not m:
            fail(f"liveliness token {t} does not have rmw_zenoh's format")
        parsed[t] = m
    nodes = {m["node"] for m in parsed.values() if m["kind"] == "NN"}
    if not {"occtrack_tracker", "occtrack_simulator"} <= nodes:
        fail(f"node tokens {sorted(nodes)}: expected occtrack_tracker and occtrack_simulator")
    for m in parsed.values():
        if m["kind"] == "NN" and (m["nid"] != m["eid"] or m["enclave"] != "%" or m["ns"] != "%"):
            fail(f"node token {m.string}: node id twice, empty enclave and root namespace as %")
        if m["kind"] in ("MP", "MS") and m["qos"] != DEFAULT_QOS:
            fail(f"token {m.string}: QoS {m['qos']}, expected ROS 2's default {DEFAULT_QOS}")
    cmd = [t for t, m in parsed.items() if m["kind"] == "MP" and m["topic"] == "%cf0%cmd_vel"]
    if len(cmd) != 1 or parsed[cmd[0]]["type"] != "geometry_msgs::msg::dds_::Twist_" \
            or parsed[cmd[0]]["node"] != "occtrack_tracker":
        fail(f"publisher tokens of /cf0/cmd_vel: {cmd}")
    if parsed[cmd[0]]["hash"] != store.hash_rihs01("geometry_msgs/msg/Twist"):
        fail("the /cf0/cmd_vel token's type hash is not Twist's")
    subs = [m for m in parsed.values() if m["kind"] == "MS" and m["topic"] == "%clock"]
    if not subs:
        fail("no subscription token for /clock")

    # Sequence numbers and GIDs: each publisher's GID is XXH3-128 of one of its tokens.
    gids = {}
    for t, m in parsed.items():
        if m["kind"] == "MP":
            h = xxhash.xxh3_128_intdigest(t.encode())
            gids[(h & (2**64 - 1)).to_bytes(8, "little") + (h >> 64).to_bytes(8, "little")] = t
    for key, seen in per_key.items():
        seqs = [s for s, _ in seen]
        # /clock = 0 is repeated until the tracker answers, before this client listened.
        first = seqs[0] if key.startswith("0/clock/") else 1
        if seqs != list(range(first, first + len(seqs))):
            fail(f"key {key}: sequence numbers {seqs[:5]}…, expected {first}, {first + 1}, …")
        gid = seen[0][1]
        if any(g != gid for _, g in seen):
            fail(f"key {key}: the GID changes")
        token = gids.get(gid)
        if token is None:
            fail(f"key {key}: GID {gid.hex()} is the XXH3-128 of no publisher token in the graph")
        m = parsed[token]
        if "/".join(key.split("/")[1:-2]) != m["topic"].replace("%", "/").lstrip("/"):
            fail(f"key {key}: GID of the token of {m['topic']}")

    # The commands on the wire are the tracker's.
    rows = list(csv.DictReader(open(work / "tracker" / "steps.csv")))
    quads = sum(1 for c in rows[0] if re.fullmatch(r"q\d+_u_x_mps", c))
    for i in range(quads):
        key = next((k for k in per_key if k.startswith(f"0/cf{i}/cmd_vel/")), None)
        if key is None:
            fail(f"no /cf{i}/cmd_vel message seen")
        twists = [store.deserialize_cdr(p, "geometry_msgs/msg/Twist") for k, p, _ in samples if k == key]
        if len(twists) != len(rows):
            fail(f"/cf{i}/cmd_vel: {len(twists)} messages, {len(rows)} steps in steps.csv")
        for r, tw in zip(rows, twists):
            got = (tw.linear.x, tw.linear.y, tw.linear.z)
            want = tuple(float(r[f"q{i}_u_{a}_mps"]) for a in "xyz")
            if got != want:
                fail(f"/cf{i}/cmd_vel at step {r['step']}: {got}, steps.csv has {want}")
    print(f"check_ros2: ok: {len(samples)} samples on {len(per_key)} keys "
          f"({', '.join(f'{n} {t}' for t, n in sorted(by_type.items()))}), {len(tokens)} liveliness tokens, "
          f"{quads} robots' commands equal to steps.csv over {len(rows)} steps")


if __name__ == "__main__":
    main()
