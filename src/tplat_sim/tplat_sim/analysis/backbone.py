"""``tplat analyze backbone``: the platform's static equilibria on the beam constraint model (4.12) and on an elastica.

For each Delta v of the report (0, +-2.5, +-3 kV) the stable equilibria (wells) of the full
model (4.27) with the BCM backbone, beside those of the same platform (same DEAs, geometry,
gravity) on the discretised elastica strip of :mod:`tplat_sim.elastica`, solved for N, 2N
and 4N segments. The elastica's 0-V wells are found from strip shapes seeded over alpha = -50..50 deg and
followed in Delta v by continuation (250 V steps), so each row compares one side's well; a
well the continuation loses (it jumps to the other side) has vanished on the elastica.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from tplat_sensing.models.equilibria import dv_to_u, full_critical_points
from tplat_sensing.params import TPlatformParams
from tplat_sim.elastica import ElasticaBackbone, refine

REPORT_DV = (-3000.0, -2500.0, 0.0, 2500.0, 3000.0)
CONVERGED_DEG = 0.05  # N -> 2N change that counts as converged


def elastica_wells(params: TPlatformParams, n: int, dv: float = 0.0) -> list[tuple[Any, np.ndarray]]:
    """The elastica's stable equilibria at ``dv``, from strip shapes seeded over alpha = -50..50 deg."""
    eb = ElasticaBackbone(params, n)
    found: list[tuple[Any, np.ndarray]] = []
    for a_deg in (-50.0, -40.0, -30.0, -20.0, -10.0, 10.0, 20.0, 30.0, 40.0, 50.0):
        q0 = np.array([-0.55e-3 * a_deg, 0.0, math.radians(a_deg)])  # about the wells' q_x / alpha ratio
        sol, z = eb.equilibrium(dv_to_u(dv), eb.initial_guess(q0))
        if sol.stable and sol.converged and all(abs(sol.q[2] - f[0].q[2]) > math.radians(0.5) for f in found):
            found.append((sol, z))
    return sorted(found, key=lambda f: f[0].q[2])


def _track(params: TPlatformParams, start: tuple[Any, np.ndarray], targets: list[float], n: int) -> dict[float, Any]:
    """Follow an elastica well (found at 0 V) to each target Delta v; None where it vanished."""
    eb = ElasticaBackbone(params, n)
    sol, z = start
    side = math.copysign(1.0, sol.q[2])
    out: dict[float, Any] = {0.0: (sol, z)}
    for sign in (1.0, -1.0):
        z_prev, alive = z, True
        dv = 0.0
        goal = max([abs(t) for t in targets if t * sign > 0], default=0.0)
        while alive and dv < goal - 1e-9:
            dv = min(dv + 250.0, goal)
            s, zz = eb.equilibrium(dv_to_u(sign * dv), z_prev)
            alive = s.stable and s.converged and s.q[2] * side > 0
            z_prev = zz
            if any(abs(sign * dv - t) < 1e-9 for t in targets):
                out[sign * dv] = (s, zz) if alive else None
        for t in targets:
            if t * sign > 0 and t not in out:
                out[t] = None
    return out


def backbone_report(params: TPlatformParams, dvs: tuple[float, ...] = REPORT_DV, n: int = 20) -> dict[str, Any]:
    """BCM against elastica (N = n, 2n, 4n) at each Delta v, per 0-V well; convergence in N."""
    ns = (n, 2 * n, 4 * n)
    rows = []
    el_wells = {("positive" if w[0].q[2] > 0 else "negative"): w for w in elastica_wells(params, ns[0])}
    bcm_sides = {"positive" if e.q[2] > 0 else "negative" for e in full_critical_points(params, 0.0) if e.stable}
    for side in sorted(set(el_wells) | bcm_sides, reverse=True):
        tracks = _track(params, el_wells[side], list(dvs), ns[0]) if side in el_wells else {}
        for dv in dvs:
            bcm = [e for e in full_critical_points(params, dv)
                   if e.stable and (e.q[2] > 0) == (side == "positive")]  # fmt: skip
            row: dict[str, Any] = {"dv_v": dv, "well": side,
                                   "bcm": None if not bcm else {"q_x_mm": bcm[0].q[0] * 1e3, "q_y_mm": bcm[0].q[1] * 1e3,
                                                                "alpha_deg": math.degrees(bcm[0].q[2])}}  # fmt: skip
            found = tracks.get(dv)
            el = []
            if found is not None:
                z = found[1]
                for k, nn in enumerate(ns):
                    eb = ElasticaBackbone(params, nn)
                    z0 = z if k == 0 else refine(z, ns[k - 1], nn)
                    s, z = eb.equilibrium(dv_to_u(dv), z0)
                    el.append({"n": nn, "q_x_mm": s.q[0] * 1e3, "q_y_mm": s.q[1] * 1e3, "alpha_deg": math.degrees(s.q[2]),
                               "stable": s.stable, "converged": s.converged, "axial_load_n": s.axial_load,
                               "load_parameter": s.axial_load * params.l_b**2 / (params.E * params.I)})  # fmt: skip
            row["elastica"] = el
            if el:
                row["convergence_deg"] = [abs(el[k + 1]["alpha_deg"] - el[k]["alpha_deg"]) for k in range(len(el) - 1)]
                row["converged_in_n"] = row["convergence_deg"][-1] < CONVERGED_DEG
                if row["bcm"]:
                    row["bcm_error"] = {k: row["bcm"][k] - el[-1][k] for k in ("q_x_mm", "q_y_mm", "alpha_deg")}
            rows.append(row)
    return {"params": params.name, "segments": list(ns), "rows": rows,
            "all_converged": all(r.get("converged_in_n", True) for r in rows),
            "elastica_plant": elastica_plant_report(params)}  # fmt: skip


