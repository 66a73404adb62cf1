"""The typed calibration file: load, validation with clear errors, atomic save, and its effect on the estimators."""

from __future__ import annotations

import copy
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from tplat_sensing import calibration as calmod
from tplat_sensing.calibration import Calibration, CalibrationError, NoiseEntry
from tplat_sensing.estimators.length_map import PhysicsLengthMap
from tplat_sensing.estimators.pose import EkfConfig
from tplat_sensing.params import load_params
from tplat_sim.scene import load_scene

BAGS = Path(__file__).parents[1] / "bags"


@pytest.fixture(scope="module")
def reference_doc() -> dict:
    return Calibration.load().as_dict()


def test_reference_round_trips_through_save(tmp_path, genb):
    ref = Calibration.load()
    out = ref.save(tmp_path / "cal.yaml")
    back = Calibration.load(out)
    assert back.as_dict() == ref.as_dict() and back.source == str(out)
    assert out.read_text().startswith("# tplat calibration")  # the header survives
    np.testing.assert_array_equal(back.length_map.coefficients, ref.length_map.coefficients)
    assert back.apply_to(genb) == ref.apply_to(genb)


def test_apply_to_uses_offsets_and_dynamics_only_where_they_apply(genb, ideal_calibration):
    cal = ideal_calibration
    assert cal.dynamics is not None and not cal.dynamics.use_in_ekf  # the ideal rig's EKF keeps nominal dynamics
    ekf = cal.apply_to(genb)
    model = cal.apply_to(genb, use_dynamics=True)
    assert ekf.a_1 == cal.kinematics.offsets_m["a_1"] != genb.a_1
    assert ekf.l_cr1 == genb.l_cr1 and model.l_cr1 == cal.dynamics.values_si["l_cr1"] != genb.l_cr1
    for cal in (ideal_calibration, Calibration.load()):  # the rule calibrate all applied, on both reference robots
        without, with_ = cal.dynamics.fit["ekf2_cost_without_with"]
        assert cal.dynamics.use_in_ekf == (with_ < without)
        forced = cal.apply_to(genb, use_dynamics=True)
        assert forced.l_cr1 == cal.dynamics.values_si["l_cr1"] != genb.l_cr1
    with pytest.raises(CalibrationError, match="parameter set 'genb', not 'gena'"):
        cal.apply_to(load_params("gena"))


def test_noise_entry_applies_to_the_config():
    cal = Calibration.load()
    cfg = cal.config_with_noise(EkfConfig(estimator="ekf3", integrator="sdirk"))
    entry = cal.noise_for("ekf3", "sdirk", 1000.0)
    assert isinstance(entry, NoiseEntry) and cfg.s_f3 == entry.s_f and cfg.s_h == entry.s_h


def _entry(
    augment: tuple[str, ...], cost: float, estimator: str = "ekf2", alpha_deg: float | None = None
) -> NoiseEntry:
    n = (4 if estimator == "ekf2" else 6) + (4 if augment else 0)
    info = {"cost_after": cost, **({"rms_after": {"alpha_deg": alpha_deg}} if alpha_deg is not None else {})}
    return NoiseEntry(estimator, "sdirk" if estimator == "ekf3" else "rk4", 1000.0, (1e-6,) * n, (1e-9, 1e-9),
                      info, augment)  # fmt: skip


