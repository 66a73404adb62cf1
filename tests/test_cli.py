"""The tplat command: JSON contracts, plots, and clear errors on bad input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

TPLAT = [sys.executable, "-m", "tplat_sim.cli"]


def run(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    proc = subprocess.run([*TPLAT, *args], capture_output=True, text=True, timeout=300)
    if check and proc.returncode != 0:
        raise AssertionError(f"tplat {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


@pytest.fixture(scope="module")
def bistability_json():
    return json.loads(run("analyze", "bistability", "--json", "--no-plots").stdout)


def test_bistability_json_contract(bistability_json):
    d = bistability_json
    assert d["params"] == "genb"
    keys = {"model", "dv_kv", "q_x_mm", "q_y_mm", "alpha_deg", "stable"}
    for e in d["equilibria"]:
        assert keys <= set(e)
        assert e["model"] in ("full", "reduced")
    for model in ("full", "reduced"):
        covered = {round(e["dv_kv"], 3) for e in d["equilibria"] if e["model"] == model}
        assert {0.0, 2.5, -2.5, 3.0, -3.0} <= covered
    stable0 = sorted(
        e["alpha_deg"] for e in d["equilibria"] if e["model"] == "full" and e["dv_kv"] == 0 and e["stable"]
    )
    assert stable0 == pytest.approx([-14.44, 21.21], abs=0.02)
    assert d["neutral"]["bistable_by_hessian_criterion"] is True


def test_bistability_set_and_symmetric():
    d = json.loads(run("analyze", "bistability", "--json", "--no-plots", "--symmetric", "right").stdout)
    assert d["neutral"]["bistable_by_hessian_criterion"] is False
    d = json.loads(run("analyze", "bistability", "--json", "--no-plots", "--set", "l_cr1=3.425mm").stdout)
    assert "l_cr1=3.425mm" in d["params"]
    assert len([e for e in d["equilibria"] if e["model"] == "full" and e["dv_kv"] == 0 and e["stable"]]) == 1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--set", "l_cr1=3kPa"], "l_cr1: unit 'kPa' is a pressure"),
        (["--set", "nonsense=1"], "nonsense: unknown parameter"),
        (["--set", "l_b"], "expected NAME=VALUE"),
        (["--params", "/no/such/file.yaml"], "neither a built-in parameter set"),
    ],
)
def test_bad_input_gives_clear_error(args, message):
    proc = run("analyze", "bistability", "--no-plots", *args, check=False)
    assert proc.returncode == 2
    assert message in proc.stderr
    assert "Traceback" not in proc.stderr


def test_bistability_plots(tmp_path: Path):
    run("analyze", "bistability", "--out", str(tmp_path), "--hessian-grid", "7")
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert pngs == ["equilibrium_map_genb.png", "hessian_criterion_genb.png", "landscape_genb.png"]
    for p in tmp_path.glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 20_000


def test_rdea_json_and_plots(tmp_path: Path):
    d = json.loads(run("analyze", "rdea", "--json", "--out", str(tmp_path)).stdout)
    rows = {(r["geometry"], r["voltage_kv"]): r for r in d["comparison"]}
    assert rows[("hollow", 3.5)]["max_abs_err_1r_mpa"] < rows[("hollow", 3.5)]["max_abs_err_su_mpa"]
    assert rows[("passive", 3.5)]["max_abs_err_su_mpa"] < rows[("passive", 3.5)]["max_abs_err_1r_mpa"]
    assert len(d["plots"]) == 3 and all(Path(p).is_file() for p in d["plots"])


def test_dynamics_json():
    d = json.loads(run("analyze", "dynamics", "--json").stdout)
    times = sorted(r["t_zero_crossing_s"] for r in d["switching"]["responses"])
    assert len(times) == 2 and 0.2 < times[0] < times[1] < 3.0
    s = d["stiffness"]
    assert s["ekf3_full_median"] > 1000 > s["ekf2_reduced_median"]


def test_live_commands_keep_discovery_on_this_host_unless_told():
    """tplat run/demo/soak/record: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST by default; the user's setting wins."""
    from tplat_sim.ros.launch import ros_network_env

    env = ros_network_env(None, base={})
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and "ROS_DOMAIN_ID" not in env
    env = ros_network_env(7, base={"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_DOMAIN_ID": "3"})
    assert env == {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET", "ROS_DOMAIN_ID": "7"}
    for cmd in (["run", "sine"], ["demo"], ["soak"], ["record", "out/x"]):
        proc = subprocess.run([*TPLAT, *cmd, "--domain-id", "999"], capture_output=True, text=True)
        assert proc.returncode == 2 and "outside the ROS domain ids 0..232" in proc.stderr, cmd


def test_report_commands_do_not_write_into_a_named_directory_without_force(tmp_path):
    """analyze/bench/demo --out DIR: a DIR that already holds files is written into only with --force."""
    keep = tmp_path / "mine.txt"
    keep.write_text("not the tool's")
    for cmd in (["analyze", "rdea"], ["analyze", "bistability"], ["analyze", "overview"], ["bench", "estimators"],
                ["demo"]):  # fmt: skip
        proc = subprocess.run([*TPLAT, *cmd, "--out", str(tmp_path)], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2 and "--force" in proc.stderr, (cmd, proc.stderr)
    ok = subprocess.run([*TPLAT, "analyze", "rdea", "--out", str(tmp_path), "--force"], capture_output=True,
                        text=True, timeout=300)  # fmt: skip
    assert ok.returncode == 0 and keep.read_text() == "not the tool's" and (tmp_path / "rdea_hollow_core.png").is_file()
    assert not list(tmp_path.glob(".*partial*"))  # written under a temporary name, then renamed


def test_a_closed_pipe_ends_the_command_quietly():
    """``tplat ... | head``: no traceback when the reader goes away (exit status 141, as for SIGPIPE)."""
    proc = subprocess.Popen([*TPLAT, "analyze", "backbone", "--segments", "20"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    proc.stdout.close()  # nobody reads: the first print hits a closed pipe
    err = proc.stderr.read()
    assert proc.wait(timeout=120) == 141 and "Traceback" not in err, err


def test_tplat_sensings_own_verbs_run_without_loading_other_packages_verbs():
    """``tplat replay`` and the other verbs no package extends skip the entry-point scan; ``bag`` and ``--help`` do not."""
    from tplat_sensing.cli import SELF_CONTAINED_VERBS, build_parser

    own = build_parser(load_plugins=False)._subparsers._group_actions[0].choices  # tplat_sensing's verbs alone
    assert SELF_CONTAINED_VERBS == set(own) - {"bag"}  # bag is the one group other packages add to (bag plot)
    probe = ("import sys, io, contextlib; from tplat_sensing.cli import main\n"
             "with contextlib.redirect_stdout(io.StringIO()) as out: rc = main(sys.argv[1:])\n"
             "print(rc, 'tplat_sim.cli' in sys.modules, 'plot' in out.getvalue())")  # fmt: skip
    run = lambda *a: subprocess.run([sys.executable, "-c", probe, *a], capture_output=True, text=True,  # noqa: E731
                                    check=True, cwd=Path(__file__).parents[1]).stdout.split()  # fmt: skip
    assert run("replay", "bags/stairs", "--json") == ["0", "False", "False"]
    out = subprocess.run([sys.executable, "-m", "tplat_sensing.cli", "bag", "--help"], capture_output=True, text=True,
                         cwd=Path(__file__).parents[1])  # fmt: skip
    assert out.returncode == 0 and "plot" in out.stdout  # tplat_sim's bag plot: the plugins were loaded
