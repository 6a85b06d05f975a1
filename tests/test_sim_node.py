"""The platform_sim node in-process (fresh rclpy Context per test), link codec, parameters."""

from __future__ import annotations

import math

import pytest
from haps_interfaces.link_codec import LINK_STATE_NAMES, LinkStateError, link_state_to_msg, msg_to_link_state
from haps_interfaces.stamps import time_to_seconds
from haps_model.params import ParameterError
from haps_sim.parameters import default_parameters, split_parameters
from haps_sim.simulator import SimConfig
from ros_helpers import spin_until
from test_sim_helpers import FakeSynthesizer, default_plan, with_battery

pytestmark = pytest.mark.ros


def test_link_state_round_trip_and_validation():
    from builtin_interfaces.msg import Time

    state = {name: float(i) for i, name in enumerate(LINK_STATE_NAMES)}
    msg = link_state_to_msg(state, Time(sec=12))
    assert list(msg.name) == list(LINK_STATE_NAMES) and msg_to_link_state(msg) == state
    msg.name[3] = "distance_km"
    with pytest.raises(LinkStateError, match="distance_km"):
        msg_to_link_state(msg)
    with pytest.raises(LinkStateError, match="p_com_w"):
        link_state_to_msg({k: v for k, v in state.items() if k != "p_com_w"}, Time())
    msg = link_state_to_msg({**state, "dropped_blocks": 1.5}, Time())
    with pytest.raises(LinkStateError, match="dropped_blocks"):
        msg_to_link_state(msg)


def test_yaml_defaults_match_the_dataclass_and_bad_values_are_named():
    values = default_parameters()
    _, scene, sim, node = split_parameters(values)
    assert sim == SimConfig() and "target_east_m" in scene
    assert node.telemetry_period_s / sim.step_s == round(node.telemetry_period_s / sim.step_s)
    with pytest.raises(ParameterError, match="telemetry_period_s: 2.5"):
        split_parameters({**values, "platform_sim.telemetry_period_s": 2.5, "platform_sim.step_s": 2.0})
    with pytest.raises(ParameterError, match="pulses_per_block"):
        split_parameters({**values, "platform_sim.pulses_per_block": 0})


def _overrides(**extra):
    from rclpy.parameter import Parameter

    values = {
        "platform_sim.step_s": 10.0,
        "platform_sim.telemetry_period_s": 100.0,
        "platform_sim.flow_consumers": [],
        **extra,
    }
    return [Parameter(name, value=value) for name, value in values.items()]


class _Listener:
    """Subscribes to everything platform_sim publishes and keeps the messages."""

    def __init__(self, context):
        from diagnostic_msgs.msg import DiagnosticArray
        from haps_interfaces import topics
        from nav_msgs.msg import Odometry
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import BatteryState, JointState, PointCloud2

        self.node = Node("sim_test_listener", context=context)
        self.got = {k: [] for k in ("clock", "odom", "battery", "link", "echo", "diag")}
        clock_qos = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)  # as rclpy's TimeSource
        for key, msg_type, topic, qos in (
            ("clock", Clock, topics.CLOCK, clock_qos),
            ("odom", Odometry, topics.ODOM, topics.QOS[topics.ODOM]),
            ("battery", BatteryState, topics.BATTERY, topics.QOS[topics.BATTERY]),
            ("link", JointState, topics.DOWNLINK_STATE, topics.QOS[topics.DOWNLINK_STATE]),
            ("echo", PointCloud2, topics.DOWNLINK_ECHO, topics.QOS[topics.DOWNLINK_ECHO]),
            ("diag", DiagnosticArray, topics.DIAGNOSTICS, topics.QOS[topics.DIAGNOSTICS]),
        ):
            self.node.create_subscription(msg_type, topic, lambda m, k=key: self.got[k].append(m), qos)


def _publish_plan(context, schedule, corrupt=False):
    from builtin_interfaces.msg import Time
    from haps_interfaces import topics
    from haps_interfaces.plan_codec import schedule_to_msg
    from rclpy.node import Node
    from trajectory_msgs.msg import JointTrajectory

    node = Node("sim_test_planner", context=context)
    pub = node.create_publisher(JointTrajectory, topics.PLAN_SCHEDULE, topics.QOS[topics.PLAN_SCHEDULE])
    msg = schedule_to_msg(schedule, Time(sec=1))
    if corrupt:
        msg.joint_names[2] = "altitude"
    pub.publish(msg)
    return node, pub


def _graph(context, schedule, battery_wh: float, corrupt: bool = False):
    """A listener, a stand-in planner that has published ``schedule`` and a platform_sim with a battery of
    ``battery_wh`` and a fake synthesiser, in one executor: (listener, planner, plan publisher, sim, executor)."""
    from haps_sim.platform_sim_node import PlatformSimNode
    from rclpy.executors import SingleThreadedExecutor

    listener = _Listener(context)
    planner, pub = _publish_plan(context, schedule, corrupt=corrupt)
    sim = PlatformSimNode(
        context=context,
        synthesizer_factory=lambda radar, scene, seed: FakeSynthesizer(4000),
        parameter_overrides=_overrides(
            **{"model.energy.battery_initial_wh": battery_wh, "model.energy.battery_capacity_wh": battery_wh}
        ),
    )
    executor = SingleThreadedExecutor(context=context)
    for node in (listener.node, planner, sim):
        executor.add_node(node)
    return listener, planner, pub, sim, executor


