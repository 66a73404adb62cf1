"""Bistability analysis of the T-Platform (thesis sec. 4.2, Fig. 4.2-4.6): numbers and plots.

:func:`bistability_report` computes, for one parameter set, the neutral
equilibrium with the Hessian criterion (4.30)/(4.41), all critical points of
the reduced landscape (4.28) and the matching full-model equilibria (4.27) at
a list of Delta v values (4.29), and the switching voltages.
:func:`plot_landscape`, :func:`plot_equilibrium_map` and
:func:`plot_hessian_maps` draw Fig. 4.2/4.3, 4.4 and 4.6.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.fileio import atomic_savefig
from tplat_sensing.models.equilibria import (
    Equilibrium,
    dv_to_u,
    equilibrium_map,
    full_critical_points,
    full_equilibrium,
    hessian_criterion,
    reduced_critical_points,
    reduced_potential_grid,
    switching_voltages,
    with_param,
)
from tplat_sensing.params import TPlatformParams

F64 = NDArray[np.float64]

REPORT_DV = (-3000.0, -2500.0, 0.0, 2500.0, 3000.0)


def neutral_point(params: TPlatformParams) -> dict[str, Any]:
    """The zero-voltage equilibrium nearest the origin and its Hessian criterion value (4.41)."""
    mn, q, ok = hessian_criterion(params)
    if not ok:
        raise RuntimeError(f"{params.name}: no zero-voltage equilibrium found")
    return {
        "q_x_mm": q[0] * 1e3,
        "q_y_mm": q[1] * 1e3,
        "alpha_deg": math.degrees(q[2]),
        "min_hessian_eig": mn,
        "bistable_by_hessian_criterion": bool(mn < 0),
    }


def bistability_report(params: TPlatformParams, dv_list: tuple[float, ...] = REPORT_DV) -> dict[str, Any]:
    """Equilibria of the full (4.27) and reduced (4.28) model at each Delta v, searched
    independently, plus the neutral point (4.41) and the switching voltages."""
    equilibria: list[Equilibrium] = []
    for dv in dv_list:
        equilibria.extend(reduced_critical_points(params, dv))
        equilibria.extend(full_critical_points(params, dv))
    sw = switching_voltages(params)
    return {
        "params": params.name,
        "neutral": neutral_point(params),
        "equilibria": [e.as_dict() for e in sorted(equilibria, key=lambda e: (e.model != "full", e.dv, e.q[2]))],
        "switching_voltages_kv": {
            k: (None if v is None else v / 1e3) for k, v in sw.items() if k != "bistable_at_zero"
        },
        "bistable_at_zero_voltage": bool(sw["bistable_at_zero"]),
    }


def format_table(report: dict[str, Any]) -> str:
    """The equilibrium table as text: Delta v, q_x, q_y, alpha, stable, min Hessian eigenvalue."""
    n = report["neutral"]
    lines = [
        f"parameter set: {report['params']}",
        f"neutral equilibrium: q_x = {n['q_x_mm']:.3f} mm, q_y = {n['q_y_mm']:.4f} mm, alpha = {n['alpha_deg']:.2f} deg,"
        f" min eig(H_V) = {n['min_hessian_eig']:.4g} -> {'bistable' if n['bistable_by_hessian_criterion'] else 'monostable'}",
        f"{'model':8s} {'dv [kV]':>8s} {'q_x [mm]':>9s} {'q_y [mm]':>9s} {'alpha [deg]':>11s} {'stable':>6s} {'kind':>7s} {'min eig H':>11s}",
    ]
    for e in report["equilibria"]:
        lines.append(
            f"{e['model']:8s} {e['dv_kv']:8.2f} {e['q_x_mm']:9.3f} {e['q_y_mm']:9.4f} {e['alpha_deg']:11.2f} "
            f"{'yes' if e['stable'] else 'no':>6s} {e['kind']:>7s} {e['min_hessian_eig']:11.4g}"
        )
    sw = report["switching_voltages_kv"]
    fmt = lambda v: "none within 3 kV" if v is None else f"{v:+.3f} kV"  # noqa: E731
    lines.append(
        f"switching voltages (stable well vanishes): to negative alpha at {fmt(sw['to_negative_alpha'])}, "
        f"to positive alpha at {fmt(sw['to_positive_alpha'])}"
    )
    return "\n".join(lines)


# --------------------------------------------------------------------------- plots
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_landscape(params: TPlatformParams, path: Path, dv_values: tuple[float, ...] = (-3000.0, 0.0, 3000.0)) -> Path:
    """Contour plot of the reduced energy V(q(r)) over r = (q_x, alpha), Fig. 4.2/4.3."""
    plt = _plt()
    p = params.to_vector()
    qx = np.linspace(-20e-3, 20e-3, 121)
    al = np.linspace(math.radians(-45), math.radians(45), 121)
    fig, axes = plt.subplots(1, len(dv_values), figsize=(5 * len(dv_values), 4.2), sharey=True)
    for ax, dv in zip(np.atleast_1d(axes), dv_values, strict=True):
        V = reduced_potential_grid(p, dv_to_u(dv), qx, al)
        V = V - V.min()
        cs = ax.contourf(qx * 1e3, np.degrees(al), V * 1e3, levels=40, cmap="viridis")
        ax.contour(qx * 1e3, np.degrees(al), V * 1e3, levels=40, colors="k", linewidths=0.3)
        for e in reduced_critical_points(p, dv):
            ax.plot(
                e.q[0] * 1e3,
                math.degrees(e.q[2]),
                "o" if e.stable else "x",
                color="w" if e.stable else "r",
                ms=8,
                mew=2,
            )
        ax.set_title(f"$\\Delta v_{{DE}}$ = {dv / 1e3:+.1f} kV")
        ax.set_xlabel("$q_x$ [mm]")
        fig.colorbar(cs, ax=ax, label="V - min V [mJ]")
    np.atleast_1d(axes)[0].set_ylabel(r"$\alpha$ [deg]")
    fig.suptitle(f"Reduced energy landscape (4.28), {params.name}: o stable, x unstable")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def slow_sweep_trajectory(
    params: TPlatformParams, quarter: float = 10.0, dv_max: float = 3000.0
) -> tuple[F64, F64, F64]:
    """3-DoF simulation with slowly varying Delta v: 0 -> +max -> -max -> 0 (Fig. 4.4, blue line).

    Returns (Delta v(t) [V], q_x(t) [m], alpha(t) [rad]).
    """
    from tplat_sim.mechanics import simulate

    def dv_of_t(t: float) -> float:
        if t < quarter:
            return dv_max * t / quarter
        if t < 3 * quarter:
            return dv_max * (1 - (t - quarter) / quarter)
        return -dv_max * (1 - (t - 3 * quarter) / quarter)

    def voltage(t: float) -> tuple[float, float]:
        dv = dv_of_t(t)
        return (dv, 0.0) if dv > 0 else (0.0, -dv)

    q0, _e, _ok = full_equilibrium(params, np.zeros(2), np.array(neutral_start(params)))
    t = np.linspace(0, 4 * quarter, 2001)
    tr = simulate(
        params, np.r_[q0, 0.0, 0.0, 0.0], t, voltage, breakpoints=np.array([quarter, 2 * quarter, 3 * quarter])
    )
    dv = np.array([dv_of_t(float(tt)) for tt in tr.t])
    return dv, tr.x[:, 0], tr.x[:, 2]


def neutral_start(params: TPlatformParams) -> tuple[float, float, float]:
    """Start configuration of the slow sweep: the stable zero-voltage well of largest alpha."""
    mins = [e for e in reduced_critical_points(params, 0.0) if e.stable]
    return max(mins, key=lambda e: e.q[2]).q


def plot_equilibrium_map(params: TPlatformParams, path: Path, *, n_dv: int = 61, with_sweep: bool = True) -> Path:
    """Equilibrium maps q_x(Delta v) and alpha(Delta v): stable o, unstable x, full-model dots; Fig. 4.4."""
    plt = _plt()
    dv = np.linspace(-3000, 3000, n_dv)
    eqs = equilibrium_map(params, dv, with_full=True, n_grid=41)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, idx, scale, label in ((axes[0], 0, 1e3, "$q_x$ [mm]"), (axes[1], 2, 180 / math.pi, r"$\alpha$ [deg]")):
        for model, ms, st_col, un_col in (("reduced", 6, "tab:green", "tab:red"), ("full", 2.5, "k", "k")):
            st = [e for e in eqs if e.model == model and e.stable]
            un = [e for e in eqs if e.model == model and not e.stable]
            ax.plot([e.dv / 1e3 for e in st], [e.q[idx] * scale for e in st], "o", ms=ms, color=st_col, mfc="none" if model == "reduced" else st_col,
                    label=f"{model} stable")  # fmt: skip
            ax.plot(
                [e.dv / 1e3 for e in un],
                [e.q[idx] * scale for e in un],
                "x",
                ms=ms + 1,
                color=un_col,
                label=f"{model} unstable",
            )
        ax.set_xlabel(r"$\Delta v_{DE}$ [kV]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    if with_sweep:
        sdv, sqx, sal = slow_sweep_trajectory(params)
        axes[0].plot(sdv / 1e3, sqx * 1e3, "-", color="tab:blue", lw=1.2, label="3-DoF slow sweep")
        axes[1].plot(sdv / 1e3, np.degrees(sal), "-", color="tab:blue", lw=1.2, label="3-DoF slow sweep")
    axes[1].legend(fontsize=7, loc="best")
    fig.suptitle(f"Equilibrium maps (4.27)/(4.28), {params.name}")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path


def hessian_map(params: TPlatformParams, x_name: str, x_vals: F64, y_name: str, y_vals: F64) -> F64:
    """Min eigenvalue of H_V at the neutral equilibrium over a parameter plane (Fig. 4.6).

    Names are 'a', 'b' (both sides changed together, symmetric variation) or 'I'.
    Grid points where no zero-voltage equilibrium is found are NaN.
    """
    base = params.to_vector()
    out = np.full((len(y_vals), len(x_vals)), np.nan)

    def setting(name: str, value: float) -> dict[str, float]:
        if name == "a":
            return {"a_1": value, "a_2": value}
        if name == "b":
            return {"b_1": value, "b_2": value}
        return {name: value}

    for i, yv in enumerate(y_vals):
        guess = None  # continuation along each row: start from the neighbour's neutral point
        for k, xv in enumerate(x_vals):
            p = with_param(base, **setting(x_name, float(xv)), **setting(y_name, float(yv)))
            mn, q, ok = hessian_criterion(p, guess)
            if ok:
                out[i, k] = mn
                guess = q
    return out


def plot_hessian_maps(params: TPlatformParams, path: Path, n: int = 21) -> Path:
    """Bistability criterion over (a_1, b_1), (b_1, I), (a_1, I), Fig. 4.6 (left column)."""
    plt = _plt()
    a = np.linspace(0.0, 12e-3, n)
    b = np.linspace(0.0, 14e-3, n)
    inertia = np.linspace(0.5, 2.0, n) * params.I
    panels = (("a", a, 1e3, "$a_1 = a_2$ [mm]", "b", b, 1e3, "$b_1 = b_2$ [mm]"),
              ("b", b, 1e3, "$b_1 = b_2$ [mm]", "I", inertia, 1e12, "$I$ [mm$^4$]"),
              ("a", a, 1e3, "$a_1 = a_2$ [mm]", "I", inertia, 1e12, "$I$ [mm$^4$]"))  # fmt: skip
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    for ax, (xn, xv, xs, xl, yn, yv, ys, yl) in zip(axes, panels, strict=True):
        M = hessian_map(params, xn, xv, yn, yv)
        lim = float(np.nanpercentile(np.abs(M), 80)) if np.isfinite(M).any() else 1.0  # robust colour range
        im = ax.pcolormesh(xv * xs, yv * ys, M, cmap="coolwarm", vmin=-lim, vmax=lim, shading="auto")
        if np.nanmin(M) < 0 < np.nanmax(M):
            ax.contour(xv * xs, yv * ys, M, levels=[0.0], colors="k", linewidths=1.5)
        base_x = {"a": params.a_1, "b": params.b_1, "I": params.I}[xn] * xs
        base_y = {"a": params.a_1, "b": params.b_1, "I": params.I}[yn] * ys
        ax.plot(base_x, base_y, "k*", ms=12, label=params.name)
        ax.set_xlabel(xl)
        ax.set_ylabel(yl)
        fig.colorbar(im, ax=ax, label="min eig $H_V$ at neutral eq. (blue < 0: bistable)")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"Hessian bistability criterion (4.30)/(4.41), {params.name}")
    fig.tight_layout()
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return path
