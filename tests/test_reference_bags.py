"""The committed reference bags are what the documented command regenerates."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.records import SummaryOffset
from mcap.stream_reader import StreamReader

from tplat_sensing.bag.reader import BagReader, bag_info
from tplat_sim.offline import simulate_to_bag
from tplat_sim.scene import load_scene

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


@pytest.mark.slow
def test_sine_bag_regenerates_identically(tmp_path):
    """scripts/make_reference_bags.sh: tplat sim sine --seed 0 --plant-seed 1 --fidelity realistic reproduces
    bags/sine."""
    out = tmp_path / "sine"
    simulate_to_bag(load_scene("sine").with_fidelity("realistic"), out, seed=0, plant_seed=1)
    a = ((m.topic, m.log_time_ns, m.data) for m in BagReader(BAGS / "sine").messages())
    b = ((m.topic, m.log_time_ns, m.data) for m in BagReader(out).messages())
    for x, y in zip(a, b, strict=True):
        assert x == y
