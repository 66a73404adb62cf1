"""Actuator-level self-sensing stage (thesis sec. 5.1.1): amplifier blocks in, DEA estimates out.

Feeds both DEAs' samples to the capacitance RLS (:mod:`capacitance_rls`), tracks
the blocks' sequence counter (a gap restarts the difference regression and is
flagged), carries the amplifier's saturation flag into the health bits, and maps
capacitance and actuation voltage to length with the configured length map. The
ROS node and the offline replay both drive this class.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from tplat_sensing.estimators import capacitance_rls as rls
from tplat_sensing.estimators.length_map import CalibratedLengthMap, PhysicsLengthMap
from tplat_sensing.flags import AmpStatus

if TYPE_CHECKING:
    from tplat_sensing.bag.data import BagData

F64 = NDArray[np.float64]


@dataclass
class DeaEstimates:
    """Outputs of one or more injection periods; arrays have one row per period."""

    sample_index: NDArray[np.int64]  # index of the period's last sample (since the first block)
    stamp_ns: NDArray[np.int64]  # its time
    capacitance: F64  # (n, 2) [F]
    resistance: F64  # (n, 2) [Ohm]
    actuation_voltage: F64  # (n, 2) [V]
    length: F64  # (n, 2) [m]
    excitation: F64  # (n, 2) [A]
    covariance_trace: F64  # (n, 2)
    health: NDArray[np.uint32]  # (n, 2)
    skipped: NDArray[np.uint32]  # (n,) both DEAs
    lost_blocks: int

    def __len__(self) -> int:
        return len(self.sample_index)

    def remapped(self, length_map: PhysicsLengthMap | CalibratedLengthMap) -> DeaEstimates:
        """The same estimates with the lengths of another map (the RLS outputs do not depend on it)."""
        return replace(self, length=length_map(self.capacitance, self.actuation_voltage))


class ActuatorEstimator:
    """Two capacitance RLS estimators plus a length map, fed with amplifier blocks."""

    def __init__(self, length_map: PhysicsLengthMap | CalibratedLengthMap, cfg: rls.RlsConfig | None = None,
                 *, use_kernel: bool = True) -> None:  # fmt: skip
        self.cfg = cfg or rls.RlsConfig()
        self.par = self.cfg.params_vector()
        self.length_map = length_map
        self.states = [rls.initial_state(self.cfg), rls.initial_state(self.cfg)]
        self.feed = rls.rls_block if use_kernel else rls.rls_reference
        self.next_sequence: int | None = None
        self.lost_blocks = 0
        self.k_next = 0  # sample index of the next expected sample
        self.t0_ns: int | None = None
        self.period_ns = 1e9 / self.cfg.sample_rate

    def warm_up(self) -> None:
        """Load (or compile) every kernel :meth:`process` uses, on a throwaway copy: this one's state is untouched.

        Nodes call it before they subscribe: a kernel loaded in the first callback stalls it
        for 0.4-0.7 s, longer than the subscription queue holds blocks.
        """
        spare = ActuatorEstimator(self.length_map, self.cfg, use_kernel=self.feed is rls.rls_block)
        n = self.cfg.period
        spare.process(0, 0, np.zeros((2, 2 * n)), np.zeros((2, 2 * n)))
        spare.process(2, 4 * n * int(spare.period_ns), np.zeros((2, 2 * n)), np.zeros((2, 2 * n)))  # the gap path

    def process(
        self, sequence: int, stamp_ns: int, voltage: F64, current: F64, status: NDArray[np.uint32] | None = None
    ) -> DeaEstimates:
        """One AmplifierBlock: voltage/current of shape (2, n), stamp of its first sample."""
        n = voltage.shape[1]
        if self.t0_ns is None:
            self.t0_ns = stamp_ns
        if self.next_sequence is not None and sequence != self.next_sequence:
            if sequence > self.next_sequence:
                self.lost_blocks += sequence - self.next_sequence
            for s in self.states:
                rls.mark_gap(s)
        self.next_sequence = sequence + 1
        # sample index from the stamp, so that lost blocks keep the period timing
        k0 = int(round((stamp_ns - self.t0_ns) / self.period_ns))
        if k0 != self.k_next:
            phase = k0 % self.cfg.period
            for s in self.states:
                s[rls.S_PHASE] = float(phase)
                s[rls.S_ACC_V] = s[rls.S_ACC_EXC] = s[rls.S_ACC_N] = 0.0
        self.k_next = k0 + n
        rows = []
        for j in range(2):
            if status is not None and int(status[j]) & AmpStatus.SATURATED:
                rls.mark_flags(self.states[j], rls.HEALTH_SATURATED)
            rows.append(self.feed(self.states[j], voltage[j], current[j], k0, self.par))
        m = min(len(rows[0]), len(rows[1]))
        r0, r1 = rows[0][:m], rows[1][:m]
        idx = r0[:, rls.O_SAMPLE].astype(np.int64)
        col = lambda c: np.column_stack([r0[:, c], r1[:, c]])  # noqa: E731
        cap, volt = col(rls.O_C), col(rls.O_VACT)
        return DeaEstimates(
            sample_index=idx,
            stamp_ns=self.t0_ns + np.round(idx * self.period_ns).astype(np.int64),
            capacitance=cap, resistance=col(rls.O_R), actuation_voltage=volt,
            length=self.length_map(cap, volt), excitation=col(rls.O_EXC), covariance_trace=col(rls.O_TRACE),
            health=col(rls.O_FLAGS).astype(np.uint32), skipped=(r0[:, rls.O_SKIPPED] + r1[:, rls.O_SKIPPED]).astype(np.uint32),
            lost_blocks=self.lost_blocks,
        )  # fmt: skip


def concat(parts: list[DeaEstimates]) -> DeaEstimates:
    """Join the outputs of many blocks."""
    if not parts:
        z2 = np.empty((0, 2))
        return DeaEstimates(np.empty(0, np.int64), np.empty(0, np.int64), z2, z2, z2, z2, z2, z2,
                            np.empty((0, 2), np.uint32), np.empty(0, np.uint32), 0)  # fmt: skip
    cat = lambda name: np.concatenate([getattr(p, name) for p in parts])  # noqa: E731
    return DeaEstimates(cat("sample_index"), cat("stamp_ns"), cat("capacitance"), cat("resistance"),
                        cat("actuation_voltage"), cat("length"), cat("excitation"), cat("covariance_trace"),
                        cat("health"), cat("skipped"), parts[-1].lost_blocks)  # fmt: skip


def run_actuator_stage(
    data: BagData, estimator: ActuatorEstimator, *, chunked: bool = True
) -> tuple[DeaEstimates, float]:
    """Feed all blocks; returns the estimates and the compute time [s]."""
    n = data.samples_per_block
    t0 = time.perf_counter()
    if not chunked:
        parts = [estimator.process(int(data.sequence[b]), int(data.block_stamp[b]), data.voltage[:, b * n:(b + 1) * n],
                                   data.current[:, b * n:(b + 1) * n], data.status[b]) for b in range(len(data.sequence))]  # fmt: skip
        return concat(parts), time.perf_counter() - t0
    # runs of consecutive sequence numbers, split also where the amplifier flagged saturation
    breaks = (
        np.flatnonzero(
            (np.diff(data.sequence) != 1)
            | (data.status[1:] & AmpStatus.SATURATED).any(axis=1)
            | (data.status[:-1] & AmpStatus.SATURATED).any(axis=1)
        )
        + 1
    )
    starts = np.r_[0, breaks]
    ends = np.r_[breaks, len(data.sequence)]
    parts = []
    for a, b in zip(starts, ends, strict=True):
        run = slice(a * n, b * n)
        parts.append(estimator.process(int(data.sequence[a]), int(data.block_stamp[a]), data.voltage[:, run],
                                       data.current[:, run], np.bitwise_or.reduce(data.status[a:b], axis=0)))  # fmt: skip
        estimator.next_sequence = int(data.sequence[b - 1]) + 1
    return concat(parts), time.perf_counter() - t0
