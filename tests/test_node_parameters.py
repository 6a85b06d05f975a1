"""Each node's parameters come from haps_model.schema with ROS descriptors: described as `ros2 param describe`
shows them, a read-only one refused with the reason, an applied one taking effect, loosely typed overrides
coerced (haps_interfaces.parameters)."""

from __future__ import annotations

import pytest
import rclpy
from conftest import domain_id
from haps_model import schema
from rcl_interfaces.srv import DescribeParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from ros_helpers import spin_until

pytestmark = pytest.mark.ros

FAST_PLANNER = [Parameter("planner.method", value="exact")]


@pytest.fixture
def graph():
    """(context, executor, nodes to destroy) on the run's domain."""
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id())
    executor = SingleThreadedExecutor(context=context)
    nodes: list = []
    try:
        yield context, executor, nodes
    finally:
        for node in reversed(nodes):
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)


def _refused(node, name: str, value) -> str:
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert not result.successful, f"{name} = {value!r} was accepted"
    return result.reason


def _accepted(node, name: str, value) -> None:
    result = node.set_parameters([Parameter(name, value=value)])[0]
    assert result.successful, result.reason


def test_describe_battery_capacity_on_the_planner_service(graph):
    """The equivalent of `ros2 param describe /planner model.energy.battery_capacity_wh`."""
    from haps_planner.planner_node import PlannerNode

    context, executor, nodes = graph
    nodes.append(planner := PlannerNode(context=context, parameter_overrides=FAST_PLANNER))
    nodes.append(client_node := rclpy.create_node("describe_client", context=context))
    executor.add_node(planner)
    executor.add_node(client_node)
    client = client_node.create_client(DescribeParameters, "/planner/describe_parameters")
    assert client.wait_for_service(timeout_sec=10.0)
    future = client.call_async(DescribeParameters.Request(names=["model.energy.battery_capacity_wh"]))
    assert spin_until(executor, future.done, 10.0)
    (descriptor,) = future.result().descriptors
    assert descriptor.name == "model.energy.battery_capacity_wh"
    assert "battery capacity" in descriptor.description and "(unit: Wh)" in descriptor.description
    assert descriptor.additional_constraints == "positive"
    (bounds,) = descriptor.floating_point_range
    assert bounds.from_value == 0.0 and bounds.to_value == float("inf")
    assert not descriptor.read_only  # the planner re-plans on a model change
    method = planner.describe_parameters(["planner.method"])[0]
    assert method.additional_constraints == "one of algorithm1, exact"


def test_planner_applies_the_setpoint_period_and_coerces_an_integer(graph):
    from haps_planner.planner_node import PlannerNode

    context, executor, nodes = graph
    nodes.append(planner := PlannerNode(context=context, parameter_overrides=FAST_PLANNER))
    _accepted(planner, "planner.setpoint_check_period_s", 0.5)
    assert planner.setpoint_check_period_s == pytest.approx(0.5)
    _accepted(planner, "model.radar.prf_hz", 1000)  # an integer for a double, as `ros2 param set` types it
    assert planner.get_parameter("model.radar.prf_hz").value == 1000.0
    assert "Min: 0.0" in _refused(planner, "model.energy.battery_capacity_wh", -1.0)  # rclpy's range check
    reason = _refused(planner, "planner.sca_rel_tol", 0.0)  # the open bound (0, inf): the schema's check
    assert reason == "planner.sca_rel_tol: must be positive, got 0.0"
    names = [f.name for f in schema.node_fields("planner")]
    assert not any(d.read_only for d in planner.describe_parameters(names))  # every change re-plans or applies


def test_platform_sim_refuses_read_only_and_applies_base_station_and_consumers(graph):
    from haps_sim.platform_sim_node import PlatformSimNode

    context, _executor, nodes = graph
    nodes.append(sim := PlatformSimNode(context=context))
    reason = _refused(sim, "platform_sim.step_s", 2.0)
    assert "read-only" in reason and "platform_sim.step_s" in reason
    assert "read-only" in _refused(sim, "model.energy.battery_capacity_wh", 900.0)
    assert "read-only" in _refused(sim, "scene.scene_diameter_m", 300.0)
    _accepted(sim, "model.link.base_station_m", [20000, 20000, 0])  # integers for doubles
    assert sim.params.link.base_station_m == (20000.0, 20000.0, 0.0)
    _accepted(sim, "platform_sim.flow_consumers", [])
    assert sim.flow.consumers == ()
    assert "ground/station" in _refused(sim, "platform_sim.flow_consumers", ["ground/station"])


