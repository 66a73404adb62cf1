"""The simulated Gen. B rig: HV amplifiers, DEA circuits, ADCs, camera, on the full model.

What the thesis' rig (sec. 4.3.1, 5.1.1, 5.2.1) gives, built from physics rather
than from the estimators' equations:

* Mechanics: the full 3-DoF model (4.19) of the *true* plant (parameters drawn
  around the nominal set from ``plant_seed``, see :func:`draw_plant`), advanced in
  0.5 ms steps (``MECHANICS_SUBSTEPS`` ADC samples) by the L-stable SDIRK3 of
  :mod:`tplat_sensing.models.stiff` and sampled at every 100 us ADC sample by cubic
  Hermite interpolation (:func:`advance_sampled`).
* Amplifier per DEA: command clamped to 0..3 kV, slew-rate limit, first-order
  bandwidth, plus a 1 kHz, 100 V sine injection at the output.
* DEA circuit per DEA (Fig. 5.2): series resistance R_s, capacitance
  C(l, v) = C_0 l / L_1 (1 + kappa(v)) from the SU model (3.57) with a voltage-dependent
  deviation kappa (sec. 5.2.1), optional leakage R_l. Over each sample interval the
  circuit ODE d(C v_c)/dt = (v_a - v_c)/R_s - v_c/R_l is solved exactly for the
  piecewise-linear actuation voltage plus the exact sine (no Tustin formula (5.3)).
* ADCs: noise, 16-bit quantization, range saturation (flagged).
* Camera (sec. 4.3.2, :mod:`tplat_sim.camera`): pose and pivot-to-pivot DEA distances
  at 120 fps from the 1 kHz truth, with noise, latency and dropped frames; ground truth
  for evaluation and calibration only.

The realistic rig (``FidelityConfig``, ``--fidelity realistic``) departs from the estimators'
model on purpose: Maxwell-Lion branches on each DEA's force (:func:`advance_hysteretic`),
a drifting parasitic capacitance and a direction-dependent C(v) (:meth:`RigSimulator._capacitance`),
R_s growing with the electrode's stretch, and robots drawn with manufacturing tolerances and
assembled until they pass acceptance (:mod:`tplat_sim.robot_build`). ``ideal`` is bit-identical
to the rig without these.

The mechanics see u = v_act^2 + A_inj^2/2: the mean square of the amplifier output
over an injection period. The 1 kHz ripple of the force averages out against the
mechanical time constants (>= 10 ms). Only what a scene needs is computed: no RC
solution or ADC without the amplifier output, no camera without its output, no
disturbance evaluation without pushes (``calls`` counts what ran).
"""

from __future__ import annotations

import copy
import functools
import math
from collections import Counter
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.flags import AmpStatus
from tplat_sensing.jit import njit
from tplat_sensing.models.equilibria import full_critical_points
from tplat_sensing.models.kernels import kernels as _kernels
from tplat_sensing.models.rdea import MaxwellLion
from tplat_sensing.models.stiff import STATE_SCALE, external_force, record_step, step_with_retry
from tplat_sensing.params import TPlatformParams, load_params
from tplat_sim import robot_build
from tplat_sim.camera import CameraStub
from tplat_sim.elastica_plant import (
    NOMINAL_L_CR_SHIFT,
    ElasticaStrip,
    elastica_robot,
    mechanics_vector,
    step_with_strip,
)
from tplat_sim.rig_config import (
    AdcConfig,
    AmplifierConfig,
    CameraConfig,
    ElectricalConfig,
    FidelityConfig,
    MismatchConfig,
    SceneError,
)
from tplat_sim.rig_config import from_dict as _from_dict
from tplat_sim.scene import Scene

F64 = NDArray[np.float64]

# AmplifierBlock status bits as plain ints, which numpy's in-place OR on uint32 arrays takes (an IntFlag
# member is cast as int64 and refused); their one source is tplat_sensing.flags.AmpStatus
STATUS_CLAMPED = int(AmpStatus.CLAMPED)
STATUS_REJECTED = int(AmpStatus.REJECTED)
STATUS_STALE_COMMAND = int(AmpStatus.STALE_COMMAND)
STATUS_INJECTION_OFF = int(AmpStatus.INJECTION_OFF)
STATUS_SATURATED = int(AmpStatus.SATURATED)
STATUS_DISCONNECTED = int(AmpStatus.DISCONNECTED)

#: Fixed epoch of simulated time 0 (2026-01-01T00:00:00Z), so simulated bags are reproducible [ns].
SIM_EPOCH_NS = 1_767_225_600 * 1_000_000_000


def draw_plant(
    nominal: TPlatformParams,
    cfg: MismatchConfig,
    plant_seed: int,
    fidelity: FidelityConfig | None = None,
    *,
    raw_draw: bool = False,
) -> tuple[TPlatformParams, dict[str, Any]]:
    """The true plant: nominal parameters perturbed by a draw from ``plant_seed``.

    Ideal fidelity: the :class:`MismatchConfig` draw alone. With ``fidelity.wide_draw`` the
    manufacturing tolerances of :mod:`tplat_sim.robot_build` follow, and with
    ``fidelity.assembly`` (unless ``raw_draw``) the robot is adjusted until it passes the
    acceptance test, or rejected and drawn again (attempt 1, 2, ... of the same seed).
    Returns the true parameters and a JSON-able record of the draw (written to bags for
    evaluation tools only): raw draw, adjustment and acceptance included. Builds are
    deterministic and memoised per process (an assembly takes seconds).
    """
    p, record = _built_plant(nominal, cfg, plant_seed, fidelity or FidelityConfig(), raw_draw)
    return p, copy.deepcopy(record)


