"""The streaming replay: bag windows, the EKF and its scoring in pieces, equal to one pass over the whole bag."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from tplat_sensing.bag.data import iter_bag, load_bag
from tplat_sensing.bag.reader import BagReader
from tplat_sensing.calibration import calibration_for_bag
from tplat_sensing.estimators.actuator import ActuatorEstimator, run_actuator_stage
from tplat_sensing.estimators.pose import EkfConfig, PoseErrorStream, PoseEstimator, PoseStream, pose_errors
from tplat_sensing.params import load_params
from tplat_sensing.replay import replay_pose

BAGS = Path(__file__).resolve().parents[1] / "bags"
TPLAT = [sys.executable, "-m", "tplat_sim.cli"]
TIMING = {"real_time_factor", "wall_s", "stages_s", "compute_real_time_factor", "estimator_real_time_factor",
          "actuator_real_time_factor", "io_real_time_factor"}  # fmt: skip


@pytest.fixture(scope="module")
def pushing():
    """bags/manual_pushing: its DEA estimates, with a stretch of invalid and NaN measurements added."""
    data = load_bag(BAGS / "manual_pushing")
    cal = calibration_for_bag(None, data.custom)
    nominal = load_params("genb")
    dea, _ = run_actuator_stage(data, ActuatorEstimator(cal.length_map_for(nominal)))
    valid = (dea.health == 0).all(axis=1)
    valid[4000:4100] = False
    dea.length[7000:7005] = np.nan
    return data, cal, cal.apply_to(nominal), dea, valid


@pytest.mark.parametrize("cfg", [EkfConfig(), EkfConfig(estimator="ekf3", integrator="sdirk"),
                                 EkfConfig(augment=("force", "bias")), EkfConfig(integrator="rk45", rate_hz=2000.0)],
                         ids=["ekf2", "ekf3", "ekf2+force+bias", "ekf2-rk45-2kHz"])  # fmt: skip
def test_pose_stream_in_pieces_is_the_whole_run_bit_for_bit(pushing, cfg):
    """Pieces of 1 to 3000 measurements, carried brackets, resets, gaps: the track of PoseEstimator.run."""
    _data, cal, p, dea, valid = pushing
    cfg = cal.config_with_noise(cfg)
    ref = PoseEstimator(p, cfg).run(dea.stamp_ns, dea.length, dea.actuation_voltage, valid)
    rng = np.random.default_rng(1)
    cuts = np.unique(np.r_[0, 1, 2, rng.integers(0, len(dea), 25), len(dea)])
    stream = PoseStream(p, cfg)
    pieces = [stream.feed(dea.stamp_ns[a:b], dea.length[a:b], dea.actuation_voltage[a:b], valid[a:b])
              for a, b in zip(cuts[:-1], cuts[1:], strict=True)]  # fmt: skip
    pieces.append(stream.finish())
    for name in ("t_ns", "x", "p_diag", "nis", "flags", "q"):
        got = np.concatenate([getattr(t, name) for t in pieces])
        assert np.array_equal(got, getattr(ref, name), equal_nan=True), name
    assert stream.resets == ref.resets and stream.min_p_eig == ref.min_p_eig


def test_pose_error_stream_is_pose_errors(pushing):
    data, cal, p, dea, valid = pushing
    track = PoseEstimator(p, cal.config_with_noise(EkfConfig())).run(dea.stamp_ns, dea.length, dea.actuation_voltage,
                                                                     valid)  # fmt: skip
    ref = pose_errors(track, data.camera_stamp, data.camera_q)
    errs = PoseErrorStream()
    cuts = np.linspace(0, len(track.t_ns), 9).astype(int)
    cam = np.searchsorted(data.camera_stamp, track.t_ns[np.minimum(cuts, len(track.t_ns) - 1)] + 3_000_000)
    cam[-1] = len(data.camera_stamp)  # camera frames a little ahead of the track, and some behind it
    for i in range(len(cuts) - 1):
        sl = slice(cuts[i], cuts[i + 1])
        piece = type(track)(track.t_ns[sl], track.q[sl], track.x[sl], track.p_diag[sl], track.nis[sl], track.flags[sl])
        errs.feed(piece, data.camera_stamp[cam[i] : cam[i + 1]], data.camera_q[cam[i] : cam[i + 1]])
    got = errs.result()
    assert got["frames"] == ref["frames"]
    for k, v in ref["rms"].items():
        assert math.isclose(got["rms"][k], v, rel_tol=1e-12), k
    assert math.isclose(got["mean_abs_alpha_err_deg"], ref["mean_abs_alpha_err_deg"], rel_tol=1e-12)


def test_bag_windows_hold_the_whole_bag():
    """Windows of 1.3 s: their blocks, camera pairs and metadata join into load_bag's arrays."""
    whole = load_bag(BAGS / "steps", truth=False)
    windows = list(iter_bag(BAGS / "steps", window_s=1.3, truth=False))
    assert len(windows) > 8 and all(w.custom == whole.custom for w in windows)  # a window: whole chunks (~2.3 s)
    for name in ("sequence", "block_stamp", "status", "camera_stamp", "camera_q", "camera_pivot"):
        assert np.array_equal(np.concatenate([getattr(w, name) for w in windows]), getattr(whole, name)), name
    assert np.array_equal(np.concatenate([w.voltage for w in windows], axis=1), whole.voltage)
    assert all(len(w.camera_stamp) == len(w.camera_q) for w in windows)
    assert BagReader(BAGS / "steps").peek_custom_data() == whole.custom


