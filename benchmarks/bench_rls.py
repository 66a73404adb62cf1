"""Actuator-level self-sensing cost: RLS (5.3)-(5.4) + length map (5.10) on 10 kHz data of both DEAs.

usage: python benchmarks/bench_rls.py [--bag bags/sine]
Side by side in one run: ns per sample of the numba kernel and of the per-sample
Python reference, and the real-time factor (compute s / data s) of the offline
replay (runs of blocks per call) and of the node's path (one 2 ms block per call).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from tplat_sensing.calibration import Calibration
from tplat_sensing.estimators import capacitance_rls as rls
from tplat_sensing.estimators.actuator import ActuatorEstimator
from tplat_sensing.params import load_params
from tplat_sensing.replay import load_bag, run_actuator_stage


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bag", default="bags/sine")
    args = ap.parse_args()
    data = load_bag(args.bag)
    lmap = Calibration.load().length_map_for(load_params("genb"))
    cfg = rls.RlsConfig()
    par = cfg.params_vector()
    v, i = data.voltage[0], data.current[0]
    rls.rls_block(rls.initial_state(cfg), v[:100], i[:100], 0, par)  # compile / load
    best = np.inf
    for _ in range(5):
        s = rls.initial_state(cfg)
        t0 = time.perf_counter()
        rls.rls_block(s, v, i, 0, par)
        best = min(best, time.perf_counter() - t0)
    kernel_ns = best / len(v) * 1e9
    m = 20_000
    s = rls.initial_state(cfg)
    t0 = time.perf_counter()
    rls.rls_reference(s, v[:m], i[:m], 0, par)
    ref_ns = (time.perf_counter() - t0) / m * 1e9
    _, chunk_s = run_actuator_stage(data, ActuatorEstimator(lmap, cfg), chunked=True)
    _, chunk_s = run_actuator_stage(data, ActuatorEstimator(lmap, cfg), chunked=True)
    _, block_s = run_actuator_stage(data, ActuatorEstimator(lmap, cfg), chunked=False)
    dur = data.duration
    print(f"bag {args.bag}: {dur:.1f} s of 10 kHz data, 2 DEAs")
    print(f"  RLS kernel (numba)          {kernel_ns:8.1f} ns per sample per DEA")
    print(f"  RLS reference (Python)      {ref_ns:8.1f} ns per sample per DEA  ({ref_ns / kernel_ns:.0f}x slower)")
    print(
        f"  offline replay (runs/call)  real-time factor {chunk_s / dur:.5f}  ({dur / chunk_s:.0f}x faster than real time)"
    )
    print(f"  node path (2 ms block/call) real-time factor {block_s / dur:.5f}")
    print(f"  bag reading + decoding      real-time factor {data.read_seconds / dur:.4f} (not part of the estimator)")


if __name__ == "__main__":
    main()