def test_ground_station_refuses_read_only_and_applies_diagnostics_period(graph):
    from ground_station.ground_station_node import GroundStationNode

    context, _executor, nodes = graph
    nodes.append(station := GroundStationNode(context=context))
    assert "read-only" in _refused(station, "ground_station.image_size_px", 512)
    assert "read-only" in _refused(station, "model.radar.prf_hz", 900.0)
    _accepted(station, "ground_station.diagnostics_period_s", 5)
    _accepted(station, "ground_station.max_echo_bytes", 4096)
    assert (station.config.diagnostics_period_s, station.config.max_echo_bytes) == (5.0, 4096)
    assert "Min: 1024" in _refused(station, "ground_station.max_echo_bytes", 10)


def test_read_only_exactly_where_the_schema_names_no_applying_node(graph):
    """Every parameter platform_sim and ground_station declare is read-only unless the schema says the node
    applies a change, the merged ones (scene.clutter_*, ground_station.coherent_image) included: a change the
    node would ignore is refused."""
    from ground_station.ground_station_node import GroundStationNode
    from haps_sim.platform_sim_node import PlatformSimNode

    context, _executor, nodes = graph
    nodes.append(sim := PlatformSimNode(context=context))
    nodes.append(station := GroundStationNode(context=context))
    for node, role in ((sim, "platform_sim"), (station, "ground_station")):
        fields = schema.node_fields(role)
        descriptors = node.describe_parameters([f.name for f in fields])
        wrong = [f.name for f, d in zip(fields, descriptors) if d.read_only == f.is_dynamic(role)]
        assert not wrong, f"{role}: read_only disagrees with the schema's dynamic for {wrong}"
        assert {"scene.clutter_enabled", "scene.clutter_diameter_m"} <= {f.name for f in fields}
    assert "read-only" in _refused(station, "ground_station.coherent_image", False)
    assert "read-only" in _refused(sim, "scene.clutter_enabled", True)
    assert "read-only" in _refused(station, "scene.clutter_cell_m", 1.0)


def test_recorder_refuses_read_only_and_applies_discovery_period(graph, tmp_path):
    from haps_bringup.recorder_node import Recorder

    context, _executor, nodes = graph
    nodes.append(recorder := Recorder(output_path=str(tmp_path / "r.mcap"), context=context))
    assert "read-only" in _refused(recorder, "output_path", str(tmp_path / "other.mcap"))
    _accepted(recorder, "discovery_period_s", 1.5)
    assert recorder.discovery_period_s == pytest.approx(1.5, rel=1e-12)
    assert recorder.get_parameter("exclude_topics").value == ["/rosout", "/parameter_events"]


def test_a_params_file_with_loose_types_is_coerced_and_a_bad_value_named(tmp_path):
    """`1000` for a double and `[]` for a string array (unset in rcl) are taken; a bad value fails naming it."""
    from haps_model.params import ParameterError
    from haps_sim.platform_sim_node import PlatformSimNode

    good = tmp_path / "good.yaml"
    good.write_text(
        "/**:\n  ros__parameters:\n    model:\n      radar: {prf_hz: 1000}\n"
        "    platform_sim: {flow_consumers: [], step_s: 5}\n"
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    platform_sim: {step_s: fast}\n")
    for path, check in ((good, None), (bad, "platform_sim.step_s: expected a number, got 'fast'")):
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain_id(), args=["--ros-args", "--params-file", str(path)])
        try:
            if check is None:
                sim = PlatformSimNode(context=context)
                assert sim.params.radar.prf_hz == 1000.0 and sim.sim_config.step_s == 5.0
                assert sim.get_parameter("model.radar.prf_hz").type_ == Parameter.Type.DOUBLE
                assert sim.flow.consumers == ()
                sim.destroy_node()
            else:
                with pytest.raises(ParameterError, match=check):
                    PlatformSimNode(context=context)
        finally:
            rclpy.try_shutdown(context=context)