def test_node_flies_the_latched_plan_and_publishes_everything(ros_context):
    from haps_interfaces.echo_codec import msg_to_blocks

    params, schedule = default_plan(with_battery(default_plan()[0], 3000.0))  # enough for the transitions
    listener, planner, _, sim, executor = _graph(ros_context, schedule, 3000.0)
    try:
        assert spin_until(executor, lambda: sim.finished, 600.0, 0.01)
        end = sim.sim.end_time_s
        generated = sim.summary()["link"]["generated_blocks"]
        got = listener.got
        published = sim.summary()["published"]

        def power_status():
            return [s for a in got["diag"] for s in a.status if s.name == "platform_sim: power"]

        assert spin_until(
            executor,
            lambda: (
                len(got["echo"]) == generated
                and power_status()
                and got["clock"]
                and got["clock"][-1].clock.sec == int(end)
                and len(got["odom"]) == published["odom"]
                and len(got["link"]) == published["link"]
            ),
            20.0,
            0.01,
        )
        summary = sim.summary()
        # one /clock per step; a transfer lasts its exact length / speed, so its last step is shorter
        assert summary["completed"] and summary["published"]["clock"] == sim.sim.flight.end_step
        assert len(got["odom"]) == summary["published"]["odom"] > 0  # nothing lost between nodes
        assert len(got["link"]) == summary["published"]["link"]
        odom = got["odom"][-1]
        assert (odom.header.frame_id, odom.child_frame_id) == ("map", "base_link")
        assert odom.twist.twist.linear.x == pytest.approx(schedule.speed_mps[-1], rel=1e-9)
        battery = got["battery"][-1]
        assert math.isnan(battery.voltage) and 0.0 <= battery.percentage <= 1.0
        assert battery.power_supply_status == battery.POWER_SUPPLY_STATUS_DISCHARGING
        link = msg_to_link_state(got["link"][-1])
        assert link["generated_blocks"] == generated and link["dropped_blocks"] == 0
        blocks = [msg_to_blocks(m) for m in got["echo"]]
        assert [seq for _, seq, _ in blocks] == list(range(generated))
        # echo_sweeps "all": the CSAR gate on ring 1's blocks only, coverage tiles (the stand-in synthesiser)
        # on every sweep; every gate's pulses recorded before the block is delivered
        gates = [{b.gate for b in gate_blocks} for gate_blocks, _, _ in blocks]
        sweep_1 = sim.sim.flight.sweep_phase(0).end_step  # steps: blocks of sweep 1 end before the transfer
        assert any(0 in g for g in gates) and any(g and 0 not in g for g in gates)
        assert sum(map(bool, gates)) < len(gates)  # CTSSAR blocks between passes carry no gate
        for msg, (gate_blocks, _, _) in zip(got["echo"], blocks):
            stamp = time_to_seconds(msg.header.stamp)
            assert all(stamp >= b.t_s[-1] for b in gate_blocks)
            if any(b.gate == 0 for b in gate_blocks):
                assert stamp <= sim.sim.flight.step_bounds_s[sweep_1]
        status = power_status()[0]
        assert status.level == status.OK and "complete" in status.message
        warnings = [s for a in got["diag"] for s in a.status if s.name == "platform_sim: transition"]
        assert len(warnings) == sum(not c["ok"] for c in summary["transitions"])
    finally:
        for node in (listener.node, planner, sim):
            node.destroy_node()


def test_node_rejects_a_bad_plan_then_reports_a_brown_out(ros_context):
    from diagnostic_msgs.msg import DiagnosticStatus

    params = with_battery(default_plan()[0], 30.0)
    _, schedule = default_plan(params)
    listener, planner, pub, sim, executor = _graph(ros_context, schedule, 30.0, corrupt=True)
    try:
        got = listener.got
        assert spin_until(executor, lambda: got["diag"], 20.0, 0.01)
        rejected = got["diag"][0].status[0]
        assert rejected.level == DiagnosticStatus.ERROR and "altitude" in rejected.message
        assert sim.sim is None and sim.step()  # still up, still waiting
        from builtin_interfaces.msg import Time
        from haps_interfaces.plan_codec import schedule_to_msg

        pub.publish(schedule_to_msg(schedule, Time(sec=2)))
        assert spin_until(executor, lambda: sim.finished, 200.0, 0.01)
        assert spin_until(
            executor, lambda: any(s.name == "platform_sim: power" for a in got["diag"] for s in a.status), 20.0, 0.01
        )
        power = [s for a in got["diag"] for s in a.status if s.name == "platform_sim: power"][0]
        assert power.level == DiagnosticStatus.ERROR and "brown-out" in power.message
        summary = sim.summary()
        assert summary["brownout"] and summary["battery"]["final_j"] == 0.0 and not sim.step()
        assert spin_until(executor, lambda: got["battery"] and got["battery"][-1].percentage == 0.0, 20.0, 0.01)
        assert got["battery"][-1].power_supply_health == got["battery"][-1].POWER_SUPPLY_HEALTH_DEAD
    finally:
        for node in (listener.node, planner, sim):
            node.destroy_node()
