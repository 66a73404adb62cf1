"""Helpers of the self-sensing nodes (imports rclpy, so it lives with the ROS tests)."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.ros


def test_latency_histogram_percentiles_within_its_bin_width():
    from tplat_sensing.ros.stages import LatencyHistogram

    x = np.random.default_rng(0).lognormal(0.5, 1.0, 100_000)
    h = LatencyHistogram()
    h.add(x[:40_000])
    h.add(x[40_000:])
    for q in (50, 90, 99, 99.9):
        assert h.percentile(q) == pytest.approx(np.percentile(x, q), rel=0.01)
    assert h.max_ms == x.max() and h.n == len(x)
    assert LatencyHistogram().percentile(99) is None
