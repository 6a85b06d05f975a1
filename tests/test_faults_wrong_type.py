"""Bad input on the graph: a wrong message type on a topic, a malformed plan message."""

from __future__ import annotations

import time

import pytest
from conftest import domain_id

pytestmark = pytest.mark.ros


def _spin(executors, seconds: float, until=lambda: False) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end and not until():
        for executor in executors:
            executor.spin_once(timeout_sec=0.01)


def test_wrong_type_in_the_same_process_is_refused_at_create_publisher(ros_context):
    import rclpy
    from ground_station.ground_station_node import GroundStationNode
    from std_msgs.msg import String

    station = GroundStationNode(context=ros_context)
    other = rclpy.create_node("wrong_type_talker", context=ros_context)
    try:
        with pytest.raises(Exception, match="incompatible type std_msgs::msg::dds_::String_") as err:
            other.create_publisher(String, "/downlink/echo", 10)
        assert type(err.value).__name__ == "RCLError"
    finally:
        other.destroy_node()
        station.destroy_node()


def test_wrong_type_from_another_participant_is_never_delivered(ros_context, tmp_path):
    import rclpy
    from ground_station.ground_station_node import GroundStationNode
    from haps_bringup.recorder_node import Recorder
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String

    station = GroundStationNode(context=ros_context)
    foreign_context = Context()
    rclpy.init(context=foreign_context, domain_id=domain_id())
    talker = rclpy.create_node("wrong_type_talker", context=foreign_context)
    recorder = None
    try:
        pub = talker.create_publisher(String, "/downlink/echo", 10)
        ex1, ex2 = SingleThreadedExecutor(context=ros_context), SingleThreadedExecutor(context=foreign_context)
        ex1.add_node(station)
        ex2.add_node(talker)
        types = {}
        for _ in range(100):
            pub.publish(String(data="not an echo block"))
            _spin([ex1, ex2], 0.03)
            types = dict(station.get_topic_names_and_types())
            if len(types.get("/downlink/echo", [])) == 2:
                break
        _spin([ex1, ex2], 0.5)
        # DDS matches readers and writers by type: nothing is delivered, no callback, no event (rmw_fastrtps).
        assert station.blocks_received == 0 and station.station.rejected == 0
        assert sorted(types["/downlink/echo"]) == ["sensor_msgs/msg/PointCloud2", "std_msgs/msg/String"]
        # A recorder that discovers the topic now refuses it with a warning.
        recorder = Recorder(
            output_path=str(tmp_path / "wrong_type.mcap"), topics=["/downlink/echo"], context=ros_context
        )
        assert "/downlink/echo" in recorder.refused_topics and "/downlink/echo" not in recorder.recorded_topics
    finally:
        if recorder is not None:
            recorder.destroy_node()
        talker.destroy_node()
        station.destroy_node()
        rclpy.shutdown(context=foreign_context)


def test_malformed_plan_rejected_by_the_ground_station_naming_the_columns(ros_context, capfd):
    from builtin_interfaces.msg import Time
    from ground_station.ground_station_node import GroundStationNode
    from haps_interfaces import topics
    from haps_interfaces.plan_codec import schedule_to_msg
    from rclpy.executors import SingleThreadedExecutor
    from test_sim_helpers import default_plan
    from trajectory_msgs.msg import JointTrajectory

    _, schedule = default_plan()
    station = GroundStationNode(context=ros_context)
    peer = __import__("rclpy").create_node("bad_planner", context=ros_context)
    try:
        pub = peer.create_publisher(JointTrajectory, topics.PLAN_SCHEDULE, topics.QOS[topics.PLAN_SCHEDULE])
        msg = schedule_to_msg(schedule, Time(sec=1))
        msg.joint_names[2] = "altitude"
        pub.publish(msg)
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(station)
        executor.add_node(peer)
        _spin([executor], 3.0, until=lambda: station.station.sweep_window_s is not None)
        assert station.station.sweep_window_s is None  # the plan was not taken
        err = capfd.readouterr().err
        assert "plan/schedule rejected: plan columns ['x_m', 'y_m', 'altitude'," in err
    finally:
        peer.destroy_node()
        station.destroy_node()
