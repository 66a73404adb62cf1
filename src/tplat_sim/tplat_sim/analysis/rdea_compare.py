"""RDEA model comparison of thesis sec. 3.1.5 (Fig. 3.5-3.7): 3R vs 1R vs SU.

For each of the three extreme geometries (hollow, active and passive core) and
for v = 0 and 3.5 kV, sweep lambda_1 in [1, 1.75] and compare the circumferential
stretches lambda_2, the axial stress sigma_1 and the stress errors of 1R and SU
against the 3R reference.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tplat_sensing.fileio import atomic_savefig
from tplat_sensing.models.rdea import COMPARISON_GEOMETRIES, compare_models

VOLTAGES = (0.0, 3500.0)
LAMBDA = np.linspace(1.0, 1.75, 61)


def rdea_comparison() -> dict[str, Any]:
    """Sweep data and the maximum stress errors per geometry and voltage."""
    data: dict[str, Any] = {}
    for key, geo in COMPARISON_GEOMETRIES.items():
        data[key] = {}
        for v in VOLTAGES:
            d = compare_models(geo, v, LAMBDA)
            data[key][v] = {
                "curves": d,
                "max_abs_err_su_mpa": float(np.max(np.abs(d["sigma_su"] - d["sigma_3r"])) / 1e6),
                "max_abs_err_1r_mpa": float(np.max(np.abs(d["sigma_1r"] - d["sigma_3r"])) / 1e6),
                "sigma_3r_range_mpa": float((d["sigma_3r"].max() - d["sigma_3r"].min()) / 1e6),
            }
    return data


def summary(data: dict[str, Any]) -> list[dict[str, Any]]:
    """JSON-able summary rows (no curves)."""
    return [
        {
            "geometry": k,
            "voltage_kv": v / 1e3,
            **{m: r[m] for m in ("max_abs_err_su_mpa", "max_abs_err_1r_mpa", "sigma_3r_range_mpa")},
        }
        for k, per_v in data.items()
        for v, r in per_v.items()
    ]


def plot_comparison(data: dict[str, Any], out_dir: Path) -> list[Path]:
    """One PNG per geometry in the layout of Fig. 3.5-3.7 (rows lambda_2, sigma_1, error; columns v)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    figure_no = {"hollow": "3.5", "active": "3.6", "passive": "3.7"}
    for key, per_v in data.items():
        fig, axes = plt.subplots(3, 2, figsize=(10, 8.5), sharex=True)
        for col, v in enumerate(VOLTAGES):
            d = per_v[v]["curves"]
            ax = axes[0, col]
            ax.plot(LAMBDA, d["lam2a_3r"], "k:", label=r"3R $\lambda_{2a}$")
            ax.plot(LAMBDA, d["lam2b_3r"], "k-", label=r"3R $\lambda_{2b}$")
            ax.plot(LAMBDA, d["lam2c_3r"], "k--", label=r"3R $\lambda_{2c}$")
            ax.plot(LAMBDA, d["lam2_1r"], "b-", label="1R")
            ax.plot(LAMBDA, d["lam2_su"], "r-", label="SU")
            ax.set_ylabel(r"$\lambda_2$")
            ax.set_title(f"v = {v / 1e3:.1f} kV")
            ax = axes[1, col]
            ax.plot(LAMBDA, d["sigma_3r"] / 1e6, "k-", label="3R")
            ax.plot(LAMBDA, d["sigma_1r"] / 1e6, "b--", label="1R")
            ax.plot(LAMBDA, d["sigma_su"] / 1e6, "r-.", label="SU")
            ax.set_ylabel(r"$\sigma_1$ [MPa]")
            ax = axes[2, col]
            ax.plot(LAMBDA, (d["sigma_1r"] - d["sigma_3r"]) / 1e6, "b-", label="1R - 3R")
            ax.plot(LAMBDA, (d["sigma_su"] - d["sigma_3r"]) / 1e6, "r-", label="SU - 3R")
            ax.set_ylabel(r"$e_{\sigma_1}$ [MPa]")
            ax.set_xlabel(r"$\lambda_1$")
            for a in axes[:, col]:
                a.grid(alpha=0.3)
        axes[0, 0].legend(fontsize=7)
        axes[1, 0].legend(fontsize=7)
        axes[2, 0].legend(fontsize=7)
        fig.suptitle(f"RDEA model comparison, {key} core (cf. thesis Fig. {figure_no[key]})")
        fig.tight_layout()
        path = out_dir / f"rdea_{key}_core.png"
        atomic_savefig(fig, path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
