"""``tplat sim``: run a scene faster than real time and write what the live nodes would publish.

Same simulator, same block size and the same CDR bytes as the live hardware and
camera nodes (:mod:`tplat_sim.outputs`), plus the ground truth. Written as a
rosbag2 MCAP bag with log time = publish time, in non-decreasing order. The
plant draw, the scene and the seeds go into the bag's custom data for
evaluation tools.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

from tplat_sensing.bag.writer import BagWriter
from tplat_sim.outputs import TOPICS, OrderedQueue, block_messages, full_topic
from tplat_sim.plant import SIM_EPOCH_NS, RigSimulator
from tplat_sim.scene import Scene

DEFAULT_NS = "tplat"
DEFAULT_BLOCK_SIZE = 20  # samples per AmplifierBlock: 2 ms at 10 kHz (measured trade-off: docs/design-notes.md sec. 6)


def run_info(sim: RigSimulator, ns: str, block_size: int) -> dict[str, Any]:
    """Custom data recorded with every simulated or live bag."""
    return {
        "scene": sim.scene.raw,
        "seed": sim.seed,
        "plant_seed": sim.plant_seed,
        "namespace": ns,
        "block_size": block_size,
        "epoch_ns": SIM_EPOCH_NS,
        "amplifier": asdict(sim.amp),
        "electrical": asdict(sim.elec),
        "adc": asdict(sim.adc),
        "camera": asdict(sim.cam),
        "fidelity": asdict(sim.fidelity),
        "raw_draw": sim.raw_draw,
    }


def simulate_to_bag(scene: Scene, out: str | Path, *, seed: int = 0, plant_seed: int = 1, ns: str = DEFAULT_NS,
                    block_size: int = DEFAULT_BLOCK_SIZE, overwrite: bool = False, progress: bool = False,
                    raw_draw: bool = False) -> dict[str, Any]:  # fmt: skip
    """Simulate ``scene`` and write the bag; returns a summary (counts, wall time, real-time factor)."""
    t_wall = time.perf_counter()
    sim = RigSimulator(scene, seed=seed, plant_seed=plant_seed, raw_draw=raw_draw)
    outputs = {"amplifier/samples"} if scene.needs_electrical else set()
    if scene.needs_camera:
        outputs |= {"camera/pose", "camera/dea_lengths"}
    if "ground_truth" in scene.outputs:
        outputs.add("ground_truth/state")
    queue = OrderedQueue()
    with BagWriter(out, overwrite=overwrite, atomic=True) as bag:  # a killed run leaves the old bag intact
        for rel in sorted(outputs):
            bag.add_topic(full_topic(ns, rel), TOPICS[rel][0], TOPICS[rel][1])
        bag.set_custom_data("plant", sim.plant_record)
        bag.set_custom_data("run", run_info(sim, ns, block_size))
        seq = 0
        last_report = time.perf_counter()
        while not sim.done:
            block = sim.step(block_size)
            for rel, stamp, pub, data in block_messages(sim, block, seq):
                queue.push(full_topic(ns, rel), stamp, pub, data)
            seq += 1
            now_ns = SIM_EPOCH_NS + int(round((block.k0 + block.n) / sim.adc.sample_rate * 1e9))
            for m in queue.pop_until(now_ns):
                bag.write(m.topic, m.publish_ns, m.data, m.publish_ns)
            if progress and time.perf_counter() - last_report > 1.0:
                last_report = time.perf_counter()
                print(f"\r  simulated {sim.time:6.1f} / {scene.duration:.1f} s", end="", file=sys.stderr, flush=True)
        for m in queue.drain():
            bag.write(m.topic, m.publish_ns, m.data, m.publish_ns)
        counts = bag.counts
    if progress:
        print("\r" + " " * 40 + "\r", end="", file=sys.stderr)
    wall = time.perf_counter() - t_wall
    return {"bag": str(out), "scene": scene.name, "fidelity": sim.fidelity.level, "duration_s": scene.duration,
            "seed": seed, "plant_seed": plant_seed,
            "blocks": seq, "messages": counts, "wall_s": wall, "real_time_factor": wall / scene.duration,
            "calls": dict(sim.calls), "plant": json.loads(json.dumps(sim.plant_record))}  # fmt: skip
