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

import numpy as np

from tplat_sensing.bag.writer import BagWriter
from tplat_sim.outputs import TIE_RANK, TOPICS, MessageGroup, OrderedQueue, batch_messages, block_messages, full_topic
from tplat_sim.plant import MECHANICS_SUBSTEPS, SIM_EPOCH_NS, RigSimulator
from tplat_sim.scene import Scene

DEFAULT_NS = "tplat"
DEFAULT_BLOCK_SIZE = 20  # samples per AmplifierBlock: 2 ms at 10 kHz (measured trade-off: docs/design-notes.md sec. 6)
BATCH_S = 0.5  # [s] of samples simulated, encoded and written per batch (docs/design-notes.md sec. 18)


class _Outbox:
    """Messages not yet due, released in publish order; ties as the per-block path orders them (TIE_RANK)."""

    def __init__(self, topics: list[str]) -> None:
        self.topics = topics
        self._index = {t: i for i, t in enumerate(topics)}
        self._rank = np.array([TIE_RANK[t] for t in topics])
        self._parts: list[tuple[np.ndarray, ...]] = []
        self._data: list[np.ndarray] = []
        self._size = 0

    def add(self, g: MessageGroup) -> None:
        k, width = g.payload.shape
        self._parts.append((np.full(k, self._index[g.topic]), g.stamp_ns, g.publish_ns,
                            self._size + width * np.arange(k, dtype=np.int64), np.full(k, width, np.int64)))  # fmt: skip
        self._data.append(g.payload.reshape(-1))
        self._size += k * width

    def add_message(self, topic: str, stamp_ns: int, publish_ns: int, data: bytes) -> None:
        self.add(
            MessageGroup(topic, np.array([stamp_ns]), np.array([publish_ns]), np.frombuffer(data, np.uint8)[None, :])
        )

    def release(self, bag: BagWriter, ns: str, until_ns: int | None) -> None:
        """Write every message due by ``until_ns`` (all: None) in order; keep the rest."""
        if not self._parts:
            return
        tidx, stamp, pub, off, ln = (np.concatenate(c) for c in zip(*self._parts, strict=True))
        data = np.concatenate(self._data) if self._data else np.zeros(0, np.uint8)
        order = np.lexsort((stamp, self._rank[tidx], pub))
        due = order if until_ns is None else order[pub[order] <= until_ns]
        bag.write_many([full_topic(ns, t) for t in self.topics], tidx[due], pub[due], pub[due],
                       data if len(data) else np.zeros(1, np.uint8), off[due], ln[due])  # fmt: skip
        keep = np.setdiff1d(order, due, assume_unique=True)
        keep = keep[np.argsort(pub[keep], kind="stable")]
        self._parts, self._data, self._size = [], [], 0
        for i in keep:
            a = int(off[i])
            self.add_message(self.topics[tidx[i]], int(stamp[i]), int(pub[i]), data[a : a + int(ln[i])].tobytes())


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


def _outputs(scene: Scene) -> set[str]:
    outputs = {"amplifier/samples"} if scene.needs_electrical else set()
    if scene.needs_camera:
        outputs |= {"camera/pose", "camera/dea_lengths"}
    if "ground_truth" in scene.outputs:
        outputs.add("ground_truth/state")
    return outputs


