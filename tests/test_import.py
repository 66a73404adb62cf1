"""Real recordings in: CSV and MATLAB logs imported as bags (tplat bag import / export), and their checks."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest
from scipy import io

from tplat_sensing.bag.data import load_bag
from tplat_sensing.bag.importer import ColumnMapping, LogImportError, import_log, read_log
from tplat_sensing.replay import replay_pose
from tplat_sim.offline import simulate_to_bag
from tplat_sim.scene import load_scene

TPLAT = [sys.executable, "-m", "tplat_sim.cli"]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """A 3 s simulator bag and its CSV export."""
    d = tmp_path_factory.mktemp("import")
    bag = d / "steps"
    simulate_to_bag(load_scene("steps").with_duration(3.0), bag, seed=4)
    proc = subprocess.run([*TPLAT, "bag", "export", str(bag), "--csv", str(d / "steps.csv"), "--json"],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return bag, d / "steps.csv"


def _rows(path):
    with open(path) as fh:
        r = list(csv.reader(fh))
    return r[0], r[1:]


def test_a_csv_log_imports_as_the_bag_it_came_from(exported, tmp_path):
    """Samples, block stamps and sequences bit for bit; camera frames on the sample grid; the same pose errors."""
    bag, path = exported
    out = tmp_path / "imp"
    proc = subprocess.run([*TPLAT, "bag", "import", "--csv", str(path), "--out", str(out), "--json"],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    res = json.loads(proc.stdout)
    a, b = load_bag(bag, truth=False), load_bag(out)
    assert res["blocks"] == len(a.sequence) and res["lost_blocks"] == 0 and res["saturated_samples"] == 0
    for name in ("sequence", "block_stamp", "voltage", "current"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert len(b.camera_stamp) == len(a.camera_stamp)
    assert np.max(np.abs(b.camera_stamp - a.camera_stamp)) <= 50_000  # on the nearest 100 us sample
    np.testing.assert_allclose(b.camera_q, a.camera_q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(b.camera_pivot, a.camera_pivot, rtol=0, atol=1e-15)
    ra, _ = replay_pose(bag)
    rb, _ = replay_pose(out)
    for k, v in ra["rms"].items():
        assert abs(rb["rms"][k] - v) <= 0.01 * v, (k, v, rb["rms"][k])


def test_a_matlab_log_in_lab_units_imports_as_the_csv_does(exported, tmp_path):
    """kV, mA and ms in one vector per signal, and a Speedgoat-style matrix (signals in rows), with scales."""
    _bag, path = exported
    csv_bag = tmp_path / "from_csv"
    import_log(path, csv_bag)
    cols = read_log(path, ColumnMapping())
    lab = {"t_ms": cols["time"] * 1e3, "V1": cols["v_1"] / 1e3, "V2": cols["v_2"] / 1e3, "I1": cols["i_1"] * 1e3,
           "I2": cols["i_2"] * 1e3}  # fmt: skip
    io.savemat(tmp_path / "log.mat", lab)
    io.savemat(tmp_path / "sg.mat", {"data": np.vstack([lab[k] for k in ("t_ms", "V1", "V2", "I1", "I2")])})
    scale = "time=1e-3,v=1000,i=1e-3"
    runs = {"vectors": ["--mat", str(tmp_path / "log.mat"), "--columns", "time=t_ms,v_1=V1,v_2=V2,i_1=I1,i_2=I2"],
            "matrix": ["--mat", str(tmp_path / "sg.mat"), "--matrix", "data", "--columns", "time=0,v_1=1,v_2=2,i_1=3,i_2=4"]}  # fmt: skip
    ref = load_bag(csv_bag)
    for name, argv in runs.items():
        out = tmp_path / name
        proc = subprocess.run([*TPLAT, "bag", "import", *argv, "--scale", scale, "--out", str(out)],
                              capture_output=True, text=True, timeout=120)  # fmt: skip
        assert proc.returncode == 0, (name, proc.stderr)
        got = load_bag(out)
        assert np.array_equal(got.block_stamp, ref.block_stamp), name
        np.testing.assert_allclose(got.voltage, ref.voltage, rtol=1e-6, atol=1e-4)
        np.testing.assert_allclose(got.current, ref.current, rtol=1e-6, atol=1e-12)


def _write(path, t, v, i):
    with open(path, "w") as fh:
        fh.write("time,v_1,v_2,i_1,i_2\n")
        for r in range(len(t)):
            fh.write(",".join(repr(float(x)) for x in (t[r], v[0, r], v[1, r], i[0, r], i[1, r])) + "\n")


def test_a_bad_log_is_a_clear_error_and_allowed_damage_is_marked(tmp_path):
    n = 2000
    t = np.arange(n) / 1e4
    v = np.vstack([1000 + 100 * np.sin(2e3 * np.pi * t)] * 2)
    i = np.vstack([1e-3 * np.cos(2e3 * np.pi * t)] * 2)
    cases = {}
    _write(tmp_path / "slow.csv", np.arange(n) / 5e3, v, i)
    cases["slow.csv"] = "sampled at 5000.0 Hz; the actuator stage runs at 10000 Hz"
    keep = np.r_[0:705, 765:n]  # 60 samples missing: blocks 36, 37 and the cut blocks 35 and 38 are lost
    _write(tmp_path / "gap.csv", t[keep], v[:, keep], i[:, keep])
    cases["gap.csv"] = "1 gap(s) in time, the first after t = 0.070400 s (60 samples missing). --allow-gaps"
    vn = v.copy()
    vn[1, 33] = np.nan
    _write(tmp_path / "nan.csv", t, vn, i)
    cases["nan.csv"] = "1 row(s) with NaN or inf samples, the first at data row 34"
    back = t.copy()
    back[10] = back[8]
    _write(tmp_path / "back.csv", back, v, i)
    cases["back.csv"] = "time does not rise at data row(s) [11]"
    (tmp_path / "cols.csv").write_text("t,v_1,v_2,i_1,i_2\n0,1,1,0,0\n")
    cases["cols.csv"] = "no column 'time' for time"
    for name, msg in cases.items():
        with pytest.raises(LogImportError) as exc:
            import_log(tmp_path / name, tmp_path / ("bag_" + name))
        assert msg in str(exc.value), (name, str(exc.value))
        assert not (tmp_path / ("bag_" + name)).exists()
    proc = subprocess.run([*TPLAT, "bag", "import", "--csv", str(tmp_path / "gap.csv"), "--out", str(tmp_path / "g")],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 2 and "--allow-gaps" in proc.stderr and "Traceback" not in proc.stderr
    res = import_log(tmp_path / "gap.csv", tmp_path / "g", allow_gaps=True)
    data = load_bag(tmp_path / "g")
    assert res["lost_blocks"] == 4 and res["dropped_samples"] == 20 and len(data.sequence) == n // 20 - 4
    assert np.diff(data.sequence).tolist().count(5) == 1 and set(np.diff(data.sequence).tolist()) == {1, 5}
    vc = v.copy()
    vc[0, 100:105] = 3200.0  # beyond the amplifier's 3.1 kV full scale
    _write(tmp_path / "clip.csv", t, vc, i)
    res = import_log(tmp_path / "clip.csv", tmp_path / "c")
    data = load_bag(tmp_path / "c")
    assert res["saturated_samples"] == 5 and (data.status[:, 0] & 16).sum() == 16 and not (data.status[:, 1] & 16).any()
    res = import_log(tmp_path / "nan.csv", tmp_path / "n", allow_nan=True)
    assert res["nan_samples"] == 1 and np.isnan(load_bag(tmp_path / "n").voltage[1, 33])
