"""Capacitance -> DEA length maps: the SU physics map (3.57) and the calibrated map (5.10).

* :class:`PhysicsLengthMap`: l = L_1 C / C_0 from the SU model, with the nominal
  C_0 of the parameter set. The uncalibrated default.
* :class:`CalibratedLengthMap`: eq. (5.10), l_j(C, v) = sum_{m<=1, n<=3} p_jmn C^m v^n,
  in scaled form: C / C_ref with C_ref = C_0j, and v / v_ref with v_ref = 3 kV, so
  that the 8 coefficients per DEA are of order one (stored in metres). v is the
  actuation voltage without the injection.

:func:`fit_length_map` fits (5.10) by linear least squares to camera-derived
lengths. The camera sees pivot-to-pivot distances, so the target is
``pivot_distance - 2 l_crj`` with the nominal clamp lengths, the same l_DE the
kinematic model (4.7) uses. The calibration file that holds the map is read and
written by :mod:`tplat_sensing.calibration`.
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
                   v_ref: float = V_REF) -> CalibratedLengthMap:  # fmt: skip
    """Least-squares fit of (5.10) per DEA: arrays of shape (n, 2); rows with NaN are ignored."""
    coeffs = np.zeros((2, 2, 4))
    info: dict[str, Any] = {"rms_residual_mm": [], "samples": []}
    for j in range(2):
        c = capacitance[:, j] / c_ref[j]
        v = voltage[:, j] / v_ref
        y = length[:, j]
        ok = np.isfinite(c) & np.isfinite(v) & np.isfinite(y)
        vp = np.column_stack([np.ones(ok.sum()), v[ok], v[ok] ** 2, v[ok] ** 3])
        X = np.hstack([vp, vp * c[ok, None]])
        sol, *_ = np.linalg.lstsq(X, y[ok], rcond=None)
        coeffs[j, 0], coeffs[j, 1] = sol[:4], sol[4:]
        info["rms_residual_mm"].append(float(np.sqrt(np.mean((X @ sol - y[ok]) ** 2)) * 1e3))
        info["samples"].append(int(ok.sum()))
        names = [f"p{m}{n}" for m in range(2) for n in range(4)]  # p[m][n] of (5.10), scaled variables
        info.setdefault("identifiability", []).append(identifiability(X, X @ sol - y[ok], names, "m"))
    return CalibratedLengthMap(coeffs, c_ref, v_ref, info=info)
