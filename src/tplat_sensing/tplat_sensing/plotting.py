"""Plots of the estimators' results (matplotlib, imported when a plot is drawn: the core does not need it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tplat_sensing.fileio import atomic_savefig

__all__ = ["plot_pose_estimate", "plot_platform_view"]


def _save(fig: object, png: str | Path, dpi: int) -> Path:
    """Write ``fig`` to ``png`` (its folder made, atomically) and close it."""
    import matplotlib.pyplot as plt

    out = Path(png)
    out.parent.mkdir(parents=True, exist_ok=True)
    atomic_savefig(fig, out, dpi=dpi)
    plt.close(fig)
    return out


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
    return _save(fig, png, dpi=110)


def plot_platform_view(frames: list[tuple[float, list]], png: str | Path, title: str) -> Path:
    """The platform markers (:mod:`tplat_sensing.markers`) at a few instants, side by side, in base_link.

    ``frames``: (t [s], markers of every namespace at t). What a 3D panel (Foxglove) shows of the
    ``markers`` topic, looked at along -z: lines as lines, the DEAs' cylinders as their side view,
    the plate's box as its rotated rectangle; mm axes.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Polygon

    from tplat_sensing.markers import CUBE, CYLINDER

    def box(m, half_w: float, half_h: float, axis: np.ndarray) -> np.ndarray:
        n = np.array([-axis[1], axis[0]])
        c = np.array(m.position[:2])
        return 1e3 * np.array([c - axis * half_h - n * half_w, c + axis * half_h - n * half_w,
                               c + axis * half_h + n * half_w, c - axis * half_h + n * half_w])  # fmt: skip

    fig, axes = plt.subplots(1, len(frames), figsize=(3.2 * len(frames) + 0.6, 4.6), squeeze=False)
    for ax, (t, markers) in zip(axes[0], frames, strict=True):
        for m in sorted(markers, key=lambda m: m.ns != "camera"):  # the camera's ghost below the estimate
            color = m.color
            x, y, z, w = m.orientation
            if m.type == CYLINDER:
                axis = np.array([2 * (x * z + w * y), 2 * (y * z - w * x)])
                axis /= max(float(np.hypot(*axis)), 1e-12)
                ax.add_patch(Polygon(box(m, m.scale[0] / 2, m.scale[2] / 2, axis), closed=True, fc=color, ec="none"))
            elif m.type == CUBE:
                yaw = 2 * np.arctan2(z, w)
                up = np.array([-np.sin(yaw), np.cos(yaw)])
                ax.add_patch(Polygon(box(m, m.scale[0] / 2, m.scale[1] / 2, up), closed=True, fc=color, ec="none"))
            elif m.points:
                pts = 1e3 * np.array(m.points)[:, :2]
                if m.type == 5:  # LINE_LIST: pairs
                    for a in range(0, len(pts) - 1, 2):
                        ax.plot(pts[a : a + 2, 0], pts[a : a + 2, 1], color=color, lw=1.5, solid_capstyle="butt")
                else:
                    ax.plot(pts[:, 0], pts[:, 1], color=color, lw=2.0)
        ax.set_aspect("equal")
        ax.set_title(f"t = {t:.2f} s", fontsize=10)
        ax.set_xlabel("x [mm]")
        ax.grid(alpha=0.3)
        ax.autoscale_view()
    axes[0, 0].set_ylabel("y [mm]")
    fig.suptitle(title, fontsize=10)
    return _save(fig, png, dpi=130)
