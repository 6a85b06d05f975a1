"""Shared fixtures. Every DDS participant stays on loopback and on this run's own domain id."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def domain_id() -> int:
    """ROS_DOMAIN_ID for this test process (distinct per pytest-xdist worker when parallel)."""
    base = int(os.environ.get("ROS_DOMAIN_ID", "42"))
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    return base + int(worker.removeprefix("gw") or 0)


@pytest.fixture
def ros_context() -> Iterator[object]:
    """A fresh rclpy Context per test (as rclpy's own tests do), shut down afterwards."""
    import rclpy
    from rclpy.context import Context

    context = Context()
    rclpy.init(context=context, domain_id=domain_id())
    try:
        yield context
    finally:
        rclpy.try_shutdown(context=context)


@pytest.fixture(scope="session")
def model_params():
    from haps_model import load_params

    return load_params()
