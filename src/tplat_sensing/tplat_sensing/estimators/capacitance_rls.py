"""Capacitance and series resistance of a DEA by recursive least squares, thesis eqs. (5.3)-(5.4).

The series RC model of Fig. 5.2b, discretised by the Tustin method pre-warped
at the injection frequency f_e, gives the regression (5.3):

    v[k] - v[k-1] = theta_1 (i[k] - i[k-1]) + theta_2 (i[k] + i[k-1]),

with R = theta_1 and C = tan(pi f_e T_s) / (2 pi f_e theta_2), eq. (5.4).
theta is estimated by exponentially weighted RLS with forgetting factor lambda
(memory of about 1 / (1 - lambda) samples).

Robustness, because these run for hours:

* **Excitation gate.** An exponential average of the squared current difference
  (the regressor that the 1 kHz injection drives) is kept. Below ``min_excitation``
  (injection off, amplifier saturated, DEA disconnected) no update is made: theta
  and P are held and the output is flagged ``LOW_EXCITATION``. So P cannot wind up.
* **Restart.** When excitation returns after more than ``restart_after`` seconds, P
  is reset to ``p0``. Theta (the pre-outage value) is re-learned within a few
  injection periods instead of at the slow forgetting rate. The outputs are
  flagged ``CONVERGING`` for ``settle_periods`` periods.
* **Bounded covariance.** P is kept symmetric; its trace is capped at ``p_max``.
  After each update it is checked positive definite, and reset to p0 if not.
* **Invalid samples.** NaN/Inf samples (and the sample pair across them, and across
  a lost block) are skipped and counted; they never enter theta or P.

One implementation, run two ways: :func:`rls_reference` interprets the per-sample
loop (readable; the specification), and :func:`rls_block` is the same loop
compiled with numba, which the node and the replay use. A test checks that the
two agree.
Outputs come once per injection period (``period`` samples). The actuation
voltage is the mean voltage over the period, in which the injection cancels.
"""

from __future__ import annotations

import math
import types
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.flags import DeaHealth
from tplat_sensing.jit import njit

F64 = NDArray[np.float64]

# health bits (tplat_sensing.flags.DeaHealth; tplat_msgs/msg/DeaEstimate.msg) as plain ints for the kernels
HEALTH_LOW_EXCITATION = int(DeaHealth.LOW_EXCITATION)
HEALTH_INVALID_SAMPLES = int(DeaHealth.INVALID_SAMPLES)
HEALTH_GAP = int(DeaHealth.GAP)
HEALTH_CONVERGING = int(DeaHealth.CONVERGING)
HEALTH_SATURATED = int(DeaHealth.SATURATED)


@dataclass(frozen=True)
class RlsConfig:
    """Settings of the capacitance RLS (SI)."""

    sample_rate: float = 10_000.0  # [Hz] T_s = 1 / sample_rate
    injection_frequency: float = 1000.0  # [Hz] f_e, the Tustin pre-warping frequency
    forgetting: float = 0.98  # lambda; memory ~ 1/(1-lambda) = 50 samples = 5 ms (trade-off: design notes sec. 7)
    min_excitation: float = 5e-5  # [A] RMS current difference below which updates are frozen
    excitation_time_constant: float = 1e-3  # [s] of the excitation average
    p0: float = 1e10  # initial / restart covariance (times identity) [Ohm^2/A^2]
    p_max: float = 1e12  # cap of trace(P)
    restart_after: float = 5e-3  # [s] frozen longer than this -> reset P when excitation returns
    settle_periods: int = 20  # periods flagged CONVERGING after a (re)start (error < 0.1 % after ~13 ms)
    r_init: float = 2000.0  # [Ohm] initial series resistance
    c_init: float = 1.7e-9  # [F] initial capacitance

    def __post_init__(self) -> None:
        if not 0.9 < self.forgetting <= 1.0:
            raise ValueError(f"forgetting factor must be in (0.9, 1], got {self.forgetting}")
        if self.sample_rate <= 2 * self.injection_frequency:
            raise ValueError("sample rate must exceed twice the injection frequency")
        if self.min_excitation < 0 or self.p0 <= 0 or self.p_max < self.p0:
            raise ValueError("need min_excitation >= 0 and 0 < p0 <= p_max")

    @property
    def period(self) -> int:
        """Samples per injection period (the output interval)."""
        n = self.sample_rate / self.injection_frequency
        if abs(n - round(n)) > 1e-9:
            raise ValueError("sample_rate must be an integer multiple of the injection frequency")
        return int(round(n))

    @property
    def tustin_gain(self) -> float:
        """tan(pi f_e T_s) / (2 pi f_e) of eq. (5.4) [s]."""
        return math.tan(math.pi * self.injection_frequency / self.sample_rate) / (
            2 * math.pi * self.injection_frequency
        )

    def params_vector(self) -> F64:
        """Flat settings for the kernels."""
        ema = 1.0 - math.exp(-1.0 / (self.excitation_time_constant * self.sample_rate))
        return np.array([self.forgetting, self.min_excitation**2, ema, self.p0, self.p_max,
                         self.restart_after * self.sample_rate, float(self.settle_periods), float(self.period),
                         self.tustin_gain])  # fmt: skip


