"""Shared fixtures. Every DDS participant stays on loopback and on this run's own domain id."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


_LEASES: list = []
_SESSION: dict = {}


def domain_id() -> int:
    """ROS_DOMAIN_ID for this test process: the environment's if set, else one leased for the session
    (haps_bringup.domains), so two test runs on one host never share a domain."""
    if "lease" not in _SESSION:
        _SESSION["lease"] = private_domain(respect_environment=True)
    return _SESSION["lease"].domain_id


def private_domain(respect_environment: bool = False):
    """A further domain id of its own (a lease held until the session ends), e.g. for a second graph."""
    from haps_bringup.domains import lease_domain

    lease = lease_domain(respect_environment=respect_environment)
    _LEASES.append(lease)
    return lease


@pytest.fixture
def ros_context() -> Iterator[object]:
    """A fresh rclpy Context per test (as rclpy's own tests do), shut down afterwards."""
    from ros_helpers import fresh_context

    with fresh_context() as context:
        yield context


@pytest.fixture(scope="session")
def model_params():
    from haps_model import load_params

    return load_params()


@pytest.fixture(scope="session")
def reduced_run(tmp_path_factory):
    """The reduced mission flown in-process once per session (tests/mission_runs.py): folder and summary.json."""
    from mission_runs import reduced_mission

    return reduced_mission(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="session")
def reduced_live_image(reduced_run):
    """The multi-look the reduced mission's live ground station published (latched, once), as recorded."""
    from mission_runs import recorded_multilook_image

    return recorded_multilook_image(reduced_run.mcap)