def test_a_decode_per_chunk_reads_what_a_decode_per_window_reads(monkeypatch):
    """The chunks held for one decode are bounded in bytes too (a bag with few amplifier blocks): decoding
    after every chunk gives the same bag as decoding once per window (bag.data.FLUSH_BYTES)."""
    from tplat_sensing.bag import data

    per_window = load_bag(BAGS / "steps")
    monkeypatch.setattr(data, "FLUSH_BYTES", 1)
    per_chunk = load_bag(BAGS / "steps")
    for name in ("sequence", "block_stamp", "status", "voltage", "current", "camera_stamp", "camera_q", "truth_stamp"):
        assert np.array_equal(getattr(per_chunk, name), getattr(per_window, name)), name
    assert all(np.array_equal(per_chunk.truth[k], per_window.truth[k]) for k in per_window.truth)


@pytest.mark.parametrize("estimator", ["ekf2", "ekf3", "model"])
def test_streaming_replay_equals_the_whole_bag_replay(estimator):
    """Windows of 1.7 s against the bag in memory (one window): every figure to 1e-12."""
    integ = "sdirk" if estimator == "ekf3" else "rk4"
    bag = BAGS / "manual_pushing"
    a, ta = replay_pose(bag, estimator=estimator, integrator=integ, window_s=1.7)
    b, tb = replay_pose(bag, estimator=estimator, integrator=integ, data=load_bag(bag))
    assert set(a) == set(b)
    for k in set(a) - TIMING:
        if isinstance(a[k], dict):
            for kk in a[k]:
                assert math.isclose(a[k][kk], b[k][kk], rel_tol=1e-12), (k, kk)
        elif isinstance(a[k], float) and not math.isnan(b[k]):
            assert math.isclose(a[k], b[k], rel_tol=1e-12), k
        elif not isinstance(a[k], float):
            assert a[k] == b[k], k
    assert np.array_equal(ta.x, tb.x, equal_nan=True)
    stages = a["stages_s"]
    assert set(stages) == {"startup", "io", "actuator", "estimator", "evaluation"}
    assert a["wall_s"] >= sum(stages.values()) * 0.99 and a["real_time_factor"] > a["compute_real_time_factor"]


def test_streaming_replay_memory_is_bounded_by_the_window():
    """Peak traced memory of a 30 s replay in 2 s windows against the bag read whole (the old replay)."""
    bag = BAGS / "sine"
    replay_pose(bag, window_s=2.0, keep_track=False)  # kernels and caches first
    tracemalloc.start()
    replay_pose(bag, window_s=2.0, keep_track=False)
    _, streaming = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    tracemalloc.start()
    replay_pose(bag, data=load_bag(bag))
    _, whole = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert streaming < 0.5 * whole, (streaming / 1e6, whole / 1e6)  # 8.6 MB against 25 MB when written


