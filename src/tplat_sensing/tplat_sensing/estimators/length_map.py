"""Capacitance -> DEA length maps: the SU physics map (3.57) and the calibrated map (5.10).

* :class:`PhysicsLengthMap`: l = L_1 C / C_0 from the SU model, with the nominal
  C_0 of the parameter set. The uncalibrated default.
* :class:`CalibratedLengthMap`: eq. (5.10), l_j(C, v) = sum_{m<=1, n<=3} p_jmn C^m v^n,
  in scaled form: C / C_ref with C_ref = C_0j, and v / v_ref with v_ref = 3 kV, so
  that the 8 coefficients per DEA are of order one (stored in metres). v is the
  actuation voltage without the injection.

:func:`fit_length_map` fits (5.10) to camera-derived lengths. The camera sees
pivot-to-pivot distances, so the target is ``pivot_distance - 2 l_crj`` with the
nominal clamp lengths, the same l_DE the kinematic model (4.7) uses. Two forms
(``form``), both stored as the 8 coefficients of (5.10):

* ``free``: plain linear least squares of all 8 coefficients, as the thesis fits (5.10).
  On a calibration scene in which each DEA's voltage and length move together (the
  ``sine``: high voltage only ever on a long DEA), the pure-voltage terms p_0n and the
  capacitance terms trade against each other (condition numbers 1e4-1e5), and the map
  extrapolates badly where a scene puts high voltage on a short DEA: a 3 kV step from the
  other well (``steps``) read DEA 2 3.4 mm long on drawn robot 3, and the EKF diverged.
* ``parasitic`` (the default): the physics of the measured capacitance, C = C_DEA(l, v)
  + C_p with C_DEA = l / g(v) (3.57 with a voltage effect), i.e. l = (C / C_ref - c_p) g(v):
  p_1n = a_n, p_0n = -c_p a_n (5 parameters), plus a deviation d(v) = sum_n d_n v^n added to
  p_0n with a Gaussian prior d_n ~ N(0, ``deviation_sigma``^2) (what the data show beyond
  the physics, e.g. the RLS's bias, stays in). c_p by a bounded scalar search (variable
  projection), the rest by linear least squares. docs/design-notes.md sec. 17.

The calibration file that holds the map is read and written by
:mod:`tplat_sensing.calibration`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.estimators.identifiability import identifiability
from tplat_sensing.params import TPlatformParams

F64 = NDArray[np.float64]

V_REF = 3000.0  # [V] voltage scale of the calibrated map
#: the ``parasitic`` form's search range of c_p = C_p / C_ref (a fit at its edge is refused by calibrate all)
PARASITIC_BOUND = 0.5
#: prior standard deviation of the ``parasitic`` form's deviation coefficients d_n [m]
DEVIATION_SIGMA = 1e-4
#: the fit forms of :func:`fit_length_map`
FORMS = ("parasitic", "free")
DEFAULT_FORM = "parasitic"


@dataclass(frozen=True)
class PhysicsLengthMap:
    """l_j = L_1j C_j / C_0j, eq. (3.57) inverted."""

    c0: tuple[float, float]
    L_1: tuple[float, float]
    kind: str = "physics"

    @classmethod
    def from_params(cls, p: TPlatformParams) -> PhysicsLengthMap:
        return cls((p.dea_c0(0), p.dea_c0(1)), (p.L_1[0], p.L_1[1]))

    def __call__(self, capacitance: F64, voltage: F64) -> F64:
        """Lengths [m], shape like ``capacitance`` (..., 2)."""
        c = np.asarray(capacitance, float)
        return c * np.asarray(self.L_1) / np.asarray(self.c0)


@dataclass(frozen=True)
class CalibratedLengthMap:
    """Eq. (5.10) per DEA in scaled variables: l = sum_mn p[j][m][n] (C/C_ref_j)^m (v/v_ref)^n."""

    coefficients: F64  # shape (2, 2, 4): DEA, m in {0, 1}, n in {0..3}  [m]
    c_ref: tuple[float, float]  # [F]
    v_ref: float = V_REF
    kind: str = "calibrated"
    info: dict[str, Any] = field(default_factory=dict, compare=False)

    def __call__(self, capacitance: F64, voltage: F64) -> F64:
        c = np.asarray(capacitance, float) / np.asarray(self.c_ref)
        v = np.asarray(voltage, float) / self.v_ref
        p = self.coefficients
        out = np.zeros_like(c)
        for j in range(2):
            cj, vj = c[..., j], v[..., j]
            vp = np.stack([np.ones_like(vj), vj, vj**2, vj**3], axis=-1)
            out[..., j] = vp @ p[j, 0] + cj * (vp @ p[j, 1])
        return out

    def as_dict(self) -> dict[str, Any]:
        return {
            "equation": "l_j = sum_{m=0..1, n=0..3} p[j][m][n] (C_j / c_ref_j)^m (v_j / v_ref)^n  (thesis eq. 5.10, scaled)",
            "units": {"p": "m", "c_ref": "F", "v_ref": "V"},
            "v_ref": self.v_ref,
            "dea1": {"c_ref": self.c_ref[0], "p": self.coefficients[0].tolist()},
            "dea2": {"c_ref": self.c_ref[1], "p": self.coefficients[1].tolist()},
            **({"fit": self.info} if self.info else {}),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> CalibratedLengthMap:
        """From a calibration file's ``length_map`` section; ValueError says what is wrong."""
        try:
            coeffs = np.array([d["dea1"]["p"], d["dea2"]["p"]], dtype=float)
            c_ref = (float(d["dea1"]["c_ref"]), float(d["dea2"]["c_ref"]))
            v_ref = float(d.get("v_ref", V_REF))
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"expected dea1/dea2 with c_ref and p ({exc})") from None
        if coeffs.shape != (2, 2, 4) or not np.all(np.isfinite(coeffs)):
            raise ValueError(f"p must be 2 x 4 finite numbers per DEA, got shape {coeffs.shape}")
        if not all(math.isfinite(v) and v > 0 for v in (*c_ref, v_ref)):
            raise ValueError(f"c_ref and v_ref must be positive and finite, got {c_ref}, {v_ref}")
        return cls(coeffs, c_ref, v_ref, info=dict(d.get("fit", {})))


