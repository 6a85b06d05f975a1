"""The planner node in-process: latched plan for a late subscriber, infeasible change, bad values."""

from __future__ import annotations

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from haps_interfaces import topics
from haps_planner.planner_node import PlannerNode
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from ros_helpers import spin_until
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

FAST = [Parameter("planner.method", value="exact")]  # the certified solver: the whole N search in ~2 s


@pytest.fixture
def ros():
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    nodes = []
    try:
        yield ctx, executor, nodes
    finally:
        for node in nodes:
            node.destroy_node()
        executor.shutdown()
        rclpy.shutdown(context=ctx)


def test_late_subscriber_receives_latched_plan(ros):
    ctx, executor, nodes = ros
    planner = PlannerNode(context=ctx, parameter_overrides=FAST)
    nodes.append(planner)
    executor.add_node(planner)
    assert spin_until(executor, lambda: planner.solves_completed >= 1, 60.0), planner.last_status
    assert planner.last_status[0] == "OK"
    # created only after the plan was published
    listener = rclpy.create_node("late_listener", context=ctx)
    nodes.append(listener)
    executor.add_node(listener)
    plans, statuses = [], []
    listener.create_subscription(JointTrajectory, topics.PLAN_SCHEDULE, plans.append, topics.QOS[topics.PLAN_SCHEDULE])
    listener.create_subscription(DiagnosticArray, topics.PLAN_STATUS, statuses.append, topics.QOS[topics.PLAN_STATUS])
    assert spin_until(executor, lambda: plans and statuses, 10.0)
    msg = plans[0]
    assert list(msg.joint_names)[0] == "x_m" and len(msg.points) % 3 == 0
    status = statuses[0].status[0]
    assert status.level == DiagnosticStatus.OK
    values = {kv.key: kv.value for kv in status.values}
    assert int(values["N_star"]) * 3 == len(msg.points)


def test_node_survives_infeasible_change_and_answers_trigger(ros):
    ctx, executor, nodes = ros
    planner = PlannerNode(context=ctx, parameter_overrides=FAST)
    nodes.append(planner)
    executor.add_node(planner)
    assert spin_until(executor, lambda: planner.solves_completed >= 1, 60.0)
    # a bad value is rejected with a reason naming it, and nothing is re-planned
    bad = planner.set_parameters([Parameter("model.energy.battery_initial_wh", value=-5.0)])[0]
    assert not bad.successful and "battery_initial_wh" in bad.reason
    # a valid but infeasible value: accepted, re-planned, status ERROR naming C14
    ok = planner.set_parameters([Parameter("model.energy.battery_initial_wh", value=200.0)])[0]
    assert ok.successful
    assert spin_until(
        executor, lambda: planner.last_status and planner.last_status[0] == "ERROR" and not planner.is_solving(), 60.0
    ), planner.last_status
    assert planner.last_status[1].startswith("C14")
    client_node = rclpy.create_node("replan_client", context=ctx)
    nodes.append(client_node)
    executor.add_node(client_node)
    client = client_node.create_client(Trigger, "/planner/replan")
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    assert spin_until(executor, future.done, 10.0)
    assert future.result().success
    # the base station can be moved at run time and the node plans again
    moved = planner.set_parameters(
        [
            Parameter("model.energy.battery_initial_wh", value=1800.0),
            Parameter("model.link.base_station_m", value=[2.0e4, 2.0e4, 0.0]),
        ]
    )
    assert all(r.successful for r in moved)
    done = planner.solves_completed
    assert spin_until(executor, lambda: planner.solves_completed > done and not planner.is_solving(), 60.0)
    assert planner.last_status[0] == "OK"


def test_uncertified_exact_search_publishes_warn(ros):
    """An exact search stopped above its tolerance is not passed off as certified: the plan is
    published (it is feasible) but /plan/status is WARN and names the N. 80 s slots keep it short."""
    ctx, executor, nodes = ros
    overrides = FAST + [
        Parameter("planner.exact_tol_radius_rel", value=1e-9),
        Parameter("model.mission.slot_duration_s", value=80.0),
    ]
    planner = PlannerNode(context=ctx, parameter_overrides=overrides)
    nodes.append(planner)
    executor.add_node(planner)
    listener = rclpy.create_node("warn_listener", context=ctx)
    nodes.append(listener)
    executor.add_node(listener)
    statuses = []
    listener.create_subscription(DiagnosticArray, topics.PLAN_STATUS, statuses.append, topics.QOS[topics.PLAN_STATUS])
    assert spin_until(executor, lambda: statuses, 90.0), planner.last_status
    status = statuses[-1].status[0]
    assert status.level == DiagnosticStatus.WARN, status.message
    assert "not certified" in status.message and "above tolerance" in status.message
    assert {kv.key: kv.value for kv in status.values}["certified"] == "false"
    assert planner.last_status[0] == "WARN"
