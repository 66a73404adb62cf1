"""System-level self-sensing (thesis sec. 5.1.2): pose and twist from DEA lengths and voltages.

:class:`PoseEstimator` drives the numba EKF kernel (:mod:`tplat_sensing.estimators.ekf`)
over a sequence of actuator-level estimates. The filter updates at ``rate_hz``.
Lengths and inputs between the 1 kHz measurements are linearly interpolated
(sec. 5.2.4). The state starts at the model's stable equilibrium whose lengths
best match the first measurement. After a detected divergence it restarts
there, with a diagnostic.

Baselines of sec. 5.2.2-5.2.3:

* ``model``: the open-loop full model (4.19) driven by the same voltages from the
  same start, with no measurement update (the "Model" column of Table 5.1).
* ``kinematic``: (4.7) with (4.21) solved for r = (q_x, alpha) at every update time by
  Newton from the previous solution. It fails near the singular curve
  det(d l_DE / d r) = 0 of Fig. 5.6c; the count of such steps is reported.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.estimators import ekf
from tplat_sensing.estimators.identifiability import identifiability
from tplat_sensing.models.equilibria import full_critical_points, reduced_critical_points
from tplat_sensing.models.kernels import kernels
from tplat_sensing.params import TPlatformParams

F64 = NDArray[np.float64]


@dataclass(frozen=True)
class EkfConfig:
    """EKF settings. S_f, S_h are the diagonals of the process and measurement noise (5.5)."""

    estimator: str = "ekf2"  # ekf2 (reduced model 4.26) | ekf3 (full model 4.19)
    integrator: str = "rk4"  # euler | rk4 | rk45 | sdirk
    rate_hz: float = 1000.0
    # process noise spectral densities per state: EKF2 [q_x, alpha, q_x_dot, alpha_dot]
    s_f2: tuple[float, ...] = (1e-8, 1e-4, 1e-3, 10.0)
    # EKF3 [q_x, q_y, alpha, q_x_dot, q_y_dot, alpha_dot]
    s_f3: tuple[float, ...] = (1e-8, 1e-9, 1e-4, 1e-3, 1e-4, 10.0)
    s_h: tuple[float, float] = (1.2e-9, 1.2e-9)  # [m^2] variance of the lengths (~0.035 mm RMS)
    # EKF2 or EKF3 augmented (issue 10 part 2, ekf.EKF2_AUGMENTED, ekf.EKF3_AUGMENTED): random-walk states, any of
    # "force" (d_x on q_x [N]), "moment" (d_alpha on alpha [N m]) and "bias" (b_j of each DEA's length [m]); their
    # noise densities s_d = (d_x [N^2/s], d_alpha [N^2 m^2/s]) and s_b [m^2/s]. Inactive states have zero noise and
    # variance.
    augment: tuple[str, ...] = ()
    s_d: tuple[float, float] = (1e-5, 1e-6)
    # with "moment": the beam-error moment map g(alpha) = sum_k c_k a^k [N m], a = alpha [rad] clipped to
    # moment_map_range, coefficients c_0.. ascending (ekf.N_PARAMS); the moment on alpha is d_alpha + g(alpha).
    # () is g = 0. The calibration fits it (tplat_sensing.calibration.fit_moment_map).
    moment_map: tuple[float, ...] = ()
    moment_map_range: tuple[float, float] = (-1.5, 1.5)
    s_b: tuple[float, float] = (1e-12, 1e-12)
    # the position map dq(alpha) (a calibrated output correction, not part of the filter): the published q_x,
    # q_y and alpha are the filter's plus polynomials in its alpha [rad], coefficients ascending [m, m, rad],
    # on position_map_range, their tangents for up to POSITION_MAP_REACH beyond it, constant further out
    # ((q_x coefficients, q_y coefficients[, alpha coefficients]); () is none; position_offsets).
    # The calibration fits it to the camera (tplat_sensing.calibration.fit_position_map).
    position_map: tuple[tuple[float, ...], ...] = ()
    position_map_range: tuple[float, float] = (-1.5, 1.5)
    gate: float = 50.0  # NIS gate (chi^2 with 2 dof: 99.9 % at 13.8); 20 rejections in a row re-acquire
    rk45_tol: float = 1e-6
    divergence_window: int = 500  # updates
    divergence_nis: float = 400.0  # mean NIS (each clipped at 10 x gate = 500) over the window: sustained rejection

    def __post_init__(self) -> None:
        if self.estimator not in ekf.MODELS:
            raise ValueError(f"estimator must be one of {', '.join(ekf.MODELS)}, got {self.estimator!r}")
        if self.integrator not in ekf.INTEGRATORS:
            raise ValueError(f"integrator must be one of {', '.join(ekf.INTEGRATORS)}, got {self.integrator!r}")
        if not 1.0 <= self.rate_hz <= 1e6:
            raise ValueError(f"rate_hz out of range: {self.rate_hz}")
        if isinstance(self.augment, str):  # "moment", "force,bias", or "none" (CLI, node parameter)
            names = "" if self.augment == "none" else self.augment
            object.__setattr__(self, "augment", tuple(a for a in names.replace("+", ",").split(",") if a))
        bad = [a for a in self.augment if a not in ekf.AUGMENT_STATES]
        if bad or len(set(self.augment)) != len(self.augment):
            raise ValueError(f"augment: a subset of {', '.join(ekf.AUGMENT_STATES)}, got {self.augment!r}")
        object.__setattr__(self, "augment", tuple(a for a in ekf.AUGMENT_STATES if a in self.augment))
        object.__setattr__(self, "moment_map", tuple(float(c) for c in self.moment_map))
        if self.moment_map and "moment" not in self.augment:
            raise ValueError("moment_map: needs the moment state (augment moment)")
        if self.moment_map and self.estimator != "ekf2":
            raise ValueError(f"moment_map: EKF2's (the reduced model's beam error), not {self.estimator}'s")
        if len(self.moment_map) > 8 or not all(math.isfinite(c) for c in self.moment_map):
            raise ValueError(f"moment_map: at most 8 finite coefficients, got {self.moment_map!r}")
        object.__setattr__(self, "moment_map_range", _checked_alpha_range("moment_map_range", self.moment_map_range))
        if self.position_map:
            pmap = tuple(tuple(float(c) for c in part) for part in self.position_map)
            if len(pmap) not in (2, 3) or not all(1 <= len(c) <= 8 and all(map(math.isfinite, c)) for c in pmap):
                raise ValueError("position_map: (q_x coefficients, q_y coefficients[, alpha coefficients]), 1 to 8 "
                                 f"finite numbers each, got {self.position_map!r}")  # fmt: skip
            object.__setattr__(self, "position_map", pmap)
        object.__setattr__(self, "position_map_range",
                           _checked_alpha_range("position_map_range", self.position_map_range))  # fmt: skip

    @property
    def n(self) -> int:
        if self.augment:
            return ekf.N_AUGMENTED if self.estimator == "ekf2" else ekf.N_AUGMENTED3
        return 4 if self.estimator == "ekf2" else 6

    @property
    def model(self) -> int:
        """The kernel's model code (:func:`tplat_sensing.estimators.ekf.model_code`)."""
        return ekf.model_code(self.estimator, self.augment)

    @property
    def label(self) -> str:
        """ekf2, ekf3 or e.g. ekf2+moment (augmented), as figures and noise entries name the filter."""
        return "+".join((self.estimator, *self.augment))

    def active(self) -> NDArray[np.bool_]:
        """Which of the state's entries are estimated (all but the inactive optional states)."""
        on = np.ones(self.n, bool)
        if self.augment:
            on[self.n - 4 :] = False
            for name in self.augment:
                on[list(ekf.augment_indices(self.estimator, name))] = True
        return on

    @property
    def s_f(self) -> F64:
        """S_f's diagonal over the whole state (the augmented states' random walks after EKF2's four or EKF3's six)."""
        base = self.s_f2 if self.estimator == "ekf2" else self.s_f3
        if not self.augment:
            return np.asarray(base, float)
        return np.where(self.active(), np.asarray((*base, *self.s_d, *self.s_b), float), 0.0)


