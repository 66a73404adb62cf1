"""The ahead-of-time build of the replay's and the sensing node's kernels (numba.pycc).

``python -m tplat_sensing.aot`` (a bootstrap step, about 40 s) compiles the kernels of
:data:`EXPORTS` with the signatures they are called with into one extension module,
``tplat_sensing/_aot_kernels*.so`` (not committed: it is built for this CPU, like numba's cache).
:mod:`tplat_sensing.jit` calls it instead of numba's dispatcher where it is usable. Each kernel is
compiled with its own numba options (error model, fast-math flags) for the host CPU. Its results are
those of the jitted kernel, bit for bit for EKF2 and plain EKF3, and to rounding (1e-15) for EKF3 with
its random-walk states, whose fast-math kernels are compiled into other surroundings (``tests/test_aot.py``).

The build carries a digest of :data:`SOURCES` (every module whose code or constants the exported
kernels compile in), numba's version and this CPU. A build whose digest differs is not used:
numba's dispatcher takes over (``python -m tplat_sensing.aot --status`` says so).
"""

from __future__ import annotations

import hashlib
import importlib
import sys
import time
from pathlib import Path
from typing import Any

PACKAGE = Path(__file__).resolve().parent
MODULE = "_aot_kernels"

#: the kernels built ahead of time, with the one signature each is called with (C-contiguous
#: arrays): the bag walker and payload gather of the bulk reader, the RLS, the EKF and the poses
EXPORTS: dict[str, str] = {
    "tplat_sensing.bag.bulk._walk": "Tuple((u1[::1], i8[::1], i8[::1], i8))(u1[::1])",
    "tplat_sensing.bag.bulk._gather": "u1[:, ::1](u1[::1], i8[::1], i8)",
    "tplat_sensing.bag.bulk._messages": "Tuple((i8[::1], i8[::1], i8[::1], i8[::1], i8[::1]))(u1[::1], u1[::1], i8[::1], i8[::1])",
    "tplat_sensing.estimators.capacitance_rls._feed_jit": "i8(f8[::1], f8[::1], f8[::1], f8, f8[::1], f8[:, ::1])",
    "tplat_sensing.estimators.ekf.run": (
        "i8(i8, i8, f8[::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], b1[::1], f8[::1], f8[::1], f8[::1], f8, f8, f8, f8,"
        " f8[::1], i8, f8[:, ::1], f8[:, ::1], f8[::1], u4[::1], f8[::1])"
    ),
    "tplat_sensing.estimators.ekf.reduced_poses": "void(f8[:, ::1], f8[::1], f8[:, ::1])",
    # EKF3's start from the full model's wells (4.27): the condensed Newton
    "tplat_sensing.models.equilibria._condensed_py": "b1(f8[::1], f8[::1], f8[::1], f8[::1], f8[:, ::1], f8[:, ::1])",
    "tplat_sensing.models.equilibria._condensed_newton_py": "b1(f8[::1], f8[::1], f8[::1], i8)",
}
_V, _M = "f8[::1]", "f8[:, ::1]"  # a vector, a matrix
#: the model functions that Python code calls (the EKF's start from the wells (4.27), the poses, analysis)
_GENERATED = {
    "full_lengths": f"void({_V}, {_V}, {_V})", "full_length_jacobian": f"void({_V}, {_V}, {_M})",
    "full_potential": f"f8({_V}, {_V}, {_V})", "full_gradient": f"void({_V}, {_V}, {_V}, {_V})",
    "full_hessian": f"void({_V}, {_V}, {_V}, {_M})", "full_rhs": f"void({_V}, {_V}, {_V}, {_V}, {_V})",
    "reduced_q": f"void({_V}, {_V}, {_V})", "reduced_lengths": f"void({_V}, {_V}, {_V})",
    "reduced_length_jacobian": f"void({_V}, {_V}, {_M})", "reduced_potential": f"f8({_V}, {_V}, {_V})",
    "reduced_gradient": f"void({_V}, {_V}, {_V}, {_V})", "reduced_hessian": f"void({_V}, {_V}, {_V}, {_M})",
    "reduced_rhs": f"void({_V}, {_V}, {_V}, {_V}, {_V})",
}  # fmt: skip
EXPORTS.update({f"tplat_sensing.models._generated.{name}": sig for name, sig in _GENERATED.items()})