def fit_length_map(capacitance: F64, voltage: F64, length: F64, c_ref: tuple[float, float],
                   v_ref: float = V_REF, *, form: str = DEFAULT_FORM,
                   deviation_sigma: float = DEVIATION_SIGMA) -> CalibratedLengthMap:  # fmt: skip
    """Fit of (5.10) per DEA in ``form`` (module docstring): arrays of shape (n, 2); rows with NaN are ignored."""
    if form not in FORMS:
        raise ValueError(f"length map form {form!r} unknown (known: {', '.join(FORMS)})")
    coeffs = np.zeros((2, 2, 4))
    info: dict[str, Any] = {"form": form, "rms_residual_mm": [], "samples": []}
    names = [f"p{m}{n}" for m in range(2) for n in range(4)]  # p[m][n] of (5.10), scaled variables
    for j in range(2):
        c = capacitance[:, j] / c_ref[j]
        v = voltage[:, j] / v_ref
        y = length[:, j]
        ok = np.isfinite(c) & np.isfinite(v) & np.isfinite(y)
        c, v, y = c[ok], v[ok], y[ok]
        vp = np.column_stack([np.ones(len(v)), v, v**2, v**3])
        X = np.hstack([vp, vp * c[:, None]])
        free, *_ = np.linalg.lstsq(X, y, rcond=None)
        sol = free
        if form == "parasitic":
            c_p, sol, ident = _parasitic_fit(vp, c, y, deviation_sigma)
            info.setdefault("parasitic_c_over_c_ref", []).append(c_p)
            info.setdefault("identifiability_with_prior", []).append(ident)
        coeffs[j, 0], coeffs[j, 1] = sol[:4], sol[4:]
        info["rms_residual_mm"].append(float(np.sqrt(np.mean((X @ sol - y) ** 2)) * 1e3))
        info["samples"].append(int(ok.sum()))
        # the data's own identification of the 8 free coefficients (the thesis' fit)
        info.setdefault("identifiability", []).append(identifiability(X, X @ free - y, names, "m"))
    if form == "parasitic":
        info["deviation_sigma_m"] = deviation_sigma
    return CalibratedLengthMap(coeffs, c_ref, v_ref, info=info)


def _parasitic_fit(vp: F64, c: F64, y: F64, sigma: float) -> tuple[float, F64, dict[str, Any]]:
    """One DEA's ``parasitic`` fit: c_p, the 8 coefficients [p_0n, p_1n], and the identifiability of
    step 2 (its Jacobian in d, a with the prior's rows).

    Step 1, l = (c - c_p) vp a: c_p by a bounded search of the least-squares residual over
    a (variable projection). Step 2, l = vp d + (c - c_p) vp a with the prior d ~ N(0, sigma^2):
    linear least squares with 4 rows s d_n / sigma, s the residual RMS of step 1 (a MAP fit
    for independent residuals of that size). p_0 = d - c_p a, p_1 = a.
    """
    from scipy.optimize import minimize_scalar  # imported where used: replay start-up does not need it

    def projected(c_p: float) -> tuple[F64, F64]:
        X = vp * (c - c_p)[:, None]
        a, *_ = np.linalg.lstsq(X, y, rcond=None)
        return a, X @ a - y

    best = minimize_scalar(lambda c_p: float(np.sum(projected(c_p)[1] ** 2)), bounds=(-PARASITIC_BOUND, PARASITIC_BOUND),
                           method="bounded", options={"xatol": 1e-10})  # fmt: skip
    c_p = float(best.x)
    a, r = projected(c_p)
    s = float(np.sqrt(np.mean(r**2)))
    prior = np.hstack([np.eye(4) * (s / sigma), np.zeros((4, 4))])
    X = np.vstack([np.hstack([vp, vp * (c - c_p)[:, None]]), prior])
    target = np.r_[y, np.zeros(4)]
    da, *_ = np.linalg.lstsq(X, target, rcond=None)
    d, a = da[:4], da[4:]
    ident = identifiability(X, X @ da - target, [f"d{n}" for n in range(4)] + [f"a{n}" for n in range(4)], "m")
    return c_p, np.r_[d - c_p * a, a], ident
