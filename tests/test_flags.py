"""The bit fields have one source (tplat_sensing.flags), and it agrees with the .msg constants."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tplat_sensing.estimators import capacitance_rls, ekf
from tplat_sensing.flags import AMP_STATUS_TEXT, AmpStatus, DeaHealth, EkfFlag, msg_constants
from tplat_sim import plant

MSG = Path(__file__).resolve().parents[1] / "src" / "tplat_msgs" / "msg"


def test_amplifier_status_bits_are_the_msg_constants():
    consts = msg_constants(MSG / "AmplifierBlock.msg", "STATUS_")
    assert consts == {n: m.value for n, m in AmpStatus.__members__.items()}
    assert set(AMP_STATUS_TEXT) == {m for m in AmpStatus if m.value}  # every bit has its words
    for name, value in consts.items():  # the simulator's numpy copies
        if value:
            assert getattr(plant, f"STATUS_{name}") == value and type(getattr(plant, f"STATUS_{name}")) is int


def test_dea_health_bits_are_the_msg_constants():
    consts = msg_constants(MSG / "DeaEstimate.msg", "HEALTH_")
    assert consts == {n: m.value for n, m in DeaHealth.__members__.items()}
    for name, value in consts.items():  # the RLS kernel's int copies
        if value:
            assert getattr(capacitance_rls, f"HEALTH_{name}") == value


def test_ekf_flags_are_distinct_bits_and_the_kernel_uses_them():
    values = [m.value for m in EkfFlag if m.value]
    assert all(v & (v - 1) == 0 for v in values) and len(set(values)) == len(values)
    for m in EkfFlag:
        if m.value:
            assert getattr(ekf, f"FLAG_{m.name}") == m.value


def test_numpy_flag_arrays_take_the_members():
    flags = np.array([0, 1, 33], np.uint32)  # numpy arrays of flags take the members in & and ==
    assert list(flags & EkfFlag.REJECTED) == [0, 1, 1] and list((flags & EkfFlag.REACQUIRING) != 0) == [0, 0, 1]