def _checked_alpha_range(name: str, value: tuple[float, ...]) -> tuple[float, float]:
    """A map's alpha range [lo, hi] [rad] as floats, within +-1.5 rad and increasing, or a ValueError naming it."""
    lo_hi = tuple(float(c) for c in value)
    if not (len(lo_hi) == 2 and -1.5 <= lo_hi[0] < lo_hi[1] <= 1.5):
        raise ValueError(f"{name}: [alpha_lo, alpha_hi] within +-1.5 rad, got {lo_hi!r}")
    return lo_hi[0], lo_hi[1]


#: [rad] how far beyond its fitted alpha range the position map follows its tangent lines (constant further out)
POSITION_MAP_REACH = math.radians(10.0)


def position_offsets(cfg: EkfConfig, alpha: F64) -> F64:
    """The position map's (dq_x, dq_y, dalpha) [m, m, rad] at each alpha [rad] (:attr:`EkfConfig.position_map`;
    zeros without one, and dalpha zero for a map of q_x and q_y only).

    Inside ``position_map_range`` the polynomials; beyond it their tangent lines at the nearer end for up
    to :data:`POSITION_MAP_REACH`, then constant. The offset stays continuous; a push a few degrees past
    the calibration bag's angles takes the tangent, and a well the bag never visited (a robot that stayed
    in one well on its calibration scene) does not take a line extrapolated across 20-30 deg.
    """
    alpha = np.asarray(alpha, float)
    out = np.zeros((len(alpha), 3))
    if not cfg.position_map:
        return out
    lo, hi = cfg.position_map_range
    if len(alpha) == 1:  # the live path (StreamingEkf.pose, every update): Python floats, ~2 us instead of ~75
        x = float(alpha[0])
        a, reach = min(max(x, lo), hi), min(max(x, lo - POSITION_MAP_REACH), hi + POSITION_MAP_REACH)
    else:
        a = np.clip(alpha, lo, hi)
        reach = np.clip(alpha, lo - POSITION_MAP_REACH, hi + POSITION_MAP_REACH)
    for k, coef in enumerate(cfg.position_map):
        value, slope = _value_and_slope(coef, a)
        out[:, k] = value + (reach - a) * slope
    return out


def _value_and_slope(coef: tuple[float, ...], a: Any) -> tuple[Any, Any]:
    """sum_k c_k a^k and its derivative by Horner's scheme (``a`` a float or an array)."""
    value, slope = 0.0 * a, 0.0 * a
    for c in reversed(coef):
        slope = slope * a + value
        value = value * a + c
    return value, slope


