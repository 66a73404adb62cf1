"""Shared fixtures: parameter sets, the ideal rig's reference bags and calibration."""

from __future__ import annotations

from pathlib import Path

import pytest

from tplat_sensing.calibration import Calibration, reference_path
from tplat_sensing.params import TPlatformParams, load_params


@pytest.fixture(scope="session")
def genb() -> TPlatformParams:
    return load_params("genb")


@pytest.fixture(scope="session")
def gena() -> TPlatformParams:
    return load_params("gena")


class IdealBags:
    """The reference scenes on the ideal rig (plant seed 1, noise seed 0), each simulated on first use.

    ``ideal_bags / "sine"`` is what ``tplat sim sine --fidelity ideal --seed 0 --plant-seed 1`` writes:
    the estimators' own model as the plant, for the tests whose exact figures hold only there
    (bags/ is the realistic rig, the default). The ideal reference calibration
    (``reference_path("ideal")``) was fitted on its sine (scripts/make_reference_bags.sh).
    """

    def __init__(self, root: Path) -> None:
        self.root = root

    def __truediv__(self, name: str) -> Path:
        from tplat_sim.offline import simulate_to_bag
        from tplat_sim.scene import load_scene

        out = self.root / name
        if not (out / "metadata.yaml").is_file():
            simulate_to_bag(load_scene(name).with_fidelity("ideal"), out, seed=0, plant_seed=1)
        return out


@pytest.fixture(scope="session")
def ideal_bags(tmp_path_factory: pytest.TempPathFactory) -> IdealBags:
    return IdealBags(tmp_path_factory.mktemp("ideal_bags"))


@pytest.fixture(scope="session")
def ideal_calibration() -> Calibration:
    """The committed reference calibration of the ideal rig (fitted on ``ideal_bags / "sine"``)."""
    return Calibration.load(reference_path("ideal"))