@functools.lru_cache(maxsize=64)
def _built_plant(nominal: TPlatformParams, cfg: MismatchConfig, plant_seed: int, fidelity: FidelityConfig,
                 raw_draw: bool) -> tuple[TPlatformParams, dict[str, Any]]:  # fmt: skip
    twin_misses: list[str] = []
    for attempt in range(robot_build.MAX_ATTEMPTS):
        p = _mismatch_draw(nominal, cfg, plant_seed, attempt)
        if not fidelity.wide_draw:  # the historic record, key for key
            rec = {"plant_seed": plant_seed, "mismatch": asdict(cfg), "true_params_si": p.as_si_dict(),
                   "nominal": nominal.name}  # fmt: skip
            if fidelity.backbone == "bcm":
                return p, rec
            try:
                return _on_elastica(p, rec, fidelity, refit=fidelity.assembly and not raw_draw)
            except ValueError as exc:
                raise SceneError(f"plant seed {plant_seed}: no elastica robot: {exc}") from None
        record: dict[str, Any] = {"plant_seed": plant_seed, "mismatch": asdict(cfg), "nominal": nominal.name}
        p, tolerances = robot_build.tolerance_draw(p, plant_seed, attempt)
        record.update(attempt=attempt, tolerance_draw=tolerances, raw_params_si=p.as_si_dict())
        scale = fidelity.hysteresis_scale if fidelity.hysteresis else None
        raw = robot_build.acceptance(p, scale)
        record["raw_acceptance"] = raw
        built = None
        if raw_draw or not fidelity.assembly or raw["accepted"]:
            record.update(adjustment_m={"l_cr1": 0.0, "l_cr2": 0.0}, acceptance=raw, true_params_si=p.as_si_dict())
            built = p
        else:
            cand, acc, (d1, d2) = robot_build.assemble(p, scale)
            if acc is not None:
                built = cand.replace(name=p.name)
                record.update(adjustment_m={"l_cr1": d1, "l_cr2": d2}, acceptance=acc,
                              true_params_si=built.as_si_dict())  # fmt: skip
        if built is None:
            continue
        if fidelity.backbone == "bcm":
            return built, record
        refit = fidelity.assembly and not raw_draw
        try:  # a robot that cannot be built to switch where its model says is rejected, as one that fails acceptance
            return _on_elastica(built, {**record, "elastica_rejected": list(twin_misses)}, fidelity, refit=refit)
        except ValueError as exc:
            twin_misses.append(str(exc))
    raise SceneError(f"plant seed {plant_seed}: no robot passed acceptance in {robot_build.MAX_ATTEMPTS} draws")


def _on_elastica(p: TPlatformParams, record: dict[str, Any], fidelity: FidelityConfig, *,
                 refit: bool = True) -> tuple[TPlatformParams, dict[str, Any]]:  # fmt: skip
    """The elastica twin of a built robot (:func:`~tplat_sim.elastica_plant.elastica_robot`; ValueError if none).

    ``refit=False`` (a raw draw, no assembly): the nominal fit's l_cr shifts, not refitted to this robot.
    """
    if refit:
        twin, info = elastica_robot(p, fidelity.elastica_ei_scale)
    else:
        d = NOMINAL_L_CR_SHIFT
        twin = p.replace(l_cr1=p.l_cr1 + d[0], l_cr2=p.l_cr2 + d[1])
        info = {"ei_scale": fidelity.elastica_ei_scale, "l_cr_shift_m": list(d), "refit": False}
    return twin, {**record, "bcm_params_si": record["true_params_si"], "true_params_si": twin.as_si_dict(),
                  "elastica": info}  # fmt: skip


def _mismatch_draw(nominal: TPlatformParams, cfg: MismatchConfig, plant_seed: int, attempt: int = 0) -> TPlatformParams:
    """Yeoh coefficients, mounting offsets and damping around the nominal set (attempt 0: the historic stream)."""
    rng = np.random.default_rng([plant_seed, 0x7A1] if attempt == 0 else [plant_seed, 0x7A1, attempt])
    u = lambda n: rng.uniform(-1.0, 1.0, n)  # noqa: E731
    y1, y2 = 1 + cfg.yeoh_rel * u(3), 1 + cfg.yeoh_rel * u(3)
    off = cfg.offset * u(8)
    damp = 1 + cfg.damping_rel * u(5)
    return nominal.replace(
        C_1h=tuple(float(c) for c in np.asarray(nominal.C_1h) * y1),
        C_2h=tuple(float(c) for c in np.asarray(nominal.C_2h) * y2),
        a_1=nominal.a_1 + off[0], a_2=nominal.a_2 + off[1], b_1=nominal.b_1 + off[2], b_2=nominal.b_2 + off[3],
        v_1=nominal.v_1 + off[4], v_2=nominal.v_2 + off[5], w_1=nominal.w_1 + off[6], w_2=nominal.w_2 + off[7],
        d_x=nominal.d_x * damp[0], d_y=nominal.d_y * damp[1], d_alpha=nominal.d_alpha * damp[2],
        eta_h=(nominal.eta_h[0] * damp[3], nominal.eta_h[1] * damp[4]),
        name=f"{nominal.name}-plant{plant_seed}",
    )  # fmt: skip


# --------------------------------------------------------------------------- numba kernels
@njit(cache=True, error_model="numpy")
def _amplifier(cmd: F64, state: F64, slew_step: float, lpf_alpha: float, out: F64) -> None:
    """Slew-rate limiter then first-order low-pass, per sample; state = [slewed, output]."""
    s, y = state[0], state[1]
    for k in range(cmd.shape[0]):
        d = cmd[k] - s
        if d > slew_step:
            d = slew_step
        elif d < -slew_step:
            d = -slew_step
        s += d
        y += lpf_alpha * (s - y)
        out[k] = y
    state[0], state[1] = s, y