def min_active_eig(cfg: EkfConfig, P: F64) -> float:
    """P's smallest eigenvalue over the states ``cfg`` estimates (an augmented EKF2's inactive states have zero
    variance by design: they are not a P that lost positive definiteness)."""
    act = cfg.active()
    return float(np.min(np.linalg.eigvalsh(P[np.ix_(act, act)])))


def parse_configs(text: str) -> list[EkfConfig]:
    """``ekf2:rk4:1000,ekf3:sdirk:1000`` as EKF configurations (``ekf2+moment:rk4:1000``: with optional states).

    Raises ValueError naming the item that is not ESTIMATOR[+STATE...]:INTEGRATOR:RATE_HZ or not valid.
    """
    out = []
    for item in text.split(","):
        parts = item.strip().split(":")
        if len(parts) != 3:
            raise ValueError(f"{item!r}: expected ESTIMATOR:INTEGRATOR:RATE_HZ, e.g. ekf2:rk4:1000")
        est, *augment = parts[0].split("+")
        try:
            out.append(EkfConfig(estimator=est, integrator=parts[1], rate_hz=float(parts[2]), augment=tuple(augment)))
        except ValueError as exc:
            raise ValueError(f"{item!r}: {exc}") from None
    return out


@dataclass
class PoseTrack:
    """Filter output at the update times."""

    t_ns: NDArray[np.int64]
    q: F64  # (n, 3) pose [m, m, rad]
    x: F64  # (n, n_state) full state
    p_diag: F64  # (n, n_state) diagonal of P
    nis: F64
    flags: NDArray[np.uint32]
    resets: list[int] = field(default_factory=list)
    min_p_eig: float = math.nan
    singular_steps: int = 0
    aborted: bool = False  # stopped after max_resets divergences

    @property
    def diverged(self) -> bool:
        return bool(self.resets)


def interpolate_inputs(t_meas: NDArray[np.int64], lengths: F64, voltages: F64, valid: NDArray[np.bool_],
                       t_upd: NDArray[np.int64], origin: int | None = None,
                       first: bool = True) -> tuple[F64, F64, NDArray[np.bool_]]:  # fmt: skip
    """Lengths, squared voltages and validity at the update times (linear interpolation, sec. 5.2.4).

    Times count from ``origin`` (default: the first measurement); a stream's pieces pass the whole
    run's first measurement, so that every piece interpolates in the same floating-point times.
    ``first``: these are the run's first updates (an update at the first measurement uses it alone).
    """
    origin = int(t_meas[0]) if origin is None else origin
    tm = (t_meas - origin).astype(float)
    tu = (t_upd - origin).astype(float)
    z = np.column_stack([np.interp(tu, tm, lengths[:, j]) for j in range(2)])
    v = np.column_stack([np.interp(tu, tm, voltages[:, j]) for j in range(2)])
    idx = np.clip(np.searchsorted(tm, tu), 1, len(tm) - 1)
    exact = tm[idx] == tu  # an update at a measurement time uses that measurement alone (as the stream does)
    ok = valid[idx] & (valid[idx - 1] | exact)
    if first:
        ok[0] = valid[0] if tu[0] == tm[0] else ok[0]
    return z, v**2, ok


@functools.lru_cache(maxsize=512)
def _stable_equilibria(p_bytes: bytes, estimator: str, dv: float) -> list:
    """Stable equilibria at the voltage difference dv (kept across runs: tuning runs the filter many times)."""
    p = np.frombuffer(p_bytes, dtype=np.float64).copy()
    find = reduced_critical_points if estimator == "ekf2" else full_critical_points
    return [e for e in find(p, dv, n_grid=25) if e.stable]


def initial_state(params: TPlatformParams, estimator: str, z0: F64, u0: F64, cache: dict | None = None) -> F64:
    """The stable equilibrium for u0 whose DEA lengths are closest to z0 (state at rest).

    ``cache`` keeps the equilibria per 10 V of input, so that repeated resets stay cheap.
    """
    u0 = np.where(np.isfinite(u0), u0, 0.0)
    dv = math.sqrt(u0[0]) if u0[0] >= u0[1] else -math.sqrt(u0[1])
    p = params.to_vector()
    key = (estimator, round(dv, -1))
    if cache is not None and key in cache:
        eqs = cache[key]
    else:
        eqs = _stable_equilibria(p.tobytes(), estimator, key[1])
        if cache is not None:
            cache[key] = eqs
    if not np.all(np.isfinite(z0)):
        z0 = np.array([np.nan, np.nan])
    if not eqs:
        return np.zeros(4 if estimator == "ekf2" else 6)
    lens = np.empty(2)

    def miss(e) -> float:
        kernels.full_lengths(np.array(e.q), p, lens)
        d = float(np.sum((lens - z0) ** 2))
        return d if math.isfinite(d) else 0.0

    best = min(eqs, key=miss)
    q = np.array(best.q)
    return np.r_[q[[0, 2]], 0.0, 0.0] if estimator == "ekf2" else np.r_[q, 0.0, 0.0, 0.0]


