"""The bit fields of tplat, one source each: amplifier status, DEA estimate health, EKF step flags.

:class:`AmpStatus` and :class:`DeaHealth` mirror the ``STATUS_*`` constants of
``tplat_msgs/msg/AmplifierBlock.msg`` and the ``HEALTH_*`` constants of
``tplat_msgs/msg/DeaEstimate.msg``; :func:`msg_constants` reads those files and a test holds the
two to each other. :class:`EkfFlag` is what :func:`tplat_sensing.estimators.ekf.run` writes per
update step (``PoseTrack.flags``). The numba kernels cannot take an ``IntFlag`` member, so they use
``int(...)`` copies made at import from these classes (``capacitance_rls.HEALTH_*``, ``ekf.FLAG_*``).
"""

from __future__ import annotations

import enum
import re
from pathlib import Path

__all__ = ["AmpStatus", "DeaHealth", "EkfFlag", "AMP_STATUS_TEXT", "msg_constants"]


class AmpStatus(enum.IntFlag):
    """Per-channel status bits of an amplifier block (``AmplifierBlock.status``, OR over the block)."""

    OK = 0
    CLAMPED = 1  # the actuation command was outside 0..3 kV and was clamped
    REJECTED = 2  # a NaN/Inf command was rejected; the last valid one is held
    STALE_COMMAND = 4  # no fresh command within the timeout; output ramped to the safe value
    INJECTION_OFF = 8  # the 1 kHz sensing injection is switched off
    SATURATED = 16  # the amplifier output or an ADC channel is at its limit
    DISCONNECTED = 32  # no DEA load detected on the channel


#: what each amplifier bit means, in the words of the diagnostics (tplat_sensing.diagnostics)
AMP_STATUS_TEXT = {AmpStatus.CLAMPED: "command clamped to 0..3 kV", AmpStatus.REJECTED: "command rejected (NaN/Inf)",
                   AmpStatus.STALE_COMMAND: "stale command (ramped to 0 V)",
                   AmpStatus.INJECTION_OFF: "sensing injection off", AmpStatus.SATURATED: "ADC saturated",
                   AmpStatus.DISCONNECTED: "no DEA load detected"}  # fmt: skip


class DeaHealth(enum.IntFlag):
    """Per-DEA health bits of an actuator-level estimate (``DeaEstimate.health``, sec. 5.1.1)."""

    OK = 0
    LOW_EXCITATION = 1  # the injection is missing or too weak: estimates are held, not updated
    INVALID_SAMPLES = 2  # NaN/Inf samples were skipped in this period
    GAP = 4  # a lost amplifier block (sequence gap) lies in or before this period
    CONVERGING = 8  # the estimator (re)started recently and has not settled yet
    SATURATED = 16  # the amplifier reported saturation in this period


class EkfFlag(enum.IntFlag):
    """Flags of one EKF update step (5.5)-(5.9), as :func:`tplat_sensing.estimators.ekf.run` writes them."""

    OK = 0
    REJECTED = 1  # the NIS gate rejected the measurement update
    INVALID = 2  # the measurement or the input was NaN/Inf (or missing): prediction only
    NOT_PD = 4  # P lost positive definiteness (reported as NOT_PD | FAILED | DIVERGED)
    DIVERGED = 8  # the filter stopped here: divergence, failure or an implausible state
    FAILED = 16  # the integrator failed or the state is implausible
    REACQUIRING = 32  # after 20 rejections in a row: P inflated, the sensor followed until it fits again


def msg_constants(msg_file: str | Path, prefix: str) -> dict[str, int]:
    """The integer constants ``<type> PREFIX_NAME = value`` of a ROS 2 .msg file, keyed by NAME."""
    out = {}
    for line in Path(msg_file).read_text().splitlines():
        m = re.match(rf"\s*u?int\d+\s+{prefix}(\w+)\s*=\s*(\d+)", line)
        if m:
            out[m.group(1)] = int(m.group(2))
    return out
