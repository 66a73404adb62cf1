"""How well a least-squares fit identifies its parameters: singular values, condition number, standard deviations.

For residuals r(theta) with Jacobian J at the solution (m residuals, p parameters), the
Gauss-Newton covariance of the estimate is sigma^2 (J^T J)^-1 with sigma^2 = |r|^2 / (m - p).
The singular values of J show which parameter combinations the data constrain; a condition
number of 1e6 means one combination is known 1e6 times worse than the best one. The
figures depend on the parameters' units, which the caller names.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

F64 = NDArray[np.float64]


def identifiability(J: F64, residual: F64, names: Sequence[str], units: str | Sequence[str]) -> dict[str, Any]:
    """Singular values of J, cond(J), each parameter's standard deviation and the covariance (Gauss-Newton).

    ``units``: the unit of every parameter (one for all, or one each), as the std is given in.
    """
    J = np.asarray(J, float)
    r = np.asarray(residual, float).ravel()
    m, p = J.shape
    sv = np.linalg.svd(J, compute_uv=False)
    sigma2 = float(r @ r) / max(m - p, 1)
    cov = np.linalg.pinv(J.T @ J) * sigma2
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    corr = cov / np.outer(np.where(std > 0, std, 1.0), np.where(std > 0, std, 1.0))
    worst = np.unravel_index(np.argmax(np.abs(corr - np.eye(p))), corr.shape) if p > 1 else (0, 0)
    return {
        "parameters": list(names),
        "units": {n: u for n, u in zip(names, [units] * p if isinstance(units, str) else units, strict=True)},
        "singular_values": [float(v) for v in sv],
        "condition_number": float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf"),
        "std": {n: float(s) for n, s in zip(names, std, strict=True)},
        "covariance": [[float(v) for v in row] for row in cov],  # in the order of ``parameters``
        "max_correlation": {"between": [names[worst[0]], names[worst[1]]], "value": float(corr[worst])},
    }