class PoseEstimator:
    """EKF2/EKF3 on a stream of DEA length estimates (offline: whole arrays at once)."""

    def __init__(self, params: TPlatformParams, cfg: EkfConfig | None = None) -> None:
        self.params = params
        self.cfg = cfg or EkfConfig()
        # the kernel's p: the model's parameters, then an augmented EKF2's moment map (ekf.N_PARAMS)
        self.p = params.to_vector()
        if self.cfg.moment_map:
            self.p = np.r_[self.p, self.cfg.moment_map_range, self.cfg.moment_map]

    def initial_covariance(self) -> F64:
        d2 = [1e-6, (math.radians(2.0)) ** 2, 1e-4, 0.05]
        d3 = [1e-6, 1e-8, (math.radians(2.0)) ** 2, 1e-4, 1e-6, 0.05]
        d = d2 if self.cfg.estimator == "ekf2" else d3
        if self.cfg.augment:  # force 0.05 N, moment 0.5 mN m, length bias 0.2 mm (1 sigma) at the start
            d = list(np.where(self.cfg.active(), [*d, 0.05**2, 5e-4**2, 2e-4**2, 2e-4**2], 0.0))
        return np.diag(d)

    def run(self, t_meas: NDArray[np.int64], lengths: F64, voltages: F64, valid: NDArray[np.bool_] | None = None,
            *, updates: bool = True, max_resets: int | None = None) -> PoseTrack:  # fmt: skip
        """Filter the measurements (stamps [ns], lengths [m], actuation voltages [V]) at ``rate_hz``.

        ``max_resets``: give up after that many divergence resets (the rest of the track
        stays NaN and ``track.aborted`` is set). Benchmarks and tuning use it. A
        configuration that keeps diverging is not worth finishing.
        """
        stream = PoseStream(self.params, self.cfg, updates=updates, max_resets=max_resets)
        track = stream.feed(t_meas, lengths, voltages, valid, final=True)  # the whole run is one piece
        track.aborted, track.min_p_eig = stream.aborted, stream.min_p_eig
        return track

    def initial_state(self, z0: F64, u0: F64, cache: dict | None = None) -> F64:
        """:func:`initial_state`, with zero force and length bias when augmented."""
        x = initial_state(self.params, self.cfg.estimator, z0, u0, cache)
        return np.r_[x, 0.0, 0.0, 0.0, 0.0] if self.cfg.augment else x

    def pose_of_state(self, xs: F64) -> F64:
        """The published pose (q_x, q_y, alpha) of each state: EKF2's q_y from (4.21), plus the position map (all
        three at the filter's alpha; the twist stays the filter's)."""
        if self.cfg.estimator == "ekf3":
            q = xs[:, :3].copy()
        else:
            q = np.full((len(xs), 3), np.nan)
            ekf.reduced_poses(np.ascontiguousarray(xs), self.p, q)
        if self.cfg.position_map:
            q += position_offsets(self.cfg, q[:, 2])
        return q


class PoseStream:
    """:meth:`PoseEstimator.run` fed in pieces: the same track, bit for bit, in memory bounded by a piece.

    :meth:`feed` takes the next actuator-level estimates and returns the track of the update
    times it can now compute: those before its last measurement, whose interpolation
    brackets (sec. 5.2.4) are complete. The last two measurements are carried into the next
    piece, so each update sees the measurements it sees in one run over the whole arrays.
    :meth:`finish` returns the rest. The update grid, the first state, the resets and the
    kernel's memory are those of the whole run (``tests/test_streaming.py`` checks equality).
    """

    def __init__(self, params: TPlatformParams, cfg: EkfConfig | None = None, *, updates: bool = True,
                 max_resets: int | None = None) -> None:  # fmt: skip
        self.est = PoseEstimator(params, cfg)
        self.cfg = self.est.cfg
        self.updates = updates
        self.max_resets = max_resets  # give up after that many resets (PoseEstimator.run's max_resets)
        self.aborted = False
        self.t0: int | None = None
        self.k_next = 0  # global index of the next update time
        self._carry: tuple[NDArray[np.int64], F64, F64, NDArray[np.bool_]] | None = None
        self.x: F64 | None = None
        self.P: F64 | None = None
        self.mem = ekf.new_memory(self.cfg.divergence_window)
        self._cache: dict = {}
        self.resets: list[int] = []
        self._p_cap = 100.0 * np.diag(self.est.initial_covariance())

    def feed(self, t_meas: NDArray[np.int64], lengths: F64, voltages: F64, valid: NDArray[np.bool_] | None = None,
             *, final: bool = False) -> PoseTrack:  # fmt: skip
        """The next measurements (stamps [ns], lengths [m], actuation voltages [V]); the track they complete."""
        valid = np.ones(len(t_meas), bool) if valid is None else np.asarray(valid, bool)
        t, z_in, v_in, ok_in = (
            np.asarray(t_meas, np.int64),
            np.asarray(lengths, float),
            np.asarray(voltages, float),
            valid,
        )
        if self._carry is not None:
            ct, cz, cv, cok = self._carry
            t, z_in, v_in, ok_in = np.r_[ct, t], np.r_[cz, z_in], np.r_[cv, v_in], np.r_[cok, ok_in]
        if not len(t):
            return self._empty()
        if self.t0 is None:
            self.t0 = int(t[0])
        self._carry = (t[-2:], z_in[-2:], v_in[-2:], ok_in[-2:])
        cfg, h = self.cfg, 1.0 / self.cfg.rate_hz
        k_end = int(math.floor((t[-1] - self.t0) / 1e9 * cfg.rate_hz)) + 1  # the whole run's n_upd, were t[-1] last
        if not final:  # only the updates strictly before the last measurement: their brackets are complete
            while k_end > self.k_next and self.t0 + int(np.round((k_end - 1) * h * 1e9)) >= t[-1]:
                k_end -= 1
        if k_end <= self.k_next:
            return self._empty()
        ks = np.arange(self.k_next, k_end)
        t_upd = self.t0 + np.round(ks * h * 1e9).astype(np.int64)
        first = self.k_next == 0
        z, u, ok = interpolate_inputs(t, z_in, v_in, ok_in, t_upd, origin=self.t0, first=first)
        if not self.updates:
            ok[:] = False
        n, m = cfg.n, len(ks)
        xs, pd = np.full((m, n), np.nan), np.full((m, n), np.nan)
        nis, flags = np.full(m, np.nan), np.zeros(m, np.uint32)
        k = 0
        if first:  # the first update time only places the state
            self.x, self.P = self.est.initial_state(z[0], u[0], self._cache), self.est.initial_covariance()
            xs[0], pd[0] = self.x, np.diag(self.P)
            k = 1
        sf, sh = cfg.s_f, np.asarray(cfg.s_h, float)
        model, integ = cfg.model, ekf.INTEGRATORS[cfg.integrator]
        resets: list[int] = []
        if self.aborted:  # gave up: the rest of the track stays NaN
            k = m
        while k < m:
            stop = ekf.run(model, integ, self.x, self.P, z, u, ok, self.est.p, sf, sh, h, cfg.gate, cfg.rk45_tol,
                           cfg.divergence_nis, self.mem, k, xs, pd, nis, flags, self._p_cap)  # fmt: skip
            if stop >= m:
                break
            resets.append(int(self.k_next + stop))
            if self.max_resets is not None and len(self.resets) + len(resets) > self.max_resets:
                self.aborted = True
                break
            self.x, self.P = self.est.initial_state(z[stop], u[stop], self._cache), self.est.initial_covariance()
            self.mem = ekf.new_memory(cfg.divergence_window)
            xs[stop], pd[stop] = self.x, np.diag(self.P)
            k = stop + 1
        self.k_next = k_end
        self.resets += resets
        return PoseTrack(t_upd, self.est.pose_of_state(xs), xs, pd, nis, flags, resets)

    def finish(self) -> PoseTrack:
        """The updates up to the last measurement (the end of the bag)."""
        return self.feed(np.zeros(0, np.int64), np.zeros((0, 2)), np.zeros((0, 2)), final=True)

    @property
    def min_p_eig(self) -> float:
        return math.nan if self.P is None else min_active_eig(self.cfg, self.P)

    def _empty(self) -> PoseTrack:
        n = self.cfg.n
        return PoseTrack(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, n)), np.zeros((0, n)), np.zeros(0),
                         np.zeros(0, np.uint32))  # fmt: skip