# state vector layout (one DEA)
S_TH1, S_TH2, S_P11, S_P12, S_P22, S_VPREV, S_IPREV, S_PREV_OK, S_EXC, S_FROZEN, S_SETTLE, S_PHASE, \
    S_ACC_V, S_ACC_EXC, S_ACC_N, S_FLAGS, S_SKIPPED = range(17)  # fmt: skip
STATE_SIZE = 17
# output row layout
O_SAMPLE, O_C, O_R, O_VACT, O_EXC, O_TRACE, O_FLAGS, O_SKIPPED = range(8)
OUT_SIZE = 8


def initial_state(cfg: RlsConfig) -> F64:
    """Estimator state at start: nominal R and C, P = p0 I, CONVERGING."""
    s = np.zeros(STATE_SIZE)
    s[S_TH1] = cfg.r_init
    s[S_TH2] = cfg.tustin_gain / cfg.c_init
    s[S_P11] = s[S_P22] = cfg.p0
    s[S_SETTLE] = cfg.settle_periods
    return s


def _step(s: F64, v: float, i: float, par: F64) -> None:
    """One sample (shared by the reference and, via numba, the kernel)."""
    lam, min_exc2, ema, p0, p_max, restart_n, settle, _period, _g = (
        par[0], par[1], par[2], par[3], par[4], par[5], par[6], par[7], par[8])  # fmt: skip
    if not (math.isfinite(v) and math.isfinite(i)):
        s[S_SKIPPED] += 1.0
        s[S_FLAGS] = float(int(s[S_FLAGS]) | HEALTH_INVALID_SAMPLES)
        s[S_PREV_OK] = 0.0
        return
    if s[S_PREV_OK] > 0.5:
        y = v - s[S_VPREV]
        f1 = i - s[S_IPREV]
        f2 = i + s[S_IPREV]
        s[S_EXC] += ema * (f1 * f1 - s[S_EXC])
        s[S_ACC_EXC] += f1 * f1
        s[S_ACC_N] += 1.0
        if s[S_EXC] < min_exc2:
            s[S_FROZEN] += 1.0
            s[S_FLAGS] = float(int(s[S_FLAGS]) | HEALTH_LOW_EXCITATION)
        else:
            if s[S_FROZEN] > restart_n:
                s[S_P11], s[S_P12], s[S_P22] = p0, 0.0, p0
                s[S_SETTLE] = settle
            s[S_FROZEN] = 0.0
            p11, p12, p22 = s[S_P11], s[S_P12], s[S_P22]
            pf1 = p11 * f1 + p12 * f2
            pf2 = p12 * f1 + p22 * f2
            den = lam + f1 * pf1 + f2 * pf2
            k1 = pf1 / den
            k2 = pf2 / den
            e = y - (s[S_TH1] * f1 + s[S_TH2] * f2)
            s[S_TH1] += k1 * e
            s[S_TH2] += k2 * e
            # P = (P - K phi^T P) / lambda, kept symmetric
            n11 = (p11 - k1 * pf1) / lam
            n12 = (p12 - 0.5 * (k1 * pf2 + k2 * pf1)) / lam
            n22 = (p22 - k2 * pf2) / lam
            tr = n11 + n22
            if tr > p_max:
                sc = p_max / tr
                n11 *= sc
                n12 *= sc
                n22 *= sc
            if not (n11 > 0.0 and n11 * n22 - n12 * n12 > 0.0):  # lost positive definiteness: restart
                n11, n12, n22 = p0, 0.0, p0
                s[S_SETTLE] = settle
            s[S_P11], s[S_P12], s[S_P22] = n11, n12, n22
    s[S_VPREV] = v
    s[S_IPREV] = i
    s[S_PREV_OK] = 1.0


