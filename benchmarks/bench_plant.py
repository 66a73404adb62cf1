"""Cost of the simulated rig per block and its real-time factor, for several block sizes.

usage: python benchmarks/bench_plant.py [--scene sine] [--seconds 5]
Measures the pure-Python core (RigSimulator.step + CDR encoding of its messages),
side by side for each block size in one run; ROS publishing is not included.
"""

from __future__ import annotations

import argparse
import time

from tplat_sim.outputs import block_messages
from tplat_sim.plant import RigSimulator
from tplat_sim.scene import load_scene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="sine")
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    scene = load_scene(args.scene)
    print(f"scene {args.scene}, {args.seconds:.0f} s of data per block size")
    print(f"  {'block':>6s} {'us/block':>9s} {'sim us':>8s} {'encode us':>10s} {'CPU share at real time':>23s}")
    for n in (10, 20, 50, 100, 200):
        sim = RigSimulator(scene)
        sim.step(n)  # compile / load kernels
        t_sim = t_enc = 0.0
        k = 0
        while sim.time < args.seconds:
            t0 = time.perf_counter()
            b = sim.step(n)
            t1 = time.perf_counter()
            for _ in block_messages(sim, b, k):
                pass
            t_enc += time.perf_counter() - t1
            t_sim += t1 - t0
            k += 1
        total = t_sim + t_enc
        print(
            f"  {n:6d} {total / k * 1e6:9.1f} {t_sim / k * 1e6:8.1f} {t_enc / k * 1e6:10.1f} {100 * total / args.seconds:22.1f} %"
        )


if __name__ == "__main__":
    main()