class PoseErrorStream:
    """:func:`pose_errors` over a track and camera frames that arrive in pieces (sums of squares kept, not frames).

    A frame is scored once the track reaches its stamp. The track is kept back to the last
    scored frame (camera stamps rise through a bag), and at most ``keep_s`` behind its end:
    a frame that arrives later than that after its time is scored at the kept track's start.
    Also keeps the first minute and a ring of the last minute's frame errors (long runs).
    """

    def __init__(self, skip_s: float = 0.5, minute_s: float = 60.0, keep_s: float = 10.0) -> None:
        self.skip_ns, self.minute_ns, self.keep_ns = int(skip_s * 1e9), int(minute_s * 1e9), int(keep_s * 1e9)
        self.t0: int | None = None
        self._te, self._tq = np.zeros(0, np.int64), np.zeros((0, 3))  # the track kept for frames still to come
        self._cam_t, self._cam_q = np.zeros(0, np.int64), np.zeros((0, 3))
        self.sq, self.abs_alpha, self.frames = np.zeros(3), 0.0, 0
        self.first_minute = [np.zeros(3), 0]
        self._tail: list[tuple[NDArray[np.int64], F64]] = []  # (camera stamps, errors) of the last minute or so

    def feed(self, track: PoseTrack, cam_t: NDArray[np.int64], cam_q: F64) -> None:
        self._cam_t, self._cam_q = (
            np.r_[self._cam_t, cam_t],
            np.r_[self._cam_q, np.asarray(cam_q, float).reshape(-1, 3)],
        )
        if not len(track.t_ns) and not len(self._te):
            return
        if self.t0 is None:
            self.t0 = int(track.t_ns[0])
        te_ns, q = np.r_[self._te, track.t_ns], np.r_[self._tq, track.q]
        done = self._cam_t <= te_ns[-1]
        ct, cq = self._cam_t[done], self._cam_q[done]
        self._cam_t, self._cam_q = self._cam_t[~done], self._cam_q[~done]
        keep_from = te_ns[-1] - self.keep_ns
        if len(ct):
            keep_from = max(keep_from, int(ct.max()))
        j = max(0, int(np.searchsorted(te_ns, keep_from, side="right")) - 1)  # from the bracket of keep_from on
        self._te, self._tq = te_ns[j:], q[j:]
        sel = ct >= self.t0 + self.skip_ns
        ct, cq = ct[sel], cq[sel]
        if not len(ct):
            return
        tc, te = (ct - self.t0).astype(float), (te_ns - self.t0).astype(float)
        est = np.column_stack([np.interp(tc, te, q[:, k]) for k in range(3)])
        err = est - cq
        fin = np.isfinite(err).all(axis=1)
        ct, err = ct[fin], err[fin]
        if not len(ct):
            return
        self.sq += np.sum(err**2, axis=0)
        self.abs_alpha += float(np.sum(np.abs(err[:, 2])))
        self.frames += len(err)
        first = ct <= self.t0 + self.minute_ns
        self.first_minute[0] = self.first_minute[0] + np.sum(err[first] ** 2, axis=0)
        self.first_minute[1] += int(first.sum())
        self._tail.append((ct, err))
        while len(self._tail) > 1 and self._tail[1][0].min() <= ct.max() - self.minute_ns:
            self._tail.pop(0)  # all older than the last minute of any track that ends after ct.max()

    @staticmethod
    def _rms(sq: F64, n: int) -> dict[str, float]:
        r = np.sqrt(sq / n) if n else np.full(3, np.nan)
        return {"q_x_mm": float(r[0] * 1e3), "q_y_mm": float(r[1] * 1e3), "alpha_deg": float(np.degrees(r[2]))}

    def result(self) -> dict[str, Any]:
        """What :func:`pose_errors` returns for the whole track."""
        return {"rms": self._rms(self.sq, self.frames),
                "mean_abs_alpha_err_deg": float(np.degrees(self.abs_alpha / self.frames)) if self.frames else math.nan,
                "frames": self.frames}  # fmt: skip

    def minutes(self, t_end_ns: int) -> dict[str, dict[str, float]]:
        """RMS of the first and of the last minute of the track (which ends at ``t_end_ns``)."""
        ct = np.concatenate([c for c, _ in self._tail]) if self._tail else np.zeros(0, np.int64)
        err = np.concatenate([e for _, e in self._tail]) if self._tail else np.zeros((0, 3))
        last = ct >= t_end_ns - self.minute_ns
        return {"rms_first_minute": self._rms(*self.first_minute),
                "rms_last_minute": self._rms(np.sum(err[last] ** 2, axis=0), int(last.sum()))}  # fmt: skip


