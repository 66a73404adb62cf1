"""Controller cost per update: the controller node's loop (tplat_sensing.control.ControlLoop) at 1 kHz.

usage: python benchmarks/bench_control.py
Side by side in one run: microseconds per update of the whole loop (reference, safe-stop checks, well
logic, PI, slew limit) while regulating in a well, while switching, and of one EKF2 rk4 step of the
streaming filter for scale; and the share of the 1 ms update interval the controller takes. Building
the well map (once, at start) is timed too. Regulating is timed on the model's map and on the reference
calibration's measured statics with the angle guard (what the node runs), side by side.
"""

from __future__ import annotations

import math
import time

import numpy as np

from tplat_sensing.calibration import Calibration
from tplat_sensing.control import ControlLoop, Estimate, WellController
from tplat_sensing.estimators.pose import EkfConfig, StreamingEkf
from tplat_sensing.params import load_params

N = 20_000


def _loop_cost(ctrl: WellController, alpha: np.ndarray, ref: float) -> float:
    loop = ControlLoop(ctrl, lambda _t: ref)
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for k in range(N):
            loop.on_estimate(Estimate(t=k * 1e-3, alpha=float(alpha[k]), alpha_dot=0.0, alpha_var=1e-6, nis=2.0))
        best = min(best, time.perf_counter() - t0)
    return best / N * 1e6


def main() -> None:
    calibration = Calibration.load()
    params = calibration.apply_to(load_params("genb"), use_dynamics=True)
    t0 = time.perf_counter()
    ctrl = WellController(params)
    build_s = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    lo, hi = ctrl.map.wells[1].reachable_alpha()
    ref = 0.5 * (lo + hi)
    noise = rng.normal(0, math.radians(0.2), N)
    regulate_us = _loop_cost(ctrl, ref + noise, ref)
    measured = WellController.for_calibration(calibration, load_params("genb"))
    lo_m, hi_m = measured.map.wells[1].reachable_alpha()
    ref_m = 0.5 * (lo_m + hi_m)
    measured_us = _loop_cost(measured, ref_m + noise, ref_m)
    switching = WellController(params)
    switch_us = _loop_cost(switching, np.full(N, ctrl.map.wells[-1].alpha_at(0.0)), ref)  # stays in the other well
    ekf = StreamingEkf(calibration.apply_to(load_params("genb")), calibration.config_with_noise(EkfConfig()))
    ekf.warm_up()
    z, u = np.array([0.0433, 0.0445]), np.array([1000.0, 0.0])
    t1 = time.perf_counter()
    for k in range(N):
        ekf.step(1_000_000 * (k + 1), z, u, True)
    ekf_us = (time.perf_counter() - t1) / N * 1e6
    print(f"well map (once, at start): {build_s:.2f} s")
    print(
        f"controller update, regulating: {regulate_us:.1f} us ({regulate_us / 50:.2f} % of the 5 ms tick, {regulate_us / 10:.1f} % of 1 ms)"
    )
    print(f"controller update, regulating on the measured statics with the angle guard: {measured_us:.1f} us "
          f"({measured_us / regulate_us:.2f} x the model map's)")  # fmt: skip
    print(f"controller update, switching:  {switch_us:.1f} us")
    print(f"streaming EKF2 rk4 step (the sensing node's, for scale): {ekf_us:.1f} us")
    print(f"controller / EKF step: {regulate_us / ekf_us:.2f}")


if __name__ == "__main__":
    main()
