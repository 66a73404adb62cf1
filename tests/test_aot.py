"""The ahead-of-time build of the kernels (tplat_sensing.aot) and the lazy numba of tplat_sensing.jit.

A replay on the build never imports numba, and its figures are those of numba's kernels, bit for bit.
The build's unboxing trusts its signatures, so arguments of other types must go to numba, never to it.
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tplat_sensing import aot, jit
from tplat_sensing.params import load_params

BAGS = Path(__file__).parents[1] / "bags"

_REPLAY = """import json, sys
from tplat_sensing import jit
from tplat_sim.cli import main
import io, contextlib
buf = io.StringIO()
with contextlib.redirect_stdout(buf):
    rc = main(["replay", *sys.argv[1:], "--json", "--no-progress"])
res = json.loads(buf.getvalue())
print(json.dumps({"rc": rc, "numba": jit.numba_loaded(), "numba_imported": "numba" in sys.modules, "res": res}))
"""

#: fields of the replay JSON that are timings (they differ from run to run)
_TIMING = {"real_time_factor", "wall_s", "stages_s", "compute_real_time_factor", "estimator_real_time_factor",
           "actuator_real_time_factor", "io_real_time_factor"}  # fmt: skip


def _replay(args: list[str], *, no_aot: bool) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "TPLAT_NO_AOT"}
    if no_aot:
        env["TPLAT_NO_AOT"] = "1"
    proc = subprocess.run([sys.executable, "-c", _REPLAY, *args], capture_output=True, text=True, env=env,
                          timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _close(a, b, path: str = "") -> list[str]:
    """Where two replay JSONs differ beyond rounding: floats to 1e-12 relative, the smallest eigenvalue of P (a
    nearly singular direction, computed at rounding level) to 1e-2; everything else exactly."""
    if isinstance(a, dict):
        return [d for k in a if k not in _TIMING for d in _close(a[k], b.get(k), f"{path}.{k}")]
    if isinstance(a, float) and isinstance(b, float) and not isinstance(a, bool):
        rel = 1e-2 if path.endswith("min_p_eigenvalue") else 1e-12
        return [] if a == b or abs(a - b) <= rel * max(abs(a), abs(b)) else [f"{path}: {a} != {b}"]
    return [] if a == b else [f"{path}: {a} != {b}"]


def test_the_build_is_current():
    assert aot.status() == "current", f"the ahead-of-time build is {aot.status()}: run make bootstrap"


@pytest.mark.parametrize("args", [["bags/steps"], ["bags/steps", "--estimator", "ekf3"],
                                  ["bags/steps", "--estimator", "ekf2", "--integrator", "rk45"]])  # fmt: skip
def test_a_replay_on_the_build_never_imports_numba_and_equals_numba(args):
    args = [str(BAGS / Path(args[0]).name), *args[1:]]
    built = _replay(args, no_aot=False)
    jitted = _replay(args, no_aot=True)
    assert not built["numba"] and not built["numba_imported"]
    assert jitted["numba"]
    a = {k: v for k, v in built["res"].items() if k not in _TIMING}
    b = {k: v for k, v in jitted["res"].items() if k not in _TIMING}
    assert a == b  # every figure, bit for bit (JSON floats round-trip exactly)


def test_ekf3_with_the_moment_state_on_the_build_equals_numba_to_rounding():
    """Not bit for bit: EKF3 + moment's figures move by about 1e-15 between the build and numba (the fast-math
    model kernels compiled into other surroundings), the same 6 rejected updates and no reset either way."""
    args = [str(BAGS / "manual_pushing"), "--estimator", "ekf3", "--augment", "moment"]
    built, jitted = _replay(args, no_aot=False), _replay(args, no_aot=True)
    assert not built["numba"] and jitted["numba"]
    assert _close(built["res"], jitted["res"]) == []
    assert built["res"]["resets"] == 0 and built["res"]["rms"]["alpha_deg"] < 1.0


def test_arguments_of_other_types_go_to_numba_not_to_the_build():
    k = jit.kernel("tplat_sensing.models._generated.reduced_q")  # the Kernel (kernels.reduced_q: numba's, once loaded)
    assert k.aot is not None
    fits = aot.argument_check(k.key)
    p = load_params("genb").to_vector()
    r, out = np.array([0.001, 0.3]), np.empty(3)
    assert fits((r, p, out))
    assert not fits((r.astype(np.float32), p, out))  # dtype
    assert not fits((np.array([0, 1]), p, out))  # an int array: the build would read its bits as floats
    assert not fits((np.array([0.001, 9.0, 0.3])[::2], p, out))  # not contiguous
    assert not fits((r[None], p, out))  # dimensions
    assert not fits((r, p))  # count
    assert not fits(([0.001, 0.3], p, out))  # not an array
    ro_out = out.copy()
    ro_out.flags.writeable = False
    assert not fits((r, p, ro_out))  # the build would write into it; numba refuses to compile a write to it
    walk = aot.argument_check("tplat_sensing.bag.bulk._walk")
    buf = np.frombuffer(b"\0" * 32, np.uint8)
    assert walk((buf,)) and not walk((buf.astype(np.int8),))
    feed = aot.argument_check("tplat_sensing.estimators.capacitance_rls._feed_jit")
    v = np.zeros(10)
    assert feed((np.zeros(40), v, v, 3.0, np.ones(20), np.zeros((2, 20))))
    assert feed((np.zeros(40), v, v, 3, np.ones(20), np.zeros((2, 20))))  # an int for f8
    assert not feed((np.zeros(40), v, v, True, np.ones(20), np.zeros((2, 20))))  # a bool is not a number here
    # the same call through the kernel: a strided r reaches numba and gives the contiguous result
    k(r, p, out)
    strided = np.array([0.001, 9.0, 0.3])[::2]
    out2 = np.empty(3)
    k(strided, p, out2)
    assert np.array_equal(out, out2)


def _imports(rel: str) -> set[str]:
    """The package modules a module imports at its top level (also under a module-level ``if``)."""
    pkg = aot.PACKAGE
    found = set()
    tree = ast.parse((pkg / rel).read_text())
    for node in tree.body:
        for n in [node, *(node.body + node.orelse if isinstance(node, ast.If) else [])]:
            if isinstance(n, ast.ImportFrom) and n.module and n.module.startswith("tplat_sensing"):
                for alias in n.names:
                    for cand in (f"{n.module}.{alias.name}", n.module):
                        path = cand.removeprefix("tplat_sensing").strip(".").replace(".", "/")
                        if (pkg / f"{path}.py").is_file():
                            found.add(f"{path}.py")
                            break
                        if cand == n.module and (pkg / path / "__init__.py").is_file():
                            found.add(f"{path}/__init__.py" if path else "__init__.py")
    return found


def test_the_digest_covers_every_module_the_exported_kernels_compile_in():
    """An edit of any of them makes the build stale, so it is never used with other code than its own."""
    modules = {jit.kernel(key).py_func.__module__ for key in aot.EXPORTS}
    rels = {m.removeprefix("tplat_sensing.").replace(".", "/") + ".py" for m in modules}
    assert rels <= set(aot.SOURCES)
    for rel in aot.SOURCES:
        missing = {m for m in _imports(rel) if not m.endswith("__init__.py")} - set(aot.SOURCES)
        assert not missing, f"{rel} imports {sorted(missing)}, which aot.SOURCES lacks"


def test_a_stale_build_is_not_used(tmp_path, monkeypatch):
    before = aot.digest()
    monkeypatch.setattr(aot, "SOURCES", (*aot.SOURCES, "replay.py"))  # as if a source had changed
    assert aot.digest() != before
    assert aot.status() == "stale"
    assert aot.load() is None