def kinematic_inversion(params: TPlatformParams, t_meas: NDArray[np.int64], lengths: F64, rate_hz: float = 1000.0,
                        r0: F64 | None = None) -> PoseTrack:  # fmt: skip
    """Purely kinematic estimate (sec. 5.2.2): solve l_DE(q(r)) = z for r by Newton, warm-started.

    Steps where the Newton iteration hits a near-singular d l_DE / d r (|det| below
    1e-4 of its typical size) or does not converge are counted in ``singular_steps``.
    """
    p = params.to_vector()
    n_upd = int(math.floor((t_meas[-1] - t_meas[0]) / 1e9 * rate_hz)) + 1
    t_upd = t_meas[0] + np.round(np.arange(n_upd) / rate_hz * 1e9).astype(np.int64)
    tm = (t_meas - t_meas[0]).astype(float)
    tu = (t_upd - t_meas[0]).astype(float)
    z = np.column_stack([np.interp(tu, tm, lengths[:, j]) for j in range(2)])
    r = np.zeros(2) if r0 is None else np.asarray(r0, float).copy()
    lens, J, qo = np.empty(2), np.empty((2, 2)), np.empty(3)
    q = np.full((n_upd, 3), np.nan)
    singular = 0
    kernels.reduced_length_jacobian(np.array([-0.01, 0.35]), p, J)  # a typical well (the origin itself is singular)
    det_ref = abs(np.linalg.det(J))
    for k in range(n_upd):
        bad = False
        for _ in range(20):
            kernels.reduced_lengths(r, p, lens)
            kernels.reduced_length_jacobian(r, p, J)
            res = lens - z[k]
            det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
            if not abs(det) >= 1e-4 * det_ref:  # also catches NaN
                bad = True
                break
            step = np.array([J[1, 1] * -res[0] - J[0, 1] * -res[1], -J[1, 0] * -res[0] + J[0, 0] * -res[1]]) / det
            r = r + step
            if abs(step[0]) < 1e-12 and abs(step[1]) < 1e-10:
                break
        else:
            bad = True
        if not np.all(np.isfinite(r)) or abs(r[1]) > 1.5:
            r = np.zeros(2)
            bad = True
        singular += bad
        kernels.reduced_q(r, p, qo)
        q[k] = qo
    return PoseTrack(t_upd, q, np.column_stack([q[:, 0], q[:, 2]]), np.zeros((n_upd, 2)), np.full(n_upd, np.nan),
                     np.zeros(n_upd, np.uint32), singular_steps=singular)  # fmt: skip


def poses_at_camera(track: PoseTrack, cam_t: NDArray[np.int64], skip_s: float = 0.5) -> tuple[NDArray[np.bool_], F64]:
    """The camera frames the track covers after its first ``skip_s`` (mask over ``cam_t``) and its poses there."""
    t0 = track.t_ns[0]
    sel = (cam_t >= t0 + skip_s * 1e9) & (cam_t <= track.t_ns[-1])
    tc = (cam_t[sel] - t0).astype(float)
    te = (track.t_ns - t0).astype(float)
    return sel, np.column_stack([np.interp(tc, te, track.q[:, j]) for j in range(3)])


