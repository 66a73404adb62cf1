"""The committed reference bags are what the documented command regenerates."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from mcap.records import SummaryOffset
from mcap.stream_reader import StreamReader

from tplat_sensing.bag.reader import BagReader, bag_info

BAGS = Path(__file__).parents[1] / "bags"
SCENES = ("sine", "modulated_sine", "steps", "stairs", "manual_pushing")


def test_reference_bags_present_and_complete():
    total = 0
    for name in SCENES:
        info = bag_info(BAGS / name)
        amp = info["topics"]["/tplat/amplifier/samples"]
        assert not info["truncated"] and info["metadata_matches_messages"]
        assert amp["lost_blocks"] == 0 and 10.0 <= info["duration_s"] <= 30.5
        plant = BagReader(BAGS / name).custom_data()["plant"]
        assert (
            plant["plant_seed"] == 1 and plant["fidelity"]["level"] == "realistic"
        )  # the reference robot, default rig
        assert plant["acceptance"]["accepted"]  # as built (assembly), not the raw draw
        with open(BAGS / name / f"{name}_0.mcap", "rb") as fh:  # no summary offset to an empty group
            offsets = [r for r in StreamReader(fh, skip_magic=False).records if isinstance(r, SummaryOffset)]
        assert offsets and all(o.group_length > 0 for o in offsets), name
        total += info["size_bytes"]
    assert total < 60e6


#: what scripts/make_reference_bags.sh sets: numpy's ufuncs on their AVX2 code paths, also on an AVX-512 host
#: (there np.tanh / np.exp differ in the last bit: the ground truth's capacitance in 18 of bags/sine's messages)
AVX2_PATHS = {"NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR"}


@pytest.mark.slow
def test_sine_bag_regenerates_identically(tmp_path):
    """scripts/make_reference_bags.sh: tplat sim sine --seed 0 --plant-seed 1 --fidelity realistic reproduces
    bags/sine, byte for byte (numpy on its AVX2 paths, as the script runs it). Without that, on an AVX-512 host,
    every message but the ground truth's last-bit capacitance is still the same bytes."""
    out = tmp_path / "sine"
    subprocess.run([sys.executable, "-m", "tplat_sim.cli", "sim", "sine", "--out", str(out), "--seed", "0",
                    "--plant-seed", "1", "--fidelity", "realistic"], check=True, capture_output=True, timeout=600,
                   env={**os.environ, **AVX2_PATHS})  # fmt: skip
    a = ((m.topic, m.log_time_ns, m.data) for m in BagReader(BAGS / "sine").messages())
    b = ((m.topic, m.log_time_ns, m.data) for m in BagReader(out).messages())
    for x, y in zip(a, b, strict=True):
        assert x == y