def elastica_plant_report(params: TPlatformParams) -> dict[str, Any]:
    """The dynamic plant's elastica twin of ``params`` (tplat_sim.elastica_plant.elastica_robot): its l_cr,
    wells and switching voltages beside the BCM's, or why there is none."""
    from tplat_sim.elastica_plant import EI_SCALE, elastica_robot

    try:
        _built, rec = elastica_robot(params)
    except ValueError as exc:
        return {"ei_scale": EI_SCALE, "error": str(exc)}
    return rec


def format_report(res: dict[str, Any]) -> str:
    ns = res["segments"]
    lines = [f"backbone: BCM (4.12) against an elastica strip ({res['params']}); elastica at N = {ns[-1]}, "
             f"convergence |alpha(N) - alpha(N/2)|", "",
             f"{'dv [V]':>7s} {'well':>8s} {'BCM alpha':>10s} {'elastica':>9s} {'error':>7s} {'BCM q_x':>8s} "
             f"{'ela q_x':>8s} {'BCM q_y':>8s} {'ela q_y':>8s} {'P l^2/EI':>8s} {'conv deg':>9s}"]  # fmt: skip
    for r in res["rows"]:
        b, e = r["bcm"], (r["elastica"][-1] if r["elastica"] else None)
        f = lambda d, k, w=8, pr=2: f"{d[k]:{w}.{pr}f}" if d else f"{'-':>{w}s}"  # noqa: E731
        err = f"{r['bcm_error']['alpha_deg']:7.2f}" if r.get("bcm_error") else f"{'-':>7s}"
        conv = f"{r['convergence_deg'][-1]:9.4f}" if r.get("convergence_deg") else f"{'-':>9s}"
        lp = f"{e['load_parameter']:8.1f}" if e else f"{'-':>8s}"
        lines.append(f"{r['dv_v']:7.0f} {r['well']:>8s} {f(b, 'alpha_deg', 10)} {f(e, 'alpha_deg', 9)} {err} "
                     f"{f(b, 'q_x_mm')} {f(e, 'q_x_mm')} {f(b, 'q_y_mm')} {f(e, 'q_y_mm')} {lp} {conv}")  # fmt: skip
    lines.append("")
    lines.append("converged in N (N/2 -> N below 0.05 deg): " + ("yes, every well" if res["all_converged"] else "NO"))
    ep = res.get("elastica_plant")
    if ep:
        lines.append("")
        if "error" in ep:
            lines.append(f"elastica plant (EI x {ep['ei_scale']:.3f}): none: {ep['error']}")
        else:
            fmt = lambda xs: " / ".join("-" if x is None else f"{x:.1f}" for x in xs)  # noqa: E731
            lines += [
                f"elastica plant (EI x {ep['ei_scale']:.3f}, l_cr shifted by "
                f"{ep['l_cr_shift_m'][0] * 1e3:+.3f} / {ep['l_cr_shift_m'][1] * 1e3:+.3f} mm to switch where the BCM does):",
                f"  0-V wells [deg]      elastica {fmt(ep['wells_deg'])}   BCM {fmt(ep['bcm_wells_deg'])}",
                f"  switching dv [V]     elastica {fmt(ep['switch_v'])}   BCM {fmt(ep['bcm_switch_v'])}",
            ]
    return "\n".join(lines)