def pose_errors(track: PoseTrack, cam_t: NDArray[np.int64], cam_q: F64, skip_s: float = 0.5) -> dict[str, Any]:
    """RMS errors per DoF against the camera poses (Table 5.1 layout) and the mean |alpha| error."""
    sel, est = poses_at_camera(track, cam_t, skip_s)
    err = est - cam_q[sel]
    err = err[np.isfinite(err).all(axis=1)]  # an aborted track has NaN poses after it stopped
    rms = np.sqrt(np.mean(err**2, axis=0)) if len(err) else np.full(3, np.nan)
    return {
        "rms": {"q_x_mm": float(rms[0] * 1e3), "q_y_mm": float(rms[1] * 1e3), "alpha_deg": float(np.degrees(rms[2]))},
        "mean_abs_alpha_err_deg": float(np.degrees(np.mean(np.abs(err[:, 2])))) if len(err) else math.nan,
        "frames": len(err),
    }


#: [m] 1-sigma prior of each mounting offset around its nominal value: the +-0.2 mm (uniform) assembly
#: tolerance of the simulated robots (tplat_sim.rig_config.MismatchConfig.offset), 0.2 mm / sqrt(3)
OFFSET_PRIOR_SIGMA = 0.2e-3 / math.sqrt(3.0)


def calibrate_kinematics(params: TPlatformParams, cam_q: F64, cam_pivot: F64, *,
                         prior_sigma: float | None = OFFSET_PRIOR_SIGMA) -> tuple[TPlatformParams, dict[str, Any]]:  # fmt: skip
    """Mounting offsets (a_j, b_j, v_j, w_j) from tracked poses and pivot distances (sec. 4.3.3).

    Nonlinear least squares per DEA of ||p_j(q) - d_j|| (4.5)-(4.6) against the camera's
    pivot distances at the camera's poses. The camera sees attachment points, so l_crj
    does not enter (the thesis sets it to zero in this step); it stays at its nominal
    value. Starts from the nominal offsets.

    b_j and v_j are nearly collinear in this fit (correlation -0.9999, docs/design-notes.md
    sec. 10): without a prior, the data let them run along that direction by millimetres on some
    robots (v_2 < 0 on 4 of 20 drawn robots). ``prior_sigma`` adds a Gaussian prior around the
    nominal offsets (maximum a posteriori): residuals (x - x_0) sigma_d / prior_sigma, with sigma_d
    the pivot-distance residual RMS of a first fit without it. None: the plain least squares.
    """
    from scipy.optimize import least_squares

    from tplat_sensing.models import tplatform as tp

    ok = np.all(np.isfinite(cam_q), axis=1) & np.all(np.isfinite(cam_pivot), axis=1)
    q, d = cam_q[ok], cam_pivot[ok]
    names = (("a_1", "b_1", "v_1", "w_1"), ("a_2", "b_2", "v_2", "w_2"))
    fitted: dict[str, float] = {}
    info: dict[str, Any] = {"frames": int(ok.sum()), "rms_residual_mm": []}
    for j, keys in enumerate(names):
        x0 = np.array([getattr(params, k) for k in keys])

        def residual(x: F64, j: int = j, keys: tuple[str, ...] = keys) -> F64:
            pj = params.replace(**dict(zip(keys, map(float, x), strict=True)))
            return tp.pivot_distances(q, pj)[:, j] - d[:, j]

        sol = least_squares(residual, x0, x_scale=1e-3, xtol=1e-12, ftol=1e-12)
        info.setdefault("identifiability", []).append(identifiability(sol.jac, sol.fun, keys, "m"))
        if prior_sigma is not None:
            w = float(np.sqrt(np.mean(sol.fun**2))) / prior_sigma
            n_d = len(d)

            def posterior(x: F64, residual=residual, x0=x0, w=w) -> F64:
                return np.r_[residual(x), w * (x - x0)]

            sol = least_squares(posterior, sol.x, x_scale=1e-3, xtol=1e-12, ftol=1e-12)
            info.setdefault("identifiability_with_prior", []).append(
                identifiability(sol.jac, sol.fun, keys, "m"))  # fmt: skip
            sol_fun = sol.fun[:n_d]
        else:
            sol_fun = sol.fun
        fitted.update(dict(zip(keys, map(float, sol.x), strict=True)))
        info["rms_residual_mm"].append(float(np.sqrt(np.mean(sol_fun**2)) * 1e3))
    if prior_sigma is not None:
        info["prior_sigma_m"] = prior_sigma
    return params.replace(**fitted), {"offsets_m": fitted, **info}


