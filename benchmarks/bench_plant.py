"""Cost of the simulated rig: per block for several block sizes (the live node), and ``tplat sim``'s bag path.

usage: python benchmarks/bench_plant.py [--scene sine] [--seconds 5] [--bag-seconds 30]
Part 1 measures the pure-Python core of the live hardware node (RigSimulator.step + CDR encoding
of its messages), side by side for each block size in one run; ROS publishing is not included. With
live commands the node steps block by block (as measured); in scene mode it simulates and
bulk-encodes SCENE_BATCH_S of blocks at once (``messages_per_block``; the last column, same blocks).
Part 2 writes the same bag three ways in one run: block by block with 100 us mechanics steps and
one message at a time (tplat sim before the batch path), the batch path on 100 us steps, and the
batch path on the default 0.5 ms grid (tplat sim now); each after a warm-up, plant build excluded.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from tplat_sim.offline import simulate_per_block, simulate_to_bag
from tplat_sim.outputs import SCENE_BATCH_S, block_messages, messages_per_block
from tplat_sim.plant import RigSimulator
from tplat_sim.scene import load_scene


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="sine")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--bag-seconds", type=float, default=30.0)
    args = ap.parse_args()
    scene = load_scene(args.scene)
    print(f"scene {args.scene}, {args.seconds:.0f} s of data per block size")
    print(f"  {'block':>6s} {'us/block':>9s} {'sim us':>8s} {'encode us':>10s} {'CPU share at real time':>23s}"
          f" {'scene mode us/block':>20s} {'ratio':>6s}")  # fmt: skip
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
        batched = scene_mode(scene, n, args.seconds)
        print(
            f"  {n:6d} {total / k * 1e6:9.1f} {t_sim / k * 1e6:8.1f} {t_enc / k * 1e6:10.1f} {100 * total / args.seconds:22.1f} %"
            f" {batched * 1e6:20.1f} {batched / (total / k):6.2f}"
        )

    bag_path(scene, args.bag_seconds)


def scene_mode(scene, n: int, seconds: float) -> float:
    """Seconds per block of the hardware node's scene mode: SCENE_BATCH_S of blocks simulated and encoded at once."""
    sim = RigSimulator(scene)
    count = max(1, int(round(SCENE_BATCH_S * sim.adc.sample_rate / n)))
    messages_per_block(sim, sim.step_blocks(count, n), 0)  # compile / load kernels
    t0, k = time.perf_counter(), 0
    while sim.time < seconds:
        messages_per_block(sim, sim.step_blocks(count, n), k)
        k += count
    return (time.perf_counter() - t0) / k


def bag_path(scene, seconds: float) -> None:
    """``tplat sim``'s bag: per block and message against the batch path, side by side."""
    sc = scene.with_duration(seconds)
    RigSimulator(sc)  # the plant build (memoised per process), not part of either figure
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        simulate_per_block(sc.with_duration(0.5), out / "w1", mechanics_substeps=1)  # compile / load kernels
        simulate_to_bag(sc.with_duration(0.5), out / "w2")
        walls = {
            "per block, 100 us steps": simulate_per_block(sc, out / "a", mechanics_substeps=1),
            "batched, 100 us steps": simulate_to_bag(sc, out / "b", mechanics_substeps=1)["wall_s"],
            "batched, 0.5 ms grid (default)": simulate_to_bag(sc, out / "c")["wall_s"],
        }
    base = walls["per block, 100 us steps"]
    print(f"tplat sim's bag path, {seconds:.0f} s of {scene.name} (amplifier, camera, ground truth):")
    print(f"  {'path':32s} {'wall s':>7s} {'x real time':>12s} {'speed-up':>9s}")
    for name, wall in walls.items():
        print(f"  {name:32s} {wall:7.2f} {seconds / wall:12.1f} {base / wall:8.1f}x")


if __name__ == "__main__":
    main()
