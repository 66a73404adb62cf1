"""Plots of the estimators' results (matplotlib, imported when a plot is drawn: the core does not need it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tplat_sensing.fileio import atomic_savefig

__all__ = ["plot_pose_estimate"]


def plot_pose_estimate(t_est: np.ndarray, q_est: np.ndarray, t_cam: np.ndarray, q_cam: np.ndarray,
                       png: str | Path, title: str) -> Path:  # fmt: skip
    """Fig. 5.7-style: camera (truth) vs estimate per DoF, and the error, over time (t in s)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scale = (1e3, 1e3, 180 / np.pi)
    labels = ("q_x [mm]", "q_y [mm]", "alpha [deg]")
    fig, axes = plt.subplots(3, 2, figsize=(12, 7), sharex=True, gridspec_kw={"width_ratios": [3, 1.2]})
    est_at_cam = np.column_stack([np.interp(t_cam, t_est, q_est[:, j]) for j in range(3)])
    for j in range(3):
        ax, ae = axes[j]
        ax.plot(t_cam, q_cam[:, j] * scale[j], color="0.3", lw=2.5, label="camera")
        ax.plot(t_est, q_est[:, j] * scale[j], color="tab:red", lw=0.9, label="estimate")
        ax.set_ylabel(labels[j])
        ae.plot(t_cam, (est_at_cam[:, j] - q_cam[:, j]) * scale[j], color="tab:red", lw=0.6)
        ae.axhline(0, color="0.5", lw=0.5)
        ae.set_ylabel("error")
    axes[0, 0].legend(loc="upper right")
    axes[0, 0].set_title(title)
    axes[-1, 0].set_xlabel("t [s]")
    axes[-1, 1].set_xlabel("t [s]")
    fig.tight_layout()
    out = Path(png)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, out, dpi=110)
    plt.close(fig)
    return out