def test_replay_plot_and_out_stream(tmp_path):
    """`tplat replay --plot --out`: the odometry bag holds the estimate at every update, as the whole-bag track."""
    bag = BAGS / "stairs"
    png, out = tmp_path / "p.png", tmp_path / "odo"
    proc = subprocess.run([*TPLAT, "replay", str(bag), "--json", "--plot", str(png), "--out", str(out)],
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    assert png.stat().st_size > 10_000 and res["out"] == str(out) and res["real_time_factor"] > 0
    _, track = replay_pose(bag, data=load_bag(bag))
    odo = [m.decode() for m in BagReader(out).messages(["/tplat/pose/odometry"])]
    assert len(odo) == int(np.isfinite(track.q).all(axis=1).sum())
    for i in (0, len(odo) // 2, len(odo) - 1):
        assert odo[i]["header"]["stamp_ns"] == track.t_ns[i]
        # to rounding, not bits: the CLI's process may run another compiled specialisation of the fast-math
        # kernels than this one (with cold numba caches they differed by 1 ulp; design notes sec. 19)
        np.testing.assert_allclose(odo[i]["position"][:2], track.q[i, :2], rtol=0, atol=1e-12)
    n_cam = sum(1 for _ in BagReader(bag).messages(["/tplat/camera/pose"]))
    assert sum(1 for _ in BagReader(out).messages(["/tplat/camera/pose"])) == n_cam
    # the platform markers at 30 Hz, estimate and camera, each drawn at its pose (tplat_sensing.markers)
    from tplat_sensing.calibration import Calibration
    from tplat_sensing.markers import decode_marker_array, platform_markers
    from tplat_sensing.params import load_params

    arrays = [decode_marker_array(m.data) for m in BagReader(out).messages(["/tplat/markers"])]
    est = [(t, ms) for t, _, ms in arrays if ms[0].ns == "estimate"]
    cam = [(t, ms) for t, _, ms in arrays if ms[0].ns == "camera"]
    duration = (track.t_ns[-1] - track.t_ns[0]) / 1e9
    assert 29 * duration <= len(est) <= 30 * duration + 1 and 20 * duration <= len(cam) <= 30 * duration + 1
    assert min(np.diff([t for t, _ in est])) >= 1e9 / 30
    k = {int(t): i for i, t in enumerate(track.t_ns)}[est[5][0]]
    again = platform_markers(track.q[k], Calibration.load().apply_to(load_params("genb")))
    np.testing.assert_allclose([m.scale for m in est[5][1]], [m.scale for m in again], rtol=1e-12, atol=0)  # as above
    view = subprocess.run([*TPLAT, "bag", "view", str(out), "-o", str(tmp_path / "v.png"), "--at", "0", "5"],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert view.returncode == 0 and "2 instants" in view.stdout and (tmp_path / "v.png").stat().st_size > 10_000
    bad = subprocess.run([*TPLAT, "bag", "view", str(bag), "-o", str(tmp_path / "w.png")], capture_output=True,
                         text=True, timeout=120)  # fmt: skip
    assert bad.returncode == 2 and "no /tplat/markers messages" in bad.stderr
    import shutil

    cut = tmp_path / "cut"  # a damaged bag: what precedes the damage is shown, and the damage said
    shutil.copytree(out, cut)
    mcap = next(cut.glob("*.mcap"))
    with open(mcap, "r+b") as fh:
        fh.truncate(mcap.stat().st_size // 2)
    view = subprocess.run([*TPLAT, "bag", "view", str(cut), "-o", str(tmp_path / "c.png")], capture_output=True,
                          text=True, timeout=120)  # fmt: skip
    assert view.returncode == 0 and "truncated or damaged" in view.stderr and (tmp_path / "c.png").is_file()
