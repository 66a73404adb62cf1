"""Compiled T-Platform kernels: the generated exact model functions, jitted with numba.

The functions of :mod:`tplat_sensing.models._generated` (derived symbolically by
:mod:`tplat_sensing.models.codegen` from eqs. (4.7)-(4.26)) are compiled here
with ``numba.njit(cache=True)``; they write into caller-provided arrays and
allocate nothing, so an estimator loop can call them at about a microsecond per
call. :class:`ModelKernels` wraps them for convenient use from Python with a
fixed parameter vector.

Set ``TPLAT_NO_JIT=1`` to run the same generated code as plain Python (slow;
for debugging and for the test that the compiled and interpreted paths agree).
"""

from __future__ import annotations

import os
from types import SimpleNamespace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tplat_sensing.models import _generated
from tplat_sensing.params import TPlatformParams

__all__ = ["FAST_MATH", "FAST_MATH_KERNELS", "KERNEL_NAMES", "kernels", "ModelKernels"]

F64 = NDArray[np.float64]

KERNEL_NAMES = (
    "full_lengths", "full_length_jacobian", "full_potential", "full_gradient", "full_hessian",
    "full_rhs", "full_rhs_jacobian", "full_rhs_layered", "full_rhs_jacobian_layered",
    "reduced_q", "reduced_lengths", "reduced_length_jacobian", "reduced_potential",
    "reduced_gradient", "reduced_hessian", "reduced_rhs", "reduced_rhs_jacobian", "reduced_rhs_jacobian_forcing",
    "reduced_lengths_jacobian", "second_order_rk4_covariance", "augmented_rk4_covariance", "moment_rk4_covariance",
    "full_lengths_jacobian",
)  # fmt: skip


#: the kernels of EKF2's step (prediction (5.6) and update (5.8)-(5.9)) and EKF3's f and A (the layered
#: full model), compiled with the floating-point reassociation, contraction (FMA) and reciprocal flags
#: of :data:`FAST_MATH`. They are used by the estimators only; the simulator's plant (``full_rhs``) and
#: the equilibrium analysis keep IEEE evaluation order. Their results move at rounding level: the generated f already
#: loses 8e-12 of its force scale to cancellation when compiled without the flags, and 4e-11 with
#: them (``tests/test_ekf_kernels.py``); fA + 3 f 0.76x of their time (design notes sec. 19).
#: Inlined into the EKF, their reassociation depends on the code around them: an edit of ekf.py
#: that is bit-neutral without the flags moved EKF2's track by 1e-13 (states) with them.
FAST_MATH_KERNELS = ("reduced_rhs", "reduced_rhs_jacobian", "reduced_rhs_jacobian_forcing", "reduced_lengths_jacobian",
                     "second_order_rk4_covariance", "augmented_rk4_covariance", "moment_rk4_covariance",
                     "full_rhs_layered", "full_rhs_jacobian_layered", "full_lengths_jacobian")  # fmt: skip
#: LLVM fast-math flags of :data:`FAST_MATH_KERNELS`: no ``nnan`` / ``ninf``, because the
#: filter relies on NaN and inf propagating into its divergence checks
FAST_MATH = frozenset({"contract", "arcp", "reassoc", "nsz"})


def _compile() -> SimpleNamespace:
    if os.environ.get("TPLAT_NO_JIT"):
        return SimpleNamespace(**{n: getattr(_generated, n) for n in KERNEL_NAMES}, jitted=False)
    from tplat_sensing.jit import njit, register_namespace

    def jit(name: str):  # error_model numpy: inf/nan, never an exception
        fastmath = set(FAST_MATH) if name in FAST_MATH_KERNELS else False
        return njit(cache=True, fastmath=fastmath, nogil=True, error_model="numpy")(getattr(_generated, name))

    return register_namespace(SimpleNamespace(**{n: jit(n) for n in KERNEL_NAMES}, jitted=True))


#: Namespace of the compiled kernels (:class:`tplat_sensing.jit.Kernel`: the ahead-of-time build or numba,
#: compiled lazily on first call).
kernels = _compile()

