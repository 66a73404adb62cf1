"""The nodes' warm-up loads every kernel their callbacks use (root cause of the flaky live test).

A numba kernel first loaded inside a callback stalls it for 0.4 s (cache load) to 0.7 s
(compile), longer than the 0.4 s of blocks the subscription queue held, and the sensing
node lost about 36 blocks right after its first one. This runs the sensing node's callback
path in a fresh process (kernels already loaded by other tests would hide a miss) and checks
that no numba dispatcher gains a signature after ``warm_up``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

PROBE = textwrap.dedent(
    """
    import importlib, json, pkgutil, sys
    import numpy as np
    from numba.core.registry import CPUDispatcher
    import tplat_sensing
    from tplat_sensing.calibration import Calibration
    from tplat_sensing.estimators.actuator import ActuatorEstimator
    from tplat_sensing.estimators.pose import EkfConfig, StreamingEkf, odometry_fields
    from tplat_sensing.params import load_params
    from tplat_sensing.replay import load_bag

    estimator, integrator = sys.argv[1], sys.argv[2]
    mods = [importlib.import_module(m.name) for m in pkgutil.walk_packages(tplat_sensing.__path__, "tplat_sensing.")
            if ".ros" not in m.name and not m.name.endswith("__main__")]

    def signatures():
        return {f"{m.__name__}.{k}": len(v.signatures) for m in mods for k, v in vars(m).items()
                if isinstance(v, CPUDispatcher)}

    calib = Calibration.load()
    nominal = load_params("genb")
    actuator = ActuatorEstimator(calib.length_map_for(nominal))
    ekf = StreamingEkf(calib.apply_to(nominal), calib.config_with_noise(EkfConfig(estimator=estimator, integrator=integrator)))
    data = load_bag(sys.argv[3])  # the probe's own input (the bulk reader's kernels): before the count
    actuator.warm_up()
    ekf.warm_up()
    before = signatures()
    n = data.samples_per_block
    for b in list(range(60)) + list(range(62, 200)):  # a lost block at 60, 61
        v, i = data.voltage[:, b * n:(b + 1) * n].copy(), data.current[:, b * n:(b + 1) * n]
        if b == 100:
            v[0, 3] = np.nan  # a NaN sample
        out = actuator.process(int(data.sequence[b]), int(data.block_stamp[b]), v, i, data.status[b])
        valid = (out.health == 0).all(axis=1)
        for r in range(len(out)):
            res = ekf.step(int(out.stamp_ns[r]), out.length[r], out.actuation_voltage[r], bool(valid[r]))
            if res is not None:
                odometry_fields(estimator, ekf.pose(res[0]), res[0], res[1])
    after = signatures()
    from tplat_sensing import jit
    print(json.dumps({"new": sorted(k for k in after if after[k] != before.get(k, 0)), "numba": jit.numba_loaded()}))
    """
)


@pytest.mark.parametrize(("estimator", "integrator"), [("ekf2", "rk4"), ("ekf3", "sdirk")])
@pytest.mark.parametrize("build", ["numba", "ahead-of-time"])
def test_callback_path_loads_no_kernel_after_warm_up(estimator, integrator, build):
    """On numba, no dispatcher gains a signature after the warm-up; on the ahead-of-time build, numba never loads."""
    from tplat_sensing import aot

    env = dict(os.environ)
    if build == "numba":
        env["TPLAT_NO_AOT"] = "1"
    else:
        env.pop("TPLAT_NO_AOT", None)
        assert aot.status() == "current", f"the ahead-of-time build is {aot.status()}: run make bootstrap"
    bag = Path(__file__).parents[1] / "bags" / "steps"
    proc = subprocess.run([sys.executable, "-c", PROBE, estimator, integrator, str(bag)],
                          capture_output=True, text=True, timeout=300, env=env)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["new"] == []
    assert out["numba"] is (build == "numba")
