"""Flow control (haps_interfaces.flow) between the simulator and a consumer, in-process over DDS: the sim
waits for the consumer's hello, never runs more than its window ahead of the acknowledgements, goes on
with a restarted consumer, finishes only once the last step is acknowledged, and a consumer taken off
its list at runtime no longer holds it."""

from __future__ import annotations

import pytest
from haps_interfaces.stamps import time_to_seconds
from ros_helpers import spin_for, spin_until
from test_sim_helpers import FakeSynthesizer, default_plan, with_battery
from test_sim_node import _overrides, _publish_plan

pytestmark = pytest.mark.ros

WINDOW_STEPS, STEP_S = 3, 10.0


class Consumer:
    """A flow consumer named ``slow``: takes every clock sample, acknowledges only up to ``allowed_s``."""

    def __init__(self, context):
        from haps_interfaces import topics
        from haps_interfaces.flow import FlowAcknowledger
        from rclpy.node import Node
        from rosgraph_msgs.msg import Clock

        self.node = Node("slow", context=context)
        self.clock_s: list[float] = []
        self.allowed_s = 0.0
        self.flow = FlowAcknowledger(self.node)
        self.node.create_subscription(Clock, topics.CLOCK, self._on_clock, topics.QOS[topics.CLOCK])

    def _on_clock(self, msg) -> None:
        self.clock_s.append(time_to_seconds(msg.clock))
        self.flow.ack(min(self.clock_s[-1], self.allowed_s))

    def allow(self, t_s: float) -> None:
        self.allowed_s = t_s
        if self.clock_s:
            self.flow.ack(min(self.clock_s[-1], t_s))


@pytest.fixture
def graph(ros_context):
    from haps_sim.platform_sim_node import PlatformSimNode
    from rclpy.executors import SingleThreadedExecutor

    params, schedule = default_plan(with_battery(default_plan()[0], 3000.0))
    planner, _ = _publish_plan(ros_context, schedule)
    sim = PlatformSimNode(
        context=ros_context,
        synthesizer_factory=lambda radar, scene, seed: FakeSynthesizer(4000),
        parameter_overrides=_overrides(
            **{
                "model.energy.battery_initial_wh": 3000.0,
                "model.energy.battery_capacity_wh": 3000.0,
                "platform_sim.flow_consumers": ["slow"],
                "platform_sim.flow_window_steps": WINDOW_STEPS,
                "platform_sim.flow_settle_s": 0.2,
            }
        ),
    )
    executor = SingleThreadedExecutor(context=ros_context)
    for node in (planner, sim):
        executor.add_node(node)
    yield ros_context, executor, sim
    executor.shutdown()
    for node in (planner, sim):
        node.destroy_node()


def test_sim_waits_for_hello_and_keeps_within_the_window(graph):
    context, executor, sim = graph
    spin_for(executor, 1.5)
    assert sim.published["clock"] == 0  # no consumer yet: not one step
    consumer = Consumer(context)
    executor.add_node(consumer.node)
    try:
        for allowed in (0.0, 50.0, 200.0):  # the consumer lets the sim go step by step
            consumer.allow(allowed)
            spin_for(executor, 1.0)
            ahead = sim.flow.produced_s - sim.flow.acked_s["slow"]
            assert ahead <= WINDOW_STEPS * STEP_S + 1e-9, (allowed, ahead)
            assert sim.published["clock"] == round(allowed / STEP_S) + WINDOW_STEPS  # held exactly at the window
        assert consumer.clock_s == [STEP_S * (k + 1) for k in range(sim.published["clock"])]  # none lost
        consumer.allow(float("inf"))
        assert spin_until(executor, lambda: sim.finished, 120.0, 0.01)
        assert sim.flow.acked_s["slow"] == pytest.approx(sim.sim.end_time_s, abs=1e-9)  # via a ns stamp
    finally:
        executor.remove_node(consumer.node)
        consumer.node.destroy_node()


def test_a_restarted_consumer_joins_at_the_present_and_a_removed_one_holds_nothing(graph):
    from rclpy.parameter import Parameter

    context, executor, sim = graph
    first = Consumer(context)
    executor.add_node(first.node)
    first.allow(100.0)
    spin_for(executor, 2.0)
    held = sim.published["clock"]
    assert held == round(100.0 / STEP_S) + WINDOW_STEPS
    executor.remove_node(first.node)
    first.node.destroy_node()  # it crashed: the sim holds
    spin_for(executor, 1.0)
    assert sim.published["clock"] == held
    second = Consumer(context)  # restarted: its hello means "from the present on"
    executor.add_node(second.node)
    assert spin_until(executor, lambda: sim.flow.restarts.get("slow") == 1, 5.0, 0.01)
    second.allow(float("inf"))
    assert spin_until(executor, lambda: sim.published["clock"] > held, 5.0, 0.01)
    executor.remove_node(second.node)
    second.node.destroy_node()  # gone for good: an operator takes it off the list
    refused = sim.set_parameters([Parameter("platform_sim.flow_consumers", value=["not/a/name"])])[0]
    assert not refused.successful and "not/a/name" in refused.reason
    assert sim.set_parameters([Parameter("platform_sim.flow_consumers", value=[])])[0].successful
    assert spin_until(executor, lambda: sim.finished, 120.0, 0.01)


def test_a_recorder_that_matches_late_still_records_the_station_outputs(ros_context, tmp_path):
    """The station's diagnostics and images and the planner's setpoints are not flow-gated: they are
    transient_local (haps_interfaces.topics.kept), so a recorder that discovers their writer after the first
    samples (a loaded machine) still records every one."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from haps_bringup.recorder_node import Recorder
    from haps_interfaces import topics
    from haps_interfaces.mcap_reader import McapBagReader
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from ros_helpers import spin_until

    station = Node("late_test_station", context=ros_context)
    pub = station.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, topics.QOS[topics.DIAGNOSTICS])
    for k in range(25):  # published before any recorder exists
        pub.publish(DiagnosticArray(status=[DiagnosticStatus(name="late", message=str(k))]))
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(station)
    recorder = Recorder(
        output_path=str(tmp_path / "late.mcap"), topics=["/diagnostics"], discovery_period_s=0.1, context=ros_context
    )
    executor.add_node(recorder)
    try:
        assert spin_until(executor, lambda: recorder.writer.topics.get("/diagnostics") is not None, 10.0)
        spin_until(executor, lambda: False, 1.0)
        recorder.close()
        messages = list(McapBagReader(tmp_path / "late.mcap").messages(topics=["/diagnostics"]))
        assert len(messages) == 25
    finally:
        executor.shutdown()
        for node in (recorder, station):
            node.destroy_node()