_ZERO3 = np.zeros(3)


class ModelKernels:
    """The compiled model bound to one parameter set, with numpy-returning helpers.

    Hot loops should call ``kernels.<name>(..., self.p, out)`` directly with
    preallocated outputs; these helpers allocate and are for analysis code.
    """

    def __init__(self, params: TPlatformParams) -> None:
        self.params = params
        self.p = params.to_vector()

    # full model (4.19)
    def lengths(self, q: ArrayLike) -> F64:
        out = np.empty(2)
        kernels.full_lengths(np.asarray(q, float), self.p, out)
        return out

    def length_jacobian(self, q: ArrayLike) -> F64:
        out = np.empty((2, 3))
        kernels.full_length_jacobian(np.asarray(q, float), self.p, out)
        return out

    def potential(self, q: ArrayLike, u: ArrayLike) -> float:
        return float(kernels.full_potential(np.asarray(q, float), np.asarray(u, float), self.p))

    def gradient(self, q: ArrayLike, u: ArrayLike) -> F64:
        out = np.empty(3)
        kernels.full_gradient(np.asarray(q, float), np.asarray(u, float), self.p, out)
        return out

    def hessian(self, q: ArrayLike, u: ArrayLike) -> F64:
        out = np.empty((3, 3))
        kernels.full_hessian(np.asarray(q, float), np.asarray(u, float), self.p, out)
        return out

    def full_rhs(self, x: ArrayLike, u: ArrayLike, w: ArrayLike | None = None) -> F64:
        out = np.empty(6)
        kernels.full_rhs(np.asarray(x, float), np.asarray(u, float),
                         _ZERO3 if w is None else np.asarray(w, float), self.p, out)  # fmt: skip
        return out

    def full_jacobian(self, x: ArrayLike, u: ArrayLike, w: ArrayLike | None = None) -> F64:
        f, A = np.empty(6), np.empty((6, 6))
        kernels.full_rhs_jacobian(np.asarray(x, float), np.asarray(u, float),
                                  _ZERO3 if w is None else np.asarray(w, float), self.p, f, A)  # fmt: skip
        return A

    # reduced model (4.26)
    def q_of_r(self, r: ArrayLike) -> F64:
        out = np.empty(3)
        kernels.reduced_q(np.asarray(r, float), self.p, out)
        return out

    def reduced_lengths(self, r: ArrayLike) -> F64:
        out = np.empty(2)
        kernels.reduced_lengths(np.asarray(r, float), self.p, out)
        return out

    def reduced_length_jacobian(self, r: ArrayLike) -> F64:
        out = np.empty((2, 2))
        kernels.reduced_length_jacobian(np.asarray(r, float), self.p, out)
        return out

    def reduced_potential(self, r: ArrayLike, u: ArrayLike) -> float:
        return float(kernels.reduced_potential(np.asarray(r, float), np.asarray(u, float), self.p))

    def reduced_gradient(self, r: ArrayLike, u: ArrayLike) -> F64:
        out = np.empty(2)
        kernels.reduced_gradient(np.asarray(r, float), np.asarray(u, float), self.p, out)
        return out

    def reduced_hessian(self, r: ArrayLike, u: ArrayLike) -> F64:
        out = np.empty((2, 2))
        kernels.reduced_hessian(np.asarray(r, float), np.asarray(u, float), self.p, out)
        return out

    def reduced_rhs(self, xi: ArrayLike, u: ArrayLike, w: ArrayLike | None = None) -> F64:
        out = np.empty(4)
        kernels.reduced_rhs(np.asarray(xi, float), np.asarray(u, float),
                            _ZERO3 if w is None else np.asarray(w, float), self.p, out)  # fmt: skip
        return out

    def reduced_jacobian(self, xi: ArrayLike, u: ArrayLike, w: ArrayLike | None = None) -> F64:
        f, A = np.empty(4), np.empty((4, 4))
        kernels.reduced_rhs_jacobian(np.asarray(xi, float), np.asarray(u, float),
                                     _ZERO3 if w is None else np.asarray(w, float), self.p, f, A)  # fmt: skip
        return A
