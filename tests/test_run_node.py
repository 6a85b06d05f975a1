"""haps_interfaces.environment.run_node, the console entries' main(): a shutdown that races the executor is a
clean end; any other error in a live context still ends the process with it."""

from __future__ import annotations

import os

import pytest
from conftest import domain_id

pytestmark = pytest.mark.ros


def _run(spin, at_exit_calls):
    from haps_interfaces.environment import run_node
    from rclpy.node import Node

    os.environ["ROS_DOMAIN_ID"] = str(domain_id())
    run_node(["test_node"], "test_node", lambda: Node("run_node_probe"), spin=spin, at_exit=at_exit_calls.append)


def test_a_shutdown_between_executor_waits_is_a_clean_end():
    """Ctrl-C shuts the context down from the signal handler; rclpy then raises RCLError from its next wait set
    (seen on a loaded machine in tests/test_multiprocess_mission.py). run_node returns, the exit hook runs."""
    import rclpy

    def spin(node):
        rclpy.shutdown()  # what the SIGINT handler does
        raise RuntimeError("failed to initialize wait set: the given context is not valid")

    calls: list = []
    _run(spin, calls)
    assert len(calls) == 1


def test_an_error_in_a_live_context_is_not_swallowed():
    def spin(node):
        raise RuntimeError("a real bug")

    calls: list = []
    with pytest.raises(RuntimeError, match="a real bug"):
        _run(spin, calls)
    assert len(calls) == 1  # the exit hook still ran and the node was destroyed