@njit(cache=True, error_model="numpy")
def rc_block(v_prev: float, v_act: F64, amp: F64, phase0: F64, omega: float, cap: F64, cap_dot: F64,
             r_s: F64, g_l: float, ts: float, vc0: float, v_a: F64, i_s: F64) -> float:  # fmt: skip
    """Exact solution of the DEA circuit over consecutive sample intervals.

    Interval k ends at sample k. On it the amplifier output is
    v_a(tau) = c0 + c1 tau + amp_k sin(omega tau + phase0_k), with the actuation voltage
    linear from v_prev (k = 0) or v_act[k-1] to v_act[k], and C = cap[k],
    dC/dt = cap_dot[k] and R_s = r_s[k] held. The capacitor voltage obeys
    C dv_c/dt = (v_a - v_c)/R_s - g_l v_c - C_dot v_c, i.e. dv_c/dt = -a v_c + b v_a,
    solved in closed form. Writes v_a and the series current i = (v_a - v_c)/R_s at
    each sample; returns v_c at the last one.
    """
    vc = vc0
    c_prev = v_prev
    for k in range(v_act.shape[0]):
        c0 = c_prev
        c1 = (v_act[k] - c_prev) / ts
        a = (1.0 / r_s[k] + g_l + cap_dot[k]) / cap[k]
        b = 1.0 / (r_s[k] * cap[k])
        A = amp[k]
        ph = phase0[k]
        den = a * a + omega * omega
        # particular solution at tau = 0 and tau = ts
        p0 = b / a * c0 - b * c1 / (a * a) + b * A * (a * math.sin(ph) - omega * math.cos(ph)) / den
        p1 = (
            b / a * (c0 + c1 * ts)
            - b * c1 / (a * a)
            + b * A * (a * math.sin(omega * ts + ph) - omega * math.cos(omega * ts + ph)) / den
        )
        vc = p1 + (vc - p0) * math.exp(-a * ts)
        va = v_act[k] + A * math.sin(omega * ts + ph)
        v_a[k] = va
        i_s[k] = (va - vc) / r_s[k]
        c_prev = v_act[k]
    return vc


_full_rhs = _kernels.full_rhs
_full_lengths = _kernels.full_lengths
_full_length_jacobian = _kernels.full_length_jacobian


@njit(cache=True, error_model="numpy")
def advance_hysteretic(x: F64, u_steps: F64, w_steps: F64, p: F64, h: float, scale: F64, states: F64,
                       lengths: F64, length_rates: F64, hyst: F64, xi: F64, L1: F64, forces: F64) -> int:  # fmt: skip
    """:func:`~tplat_sensing.models.stiff.advance` with a Maxwell-Lion force on each DEA, eqs. (3.68)-(3.72).

    The realistic rig's mechanics. Per DEA j (rows of ``hyst``: [A k_p, a_p, A k_v, a_v], A the
    roll's cross-section, a = k / eta the branches' rates of (3.68); ``xi`` [xi_p, xi_v], the
    internal stretches, carried across calls), the branch stress turns into the axial force
    F_j = A (k_p (lambda - xi_p) + k_v (lambda - xi_v)) / lambda (from (3.73)), lambda = l_DE / L_1,
    which acts on the platform as the generalised force -J^T F ((4.16)). It is held over each
    100 us step (the branches change on the mechanics' time scale, not faster), then the
    internal stretches advance exactly for the step's mean stretch (rdea.branch_states).
    Writes the hysteresis forces per step into ``forces``; returns the retried steps (or -1).
    """
    n = u_steps.shape[0]
    l = np.empty(2)
    J = np.empty((2, 3))
    w = np.empty(3)
    F = np.empty(2)
    lam_old = np.empty(2)
    xs = np.empty(6)
    retries = 0
    _full_lengths(x[:3], p, l)
    _full_length_jacobian(x[:3], p, J)
    for k in range(n):
        for j in range(2):
            lam = l[j] / L1[j]
            lam_old[j] = lam
            F[j] = (hyst[j, 0] * (lam - xi[j, 0]) + hyst[j, 2] * (lam - xi[j, 1])) / lam
        for i in range(3):
            w[i] = w_steps[k, i] - (J[0, i] * F[0] + J[1, i] * F[1])
        r = step_with_retry(x, u_steps[k], w, p, h, scale, xs)
        if r < 0:
            return -1
        retries += r
        record_step(x, p, k, states, lengths, length_rates, l, J)  # leaves the new lengths in l, J
        for j in range(2):
            lam_new = l[j] / L1[j]
            lam_m = 0.5 * (lam_new + lam_old[j])
            xi[j, 0] = lam_m + (xi[j, 0] - lam_m) * math.exp(-hyst[j, 1] * abs(lam_new - lam_old[j]))
            xi[j, 1] = lam_m + (xi[j, 1] - lam_m) * math.exp(-hyst[j, 3] * h)
            forces[k, j] = F[j]
    return retries


