"""Shared fixtures. Every DDS participant stays on loopback and on this run's own domain id."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


#: The modules that take longest (pytest --durations, 2 cores), longest first. Under pytest-xdist
#: (scripts/test.sh: ``-n 2 --dist loadfile --no-loadscope-reorder``) a module is one unit of work, handed to
#: the next free worker in collection order, so these go first and the short ones fill in at the end (longest
#: processing time first: the workers finish close together). A module missing here only balances worse.
LONGEST_FIRST = (
    "test_multiprocess_mission.py",
    "test_closed_loop_mission.py",
    "test_scenarios_flight.py",
    "test_nodes_by_hand.py",
    "test_mission_integration.py",
    "test_replay_mission.py",
    "test_replay_live.py",
    "test_planner_core.py",
    "test_faults_outage.py",
    "test_faults_recorder.py",
    "test_faults_ground_station.py",
    "test_closed_loop_outage.py",
    "test_planner_forecast.py",
    "test_entry_points.py",
    "test_faults_base_station.py",
    "test_faults_battery.py",
    "test_planner_node.py",
    "test_faults_bad_echo.py",
)


def pytest_collection_modifyitems(config, items):
    """On an xdist worker (every worker collects alike): LONGEST_FIRST's modules first, in that order; the order
    within a module and of the other modules is kept."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
        items.sort(key=lambda item: rank.get(item.path.name, len(rank)))


_LEASES: list = []
_SESSION: dict = {}


def domain_id() -> int:
    """ROS_DOMAIN_ID for this test process: the environment's if set and the session runs in one process, else
    one leased for the session (haps_bringup.domains), so two test runs on one host never share a domain. Under
    pytest-xdist with more than one worker each worker leases its own (a set ROS_DOMAIN_ID is not used: the
    workers' graphs would meet on it)."""
    if "lease" not in _SESSION:
        workers = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
        _SESSION["lease"] = private_domain(respect_environment=workers <= 1)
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


def shared_tmp_root(tmp_path_factory) -> Path:
    """A temporary directory every process of this test session sees: the basetemp, or under pytest-xdist the
    directory above each worker's basetemp (the one the controller made)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@pytest.fixture(scope="session", autouse=True)
def _share_scenario_plans(tmp_path_factory) -> None:
    """The scenario plans (tests/scenario_runs.py) are kept where every worker of the session finds them."""
    import scenario_runs

    scenario_runs.SHARED_DIR = shared_tmp_root(tmp_path_factory) / "scenario_plans"


@pytest.fixture(scope="session")
def reduced_run(tmp_path_factory):
    """The reduced mission flown in-process once per session, whichever xdist worker asks first
    (tests/mission_runs.py): folder and summary.json."""
    from mission_runs import reduced_mission

    return reduced_mission(shared_tmp_root(tmp_path_factory))


@pytest.fixture(scope="session")
def reduced_live_image(reduced_run):
    """The multi-look the reduced mission's live ground station published (latched, once), as recorded."""
    from mission_runs import recorded_multilook_image

    return recorded_multilook_image(reduced_run.mcap)
