"""Fill numba's on-disk cache for every kernel the nodes, replay and tests use (a bootstrap step).

On a fresh clone nothing is compiled yet: the first ``tplat run`` would spend about 45 s
of CPU in the sensing node and 27 s in the hardware node compiling, while the hardware
node waits for its subscribers. Run once by ``scripts/bootstrap.sh`` after the install
(``python scripts/warm_kernels.py``), the cache then only needs loading (well under a
second per node). Two processes, one per core: the rig's kernels and the estimators'.
"""

from __future__ import annotations

import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

# numba's cache, not the ahead-of-time build (tplat_sensing.aot): a process that loads numba runs every
# kernel on it from then on (tplat_sensing.jit), so every kernel must be in numba's cache too
os.environ["TPLAT_NO_AOT"] = "1"


def warm_rig() -> str:
    """The simulated rig (plant, amplifier, RC circuit, SDIRK3 of the full model) and the equilibria."""
    from tplat_sim.outputs import block_messages
    from tplat_sim.plant import RigSimulator
    from tplat_sim.scene import load_scene

    for scene in ("sine", "manual_pushing"):
        sim = RigSimulator(load_scene(scene))
        list(block_messages(sim, sim.step(20), 0))
        list(block_messages(sim, sim.step(20, live=True), 1))
    # the realistic rig's mechanics (Maxwell-Lion branches) and the branch states of (3.68)
    from tplat_sensing.models.rdea import MaxwellLion
    from tplat_sensing.models.stiff import STATE_SCALE
    from tplat_sim.plant import advance_hysteretic, hysteresis_parameters

    p = sim.params.to_vector()
    hyst, _ = hysteresis_parameters(sim.params)
    x = sim.x.copy()
    n = 4
    out = [np.empty((n, 6)), np.empty((n, 2)), np.empty((n, 2))]
    advance_hysteretic(x, np.zeros((n, 2)), np.zeros((n, 3)), p, 1e-4, STATE_SCALE, *out, hyst,
                       np.full((2, 2), 1.5), np.array(sim.params.L_1), np.empty((n, 2)))  # fmt: skip
    MaxwellLion().simulate(np.linspace(0.0, 1.0, 5), np.linspace(1.0, 1.2, 5))
    # the elastica backbone (tplat_sim.elastica_plant): the strip's shooting, its statics and the plant's step
    ela = RigSimulator(load_scene("steps").with_fidelity({"level": "realistic", "backbone": "elastica"}))
    ela.step(20)
    return "rig"


def warm_estimators() -> str:
    """RLS, length maps, EKF2/EKF3 with every integrator (streaming and batch), baselines, tuning's shooting."""
    from tplat_sensing.calibration import Calibration
    from tplat_sensing.estimators.actuator import ActuatorEstimator
    from tplat_sensing.estimators.ekf import INTEGRATORS, MODELS
    from tplat_sensing.estimators.pose import EkfConfig, PoseEstimator, StreamingEkf, kinematic_inversion
    from tplat_sensing.params import load_params
    from tplat_sensing.tuning import _shoot, identify_tau_y

    calib, nominal = Calibration.load(), load_params("genb")
    ActuatorEstimator(calib.length_map_for(nominal)).warm_up()
    params = calib.apply_to(nominal)
    t = np.arange(40, dtype=np.int64) * 1_000_000
    z = np.tile([0.037, 0.039], (40, 1))
    u = np.zeros((40, 2))
    for est in MODELS:
        for integ in INTEGRATORS:
            cfg = EkfConfig(estimator=est, integrator=integ)
            StreamingEkf(params, cfg).warm_up()
            PoseEstimator(params, cfg).run(t, z, u)
    kinematic_inversion(params, t, z)
    identify_tau_y(params, np.array([[-0.01, 0.0, 0.35]]))
    p = params.to_vector()
    _shoot(np.zeros((1, 6)), np.zeros(1, np.int64), 2, np.zeros((4, 2)), p, 1e-3, np.empty((1, 2, 3)))
    return "estimators"


def main() -> int:
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=2) as pool:
        done = [f.result() for f in [pool.submit(warm_rig), pool.submit(warm_estimators)]]
    print(f"[bootstrap] numba kernels cached ({', '.join(done)}) in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
