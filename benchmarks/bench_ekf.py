"""System-level self-sensing cost: the CD-EKF kernel (5.5)-(5.9), and the whole offline chain.

usage: python benchmarks/bench_ekf.py [--bag bags/sine] [--repeats 5]
Side by side in one run, on the bag's actuator-stage lengths (computed once):
microseconds per update and the real-time factor (compute s / data s) of the
kernel alone (``ekf.run``, the prediction and update of every step) for EKF2 RK4, EKF2+moment
RK4 (the realistic reference calibration's EKF2, ``noise.ekf2_states``), EKF3 SDIRK and EKF3+moment SDIRK
(a study's calibrations' EKF3, ``noise.ekf3_states``; the reference has no such entry: EKF3's noise, the moment's
default) at 1 kHz. Also the whole ``PoseEstimator.run`` (interpolation, start
state, pose of the state), the RLS + length map stage, and the chain RLS + EKF2.
Also the readable numpy reference EKF on a few steps, for scale, and the augmented EKF2's
covariance transition: the loop version against the generated straight-line one. Targets of
the issue: EKF2 RK4 at 1 kHz <= 0.001, RLS + length map + EKF2 <= 0.0033,
EKF3 at 1 kHz <= 0.01. Best of ``repeats``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from bench_models import best_of  # benchmarks/ is the script's directory

from tplat_sensing.calibration import calibration_for_bag
from tplat_sensing.estimators import ekf
from tplat_sensing.estimators.actuator import ActuatorEstimator
from tplat_sensing.estimators.ekf_reference import ReferenceEkf
from tplat_sensing.estimators.pose import EkfConfig, PoseEstimator, interpolate_inputs
from tplat_sensing.params import load_params
from tplat_sensing.replay import load_bag, run_actuator_stage


def covariance_side_by_side(repeats: int, calls: int = 200_000) -> dict[str, float]:
    """us per call of the augmented EKF2's covariance transition: the loop version (``ekf._rk4_covariance``,
    m = 4) against the generated ``augmented_rk4_covariance``, the moment state's alone
    (``moment_rk4_covariance``, on a P with the force and the biases inactive), and plain EKF2's generated 4 x 4,
    in one run."""
    import numba

    from tplat_sensing.models.kernels import kernels

    rng = np.random.default_rng(0)
    A = np.zeros((8, 8))
    A[0, 2] = A[1, 3] = 1.0
    A[2:4, :6] = rng.normal(size=(2, 6)) * 0.1
    m = rng.normal(size=(8, 10))
    P, Sf, scratch = m @ m.T * 1e-8, np.full(8, 1e-9), np.empty((7, 8, 8))
    loop_cov, gen8, gen4 = ekf._rk4_covariance, kernels.augmented_rk4_covariance, kernels.second_order_rk4_covariance
    gen_moment = kernels.moment_rk4_covariance
    P_moment = P.copy()
    P_moment[[4, 6, 7], :] = P_moment[:, [4, 6, 7]] = 0.0

    @numba.njit
    def loop(n, A, P0, Sf, scratch):  # P reset each call: the same input every time
        P = P0.copy()
        for _ in range(n):
            P[:] = P0
            loop_cov(A, P, Sf, 1e-3, scratch, 4)

    def generated_loop(kernel):  # a loop over one generated transition (the kernel: a numba dispatcher)
        @numba.njit
        def timed(n, A, P0, Sf):
            P = P0.copy()
            for _ in range(n):
                P[:] = P0
                kernel(A, P, Sf, 1e-3)

        return timed

    generated, generated_moment, generated_4x4 = (generated_loop(k) for k in (gen8, gen_moment, gen4))

    cases = {"loop": (loop, (A, P, Sf, scratch)), "generated": (generated, (A, P, Sf)),
             "generated_moment": (generated_moment, (A, P_moment, Sf)),
             "generated_4x4": (generated_4x4, (A[:4, :4].copy(), P[:4, :4].copy(), Sf[:4].copy()))}  # fmt: skip
    for f, a in cases.values():
        f(10, *a)
    return {k: best_of(lambda f=f, a=a: f(calls, *a), repeats) / calls * 1e6 for k, (f, a) in cases.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bag", default="bags/sine")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--out", default="out/bench/bench_ekf.json")
    args = ap.parse_args()
    data = load_bag(args.bag)
    cal, nominal = calibration_for_bag(None, data.custom), load_params("genb")
    params = cal.apply_to(nominal)
    lmap = cal.length_map_for(nominal)
    run_actuator_stage(data, ActuatorEstimator(lmap))  # load kernels
    rls_s = best_of(lambda: run_actuator_stage(data, ActuatorEstimator(lmap)), args.repeats)
    dea, _ = run_actuator_stage(data, ActuatorEstimator(lmap))
    valid = (dea.health == 0).all(axis=1)
    seconds = data.duration
    res: dict = {"bag": args.bag, "data_seconds": seconds, "rls_length_map_rtf": rls_s / seconds}
    print(f"{args.bag}: {seconds:.1f} s of data; RLS + length map: RTF {rls_s / seconds:.5f}")
    for est, integ, aug in (
        ("ekf2", "rk4", ()),
        ("ekf2", "rk4", ("moment",)),
        ("ekf3", "sdirk", ()),
        ("ekf3", "sdirk", ("moment",)),
    ):
        cfg = cal.config_with_noise(EkfConfig(estimator=est, integrator=integ, augment=aug))
        pe = PoseEstimator(params, cfg)
        n_upd = len(dea.stamp_ns)
        t_upd = dea.stamp_ns
        z, u, ok = interpolate_inputs(dea.stamp_ns, dea.length, dea.actuation_voltage, valid, t_upd)
        x0 = pe.initial_state(z[0], u[0])
        p, sf, sh = pe.p, cfg.s_f, np.asarray(cfg.s_h, float)  # pe.p: with an EKF2+moment's moment map
        n = cfg.n
        xs, pd, nis, fl = np.empty((n_upd, n)), np.empty((n_upd, n)), np.empty(n_upd), np.zeros(n_upd, np.uint32)
        cap = 100 * np.diag(pe.initial_covariance())

        def kernel(x0=x0, z=z, u=u, ok=ok, p=p, sf=sf, sh=sh, cfg=cfg, xs=xs, pd=pd, nis=nis, fl=fl, cap=cap, pe=pe):
            return ekf.run(cfg.model, ekf.INTEGRATORS[cfg.integrator], x0.copy(),
                           pe.initial_covariance(), z, u, ok, p, sf, sh, 1e-3, cfg.gate, cfg.rk45_tol,
                           cfg.divergence_nis, ekf.new_memory(cfg.divergence_window), 1, xs, pd, nis, fl, cap)  # fmt: skip

        assert kernel() == n_upd  # compiled, and no divergence
        k_s = best_of(kernel, args.repeats)
        full_s = best_of(lambda pe=pe: pe.run(dea.stamp_ns, dea.length, dea.actuation_voltage, valid), args.repeats)
        ref = ReferenceEkf(params, est, sf, sh, augment=bool(aug), moment_map=cfg.moment_map,
                           moment_map_range=cfg.moment_map_range)  # fmt: skip
        m = 30 if integ == "rk4" else 0
        ref_us = np.nan
        if m:  # the reference has Euler and RK4 only
            t0 = time.perf_counter()
            ref.run(x0.copy(), pe.initial_covariance(), z[1 : m + 1], u[1 : m + 1], 1e-3, integ)
            ref_us = (time.perf_counter() - t0) / m * 1e6
        row = {"kernel_us_per_update": k_s / n_upd * 1e6, "kernel_rtf": k_s / seconds,
               "pose_estimator_rtf": full_s / seconds, "reference_us_per_update": ref_us}  # fmt: skip
        res[f"{cfg.label}_{integ}_1khz"] = row
        print(f"{cfg.label} {integ} @ 1 kHz: kernel {row['kernel_us_per_update']:.3f} us/update, RTF {row['kernel_rtf']:.5f}; "
              f"PoseEstimator.run RTF {row['pose_estimator_rtf']:.5f}"
              + (f"; numpy reference {ref_us:.0f} us/update" if m else ""))  # fmt: skip
    res["augmented_covariance_us"] = cov = covariance_side_by_side(args.repeats)
    print(
        f"augmented EKF2's RK4 covariance (8 x 8): loop {cov['loop']:.3f} us, generated {cov['generated']:.3f} us "
        f"({cov['loop'] / cov['generated']:.2f}x); the moment state alone {cov['generated_moment']:.3f} us; "
        f"plain EKF2's generated 4 x 4 {cov['generated_4x4']:.3f} us"
    )
    chain = res["rls_length_map_rtf"] + res["ekf2_rk4_1khz"]["kernel_rtf"]
    res["chain_rls_ekf2_rtf"] = chain
    print(f"chain RLS + length map + EKF2 RK4 kernel: RTF {chain:.5f}")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()
