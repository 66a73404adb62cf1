"""Shared fixtures: parameter sets and the compiled model."""

from __future__ import annotations

import pytest

from tplat_sensing.params import TPlatformParams, load_params


@pytest.fixture(scope="session")
def genb() -> TPlatformParams:
    return load_params("genb")


@pytest.fixture(scope="session")
def gena() -> TPlatformParams:
    return load_params("gena")