#: arguments the kernel only reads, which may be read-only arrays (a bag's bytes); the build's unboxing
#: checks neither dtype nor writability, so :func:`argument_check` does, before every call
READ_ONLY: dict[str, tuple[int, ...]] = {
    "tplat_sensing.bag.bulk._walk": (0,),
    "tplat_sensing.bag.bulk._gather": (0,),
    "tplat_sensing.bag.bulk._messages": (0,),
}

_DTYPES = {"f8": "float64", "i8": "int64", "u1": "uint8", "u4": "uint32", "b1": "bool"}


def _split_args(sig: str) -> list[str]:
    """The argument types of a signature ``RET(ARG, ...)``: the last parenthesised group, split at its top level."""
    depth, k = 0, len(sig) - 1
    while True:  # the "(" that matches the final ")"
        depth += {")": 1, "(": -1}.get(sig[k], 0)
        if depth == 0:
            break
        k -= 1
    args, depth, cur = [], 0, ""
    for ch in sig[k + 1 : -1]:
        depth += {"[": 1, "(": 1, "]": -1, ")": -1}.get(ch, 0)
        if ch == "," and depth == 0:
            args.append(cur.strip())
            cur = ""
        else:
            cur += ch
    return [a for a in (*args, cur.strip()) if a]


def argument_check(key: str) -> Any:
    """A function args -> bool: whether ``args`` have exactly the types of kernel ``key``'s build.

    Arrays: dtype, number of dimensions, C order (and aligned), and writable unless the argument is
    in :data:`READ_ONLY`; scalars: a float or int for f8, an int for i8, a bool for b1. The check is
    generated as one expression per kernel (about 2 us for ``ekf.run``'s 21 arguments).
    """
    import numpy as np

    conds, env = [], {"ndarray": np.ndarray, "integer": (int, np.integer), "bool_": (bool, np.bool_),
                      "number": (float, int, np.floating, np.integer)}  # fmt: skip
    args = _split_args(EXPORTS[key])
    for i, a in enumerate(args):
        x = f"a{i}"
        if "[" in a:
            env[f"D{i}"] = np.dtype(_DTYPES[a[: a.index("[")]])
            layout = "c_contiguous and {x}.flags.aligned" if i in READ_ONLY.get(key, ()) else "carray"
            conds.append(f"type({x}) is ndarray and ({x}.dtype is D{i} or {x}.dtype == D{i}) "
                         f"and {x}.ndim == {a.count(':') - a.count('::')} and {x}.flags.{layout.format(x=x)}")  # fmt: skip
        elif a == "f8":
            conds.append(f"(type({x}) is float or (isinstance({x}, number) and not isinstance({x}, bool_)))")
        elif a == "i8":
            conds.append(f"(type({x}) is int or (isinstance({x}, integer) and not isinstance({x}, bool_)))")
        else:
            conds.append(f"isinstance({x}, bool_)")
    names = "".join(f"a{i}, " for i in range(len(args)))
    code = (f"def check(args):\n    if len(args) != {len(args)}:\n        return False\n"
            f"    {names}= args\n    return bool({' and '.join(conds) or 'True'})\n")  # fmt: skip
    exec(compile(code, f"<argument check of {key}>", "exec"), env)  # generated from EXPORTS
    return env["check"]


#: the modules whose code or constants the exported kernels compile in (a test checks the imports' closure)
SOURCES = (
    "jit.py", "aot.py", "fileio.py", "flags.py", "params.py", "bag/bulk.py", "bag/cdr.py",
    "estimators/capacitance_rls.py", "estimators/ekf.py",
    "models/_generated.py", "models/equilibria.py", "models/kernels.py", "models/stiff.py",
)  # fmt: skip


