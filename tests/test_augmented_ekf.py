"""EKF2 and EKF3 with optional random-walk states (issue 10, part 2): force, moment, length bias.

The kernel against the readable reference (exact Jacobians, inactive states included), the
configuration and noise-entry checks, and what the states do on the default (realistic) rig.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tplat_sensing.calibration import Calibration, CalibrationError, NoiseEntry, calibration_for_bag, with_noise
from tplat_sensing.estimators.actuator import ActuatorEstimator
from tplat_sensing.estimators.consistency import chi2_mean_bounds, consistency
from tplat_sensing.estimators.ekf import N_PARAMS
from tplat_sensing.estimators.ekf_reference import ReferenceEkf
from tplat_sensing.estimators.pose import EkfConfig, PoseEstimator, interpolate_inputs
from tplat_sensing.flags import EkfFlag
from tplat_sensing.params import load_params
from tplat_sensing.replay import load_bag, replay_pose, run_actuator_stage

BAGS = Path(__file__).parents[1] / "bags"


@pytest.fixture(scope="module")
def sine(genb):
    data = load_bag(BAGS / "sine")
    cal = calibration_for_bag(None, data.custom)
    dea, _ = run_actuator_stage(data, ActuatorEstimator(cal.length_map_for(genb)))
    return data, dea, (dea.health == 0).all(axis=1), cal.apply_to(genb)


#: a beam-error moment map (N m over alpha in rad) whose range ends inside the slice's alpha (-0.23 to -0.20 rad),
#: so that both the polynomial and the clip beyond it are exercised
MAP = {"moment_map": (-7e-4, -9e-3, 5e-3, 0.1), "moment_map_range": (-0.21, 0.3)}


@pytest.mark.parametrize("augment,mapped", [(("force", "moment", "bias"), False), (("moment",), False),
                                            (("force", "bias"), False), (("moment",), True),
                                            (("force", "moment", "bias"), True)])  # fmt: skip
def test_augmented_kernel_equals_the_readable_reference(sine, augment, mapped):
    """ekf.run (numba; df/dd by differences of the affine f) against ReferenceEkf (df/dd = [0; M_r^-1] of 4.24),
    with and without a moment map g(alpha) (its slope in A's alpha column, constant beyond its range)."""
    _data, dea, _valid, p = sine
    cfg = EkfConfig(augment=augment, gate=1e12, **(MAP if mapped else {}))
    pe = PoseEstimator(p, cfg)
    sl = slice(3000, 3200)
    track = pe.run(dea.stamp_ns[sl], dea.length[sl], dea.actuation_voltage[sl])
    z, u, _ok = interpolate_inputs(dea.stamp_ns[sl], dea.length[sl], dea.actuation_voltage[sl], np.ones(200, bool),
                                   track.t_ns)  # fmt: skip
    ref = ReferenceEkf(p, "ekf2", cfg.s_f, np.asarray(cfg.s_h), gate=1e12, augment=True,
                       **(MAP if mapped else {}))  # fmt: skip
    xs, Ps = ref.run(track.x[0], pe.initial_covariance(), z[1:], u[1:], 1e-3, "rk4")
    if mapped and augment == ("moment",):  # the slice crosses the map's lower end (with all three: beyond it)
        assert xs[:, 1].min() < MAP["moment_map_range"][0] < xs[:, 1].max(), (xs[:, 1].min(), xs[:, 1].max())
    assert (
        len(xs) > 150 and not np.any(track.flags & EkfFlag.NOT_PD) and track.min_p_eig > 0
    )  # P PD on the active states
    np.testing.assert_allclose(track.x[1:], xs, rtol=0, atol=1e-9)
    d = np.diagonal(Ps, axis1=1, axis2=2)
    np.testing.assert_allclose(track.p_diag[1:], d, rtol=1e-6, atol=0)
    off = ~cfg.active()
    assert np.all(track.p_diag[:, off] == 0.0) and np.all(track.x[:, off] == 0.0)  # inactive: exactly frozen


@pytest.mark.parametrize("augment", [("force", "moment", "bias"), ("moment",), ("force", "bias")])
def test_augmented_ekf3_kernel_equals_the_readable_reference(sine, augment):
    """EKF3's augmented kernel (df/dd = [0; M^-1 E] of (4.10), z = l_DE(q) + b) against ReferenceEkf, with RK4 at
    25.6 kHz (the reference has no SDIRK3; EKF3's RK4 is stable there), inactive states included."""
    _data, dea, _valid, p = sine
    cfg = EkfConfig(estimator="ekf3", integrator="rk4", rate_hz=25600.0, augment=augment, gate=1e12)
    pe = PoseEstimator(p, cfg)
    sl = slice(3000, 3008)  # 8 ms: 180 steps
    track = pe.run(dea.stamp_ns[sl], dea.length[sl], dea.actuation_voltage[sl])
    z, u, _ok = interpolate_inputs(dea.stamp_ns[sl], dea.length[sl], dea.actuation_voltage[sl], np.ones(8, bool),
                                   track.t_ns)  # fmt: skip
    ref = ReferenceEkf(p, "ekf3", cfg.s_f, np.asarray(cfg.s_h), gate=1e12, augment=True)
    xs, Ps = ref.run(track.x[0], pe.initial_covariance(), z[1:], u[1:], 1.0 / 25600.0, "rk4")
    assert len(xs) > 150 and not np.any(track.flags & EkfFlag.NOT_PD) and track.min_p_eig > 0
    np.testing.assert_allclose(track.x[1:], xs, rtol=0, atol=1e-9)
    on = cfg.active()
    np.testing.assert_allclose(track.p_diag[1:, on], np.diagonal(Ps, axis1=1, axis2=2)[:, on], rtol=1e-6, atol=0)
    assert np.all(track.p_diag[:, ~on] == 0.0) and np.all(track.x[:, ~on] == 0.0)  # inactive: exactly frozen
    assert np.ptp(track.x[:, list(range(6, 10))][:, on[6:]], axis=0).min() > 0  # the active ones do move


def test_augmented_ekf3_sdirk_with_its_optional_states_switched_off_is_plain_ekf3(sine, monkeypatch):
    """EKF3's SDIRK3 step with the force held from the state (the random walk's mean over the step) and the
    covariance through I - h A's 6 x 6 block: with every optional state's noise and start variance zero, plain
    EKF3 (to rounding), over 4 s of the default rig's sine, no reset in either."""
    _data, dea, _valid, p = sine
    plain = Calibration.load().config_with_noise(EkfConfig(estimator="ekf3", integrator="sdirk"))
    off = EkfConfig(**{**plain.__dict__, "augment": ("force", "moment", "bias"), "s_d": (0.0, 0.0), "s_b": (0.0, 0.0)})
    P0 = np.diag(np.r_[np.diag(PoseEstimator(p, plain).initial_covariance()), np.zeros(4)])
    original = PoseEstimator.initial_covariance
    monkeypatch.setattr(PoseEstimator, "initial_covariance", lambda self: P0.copy() if self.cfg.augment
                        else original(self))  # fmt: skip
    sl = slice(0, 4000)
    a = PoseEstimator(p, plain).run(dea.stamp_ns[sl], dea.length[sl], dea.actuation_voltage[sl])
    b = PoseEstimator(p, off).run(dea.stamp_ns[sl], dea.length[sl], dea.actuation_voltage[sl])
    assert not a.resets and not b.resets and len(a.x) == len(b.x) > 3900
    scale = np.abs(a.x).max(axis=0)
    np.testing.assert_allclose(b.x[:, :6], a.x, rtol=0, atol=1e-10 * scale.max())
    np.testing.assert_allclose(b.x[:, :6] / scale, a.x / scale, rtol=0, atol=1e-10)
    np.testing.assert_allclose(b.p_diag[:, :6], a.p_diag, rtol=1e-9, atol=0)
    assert np.all(b.x[:, 6:] == 0.0) and np.all(b.p_diag[:, 6:] == 0.0)


def test_augment_configuration_and_noise_entries():
    assert EkfConfig(augment="none").augment == EkfConfig(augment="").augment == ()  # --augment none
    cfg = EkfConfig(augment="moment,force")
    assert cfg.augment == ("force", "moment") and cfg.n == 8 and cfg.label == "ekf2+force+moment"
    assert cfg.s_f[6] == cfg.s_f[7] == 0.0 and cfg.s_f[4] > 0 and cfg.s_f[5] > 0
    for bad in ({"augment": "drag"}, {"augment": ("bias", "bias")}):
        with pytest.raises(ValueError, match="augment"):
            EkfConfig(**bad)
    cfg3 = EkfConfig(estimator="ekf3", augment="moment")  # EKF3's six states, then the same four optional ones
    assert cfg3.n == 10 and cfg3.label == "ekf3+moment" and list(np.flatnonzero(~cfg3.active())) == [6, 8, 9]
    assert cfg3.s_f[7] == cfg3.s_d[1] and cfg3.s_f[6] == 0.0 and tuple(cfg3.s_f[:6]) == cfg3.s_f3
    with pytest.raises(ValueError, match="moment_map: EKF2's"):
        EkfConfig(estimator="ekf3", augment="moment", moment_map=(0.0, 0.1))
    entry = {"estimator": "ekf2", "integrator": "rk4", "rate_hz": 1000.0, "augment": ["moment"],
             "s_f": [1e-8, 1e-4, 1e-3, 10.0, 0.0, 2e-6, 0.0, 0.0], "s_h": [1e-9, 1e-9]}  # fmt: skip
    e = NoiseEntry.from_dict(entry, "entry")
    assert e.augment == ("moment",) and NoiseEntry.from_dict(e.as_dict(), "again") == e
    with pytest.raises(CalibrationError, match="s_f"):
        NoiseEntry.from_dict({**entry, "s_f": entry["s_f"][:4]}, "short")
    with pytest.raises(CalibrationError, match="s_f: expected a list of 10"):
        NoiseEntry.from_dict({**entry, "estimator": "ekf3"}, "ekf3")  # EKF3+moment's S_f has 6 + 4 terms
    e3 = NoiseEntry.from_dict({**entry, "estimator": "ekf3", "integrator": "sdirk",
                               "s_f": [1e-8, 1e-9, 1e-4, 1e-3, 1e-4, 10.0, 0.0, 2e-6, 0.0, 0.0]}, "ekf3")  # fmt: skip
    c3 = with_noise(EkfConfig(estimator="ekf3", integrator="sdirk", augment="moment"), e3)
    assert c3.s_f3 == (1e-8, 1e-9, 1e-4, 1e-3, 1e-4, 10.0) and c3.s_d[1] == 2e-6 and c3.s_f[7] == 2e-6
    # a moment map goes with the moment state's entry into the filter (and its p: parameters, range, coefficients)
    mapped = NoiseEntry.from_dict({**entry, "moment_map": [1e-4, -0.014, -0.03], "moment_map_range": [-0.2, 0.45]}, "m")
    assert mapped.moment_map == (1e-4, -0.014, -0.03) and NoiseEntry.from_dict(mapped.as_dict(), "again") == mapped
    cfg = with_noise(EkfConfig(augment="moment"), mapped)
    assert cfg.moment_map == mapped.moment_map and cfg.moment_map_range == (-0.2, 0.45)
    assert with_noise(EkfConfig(augment="moment"), e).moment_map == ()
    pe = PoseEstimator(Calibration.load().apply_to(load_params("genb")), cfg)
    assert len(pe.p) == N_PARAMS + 5 and tuple(pe.p[N_PARAMS:]) == (-0.2, 0.45, 1e-4, -0.014, -0.03)
    assert len(PoseEstimator(pe.params, EkfConfig(augment="moment")).p) == N_PARAMS  # no map: g = 0
    for change, message in [({"moment_map": [float("nan"), 0.0]}, r"moment_map\[0\]: must be finite"),
                            ({"moment_map_range": [0.4, -0.2]}, "moment_map_range: .alpha_lo, alpha_hi."),
                            ({"moment_map_range": None}, "moment_map_range: expected a list of 2"),
                            ({"moment_map": [0.0] * 9}, "moment_map: expected a list of 1 to 8 numbers"),
                            ({"moment_map": 0.1}, "moment_map: expected a list of 1 to 8 numbers"),
                            ({"augment": ["force"], "s_f": [1e-8, 1e-4, 1e-3, 10.0, 1e-5, 0.0, 0.0, 0.0]},
                             "moment_map: needs the moment state")]:  # fmt: skip
        with pytest.raises(CalibrationError, match=message):
            NoiseEntry.from_dict({**mapped.as_dict(), **change}, "bad")
    # an augmented filter takes its own tuned entry (the reference tunes EKF2+moment); a calibration without
    # augmented entries gives it EKF2's tuned terms, its own defaults for the rest
    ref = Calibration.load()
    own = ref.noise_for("ekf2", "rk4", 1000.0, ("moment",))
    assert own.augment == ("moment",) and ref.config_with_noise(EkfConfig(augment="moment")).s_d[1] == own.s_f[5]
    cal = ref.with_sections(noise=tuple(e for e in ref.noise if not e.augment))
    plain, aug = cal.config_with_noise(EkfConfig()), cal.config_with_noise(EkfConfig(augment="moment"))
    assert aug.s_f2 == plain.s_f2 and aug.s_h == plain.s_h and aug.s_d == EkfConfig().s_d


def test_the_calibrated_moment_state_takes_up_the_beam_error_under_pushes_and_on_voltage_scenes():
    """bags/ (realistic, the elastica backbone): the reference calibration's EKF2 (EKF2+moment with its moment map
    g(alpha), noise.ekf2_states) against plain EKF2 (``none``). The beam-model error is a moment that depends on the
    pose; the map follows a push at once, the random walk takes up the rest: alpha on manual_pushing more than
    15 % lower, no reset; on sine alpha below 0.7x of plain EKF2's. q_x and q_y are each filter's position map's
    (calibration.fit_position_map): both within 0.25 / 0.1 mm on sine (before the map, stop 31: q_x 0.251 and 0.518
    mm, the moment state's below half of plain's). (Without the moment map the moment state reset 4 times on
    manual_pushing; the force state diverges there on this rig: design notes sec. 12.)"""
    push, _ = replay_pose(BAGS / "manual_pushing", augment="none")
    push_m, _ = replay_pose(BAGS / "manual_pushing")
    assert push_m["augment"] == ["moment"] and "augment" not in push
    assert push_m["rms"]["alpha_deg"] <= 0.85 * push["rms"]["alpha_deg"], (push["rms"], push_m["rms"])
    assert push_m["resets"] == 0 and not push_m["diverged"] and push["resets"] == 0
    sine, _ = replay_pose(BAGS / "sine", augment="none")
    sine_m, _ = replay_pose(BAGS / "sine")
    assert sine_m["rms"]["alpha_deg"] < 0.7 * sine["rms"]["alpha_deg"], (sine["rms"], sine_m["rms"])
    for r in (sine["rms"], sine_m["rms"]):
        assert r["q_x_mm"] <= 0.25 and r["q_y_mm"] <= 0.1, (sine["rms"], sine_m["rms"])


def test_consistency_on_the_default_rig_plain_ekf2_is_overconfident_and_the_moment_state_is_not(sine):
    """On the realistic rig (elastica backbone) plain EKF2's innovations look consistent (mean NIS near its 2) while
    its state errors are beyond its P (mean NEES 13.7, more than 3x its 95 % bound; 66.8 before the tuner's second
    start, stop 30): the beam-model error is in no covariance. The calibration's EKF2+moment with its moment map
    has its NIS near 2 too and a NEES below its bound (conservative: P covers the errors). 10 s of sine."""
    data, dea, valid, p = sine
    n = 10_000
    cal = calibration_for_bag(None, data.custom)
    args = (dea.stamp_ns[:n], dea.length[:n], dea.actuation_voltage[:n], valid[:n], data.truth_stamp,
            data.truth["q"], data.truth["q_dot"])  # fmt: skip
    plain = consistency(p, cal.config_with_noise(EkfConfig(augment="none")), *args)
    moment = consistency(p, cal.config_with_noise(EkfConfig(augment=cal.ekf2_states)), *args)
    lo, hi = chi2_mean_bounds(4, plain["nees"]["n"])
    assert plain["nees"]["bounds_95"] == [lo, hi] and 3.8 < lo < 4.0 < hi < 4.2 and plain["nees"]["n"] > 9000
    assert moment["filter"] == "ekf2+moment" and plain["filter"] == "ekf2"
    assert plain["nees"]["mean"] > 3 * hi and not plain["nees"]["within"]
    assert moment["nees"]["mean"] < hi and moment["nees"]["mean"] < plain["nees"]["mean"] / 5
    for res in (plain, moment):
        assert 0.5 < res["nis"]["mean"] < 4.0 and res["nis"]["dof"] == 2


def test_consistency_of_ekf3_on_its_six_states(sine):
    """EKF3's NEES is over its base state [q, q_dot] (6 dof; EKF3+moment's moment has no truth and is left out).
    On the realistic rig its NIS is near 2 while the state errors are far beyond its P (stop 35: mean NEES
    6e4-8e4 on 10 s of sine; per state, q_y's squared error is 150x its variance: the BCM's q_y error on the
    elastica, design notes sec. 14, which no state of the full model takes up)."""
    data, dea, valid, p = sine
    n = 10_000
    cal = calibration_for_bag(None, data.custom)
    args = (dea.stamp_ns[:n], dea.length[:n], dea.actuation_voltage[:n], valid[:n], data.truth_stamp,
            data.truth["q"], data.truth["q_dot"])  # fmt: skip
    for aug in ("none", "moment"):
        res = consistency(p, cal.config_with_noise(EkfConfig(estimator="ekf3", integrator="sdirk", augment=aug)), *args)
        assert res["nees"]["dof"] == 6 and res["nees"]["bounds_95"] == list(chi2_mean_bounds(6, res["nees"]["n"]))
        assert res["nees"]["n"] > 9000 and 0.5 < res["nis"]["mean"] < 4.0
        assert res["nees"]["mean"] > 100 * res["nees"]["bounds_95"][1]  # overconfident, as measured


def test_an_augmented_filters_inactive_states_do_not_read_as_a_lost_positive_definiteness(sine):
    """EKF2+moment carries force and bias at zero variance: P's smallest eigenvalue over all 8 states is 0, over
    the estimated ones positive. The nodes' diagnostics (PoseStats) and the replay report the latter; the
    full-P figure made the live sensing node report 'P not positive definite' (ERROR) every period."""
    from tplat_sensing.estimators.pose import StreamingEkf, min_active_eig

    data, dea, valid, p = sine
    ekf = StreamingEkf(p, Calibration.load().config_with_noise(EkfConfig(augment="moment")))
    out = None
    for k in range(300):
        out = ekf.step(int(dea.stamp_ns[k]), dea.length[k], dea.actuation_voltage[k], bool(valid[k])) or out
    _x, P = out
    assert P.shape == (8, 8) and np.min(np.linalg.eigvalsh(P)) <= 1e-30
    assert min_active_eig(ekf.cfg, P) > 0 and min_active_eig(EkfConfig(), P[:4, :4]) > 0