def test_the_calibration_chooses_an_optional_ekf2_state_only_where_it_pays_and_every_consumer_follows(tmp_path):
    """choose_states: the augmented EKF2 unless plain EKF2's tuned cost is >= 10 % below it and its alpha
    lower too (EKF3 by the same rule, each among its own entries); the file records the choices and states_for
    hands them to whoever names no states ('none' is plain)."""
    plain, ekf3 = _entry((), 5.0), _entry((), 1.0, "ekf3")  # EKF3's lower cost does not enter the EKF2 choice
    assert calmod.choose_states([plain, _entry(("moment",), 4.4), ekf3]) == (("moment",),
                                                                               {"ekf2": 5.0, "ekf2+moment": 4.4})  # fmt: skip
    assert calmod.choose_states([plain, _entry(("moment",), 5.4), ekf3])[0] == ("moment",)  # plain 7 % lower
    assert calmod.choose_states([plain, _entry(("moment",), 5.6), ekf3])[0] == ()  # plain 11 % lower
    assert calmod.choose_states([plain, _entry(("force",), 5.2), _entry(("moment",), 4.9)])[0] == ("moment",)
    assert calmod.choose_states([plain, ekf3]) == ((), {"ekf2": 5.0})  # nothing augmented to choose
    # a plain EKF2 whose lower cost is its q_x while the moment filter tracks alpha better (robot 10 of the
    # control study: 8.24 against 12.93, alpha 0.42 against 0.26 deg): the moment filter
    lower_cost = _entry((), 8.24, alpha_deg=0.42)
    assert calmod.choose_states([lower_cost, _entry(("moment",), 12.93, alpha_deg=0.26)])[0] == ("moment",)
    assert calmod.choose_states([lower_cost, _entry(("moment",), 12.93, alpha_deg=0.45)])[0] == ()
    cal = Calibration.load().with_sections(noise=(plain, _entry(("moment",), 4.0), ekf3),
                                           noise_info=calmod.noise_info((plain, _entry(("moment",), 4.0), ekf3), "b"))  # fmt: skip
    back = Calibration.load(cal.save(tmp_path / "c.yaml"))
    assert back.ekf2_states == ("moment",) and back.noise_info["ekf2_choice"] == {"ekf2": 5.0, "ekf2+moment": 4.0}
    assert back.states_for("ekf2", None) == ("moment",) and back.states_for("ekf3", None) == ()
    assert "ekf3_states" not in back.noise_info  # one EKF3 entry: nothing to choose, plain EKF3
    ekf3_moment = _entry(("moment",), 0.95, "ekf3")
    assert calmod.choose_states([plain, ekf3, ekf3_moment], "ekf3") == (("moment",), {"ekf3": 1.0, "ekf3+moment": 0.95})
    # EKF3 takes its augmented entry even where plain EKF3 is cheaper on the calibration bag (the study's choice)
    assert calmod.choose_states([plain, ekf3, _entry(("moment",), 1.2, "ekf3", alpha_deg=0.3)], "ekf3")[0] == (
        "moment",
    )
    assert calmod.choose_states([plain, ekf3], "ekf3") == ((), {"ekf3": 1.0})
    both = (plain, _entry(("moment",), 4.0), ekf3, ekf3_moment)
    again = Calibration.load(Calibration.load().with_sections(noise=both, noise_info=calmod.noise_info(both, "b"))
                             .save(tmp_path / "c3.yaml"))  # fmt: skip
    assert again.states_for("ekf3", None) == ("moment",) and again.states_for("ekf3", "none") == "none"
    assert again.config_with_noise(EkfConfig(estimator="ekf3", augment="moment")).s_f3 == (1e-6,) * 6
    assert EkfConfig(augment=back.states_for("ekf2", "none")).augment == ()  # an explicit plain EKF2
    assert back.states_for("ekf2", ("force",)) == ("force",)
    assert EkfConfig(augment=back.states_for("ekf2", "")).augment == ()
    assert back.config_with_noise(EkfConfig(augment=back.ekf2_states)).s_f2 == (1e-6,) * 4
    doc = yaml.safe_load((tmp_path / "c.yaml").read_text())
    doc["noise"]["ekf2_states"] = ["momentum"]
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(doc))
    with pytest.raises(CalibrationError, match=r"noise.ekf2_states: augment: a subset of"):
        Calibration.load(tmp_path / "bad.yaml")


