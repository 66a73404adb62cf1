"""Per-call cost of the T-Platform model: compiled kernels vs the numpy reference.

Measures, side by side in one run (ratios are what to compare on a noisy machine):
  * compiled f(x,u) and f + exact Jacobian A, called N times from a numba loop
    (the cost an estimator loop pays per call),
  * the same kernels called from Python (adds numba dispatch overhead),
  * the readable numpy reference f and a central finite-difference Jacobian of it.
for the full model (4.19, EKF3) and the reduced model (4.26, EKF2).

usage: python benchmarks/bench_models.py [--n N] [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numba
import numpy as np

from tplat_sensing.models import tplatform as tp
from tplat_sensing.models.kernels import kernels
from tplat_sensing.params import load_params

_full_rhs, _full_jac = kernels.full_rhs, kernels.full_rhs_jacobian
_red_rhs, _red_jac = kernels.reduced_rhs, kernels.reduced_rhs_jacobian


@numba.njit(cache=True)
def loop_full_rhs(x, u, w, p, n):
    out = np.empty(6)
    acc = 0.0
    y = x.copy()
    for i in range(n):
        y[5] = x[5] + 1e-9 * i  # vary the input so nothing is hoisted
        _full_rhs(y, u, w, p, out)
        acc += out[5]
    return acc


@numba.njit(cache=True)
def loop_full_jac(x, u, w, p, n):
    f, A = np.empty(6), np.empty((6, 6))
    acc = 0.0
    y = x.copy()
    for i in range(n):
        y[5] = x[5] + 1e-9 * i
        _full_jac(y, u, w, p, f, A)
        acc += A[5, 2]
    return acc


@numba.njit(cache=True)
def loop_red_rhs(x, u, w, p, n):
    out = np.empty(4)
    acc = 0.0
    y = x.copy()
    for i in range(n):
        y[3] = x[3] + 1e-9 * i
        _red_rhs(y, u, w, p, out)
        acc += out[3]
    return acc


@numba.njit(cache=True)
def loop_red_jac(x, u, w, p, n):
    f, A = np.empty(4), np.empty((4, 4))
    acc = 0.0
    y = x.copy()
    for i in range(n):
        y[3] = x[3] + 1e-9 * i
        _red_jac(y, u, w, p, f, A)
        acc += A[3, 1]
    return acc


def best_of(fn, repeats: int = 5) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200_000, help="calls per compiled measurement")
    ap.add_argument("--json", type=Path, default=Path("out/bench/bench_models.json"))
    args = ap.parse_args()
    params = load_params("genb")
    p = params.to_vector()
    x = np.array([-9.8e-3, -1.75e-3, 0.37, 0.01, -0.001, 0.3])
    xi = x[[0, 2, 3, 5]].copy()
    u = np.array([1500.0**2, 0.0])
    w = np.zeros(3)
    n = args.n
    for fn, xx in ((loop_full_rhs, x), (loop_full_jac, x), (loop_red_rhs, xi), (loop_red_jac, xi)):
        fn(xx, u, w, p, 10)  # compile / load cache
    res: dict[str, float] = {}
    res["full_f_compiled_us"] = best_of(lambda: loop_full_rhs(x, u, w, p, n)) / n * 1e6
    res["full_f_and_A_compiled_us"] = best_of(lambda: loop_full_jac(x, u, w, p, n)) / n * 1e6
    res["reduced_f_compiled_us"] = best_of(lambda: loop_red_rhs(xi, u, w, p, n)) / n * 1e6
    res["reduced_f_and_A_compiled_us"] = best_of(lambda: loop_red_jac(xi, u, w, p, n)) / n * 1e6
    m = 20_000
    out6, out4, f6, A6 = np.empty(6), np.empty(4), np.empty(6), np.empty((6, 6))

    def py_calls_full():
        for _ in range(m):
            _full_rhs(x, u, w, p, out6)

    def py_calls_full_jac():
        for _ in range(m):
            _full_jac(x, u, w, p, f6, A6)

    def py_calls_red():
        for _ in range(m):
            _red_rhs(xi, u, w, p, out4)

    res["full_f_from_python_us"] = best_of(py_calls_full) / m * 1e6
    res["full_f_and_A_from_python_us"] = best_of(py_calls_full_jac) / m * 1e6
    res["reduced_f_from_python_us"] = best_of(py_calls_red) / m * 1e6
    k = 500
    res["full_f_numpy_reference_us"] = best_of(lambda: [tp.full_rhs(x, u, params) for _ in range(k)], 3) / k * 1e6
    res["reduced_f_numpy_reference_us"] = (
        best_of(lambda: [tp.reduced_rhs(xi, u, params) for _ in range(k)], 3) / k * 1e6
    )
    steps = np.array([1e-6, 1e-7, 1e-5, 1e-4, 1e-4, 1e-3])

    def fd_full():
        for s, e in zip(steps, np.eye(6), strict=True):
            tp.full_rhs(x + s * e, u, params) - tp.full_rhs(x - s * e, u, params)

    def fd_red():
        for s, e in zip(steps[[0, 2, 3, 5]], np.eye(4), strict=True):
            tp.reduced_rhs(xi + s * e, u, params) - tp.reduced_rhs(xi - s * e, u, params)

    res["full_A_fd_numpy_us"] = best_of(lambda: [fd_full() for _ in range(50)], 3) / 50 * 1e6
    res["reduced_A_fd_numpy_us"] = best_of(lambda: [fd_red() for _ in range(50)], 3) / 50 * 1e6
    ratios = {
        "full_f_numpy_over_compiled": res["full_f_numpy_reference_us"] / res["full_f_compiled_us"],
        "reduced_f_numpy_over_compiled": res["reduced_f_numpy_reference_us"] / res["reduced_f_compiled_us"],
        "full_A_fd_numpy_over_compiled_f_and_A": res["full_A_fd_numpy_us"] / res["full_f_and_A_compiled_us"],
        "reduced_A_fd_numpy_over_compiled_f_and_A": res["reduced_A_fd_numpy_us"] / res["reduced_f_and_A_compiled_us"],
    }
    meta = {"machine": platform.processor() or platform.machine(), "python": platform.python_version(),
            "numba": numba.__version__, "numpy": np.__version__, "n_compiled_calls": n}  # fmt: skip
    print(f"T-Platform model cost per call ({meta['machine']}, numba {meta['numba']}), best of repeats:")
    print(f"  {'':38s} {'full (4.19)':>12s} {'reduced (4.26)':>15s}")
    rows = [
        ("f(x,u), compiled, in a numba loop", "full_f_compiled_us", "reduced_f_compiled_us"),
        ("f + exact A, compiled, numba loop", "full_f_and_A_compiled_us", "reduced_f_and_A_compiled_us"),
        ("f(x,u), compiled, called from Python", "full_f_from_python_us", "reduced_f_from_python_us"),
        ("f(x,u), numpy reference", "full_f_numpy_reference_us", "reduced_f_numpy_reference_us"),
        ("A by central FD of numpy reference", "full_A_fd_numpy_us", "reduced_A_fd_numpy_us"),
    ]
    for label, a, b in rows:
        print(f"  {label:38s} {res[a]:10.3f} us {res[b]:12.3f} us")
    print("  ratios: " + ", ".join(f"{k} = {v:.0f}x" for k, v in ratios.items()))
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"us_per_call": res, "ratios": ratios, "meta": meta}, indent=1))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