@njit(cache=True, error_model="numpy")
def advance_sampled(x: F64, u_samples: F64, w_samples: F64, p: F64, ts: float, m: int, scale: F64, hyst: F64,
                    xi: F64, L1: F64, states: F64, lengths: F64, length_rates: F64, forces: F64,
                    strip: F64, strip_state: F64, minv: F64) -> int:  # fmt: skip
    """The rig's mechanics over consecutive samples: SDIRK3 steps of ``m`` samples, sampled by cubic Hermite.

    Step s covers the sample intervals s m .. s m + r - 1 (r = m, fewer only where the input
    ends). Its input is the mean of u (the mean-square voltage of each interval) and of w over
    them, so the force program is seen as finely as by per-sample steps. At each sample time
    the state is the cubic Hermite interpolant between the step's ends (q from q and q_dot,
    q_dot from q_dot and the accelerations f(x, u, w) at both ends); ``lengths`` (4.7) and
    ``length_rates`` J q_dot (4.16) are evaluated there. Without hysteresis, m = 1 is
    :func:`~tplat_sensing.models.stiff.advance` exactly (the sample rows are the states before
    each step). ``hyst`` (2, 4) adds the Maxwell-Lion force of :func:`advance_hysteretic`, held
    over each step, but taken at the step's middle (stretch and branches extrapolated by h/2
    along J q_dot; :func:`advance_hysteretic` takes the start's), and written per sample into
    ``forces``; a (0, 4) array leaves it out. ``strip`` (8,) replaces the BCM by the elastica strip of
    :mod:`tplat_sim.elastica_plant` (``p`` must then have E = 0, ``strip_state`` carries the shooting's
    warm start and linearisation, ``minv`` = 1 / diag(M)): its wrench as a Taylor model re-solved near
    each step's predicted midpoint, implicit in the step (:func:`~tplat_sim.elastica_plant.step_with_strip`),
    also in the Hermite end accelerations; a (0,) array keeps the BCM. Returns the retried steps, or -1 if a step failed.
    """
    n = u_samples.shape[0]
    use_h = hyst.shape[0] == 2
    l = np.empty(2)
    J = np.empty((2, 3))
    um = np.empty(2)
    wm = np.empty(3)
    w = np.empty(3)
    F = np.zeros(2)
    lam_old = np.empty(2)
    xs = np.empty(6)
    x0 = np.empty(6)
    a0 = np.empty(6)
    a1 = np.empty(6)
    q = np.empty(3)
    use_s = strip.shape[0] == 8
    w0 = np.empty(3)
    Ks = np.empty((3, 3))
    we = np.empty(3)
    retries = 0
    k = 0
    while k < n:
        r = min(m, n - k)
        h = r * ts
        for i in range(2):
            acc = 0.0
            for s in range(r):
                acc += u_samples[k + s, i]
            um[i] = acc / r
        for i in range(3):
            acc = 0.0
            for s in range(r):
                acc += w_samples[k + s, i]
            wm[i] = acc / r
        _full_lengths(x[:3], p, l)
        _full_length_jacobian(x[:3], p, J)
        if use_h:  # the branch force at the step's middle: stretch and branches extrapolated by h/2
            for j in range(2):
                lam = l[j] / L1[j]
                lam_old[j] = lam
                lam_mid = lam + 0.5 * h * (J[j, 0] * x[3] + J[j, 1] * x[4] + J[j, 2] * x[5]) / L1[j]
                lam_a = 0.5 * (lam + lam_mid)
                xp = lam_a + (xi[j, 0] - lam_a) * math.exp(-hyst[j, 1] * abs(lam_mid - lam))
                xv = lam_a + (xi[j, 1] - lam_a) * math.exp(-hyst[j, 3] * 0.5 * h)
                F[j] = (hyst[j, 0] * (lam_mid - xp) + hyst[j, 2] * (lam_mid - xv)) / lam_mid
        for i in range(3):
            w[i] = wm[i] - (J[0, i] * F[0] + J[1, i] * F[1]) if use_h else wm[i]
        x0[:] = x
        if use_s:
            rr = step_with_strip(x, um, w, p, h, scale, strip, strip_state, minv, w0, Ks, xs)
        else:
            if r > 1:
                _full_rhs(x0, um, w, p, a0)
            rr = step_with_retry(x, um, w, p, h, scale, xs)
        if rr < 0:
            return -1
        retries += rr
        if r > 1 and use_s:  # the step's affine strip force at both ends
            external_force(x0, w0, Ks, we)
            _full_rhs(x0, um, we, p, a0)
            external_force(x, w0, Ks, we)
            _full_rhs(x, um, we, p, a1)
        elif r > 1:
            _full_rhs(x, um, w, p, a1)
        for s in range(r):
            if s == 0:
                for i in range(6):
                    states[k, i] = x0[i]
                for j in range(2):
                    lengths[k, j] = l[j]
                    length_rates[k, j] = J[j, 0] * x0[3] + J[j, 1] * x0[4] + J[j, 2] * x0[5]
            else:
                t = s / r
                h00 = (1.0 + 2.0 * t) * (1.0 - t) * (1.0 - t)
                h10 = t * (1.0 - t) * (1.0 - t) * h
                h01 = t * t * (3.0 - 2.0 * t)
                h11 = t * t * (t - 1.0) * h
                for i in range(3):
                    q[i] = h00 * x0[i] + h10 * x0[i + 3] + h01 * x[i] + h11 * x[i + 3]
                    states[k + s, i] = q[i]
                    states[k + s, i + 3] = h00 * x0[i + 3] + h10 * a0[i + 3] + h01 * x[i + 3] + h11 * a1[i + 3]
                _full_lengths(q, p, l)
                _full_length_jacobian(q, p, J)
                for j in range(2):
                    lengths[k + s, j] = l[j]
                    length_rates[k + s, j] = (J[j, 0] * states[k + s, 3] + J[j, 1] * states[k + s, 4]
                                              + J[j, 2] * states[k + s, 5])  # fmt: skip
            for j in range(2):
                forces[k + s, j] = F[j]
        if use_h:
            _full_lengths(x[:3], p, l)
            for j in range(2):
                lam_new = l[j] / L1[j]
                lam_m = 0.5 * (lam_new + lam_old[j])
                xi[j, 0] = lam_m + (xi[j, 0] - lam_m) * math.exp(-hyst[j, 1] * abs(lam_new - lam_old[j]))
                xi[j, 1] = lam_m + (xi[j, 1] - lam_m) * math.exp(-hyst[j, 3] * h)
        k += r
    return retries