def _cpu() -> str:
    """This CPU's model and feature flags (the build targets the host's instructions)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        import platform

        return platform.processor() or platform.machine()
    lines = [ln for ln in text.splitlines() if ln.startswith(("model name", "flags"))]
    return "\n".join(sorted(set(lines)))


def digest() -> int:
    """The digest a usable build carries: the sources, numba's version and this CPU (a positive int63)."""
    from importlib.util import find_spec

    h = hashlib.sha256()
    for rel in SOURCES:
        h.update(rel.encode() + b"\0" + (PACKAGE / rel).read_bytes() + b"\0")
    spec = find_spec("numba")  # its version file, without importing numba
    numba_version = Path(spec.origin).with_name("_version.py").read_bytes() if spec and spec.origin else b"?"
    h.update(numba_version + b"\0" + _cpu().encode())
    return int.from_bytes(h.digest()[:8], "little") >> 1


def _built() -> Path | None:
    found = sorted(PACKAGE.glob(f"{MODULE}.*.so")) + sorted(PACKAGE.glob(f"{MODULE}.*.pyd"))
    return found[0] if found else None


def status() -> str:
    """'current', 'stale' (sources, numba or CPU changed since the build) or 'missing'."""
    if _built() is None:
        return "missing"
    return "stale" if load() is None else "current"


def load() -> Any:
    """The build's module when it is current, else None (the kernels then run on numba)."""
    if _built() is None:
        return None
    try:
        mod = importlib.import_module(f"tplat_sensing.{MODULE}")
    except ImportError:
        return None
    return mod if mod.aot_digest() == digest() else None


def build(out_dir: Path = PACKAGE) -> Path:
    """Compile :data:`EXPORTS` into ``out_dir`` (each with its numba options, for the host CPU)."""
    import numba.pycc.compiler as pycc_compiler
    from numba.core.cpu_options import FastMathOptions
    from numba.pycc import CC

    from tplat_sensing import jit

    kernels = {key: jit.kernel(key) for key in EXPORTS}
    jit.materialize()  # the kernels' callees are the dispatchers numba compiles in, as in the JIT
    cc = CC(MODULE)
    cc.output_dir = str(out_dir)
    cc.target_cpu = "host"
    cc.verbose = False
    options: dict[Any, dict[str, Any]] = {}
    for key, sig in EXPORTS.items():
        k = kernels[key]
        options[k.py_func] = k.options
        cc.export(jit.export_name(key), sig)(k.py_func)
    code = f"def aot_digest():\n    return {digest()}\n"
    space: dict[str, Any] = {}
    exec(compile(code, f"<{MODULE} digest>", "exec"), space)
    cc.export("aot_digest", "i8()")(space["aot_digest"])

    plain = pycc_compiler.compile_extra

    def compile_extra(typingctx, targetctx, func, args, return_type, flags, locals, library):
        opts = options.get(func, {})
        flags.error_model = opts.get("error_model", "python")
        flags.fastmath = FastMathOptions(opts.get("fastmath", False))
        return plain(typingctx, targetctx, func, args, return_type, flags, locals=locals, library=library)

    pycc_compiler.compile_extra = compile_extra
    try:
        cc.compile()
    finally:
        pycc_compiler.compile_extra = plain
    built = _built() if out_dir == PACKAGE else next(Path(out_dir).glob(f"{MODULE}.*"))
    assert built is not None
    return built


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m tplat_sensing.aot", description=__doc__.splitlines()[0])
    what = ap.add_mutually_exclusive_group()
    what.add_argument("--status", action="store_true", help="print current, stale or missing; build nothing")
    what.add_argument("--if-stale", action="store_true", help="build only if the build is not current")
    args = ap.parse_args(argv)
    if args.status:
        print(status())
        return 0
    if args.if_stale and status() == "current":
        print("ahead-of-time kernels: current")
        return 0
    t0 = time.perf_counter()
    path = build()
    print(f"ahead-of-time kernels: {path.name} ({len(EXPORTS)} kernels) in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
