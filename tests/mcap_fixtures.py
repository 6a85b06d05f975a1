"""Helpers for the MCAP recorder/replayer tests (until the shared conftest provides them).

Every rclpy test gets a fresh ``rclpy.Context`` on the domain id of ``ROS_DOMAIN_ID`` (the
test runner exports a private one), always on loopback.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import pytest

ROS_AVAILABLE = True
try:
    import rclpy
    from rclpy.context import Context
except ImportError:  # pragma: no cover - the venv always has rclpy
    ROS_AVAILABLE = False

needs_ros = pytest.mark.skipif(not ROS_AVAILABLE, reason="rclpy not installed")


def domain_id() -> int:
    """The DDS domain of this test process (conftest: the environment's, else a leased private one)."""
    from conftest import domain_id as session_domain_id

    return session_domain_id()


@contextmanager
def ros_context() -> Iterator[Context]:
    """A fresh, initialised rclpy context, shut down on exit."""
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain_id())
    try:
        yield ctx
    finally:
        rclpy.try_shutdown(context=ctx)