def _broken(doc: dict, path: tuple, value) -> dict:
    d = copy.deepcopy(doc)
    node = d
    for k in path[:-1]:
        node = node[k]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return d


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (("length_map", "dea1", "c_ref"), float("nan"), "c_ref and v_ref must be positive and finite"),
        (("length_map", "v_ref"), -1.0, "c_ref and v_ref must be positive"),
        (("length_map", "dea2", "p"), [[1, 2]], "expected dea1/dea2 with c_ref and p"),
        (("length_map", "dea1", "p"), [[float("nan"), 0, 0, 0], [0, 0, 0, 0]], "p must be 2 x 4 finite numbers"),
        (("noise", "configs", 0, "s_f"), [float("nan"), 1, 1, 1], r"noise.configs\[0\].s_f\[0\]: must be finite"),
        (("noise", "configs", 0, "s_f"), 1e-9, "expected a list of 4 numbers"),
        (("noise", "configs", 0, "s_f"), [-1, 1, 1, 1], "must be positive"),
        (("noise", "configs", 0, "s_h"), [0.0, 1e-9], r"s_h\[0\]: must be positive"),
        (("noise", "configs", 1, "s_f"), [1, 1, 1, 1], "expected a list of 8 numbers"),  # EKF2+moment: 8 states
        (("noise", "configs", 2, "s_f"), [1, 1, 1, 1], "expected a list of 6 numbers"),  # EKF3 has 6 states
        (("noise", "configs", 0, "estimator"), "ekf9", "estimator: must be one of"),
        (("noise", "configs", 1, "estimator"), [], "estimator: must be one of"),  # was a TypeError (fuzz)
        (("noise", "ekf2_states"), ["moment", "moment"], "noise.ekf2_states: augment"),
        (("noise", "configs", 0, "rate_hz"), 0, "rate_hz: 0 is outside"),
        (("kinematics", "offsets_m", "a_1"), [0.005, 0.006], "kinematics.offsets_m.a_1: expected a number"),
        (("kinematics", "offsets_m", "a_1"), 5.0, "outside 0 .. 0.1"),
        (("kinematics", "offsets_m", "z_9"), 0.005, "unknown z_9"),
        (("dynamics", "values_si", "l_cr1"), float("inf"), "must be finite"),
        (("dynamics", "use_in_ekf"), "yes", "expected true or false"),
        (("version",), 2, "version 2 is not supported"),
        (("kind",), "something", "not a tplat calibration"),
        (("extra_section",), {}, "unknown extra_section"),
        (("statics", "wells", "1", "dv_v"), [0.0, 200.0, 100.0], r"statics.wells.1.dv_v: expected increasing"),
        (("statics", "wells", "1", "dv_v"), [0.0, 100.0], "expected a list of at least 3 numbers"),
        (("statics", "wells", "-1", "alpha_rad"), [-0.2, 0.1, -0.2], r"wells.-1.alpha_rad: 0.1 is outside"),
        (("statics", "wells", "2"), {}, "unknown 2"),
        (("statics", "wells", "1", "leave_dv_v"), KeyError, "leave_alpha_rad and leave_dv_v go together"),
        (("statics", "wells", "1", "leave_alpha_rad"), -0.1, r"wells.1.leave_alpha_rad: -0.1 is outside"),
    ],
)
def test_invalid_values_are_refused_naming_the_field(tmp_path, reference_doc, path, value, message):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(_broken(reference_doc, path, value)))
    with pytest.raises(CalibrationError, match=message) as exc:
        Calibration.load(bad)
    assert str(bad) in str(exc.value)


def test_missing_length_map_is_an_error_not_a_silent_physics_map(tmp_path, reference_doc, genb):
    path = tmp_path / "no_map.yaml"
    path.write_text(yaml.safe_dump(_broken(reference_doc, ("length_map",), KeyError)))
    cal = Calibration.load(path)
    with pytest.raises(CalibrationError, match="has no length_map section"):
        cal.length_map_for(genb)
    assert isinstance(cal.length_map_for(genb, physics=True), PhysicsLengthMap)  # asked for explicitly


def test_unreadable_files_give_one_line_errors(tmp_path):
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00\x81 not text")
    (tmp_path / "bad.yaml").write_text("kind: [unclosed\n")
    for name, message in (("bin.yaml", "cannot be read as text"), ("bad.yaml", "not valid YAML")):
        with pytest.raises(CalibrationError, match=message) as exc:
            Calibration.load(tmp_path / name)
        assert "\n" not in str(exc.value)
    with pytest.raises(CalibrationError, match="is a directory"):
        Calibration.load().save(tmp_path)