def _emit(s: F64, par: F64, sample_index: float, out_row: F64) -> None:
    """Close an injection period: write the output row and reset the period accumulators."""
    g = par[8]
    n = s[S_ACC_N]
    out_row[O_SAMPLE] = sample_index
    out_row[O_C] = g / s[S_TH2] if s[S_TH2] != 0.0 else math.nan
    out_row[O_R] = s[S_TH1]
    out_row[O_VACT] = s[S_ACC_V] / par[7]
    out_row[O_EXC] = math.sqrt(s[S_ACC_EXC] / n) if n > 0 else 0.0
    out_row[O_TRACE] = s[S_P11] + s[S_P22]
    flags = int(s[S_FLAGS])
    if s[S_SETTLE] > 0:
        flags |= HEALTH_CONVERGING
        s[S_SETTLE] -= 1.0
    out_row[O_FLAGS] = float(flags)
    out_row[O_SKIPPED] = s[S_SKIPPED]
    s[S_ACC_V] = 0.0
    s[S_ACC_EXC] = 0.0
    s[S_ACC_N] = 0.0
    s[S_FLAGS] = 0.0
    s[S_SKIPPED] = 0.0


def _feed(s: F64, v: F64, i: F64, k0: float, par: F64, out: F64) -> int:
    """Process consecutive samples (first sample index k0); return the number of output rows written."""
    period = par[7]
    n_out = 0
    last_v = 0.0
    for k in range(v.shape[0]):
        vk, ik = v[k], i[k]
        _step(s, vk, ik, par)
        if math.isfinite(vk):
            last_v = vk
        # the period mean of v removes the injection; a skipped sample contributes the last valid value
        s[S_ACC_V] += vk if math.isfinite(vk) else last_v
        s[S_PHASE] += 1.0
        if s[S_PHASE] >= period:
            s[S_PHASE] = 0.0
            _emit(s, par, k0 + k, out[n_out])
            n_out += 1
    return n_out


_step_jit = njit(cache=True, error_model="numpy")(_step)
_emit_jit = njit(cache=True, error_model="numpy")(_emit)
# The kernel is _feed itself, compiled with its helpers bound to their compiled versions: one source
# for the reference loop and the kernel.
_feed_jit = njit(cache=True, error_model="numpy")(
    types.FunctionType(_feed.__code__, {**globals(), "_step": _step_jit, "_emit": _emit_jit}, "_feed_jit")
)


def mark_gap(state: F64) -> None:
    """A lost block: the next sample has no valid predecessor; flag the period."""
    state[S_PREV_OK] = 0.0
    state[S_FLAGS] = float(int(state[S_FLAGS]) | HEALTH_GAP)


def mark_flags(state: F64, flags: int) -> None:
    """OR extra health flags (e.g. SATURATED from the amplifier) into the current period."""
    state[S_FLAGS] = float(int(state[S_FLAGS]) | flags)


def rls_block(state: F64, v: F64, i: F64, k0: int, par: F64) -> F64:
    """Numba kernel: feed a block of one DEA's samples; returns (n_periods, OUT_SIZE) output rows."""
    out = np.empty((v.shape[0] // int(par[7]) + 1, OUT_SIZE))
    n = _feed_jit(state, np.ascontiguousarray(v, dtype=np.float64), np.ascontiguousarray(i, dtype=np.float64),
                  float(k0), par, out)  # fmt: skip
    return out[:n]


def rls_reference(state: F64, v: F64, i: F64, k0: int, par: F64) -> F64:
    """Plain-Python per-sample implementation of :func:`rls_block` (the readable specification)."""
    out = np.empty((len(v) // int(par[7]) + 1, OUT_SIZE))
    n = _feed(state, np.asarray(v, float), np.asarray(i, float), float(k0), par, out)
    return out[:n]