def hysteresis_parameters(params: TPlatformParams, scale: float = 1.0) -> tuple[F64, dict[str, Any]]:
    """Table 3.6's Maxwell-Lion branches carried over to the Gen. B DEAs (rows of :func:`advance_hysteretic`).

    The branches' stresses are material properties of the elastomer, measured on the Table 3.5
    specimen. Gen. B's rolls are of another batch (C_10 380 / 248 kPa against 210.66 kPa), so the
    branch stiffnesses k_p, k_v are scaled by each DEA's C_10 / 210.66 kPa: the hysteresis keeps
    its share of the elastic stress. The rates a_p = k_p / eta_p (per unit stretch) and
    a_v = k_v / eta_v [1/s] are kept; the force uses the roll's own cross-section pi (R_o^2 - R_i^2).
    Table 3.6's parallel dashpot eta_v0 is left out: the model's DEA damping eta_j already is one.
    """
    ml = MaxwellLion()
    a_p, a_v = ml.rates()
    rows = np.empty((2, 4))
    info: dict[str, Any] = {"source": "Table 3.6, Maxwell-Lion column", "scale": scale, "per_dea": []}
    for j in range(2):
        c10 = (params.C_1h if j == 0 else params.C_2h)[0]
        ratio = c10 / ml.yeoh[0] * scale
        area = math.pi * (params.R_o[j] ** 2 - params.R_i[j] ** 2)
        rows[j] = (area * ml.k_p[0] * ratio, a_p[0], area * ml.k_v[0] * ratio, a_v[0])
        info["per_dea"].append({"k_p_pa": ml.k_p[0] * ratio, "eta_p_pa": ml.eta_p[0] * ratio, "k_v_pa": ml.k_v[0] * ratio,
                                "eta_v_pa_s": ml.eta_v[0] * ratio, "area_m2": area})  # fmt: skip
    return rows, info


def quantize(x: F64, full_scale: float, bits: int) -> tuple[F64, NDArray[np.bool_]]:
    """Mid-tread ADC: round to the LSB, clip to the range; also return which samples saturated."""
    lsb = 2 * full_scale / 2**bits
    codes = np.round(x / lsb)
    lo, hi = -(2 ** (bits - 1)), 2 ** (bits - 1) - 1
    sat = (codes <= lo) | (codes >= hi)
    return np.clip(codes, lo, hi) * lsb, sat


# --------------------------------------------------------------------------- simulator
@dataclass
class Block:
    """What one block of samples produced (SI; times in s from scene start)."""

    k0: int  # index of the first sample
    t0: float  # [s] time of the first sample
    n: int
    voltage: NDArray[np.float32] | None  # (2, n) measured amplifier output voltage [V]
    current: NDArray[np.float32] | None  # (2, n) measured current [A]
    status: NDArray[np.uint32]  # (2,) OR of the flags over the block
    truth_t: F64 = field(default_factory=lambda: np.empty(0))  # ground truth at 1 kHz
    truth: dict[str, F64] = field(default_factory=dict)
    camera_t: F64 = field(default_factory=lambda: np.empty(0))  # capture times of delivered frames
    camera: dict[str, F64] = field(default_factory=dict)


@dataclass
class BlockBatch:
    """``count`` consecutive blocks of ``block_size`` samples, as whole arrays (the offline writer's unit)."""

    k0: int  # index of the first sample
    count: int
    block_size: int
    voltage: NDArray[np.float32] | None  # (2, count * block_size)
    current: NDArray[np.float32] | None
    status: NDArray[np.uint32]  # (count, 2): OR of the flags over each block
    truth_t: F64 = field(default_factory=lambda: np.empty(0))
    truth: dict[str, F64] = field(default_factory=dict)
    camera_t: F64 = field(default_factory=lambda: np.empty(0))
    camera: dict[str, F64] = field(default_factory=dict)


#: Per-sample arrays of :meth:`RigSimulator._generate` with samples on the last axis (the rest: first).
_SAMPLE_AXIS_LAST = frozenset({"v_act", "flags", "cap", "voltage", "current"})

#: Samples per mechanics step of the rig (0.5 ms): SDIRK3 at 0.5 ms, sampled at 10 kHz by cubic Hermite
#: interpolation, stays within 6e-8 m and 2.2e-4 deg of 100 us steps (docs/design-notes.md sec. 18)
MECHANICS_SUBSTEPS = 5