def simulate_to_bag(scene: Scene, out: str | Path, *, seed: int = 0, plant_seed: int = 1, ns: str = DEFAULT_NS,
                    block_size: int = DEFAULT_BLOCK_SIZE, overwrite: bool = False, progress: bool = False,
                    raw_draw: bool = False, mechanics_substeps: int = MECHANICS_SUBSTEPS) -> dict[str, Any]:  # fmt: skip
    """Simulate ``scene`` and write the bag; returns a summary (counts, wall time, real-time factor).

    Batches of ``BATCH_S`` are simulated (:meth:`RigSimulator.step_blocks`), bulk-encoded
    (:func:`~tplat_sim.outputs.batch_messages`) and written in one call each: the bytes of
    :func:`simulate_per_block`, several times faster.
    """
    t_wall = time.perf_counter()
    sim = RigSimulator(
        scene, seed=seed, plant_seed=plant_seed, raw_draw=raw_draw, mechanics_substeps=mechanics_substeps
    )
    outputs = _outputs(scene)
    fs = sim.adc.sample_rate
    per_batch = max(1, int(round(BATCH_S * fs / block_size)))
    with BagWriter(out, overwrite=overwrite, atomic=True) as bag:  # a killed run leaves the old bag intact
        for rel in sorted(outputs):
            bag.add_topic(full_topic(ns, rel), TOPICS[rel][0], TOPICS[rel][1])
        bag.set_custom_data("plant", sim.plant_record)
        bag.set_custom_data("run", run_info(sim, ns, block_size))
        outbox = _Outbox(sorted(outputs))
        seq = 0
        last_report = time.perf_counter()
        while not sim.done:
            count = min(per_batch, (sim.n_total - sim.k) // block_size)
            if count:  # whole blocks, simulated and encoded at once
                for group in batch_messages(sim, sim.step_blocks(count, block_size), seq):
                    outbox.add(group)
                seq += count
            else:  # the scene's last, shorter block
                for rel, stamp, pub, data in block_messages(sim, sim.step(block_size), seq):
                    outbox.add_message(rel, stamp, pub, data)
                seq += 1
            outbox.release(bag, ns, SIM_EPOCH_NS + int(round(sim.k / fs * 1e9)))
            if progress and time.perf_counter() - last_report > 1.0:
                last_report = time.perf_counter()
                print(f"\r  simulated {sim.time:6.1f} / {scene.duration:.1f} s", end="", file=sys.stderr, flush=True)
        outbox.release(bag, ns, None)
        counts = bag.counts
    if progress:
        print("\r" + " " * 40 + "\r", end="", file=sys.stderr)
    wall = time.perf_counter() - t_wall
    return {"bag": str(out), "scene": scene.name, "fidelity": sim.fidelity.level, "duration_s": scene.duration,
            "seed": seed, "plant_seed": plant_seed,
            "blocks": seq, "messages": counts, "wall_s": wall, "real_time_factor": wall / scene.duration,
            "calls": dict(sim.calls), "plant": json.loads(json.dumps(sim.plant_record))}  # fmt: skip


def simulate_per_block(scene: Scene, out: str | Path, *, seed: int = 0, plant_seed: int = 1, ns: str = DEFAULT_NS,
                       block_size: int = DEFAULT_BLOCK_SIZE, overwrite: bool = False,
                       mechanics_substeps: int = MECHANICS_SUBSTEPS) -> float:  # fmt: skip
    """The reference for :func:`simulate_to_bag`: one block, one CDR encoding and one bag write per message.

    This is how ``tplat sim`` wrote its bags before the batch path; the live hardware node still
    works block by block. Kept for ``tests/test_sim_batch.py`` (same bytes) and
    ``benchmarks/bench_plant.py`` (the speed-up). Returns the wall time [s].
    """
    t_wall = time.perf_counter()
    sim = RigSimulator(scene, seed=seed, plant_seed=plant_seed, mechanics_substeps=mechanics_substeps)
    queue = OrderedQueue()
    with BagWriter(out, overwrite=overwrite, atomic=True) as bag:
        for rel in sorted(_outputs(scene)):
            bag.add_topic(full_topic(ns, rel), TOPICS[rel][0], TOPICS[rel][1])
        bag.set_custom_data("plant", sim.plant_record)
        bag.set_custom_data("run", run_info(sim, ns, block_size))
        seq = 0
        while not sim.done:
            block = sim.step(block_size)
            for rel, stamp, pub, data in block_messages(sim, block, seq):
                queue.push(full_topic(ns, rel), stamp, pub, data)
            seq += 1
            now_ns = SIM_EPOCH_NS + int(round((block.k0 + block.n) / sim.adc.sample_rate * 1e9))
            for m in queue.pop_until(now_ns):
                bag.write(m.topic, m.publish_ns, m.data, m.publish_ns)
        for m in queue.drain():
            bag.write(m.topic, m.publish_ns, m.data, m.publish_ns)
    return time.perf_counter() - t_wall