class StreamingEkf:
    """The EKF fed one actuator-level estimate at a time (the node's path).

    Between consecutive measurements it predicts in ``round(dt * rate_hz)`` sub-steps
    and updates at the measurement. Out-of-order and duplicate stamps are rejected
    and counted. A measurement after a gap longer than ``stale_after`` seconds
    restarts the filter at the matching equilibrium. So does a detected divergence
    (both counted in ``resets``).
    """

    def __init__(self, params: TPlatformParams, cfg: EkfConfig | None = None, stale_after: float = 0.1) -> None:
        self.params = params
        self.cfg = cfg or EkfConfig()
        self.stale_after = stale_after
        self.x: F64 | None = None
        self.P: F64 | None = None
        self.last_ns: int | None = None
        self.rejected_order = 0
        self.resets = 0
        self.last_nis = math.nan
        self.last_flags = 0
        self._cache: dict = {}
        self._helper = PoseEstimator(params, self.cfg)
        self.p = self._helper.p  # the model's parameters (and an augmented EKF2's moment map)
        self._p_cap = 100.0 * np.diag(self._helper.initial_covariance())
        self._mem = ekf.new_memory(self.cfg.divergence_window)
        self._model, self._integ = self.cfg.model, ekf.INTEGRATORS[self.cfg.integrator]
        self._sf, self._sh = self.cfg.s_f, np.asarray(self.cfg.s_h, float)
        self._buffers: dict[int, tuple] = {}

    def reset(self) -> None:
        """Restart at the next measurement (the node's reset service)."""
        self.x = None

    def _restart(self, z: F64, u: F64) -> None:
        self.x = self._helper.initial_state(z, u, self._cache)
        self.P = self._helper.initial_covariance()
        self._mem = ekf.new_memory(self.cfg.divergence_window)

    def _work(self, n_sub: int) -> tuple:
        """Per-step buffers for n_sub sub-steps (kept: no allocation per measurement)."""
        if n_sub not in self._buffers:
            n = self.cfg.n
            self._buffers[n_sub] = (np.empty((n_sub, 2)), np.empty((n_sub, 2)), np.zeros(n_sub, bool),
                                    np.empty((n_sub, n)), np.empty((n_sub, n)), np.empty(n_sub),
                                    np.zeros(n_sub, np.uint32))  # fmt: skip
        return self._buffers[n_sub]

    def step(self, stamp_ns: int, length: F64, voltage: F64, valid: bool = True) -> tuple[F64, F64] | None:
        """One measurement; returns (state, P) after the update, or None if the stamp was rejected."""
        cfg = self.cfg
        u = np.asarray(voltage, float) ** 2
        z = np.asarray(length, float)
        if self.last_ns is not None and stamp_ns <= self.last_ns:
            self.rejected_order += 1
            return None
        if self.x is None or self.last_ns is None or (stamp_ns - self.last_ns) / 1e9 > self.stale_after:
            if self.x is not None:
                self.resets += 1
            if not (np.all(np.isfinite(z)) and np.all(np.isfinite(u))):
                return None
            self._restart(z, u)
            self.last_ns = stamp_ns
            return self.x.copy(), self.P.copy()
        dt = (stamp_ns - self.last_ns) / 1e9
        n_sub = max(1, int(round(dt * cfg.rate_hz)))
        zs, us, ok, xs, pd, nis, flags = self._work(n_sub)
        zs[:] = z  # lengths and inputs held over the interval; the update is at its end
        us[:] = u
        ok[-1] = bool(valid)
        stop = ekf.run(self._model, self._integ, self.x, self.P, zs, us, ok, self.p, self._sf, self._sh, dt / n_sub,
                       cfg.gate, cfg.rk45_tol, cfg.divergence_nis, self._mem, 0, xs, pd, nis, flags, self._p_cap)  # fmt: skip
        self.last_ns = stamp_ns
        self.last_flags = int(flags[-1])
        if stop < n_sub:
            self.resets += 1
            self._restart(z, u)
        self.last_nis = float(nis[-1])
        return self.x.copy(), self.P.copy()

    def pose(self, x: F64) -> F64:
        return self._helper.pose_of_state(np.asarray(x, float)[None, :])[0]

    def warm_up(self) -> None:
        """Load (or compile) every kernel of the node's path on a throwaway filter: step, pose, restart.

        Nodes call it before they subscribe. A kernel first loaded in a callback stalls it for
        0.4-0.7 s (numba cache load or compile), longer than the subscription queue holds.
        """
        spare = StreamingEkf(self.params, self.cfg, self.stale_after)
        z, u = np.array([0.037, 0.039]), np.zeros(2)
        for k in range(3):
            out = spare.step(k * 1_000_000, z, u)
        spare.step(4_000_000, z, u, valid=False)  # prediction only
        if out is not None:
            spare.pose(out[0])
        spare.step(4_000_000 + int(2e9 * self.stale_after), z, u)  # the stale-gap restart


def odometry_fields(estimator: str, q: F64, x: F64, P: F64) -> dict[str, Any]:
    """nav_msgs/Odometry fields (flattened, as :mod:`tplat_sensing.bag.cdr` lays them out) of one estimate.

    REP 103: x right, y up in the platform plane, alpha as yaw about z. The pose
    covariance holds the state's (q_x, [q_y,] alpha) block at (x, [y,] yaw), the twist
    covariance the rate block. EKF2 has no q_y state: q_y(r) of (4.22) follows from r. ``q`` is the
    published pose (with the position map's offsets, :func:`position_offsets`); the covariances are the
    filter's (the map's own uncertainty is not in them).
    """
    pc = np.zeros((6, 6))
    tc = np.zeros((6, 6))
    if estimator == "ekf2":  # [q_x, alpha, q_x_dot, alpha_dot]
        idx, off, twist = {0: 0, 5: 1}, 2, (x[2], 0.0, x[3])
    else:  # [q_x, q_y, alpha, q_x_dot, q_y_dot, alpha_dot]
        idx, off, twist = {0: 0, 1: 1, 5: 2}, 3, (x[3], x[4], x[5])
    for a, i in idx.items():
        for b, j in idx.items():
            pc[a, b] = P[i, j]
            tc[a, b] = P[i + off, j + off]
    return {
        "position": [float(q[0]), float(q[1]), 0.0],
        "orientation": [0.0, 0.0, math.sin(q[2] / 2), math.cos(q[2] / 2)],
        "pose_covariance": pc.reshape(-1),
        "linear": [float(twist[0]), float(twist[1]), 0.0],
        "angular": [0.0, 0.0, float(twist[2])],
        "twist_covariance": tc.reshape(-1),
    }
