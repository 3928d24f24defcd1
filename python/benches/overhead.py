"""The Python bindings' overhead on run_episode: the call's wall time against the Rust
episode's own (``episode_seconds``), over several seeds (README "From Python").

    python3 python/benches/overhead.py [--steps 400] [--repeats 9]
"""

import argparse
import statistics
import time

import occtrack


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args()
    s = occtrack.Scenario()
    over = []
    for seed in range(args.repeats):
        t = time.perf_counter()
        r = occtrack.run_episode(s, seed=seed, steps=args.steps, timing=False)
        wall = time.perf_counter() - t
        over.append((wall - r["episode_seconds"]) / r["episode_seconds"])
        print(f"seed {seed}: call {wall:.4f} s, episode {r['episode_seconds']:.4f} s")
    print(f"overhead: median {100 * statistics.median(over):.3f} %, max {100 * max(over):.3f} %")


if __name__ == "__main__":
    main()