def test_save_is_atomic_a_failed_write_keeps_the_old_file(tmp_path, monkeypatch):
    out = tmp_path / "cal.yaml"
    Calibration.load().save(out)
    before = out.read_bytes()

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(calmod.os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        Calibration.load().with_sections(noise=()).save(out)
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["cal.yaml"]  # no temporary left behind
    monkeypatch.setattr(calmod.os, "replace", os.replace)


def test_calibrate_all_runs_the_rls_once(monkeypatch, genb, ideal_bags, ideal_calibration):
    """The pipeline re-maps the lengths for every stage instead of re-running the RLS."""
    from tplat_sensing.replay import load_bag

    data = load_bag(ideal_bags / "sine")
    calls = []
    real = calmod.run_actuator_stage

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(calmod, "run_actuator_stage", counting)
    cal = calmod.calibrate_all(data, genb, [EkfConfig()], bag="sine", max_evals=3, seconds=3.0, log=lambda _m: None)
    assert len(calls) == 1
    assert cal.length_map is not None and cal.kinematics is not None and cal.dynamics is not None
    assert len(cal.noise) == 1 and cal.noise[0].estimator == "ekf2"
    # the fitted offsets reproduce the committed ideal reference calibration's (same bag, same pipeline)
    ref = ideal_calibration
    np.testing.assert_allclose(cal.kinematics.offsets_m["a_1"], ref.kinematics.offsets_m["a_1"], rtol=1e-6)
    # the pose accuracy it predicts: the tuned in-sample RMS with the calibration's uncertainty on top
    pred = cal.prediction
    unc, rms, tuned = pred["calibration_uncertainty_rms"], pred["rms"][cal.noise[0].label], cal.noise[0].info
    # q_x and q_y: the published pose's, with the entry's position map (fit_position_map)
    mapped = dict(zip(("q_x_mm", "q_y_mm"), tuned["position_map_fit"]["rms_with_mm"], strict=True))
    mapped["alpha_deg"] = tuned["position_map_fit"]["alpha_rms_without_with_deg"][1]
    for d in ("q_x_mm", "q_y_mm", "alpha_deg"):
        assert 0 < unc[d] < rms[d] and rms[d] == pytest.approx(np.hypot(mapped.get(d, tuned["rms_after"][d]), unc[d]))
    assert min(pred["well_share"].values()) > 0.2 and "warning" not in pred  # the sine switches both ways
    assert Calibration.from_dict(cal.as_dict()).prediction == pred


def test_predicted_accuracy_propagates_the_offsets_covariance(genb, ideal_bags, ideal_calibration):
    """The calibration-uncertainty part of the prediction, against Monte Carlo: offsets drawn from their
    posterior covariance, each camera pose's lengths inverted with the drawn offsets (Newton on (4.26))."""
    from tplat_sensing.estimators.length_map import CalibratedLengthMap
    from tplat_sensing.models.kernels import kernels
    from tplat_sensing.params import PARAM_NAMES
    from tplat_sensing.replay import load_bag

    data = load_bag(ideal_bags / "sine")
    lm = ideal_calibration.length_map
    cal = ideal_calibration.with_sections(length_map=CalibratedLengthMap(lm.coefficients, lm.c_ref), noise=())
    dea = calmod.actuator_outputs(data, genb)
    pred = calmod.predicted_accuracy(cal, data, dea, genb, every=60)
    p = cal.apply_to(genb).to_vector()
    rng = np.random.default_rng(4)
    kin = cal.kinematics.fit["identifiability_with_prior"]
    inside = calmod._at_camera_frames(data, dea, 0.2)[0]  # the frames the prediction uses
    poses = data.camera_q[inside][::60]
    poses = poses[np.isfinite(poses).all(axis=1)]
    z, zp, J, err = np.empty(2), np.empty(2), np.empty((2, 2)), []
    dets = []
    for q in poses:
        kernels.reduced_length_jacobian(np.array([q[0], q[2]]), p, J)
        dets.append(abs(np.linalg.det(J)))
    poses = poses[np.array(dets) > calmod.SINGULAR_FRACTION * np.median(dets)]  # as the prediction does
    assert len(poses) == pred["poses"]
    for _ in range(100):
        pp = p.copy()
        for j in range(2):
            draw = rng.multivariate_normal(np.zeros(4), np.asarray(kin[j]["covariance"]))
            for name, d in zip(kin[j]["parameters"], draw, strict=True):
                pp[PARAM_NAMES.index(name)] += d
        for q in poses:
            r = np.array([q[0], q[2]])
            kernels.reduced_lengths(r, p, z)  # what the true offsets give
            x = r.copy()
            for _it in range(8):
                kernels.reduced_lengths(x, pp, zp)
                kernels.reduced_length_jacobian(x, pp, J)
                x -= np.linalg.solve(J, zp - z)
            err.append(x - r)
    mc = np.sqrt(np.mean(np.square(err), axis=0))
    unc = pred["calibration_uncertainty_rms"]
    assert unc["q_x_mm"] == pytest.approx(mc[0] * 1e3, rel=0.15) and unc["alpha_deg"] == pytest.approx(
        np.degrees(mc[1]), rel=0.15)  # fmt: skip


def test_identifiability_of_a_linear_fit_matches_the_textbook():
    """y = a + b x with known noise: the Gauss-Newton std and the condition number, and collinearity shows."""
    from tplat_sensing.estimators.identifiability import identifiability

    rng = np.random.default_rng(3)
    x = np.linspace(0, 1, 2000)
    J = np.column_stack([np.ones_like(x), x])
    sol, *_ = np.linalg.lstsq(J, 1.0 + 2.0 * x + 0.01 * rng.standard_normal(len(x)), rcond=None)
    r = J @ sol - (1.0 + 2.0 * x + 0.01 * rng.standard_normal(len(x)) * 0)  # residual of the noisy fit
    ident = identifiability(J, r, ("a", "b"), ("m", "m/s"))
    expected = np.sqrt(np.diag(np.linalg.inv(J.T @ J)) * (r @ r) / (len(x) - 2))
    np.testing.assert_allclose([ident["std"]["a"], ident["std"]["b"]], expected, rtol=1e-9)
    assert ident["units"] == {"a": "m", "b": "m/s"} and 1 < ident["condition_number"] < 10
    collinear = identifiability(np.column_stack([x, x * (1 + 1e-7)]), r, ("a", "b"), "m")
    assert collinear["condition_number"] > 1e6 and abs(collinear["max_correlation"]["value"]) > 0.999


def test_a_calibration_the_data_do_not_identify_is_refused(tmp_path):
    """A calibration bag without excitation (0 V throughout, the platform at rest): the length map and the offsets
    are not identified (cond > 1e6) and the dynamics fit runs to its bounds. Exit 1, no file. (Robot 777, the
    monostable robot that used to be refused here, calibrates since the offsets have their prior.)"""
    import subprocess
    import sys

    tplat = [sys.executable, "-m", "tplat_sim.cli"]
    scene = tmp_path / "still.yaml"
    raw = {**load_scene("sine").raw, "name": "still", "duration": 6.0, "fidelity": "ideal",
           "program": {"dv": {"type": "constant", "value": 0.0}}}  # fmt: skip
    scene.write_text(yaml.safe_dump(raw))
    bag, out = tmp_path / "still", tmp_path / "cal.yaml"
    sim = subprocess.run([*tplat, "sim", str(scene), "--out", str(bag)], capture_output=True, text=True)
    assert sim.returncode == 0, sim.stderr
    cmd = [*tplat, "calibrate", "all", str(bag), "-o", str(out), "--configs", "ekf2:rk4:1000", "--max-evals", "8"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    assert proc.returncode == 1 and "calibration refused" in proc.stderr, proc.stderr
    assert "hit its bounds" in proc.stderr or "implausible" in proc.stderr
    assert "Traceback" not in proc.stderr and not out.exists()
    assert "identifiability" in proc.stdout and "cond" in proc.stdout
    proc = subprocess.run([*cmd, "--write-invalid"], capture_output=True, text=True)
    assert proc.returncode == 1 and "MARKED INVALID" in proc.stderr and out.is_file()
    assert yaml.safe_load(out.read_text())["invalid"]
    with pytest.raises(CalibrationError, match="marked invalid|must be positive"):
        Calibration.load(out).apply_to(load_params("genb"))
    rp = subprocess.run([*tplat, "replay", str(bag), "--calib", str(out)], capture_output=True, text=True)
    assert rp.returncode in (1, 2) and "Traceback" not in rp.stderr and str(out) in rp.stderr


def test_the_length_map_of_drawn_robot_3_holds_on_a_step_from_the_other_well(tmp_path, genb):
    """Robot 3 of the ideal draw, calibrated on its sine: 3 kV on DEA 2 at t = 9 s of ``steps`` while the
    platform is still in the other well (DEA 2 short). The free fit of (5.10) read DEA 2 3.4 mm long there
    and the EKF diverged (docs/design-notes.md sec. 17); the parasitic form stays at the map's own scatter."""
    from tplat_sensing.bag.data import load_bag
    from tplat_sensing.calibration import actuator_outputs, length_targets
    from tplat_sensing.estimators.length_map import fit_length_map
    from tplat_sim.offline import simulate_to_bag

    def targets(scene, duration, seed):
        bag = tmp_path / scene
        simulate_to_bag(load_scene(scene).with_fidelity("ideal").with_duration(duration), bag, seed=seed,
                        plant_seed=3)  # fmt: skip
        data = load_bag(bag)
        dea = actuator_outputs(data, genb)
        return (*length_targets(data, dea, genb)[:3], data, dea)

    c_ref = (genb.dea_c0(0), genb.dea_c0(1))
    cap, volt, lengths, data, dea = targets("sine", 20.0, 100)
    cap_s, volt_s, lengths_s, _, _ = targets("steps", 12.0, 0)
    after = np.arange(len(cap_s)) >= 9 * 120  # camera frames after the 3 kV step on DEA 2 (120 fps)
    rms = {form: np.sqrt(np.mean((fit_length_map(cap, volt, lengths, c_ref, form=form)(cap_s, volt_s)
                                  - lengths_s)[after, 1] ** 2)) for form in ("free", "parasitic")}  # fmt: skip
    assert rms["free"] > 3e-4 and rms["parasitic"] < 1e-4, rms
    # robot 3 needs 2.5 s at 3 kV to switch: its sine never takes it to the negative well, and calibrate all says so
    cal = Calibration(length_map=fit_length_map(cap, volt, lengths, c_ref))
    pred = calmod.predicted_accuracy(cal, data, dea, genb)
    assert pred["well_share"]["negative"] < 0.01 and "hardly visits the negative well" in pred["warning"]


def test_the_moment_map_is_fitted_tuned_and_kept_only_where_it_lowers_the_tuned_cost(genb):
    """tune_configs gives EKF2+moment a beam-error moment map g(alpha) (fit_moment_map), tunes the filter again
    with it, and keeps it only where the tuned camera cost is lower; the map is the part of the moment state that
    is a function of alpha, over the alpha range of the track; plain EKF2 and EKF3 get none."""
    from tplat_sensing.replay import load_bag
    from tplat_sensing.tuning import evaluate_noise

    data, cal = load_bag(BAGS / "sine"), Calibration.load()
    problem = calmod.pose_problem(data, calmod.actuator_outputs(data, genb), cal, genb).window(8.0)
    logs: list[str] = []
    plain, moment = calmod.tune_configs(problem, [EkfConfig(), EkfConfig(augment="moment")], max_evals=12,
                                        log=logs.append)  # fmt: skip
    assert "moment_map_fit" not in plain.info and not plain.moment_map
    fit = moment.info["moment_map_fit"]
    without, with_map = fit["cost_without_with"]
    assert fit["kept"] == bool(moment.moment_map) == (with_map < without) and fit["degree"] == calmod.MOMENT_MAP_DEGREE
    assert any("moment map g(alpha)" in line for line in logs)
    # the fit itself: the tuned filter's moment state over its alpha, least squares
    tuned = calmod.with_noise(EkfConfig(augment="moment"), replace_map(moment))
    coef, (lo, hi) = calmod.fit_moment_map(problem, tuned)
    _err, track = evaluate_noise(problem, tuned, max_resets=None)
    a, d = track.x[:, 1], track.x[:, 5]
    assert (lo, hi) == (a.min(), a.max()) and len(coef) == calmod.MOMENT_MAP_DEGREE + 1
    resid = d - np.polynomial.polynomial.polyval(a, coef)
    assert (
        abs(resid.mean()) < 1e-3 * np.abs(d).max()
        and np.abs(np.polynomial.polynomial.polyfit(a, resid, 2)).max() < 1e-9
    )
    kept = moment if moment.moment_map else replace_map(moment, fit["coefficients"], fit["alpha_range_rad"])
    back = NoiseEntry.from_dict(kept.as_dict(), "again")
    assert back.moment_map == tuple(kept.moment_map) and calmod.with_noise(EkfConfig(augment="moment"), back).moment_map
    with pytest.raises(ValueError, match="needs the moment state"):
        calmod.fit_moment_map(problem, EkfConfig())


def replace_map(entry: NoiseEntry, coef=(), lo_hi=None) -> NoiseEntry:
    """``entry`` with (or, by default, without) a moment map."""
    from dataclasses import replace

    return replace(entry, moment_map=tuple(coef), moment_map_range=None if lo_hi is None else tuple(lo_hi))


def test_the_position_map_recovers_a_kinematic_error_the_filter_cannot_see(genb, ideal_bags, ideal_calibration):
    """fit_position_map: a camera whose q_x, q_y and alpha differ from the model's by known functions of alpha
    (what a strip that is not the BCM (4.12) does to the reduced kinematics) gives a map equal to those
    functions on the alpha range of the bag; the published pose then carries it, and the filter's states do
    not change. A file's map without the alpha polynomial (before stop 34) still loads, with dalpha = 0."""
    from dataclasses import replace

    from tplat_sensing.estimators.pose import PoseEstimator, position_offsets
    from tplat_sensing.replay import load_bag
    from tplat_sensing.tuning import evaluate_noise

    data = load_bag(ideal_bags / "sine")
    problem = calmod.pose_problem(data, calmod.actuator_outputs(data, genb), ideal_calibration, genb).window(10.0)
    a = problem.cam_q[:, 2]
    true_x, true_y = 2e-4 - 1.5e-3 * a + 4e-3 * a**2, -1e-4 + 6e-3 * a**2  # [m]
    true_a = 3e-3 - 1e-2 * a + 4e-2 * a**2  # [rad]: 0.17 deg at 0, 0.5 deg at 0.2 rad
    shifted = replace(problem, cam_q=problem.cam_q + np.column_stack([true_x, true_y, true_a]))
    cfg = replace(ideal_calibration.config_with_noise(EkfConfig(augment="none")), position_map=())
    pmap, fit = calmod.fit_position_map(shifted, cfg)
    lo, hi = pmap["alpha_range_rad"]
    assert lo < -0.15 and hi > 0.15 and fit["degree"] == calmod.POSITION_MAP_DEGREE  # the sine switches both ways
    # least squares is linear in the camera: the shifted bag's map is the bag's own (the ideal calibration's
    # remaining bias, tenths of a mm) plus the known functions, at the filter's alpha (its error of a few mrad
    # times their slope: < 20 um)
    own, _fit = calmod.fit_position_map(problem, cfg)
    assert own["alpha_range_rad"] == [lo, hi]
    grid = np.linspace(lo, hi, 50)
    keys = ("q_x_m", "q_y_m", "alpha_rad")
    mapped = replace(cfg, position_map=tuple(tuple(pmap[k]) for k in keys), position_map_range=(lo, hi))
    off = position_offsets(mapped, grid) - position_offsets(
        replace(mapped, position_map=tuple(tuple(own[k]) for k in keys)), grid
    )
    p = np.polynomial.polynomial
    np.testing.assert_allclose(off[:, 0], p.polyval(grid, [2e-4, -1.5e-3, 4e-3]), atol=2e-5)
    np.testing.assert_allclose(off[:, 1], p.polyval(grid, [-1e-4, 0.0, 6e-3]), atol=2e-5)
    np.testing.assert_allclose(off[:, 2], p.polyval(grid, [3e-3, -1e-2, 4e-2]), atol=2e-4)  # 0.01 deg
    without, with_map = fit["rms_without_mm"], fit["rms_with_mm"]
    assert with_map[0] < 0.5 * without[0] and with_map[1] < 0.5 * without[1], fit
    alpha_without, alpha_with = fit["alpha_rms_without_with_deg"]
    assert alpha_with < 0.5 * alpha_without, fit
    err_map, track_map = evaluate_noise(shifted, mapped, max_resets=None)
    err, track = evaluate_noise(shifted, cfg, max_resets=None)
    np.testing.assert_array_equal(track_map.x, track.x)  # the filter itself is the same
    np.testing.assert_allclose(track_map.q - track.q, position_offsets(mapped, track.q[:, 2]), atol=1e-15)
    assert err_map["rms"]["q_x_mm"] < 0.5 * err["rms"]["q_x_mm"]
    assert err_map["rms"]["alpha_deg"] < 0.5 * err["rms"]["alpha_deg"]
    # beyond the fitted range: the tangent line at the nearer end for up to POSITION_MAP_REACH, constant further
    from tplat_sensing.estimators.pose import POSITION_MAP_REACH

    d = [p.polyder(mapped.position_map[k]) for k in range(3)]
    step = 0.5 * POSITION_MAP_REACH
    beyond = position_offsets(mapped, np.array([hi + step, lo - step]))
    far = position_offsets(mapped, np.array([hi + 3 * POSITION_MAP_REACH, lo - 3 * POSITION_MAP_REACH]))
    edge = position_offsets(mapped, np.array([hi + POSITION_MAP_REACH, lo - POSITION_MAP_REACH]))
    at = position_offsets(mapped, np.array([hi, lo]))
    for k in range(3):
        np.testing.assert_allclose(beyond[:, k], at[:, k] + [step * p.polyval(hi, d[k]), -step * p.polyval(lo, d[k])])
        np.testing.assert_allclose(edge[:, k], at[:, k] + 2 * (beyond[:, k] - at[:, k]))
    np.testing.assert_array_equal(far, edge)
    # the live path (one pose per update, Python floats) is the offline path's, inside, beyond and far out
    points = np.array([lo, 0.5 * (lo + hi), hi, hi + step, lo - step, hi + 3 * POSITION_MAP_REACH])
    single = np.vstack([position_offsets(mapped, points[i : i + 1]) for i in range(len(points))])
    np.testing.assert_allclose(single, position_offsets(mapped, points), rtol=1e-13, atol=1e-18)
    # an entry carries it through the file to every consumer of config_with_noise
    entry = replace(ideal_calibration.noise_for("ekf2", "rk4", 1000.0), position_map=pmap)
    back = NoiseEntry.from_dict(entry.as_dict(), "again")
    assert back.position_map == pmap
    assert calmod.with_noise(EkfConfig(augment="none"), back).position_map == mapped.position_map
    assert PoseEstimator(genb, calmod.with_noise(EkfConfig(augment="moment"), back)).cfg.position_map == ()
    old_file = {k: v for k, v in entry.as_dict().items()}  # a map of q_x and q_y only: dalpha = 0
    old_file["position_map"] = {k: v for k, v in old_file["position_map"].items() if k != "alpha_rad"}
    old = calmod.with_noise(EkfConfig(augment="none"), NoiseEntry.from_dict(old_file, "old"))
    assert len(old.position_map) == 2
    off_old = position_offsets(old, grid)
    np.testing.assert_array_equal(off_old[:, :2], position_offsets(mapped, grid)[:, :2])
    np.testing.assert_array_equal(off_old[:, 2], 0.0)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"q_x_m": [float("nan"), 0.0]}, r"position_map.q_x_m\[0\]: must be finite"),
        ({"q_y_m": [0.0] * 9}, "position_map.q_y_m: expected a list of 1 to 8 numbers"),
        ({"alpha_range_rad": [0.3, -0.2]}, r"position_map_range: \[alpha_lo, alpha_hi\]"),
        ({"alpha_range_rad": None}, "alpha_range_rad: expected a list of 2"),
        ({"q_z_m": [0.0]}, "position_map: unknown q_z_m"),
        ({"alpha_rad": [0.0, float("inf")]}, r"position_map.alpha_rad\[1\]: must be finite"),
    ],
)
def test_a_malformed_position_map_is_refused_naming_the_field(change, message):
    entry = {"estimator": "ekf2", "integrator": "rk4", "rate_hz": 1000.0, "s_f": [1e-8, 1e-4, 1e-3, 10.0],
             "s_h": [1e-9, 1e-9], "position_map": {"q_x_m": [1e-4, 0.0], "q_y_m": [0.0], "alpha_range_rad": [-0.2, 0.3],
                                                    **change}}  # fmt: skip
    with pytest.raises(CalibrationError, match=message):
        NoiseEntry.from_dict(entry, "noise[0]")