class RigSimulator:
    """Deterministic simulation of one scene on one plant, advanced block by block.

    The output depends only on (scene, seed, plant_seed, commands), not on how the
    samples are grouped into blocks: the mechanics step on a fixed grid of
    ``mechanics_substeps`` samples from the scene's start (:func:`advance_sampled`),
    everything else is per sample, and each noise source has its own random stream
    consumed in sample order.
    """

    def __init__(self, scene: Scene, *, seed: int = 0, plant_seed: int = 1, raw_draw: bool = False,
                 mechanics_substeps: int = MECHANICS_SUBSTEPS) -> None:  # fmt: skip
        if int(mechanics_substeps) < 1:
            raise ValueError(f"mechanics_substeps must be >= 1, got {mechanics_substeps}")
        self.mechanics_substeps = int(mechanics_substeps)
        self.scene = scene
        self.seed, self.plant_seed = seed, plant_seed
        self.fidelity = scene.fidelity
        self.raw_draw = raw_draw
        try:
            self.amp = _from_dict(AmplifierConfig, scene.amplifier, "amplifier")
            self.elec = _from_dict(ElectricalConfig, scene.electrical, "electrical")
            self.adc = _from_dict(AdcConfig, scene.adc, "adc")
            self.cam = _from_dict(CameraConfig, scene.camera, "camera")
            self.mismatch = _from_dict(MismatchConfig, scene.mismatch, "mismatch")
        except SceneError as exc:
            raise SceneError(f"scene {scene.name}: {exc}") from None
        self.nominal = load_params(scene.params)
        self.params, self.plant_record = draw_plant(self.nominal, self.mismatch, plant_seed, self.fidelity,
                                                    raw_draw=raw_draw)  # fmt: skip
        self.plant_record["fidelity"] = asdict(self.fidelity)
        self.p = self.params.to_vector()
        self.ts = 1.0 / self.adc.sample_rate
        self.n_total = int(round(scene.duration * self.adc.sample_rate))
        self.calls: Counter[str] = Counter()
        # one stream per noise source, drawn sample-major: the values never depend on the block size
        self.rng_v = np.random.default_rng([seed, 1])
        self.rng_i = np.random.default_rng([seed, 3])
        self.k = 0  # samples handed out
        self._k_gen = 0  # samples generated (up to the mechanics grid ahead of k)
        self._ahead: dict[str, Any] | None = None
        self._v_act_prev = np.zeros(2)
        self._amp_state = np.zeros((2, 2))
        self._v_prev = np.zeros(2)
        self._vc = np.zeros(2)
        self.camera = CameraStub(self.cam, self.params, seed) if scene.needs_camera else None
        self._cmd: tuple[float, float] | None = None
        self._cmd_time = -math.inf
        self._cmd_flags = np.zeros(2, dtype=np.uint32)
        # start at rest in the chosen zero-voltage well of the true plant
        self._strip = np.empty(0)  # the BCM backbone of the generated model; else the elastica strip's constants
        self._strip_state = np.zeros(0)
        self._minv = 1.0 / np.array([self.params.m_H, self.params.m_H, self.params.J_H])
        if self.fidelity.backbone == "elastica":
            self._start_on_elastica(scene)
        else:
            wells = [e for e in full_critical_points(self.params, 0.0) if e.stable]
            if not wells:
                raise SceneError(f"scene {scene.name}: the plant has no stable zero-voltage equilibrium")
            well = wells[-1] if scene.initial_well == "positive" else wells[0]
            self.x = np.array([*well.q, 0.0, 0.0, 0.0])
        l0 = np.empty(2)
        _kernels.full_lengths(self.x[:3], self.p, l0)
        c0 = np.array([self.params.dea_c0(j) for j in range(2)])
        self._c0 = c0
        self._c0_per_len = c0 / np.array(self.params.L_1)
        self._L1 = np.array(self.params.L_1, float)
        self._lam0 = l0 / self._L1  # R_s(lambda) is relative to the stretch at rest in the well
        self._hyst: F64 | None = None
        self._xi = np.zeros((2, 2))  # the Maxwell-Lion branches' internal stretches (realistic rig)
        if self.fidelity.hysteresis:
            self._hyst, info = hysteresis_parameters(self.params, self.fidelity.hysteresis_scale)
            self.plant_record["hysteresis"] = info
            self._xi = np.column_stack([self._lam0, self._lam0])  # branches relaxed at the start
        self.hysteresis_force = np.zeros(2)  # [N] last step's branch force per DEA (realistic rig)

    def _start_on_elastica(self, scene: Scene) -> None:
        """The elastica plant (``self.params`` is the robot's elastica twin, :func:`_built_plant`): the model without
        (4.12), the strip's constants, and the twin's 0-V well on the scene's side."""
        strip = ElasticaStrip(self.params, self.fidelity.elastica_ei_scale)
        side = 1.0 if scene.initial_well == "positive" else -1.0
        found = [w for w in strip.wells(np.zeros(2)) if w.q[2] * side > 0]
        if not found:
            raise SceneError(f"scene {scene.name}: the plant on the elastica backbone has no stable zero-voltage "
                             f"{scene.initial_well} well")  # fmt: skip
        well = found[0] if side < 0 else found[-1]
        self.p = mechanics_vector(self.params)
        self._strip = strip.const
        self._strip_state = well.state.copy()
        self.x = np.array([*well.q, 0.0, 0.0, 0.0])
        self.plant_record["elastica"].update(segments=int(strip.const[4]), initial_well_q=[float(v) for v in well.q])

    @staticmethod
    def plant_params(scene: Scene, plant_seed: int, *, raw_draw: bool = False) -> TPlatformParams:
        """The true plant of ``scene`` for ``plant_seed`` (as the simulator draws it, at the scene's fidelity)."""
        mismatch = _from_dict(MismatchConfig, scene.mismatch, "mismatch")
        return draw_plant(load_params(scene.params), mismatch, plant_seed, scene.fidelity, raw_draw=raw_draw)[0]

    # -- live command path ----------------------------------------------------------
    def set_command(self, voltages: tuple[float, float], t: float) -> int:
        """Accept a live voltage command issued at scene time t; returns the status bits it caused.

        NaN/Inf is rejected (the last valid command stays); values outside the amplifier's
        range are clamped. Both are flagged in the next block's status.
        """
        v = np.asarray(voltages, float)
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            self._cmd_flags |= STATUS_REJECTED
            return STATUS_REJECTED
        clamped = np.clip(v, self.amp.v_min, self.amp.v_max)
        flags = 0
        for j in range(2):
            if clamped[j] != v[j]:
                self._cmd_flags[j] |= STATUS_CLAMPED
                flags |= STATUS_CLAMPED
        self._cmd = (float(clamped[0]), float(clamped[1]))
        self._cmd_time = t
        return flags

    @property
    def done(self) -> bool:
        return self.k >= self.n_total

    @property
    def time(self) -> float:
        return self.k * self.ts

    def _commands(self, t: F64, live: bool) -> tuple[F64, NDArray[np.uint32]]:
        """Commanded voltages (n, 2) and the status bits they cause per channel and sample (2, n)."""
        flags = np.zeros((2, len(t)), dtype=np.uint32)
        if not live:
            cmd = self.scene.voltages(t)
        elif self._cmd is None or t[0] - self._cmd_time > self.amp.command_timeout:
            cmd = np.full((len(t), 2), self.amp.v_min)
            if self._cmd is not None:
                flags |= STATUS_STALE_COMMAND
        else:
            cmd = np.tile(np.asarray(self._cmd), (len(t), 1))
        bad = ~np.isfinite(cmd)
        if bad.any():
            flags[bad.T] |= STATUS_REJECTED
            cmd = np.where(bad, self.amp.v_min, cmd)
        clipped = np.clip(cmd, self.amp.v_min, self.amp.v_max)
        flags[(clipped != cmd).T] |= STATUS_CLAMPED
        return clipped, flags

    def _generate(self, n: int, live: bool) -> dict[str, Any]:
        """Samples k_gen .. k_gen + n - 1, per sample (``n`` ends on the mechanics grid or at the scene's end)."""
        k0 = self._k_gen
        t = (k0 + np.arange(n)) * self.ts
        cmd, flags = self._commands(t, live)
        self.calls["amplifier"] += 1
        v_act = np.empty((2, n))
        slew_step = self.amp.slew_rate * self.ts
        alpha = 1.0 - math.exp(-2 * math.pi * self.amp.bandwidth_hz * self.ts)
        for j in range(2):
            _amplifier(np.ascontiguousarray(cmd[:, j]), self._amp_state[j], slew_step, alpha, v_act[j])
        inj = np.full(n, self.amp.injection_amplitude)
        for a, b in self.amp.injection_off:
            off = (t >= a) & (t < b)
            if off.any():
                inj[off] = 0.0
                flags[:, off] |= STATUS_INJECTION_OFF
        # mechanics: the interval from sample k to k+1 sees the mean-square voltage over it
        u_samples = np.ascontiguousarray((v_act**2).T + (inj**2 / 2.0)[:, None])
        w_fn = self.scene.external_force(t + 0.5 * self.ts) if self.scene.pushes else None
        if w_fn is not None:
            self.calls["disturbance"] += 1
        w = np.zeros((n, 3)) if w_fn is None else np.ascontiguousarray(w_fn)
        x_s, l_s, r_s, forces = np.empty((n, 6)), np.empty((n, 2)), np.empty((n, 2)), np.empty((n, 2))
        hyst = self._hyst if self._hyst is not None else np.empty((0, 4))
        retries = advance_sampled(self.x, u_samples, w, self.p, self.ts, self.mechanics_substeps, STATE_SCALE, hyst,
                                  self._xi, self._L1, x_s, l_s, r_s, forces, self._strip, self._strip_state,
                                  self._minv)  # fmt: skip
        self.calls["mechanics"] += 1
        if retries < 0:
            raise RuntimeError(f"mechanics integration failed near t = {t[0]:.4f} s")
        # dv/dt over the interval ending at each sample (the RC solution's piecewise-linear v_act)
        v_dot = np.diff(v_act, axis=1, prepend=self._v_act_prev[:, None]) / self.ts
        self._v_act_prev = v_act[:, -1].copy()
        cap, cap_dot = self._capacitance(l_s.T, r_s.T, v_act, t, v_dot)
        out: dict[str, Any] = {"t": t, "v_act": v_act, "flags": flags, "x": x_s, "l": l_s, "w": w, "cap": cap,
                               "forces": forces if self._hyst is not None else None,
                               "voltage": None, "current": None}  # fmt: skip
        if self.scene.needs_electrical:
            r_ser = self._series_resistance(l_s.T)
            out["voltage"], out["current"], sat = self._electrical(t, v_act, inj, cap, cap_dot, r_ser)
            flags[sat] |= STATUS_SATURATED
        self._k_gen += n
        return out

    def _take(self, n: int, live: bool) -> dict[str, Any]:
        """The next ``n`` samples: from what was generated ahead, generating up to the mechanics grid as needed."""
        have = 0 if self._ahead is None else len(self._ahead["t"])
        if have < n:
            m = self.mechanics_substeps
            end = min(-(-(self._k_gen + n - have) // m) * m, self.n_total)
            new = self._generate(end - self._k_gen, live)
            if have:
                new = {key: None if v is None else np.concatenate([self._ahead[key], v], axis=-1 if key in _SAMPLE_AXIS_LAST else 0)
                       for key, v in new.items()}  # fmt: skip
            self._ahead = new
        cur = self._ahead
        axis_last = _SAMPLE_AXIS_LAST
        part = {key: None if v is None else (v[..., :n] if key in axis_last else v[:n]) for key, v in cur.items()}
        rest = len(cur["t"]) - n
        self._ahead = {key: None if v is None else (v[..., n:] if key in axis_last else v[n:]) for key, v in cur.items()} if rest else None  # fmt: skip
        if part["forces"] is not None:
            self.hysteresis_force = part["forces"][-1].copy()
        return part

    def _truth(self, k0: int, part: dict[str, Any]) -> tuple[F64, dict[str, F64]]:
        """The 1 kHz ground truth within ``part`` (samples k0 ...)."""
        n = len(part["t"])
        dec = int(round(self.adc.sample_rate / 1000.0))
        sel = np.flatnonzero((k0 + np.arange(n)) % dec == 0)
        x_s, cap = part["x"], part["cap"]
        truth = {"q": x_s[sel, :3], "q_dot": x_s[sel, 3:], "dea_length": part["l"][sel], "capacitance": cap.T[sel],
                 "actuation_voltage": part["v_act"].T[sel], "external_force": part["w"][sel]}  # fmt: skip
        if part["forces"] is not None:  # the branch force on each DEA over the step from each sample [N]
            truth["hysteresis_force"] = part["forces"][sel]
        return part["t"][sel], truth

    def step(self, n: int, *, live: bool = False) -> Block:
        """Simulate the next ``n`` samples (fewer at the scene's end).

        Live, the command in force when a block is generated holds for all of it; a block size that
        is not a multiple of ``mechanics_substeps`` generates up to the next multiple ahead (the
        samples ahead keep that command).
        """
        n = min(n, self.n_total - self.k)
        if n <= 0:
            raise RuntimeError("scene finished")
        k0 = self.k
        part = self._take(n, live)
        status = np.bitwise_or.reduce(part["flags"], axis=1) | self._cmd_flags
        self._cmd_flags[:] = 0
        block = Block(k0=k0, t0=float(part["t"][0]), n=n, voltage=part["voltage"], current=part["current"],
                      status=status.astype(np.uint32))  # fmt: skip
        if "ground_truth" in self.scene.outputs or self.scene.needs_camera:
            block.truth_t, block.truth = self._truth(k0, part)
        if self.scene.needs_camera:
            self._camera(block)
        self.k += n
        return block

    def step_blocks(self, count: int, block_size: int) -> BlockBatch:
        """Simulate ``count`` whole blocks of ``block_size`` samples at once (offline; the same samples as ``step``)."""
        n = count * block_size
        if count <= 0 or n > self.n_total - self.k:
            raise RuntimeError(
                f"step_blocks: {count} blocks of {block_size} do not fit in the scene's remaining samples"
            )
        k0 = self.k
        part = self._take(n, False)
        status = np.bitwise_or.reduce(part["flags"].reshape(2, count, block_size), axis=2).T.copy()
        status[0] |= self._cmd_flags
        self._cmd_flags[:] = 0
        batch = BlockBatch(k0=k0, count=count, block_size=block_size, voltage=part["voltage"],
                           current=part["current"], status=status)  # fmt: skip
        if "ground_truth" in self.scene.outputs or self.scene.needs_camera:
            batch.truth_t, batch.truth = self._truth(k0, part)
        if self.scene.needs_camera:
            self.calls["camera"] += 1
            fr = self.camera.feed(batch.truth_t, batch.truth["q"])
            batch.camera_t = fr.t
            batch.camera = {"q": fr.q, "pivot_distance": fr.pivot_distance, "q_true": fr.q_true, "dropped": fr.dropped}  # type: ignore[dict-item]
        self.k += n
        return batch

    def _capacitance(self, l: F64, ldot: F64, v_act: F64, t: F64, v_dot: F64) -> tuple[F64, F64]:
        """C(l, v) = C_0 l / L_1 (1 + kappa(v)) and dC/dt, per channel, shape (2, n).

        The realistic rig adds (each by its switch in :class:`FidelityConfig`): a voltage effect
        that depends on the direction of motion, c tanh(l_dot / 1 mm/s) (v / 3 kV)^2, on the DEA's
        C; and a parasitic capacitance in parallel, C_0 (f + d g(t)) with the warm-up
        g(t) = (1 - exp(-t / T)) / (1 - exp(-1)) (d reached at t = T). dC/dt carries the
        voltage and drift terms exactly (``v_dot``: dv/dt over the interval ending at each sample, as
        the RC solution sees v_act); the direction term's switch at a reversal (a sech^2 pulse in
        l_ddot) is left out of dC/dt.
        """
        c = self.elec.cap_deviation
        x = v_act / self.elec.cap_deviation_vref
        kappa = c[0] * x + c[1] * x**2 + c[2] * x**3
        dkappa_dv = (c[0] + 2 * c[1] * x + 3 * c[2] * x**2) / self.elec.cap_deviation_vref
        fid = self.fidelity
        if fid.cap_direction:
            xd = v_act / 3000.0
            tanh = np.tanh(ldot / 1e-3)
            kappa = kappa + fid.cap_direction * tanh * xd**2
            dkappa_dv = dkappa_dv + fid.cap_direction * tanh * 2 * xd / 3000.0
        k = self._c0_per_len[:, None]
        cap = k * l * (1 + kappa)
        cap_dot = k * (ldot * (1 + kappa) + l * dkappa_dv * v_dot)
        if fid.parasitic_fraction or fid.parasitic_drift:
            norm = 1.0 - math.exp(-1.0)
            e = np.exp(-t / fid.drift_time_s)
            c0 = self._c0[:, None]
            cap = cap + c0 * (fid.parasitic_fraction + fid.parasitic_drift * (1.0 - e) / norm)[None, :]
            cap_dot = cap_dot + c0 * (fid.parasitic_drift * e / (fid.drift_time_s * norm))[None, :]
        return cap, cap_dot

    def _series_resistance(self, l: F64) -> F64:
        """R_s per channel and sample, shape (2, n): R_s0 (lambda / lambda_0)^n on the realistic rig (stretched electrode)."""
        r0 = np.asarray(self.elec.series_resistance, float)[:, None]
        n_exp = self.fidelity.resistance_stretch_exponent
        if not n_exp:
            return np.broadcast_to(r0, l.shape)
        return r0 * ((l / self._L1[:, None]) / self._lam0[:, None]) ** n_exp

    def _electrical(self, t: F64, v_act: F64, inj: F64, cap: F64, cap_dot: F64, r_s: F64):
        self.calls["electrical"] += 1
        n = len(t)
        omega = 2 * math.pi * self.amp.injection_frequency
        # phase of the injection at the start of each interval (the previous sample time)
        cycles = ((np.arange(n) + self._k_gen - 1) * self.ts * self.amp.injection_frequency) % 1.0
        phase0 = 2 * math.pi * cycles
        g_l = 0.0 if self.elec.leakage_resistance is None else 1.0 / self.elec.leakage_resistance
        v_a = np.empty((2, n))
        i_s = np.empty((2, n))
        for j in range(2):
            self._vc[j] = rc_block(self._v_prev[j], np.ascontiguousarray(v_act[j]), inj, phase0, omega,
                                   np.ascontiguousarray(cap[j]), np.ascontiguousarray(cap_dot[j]),
                                   np.ascontiguousarray(r_s[j]), g_l, self.ts, self._vc[j], v_a[j], i_s[j])  # fmt: skip
        self._v_prev = v_act[:, -1].copy()
        noise_v = self.rng_v.standard_normal((n, 2)).T * self.adc.voltage_noise
        noise_i = self.rng_i.standard_normal((n, 2)).T * self.adc.current_noise
        vm, sat_v = quantize(v_a + noise_v, self.adc.voltage_range, self.adc.voltage_bits)
        im, sat_i = quantize(i_s + noise_i, self.adc.current_range, self.adc.current_bits)
        return vm.astype(np.float32), im.astype(np.float32), sat_v | sat_i

    def _camera(self, block: Block) -> None:
        """Frames captured during this block, from the 1 kHz truth (see :mod:`tplat_sim.camera`)."""
        self.calls["camera"] += 1
        fr = self.camera.feed(block.truth_t, block.truth["q"])
        block.camera_t = fr.t
        block.camera = {"q": fr.q, "pivot_distance": fr.pivot_distance, "q_true": fr.q_true, "dropped": fr.dropped}  # type: ignore[dict-item]
