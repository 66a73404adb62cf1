"""Fixtures of the live (rclpy) tests."""

from __future__ import annotations

import os
import random

import pytest


@pytest.fixture
def ros_env(monkeypatch):
    """The environment of a live test's nodes: a DDS domain of its own (100..200), discovery on this host."""
    monkeypatch.setenv("ROS_DOMAIN_ID", str(random.randint(100, 200)))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return dict(os.environ)
