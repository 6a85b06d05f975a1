"""The ground_station node in-process: echo blocks + link states in, /diagnostics and images out."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from ground_station.config import default_scene
from ground_station.ground_station_node import GroundStationNode
from haps_interfaces import topics
from haps_interfaces.echo_codec import block_to_msg
from haps_interfaces.link_codec import LINK_STATE_NAMES, link_state_to_msg
from haps_interfaces.stamps import seconds_to_time
from haps_model.scene import scene_from_parameters
from haps_sim.echo import EchoSynthesizer
from haps_sim.synthetic import Circle, arc_blocks
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from ros_helpers import spin_until
from sensor_msgs.msg import Image, JointState, PointCloud2, PointField

pytestmark = pytest.mark.ros


def _link_state(slot: int, capacity: float, required: float, stamp_s: float) -> JointState:
    """A /downlink/state message through the simulator's encoder (haps_interfaces.link_codec)."""
    state = dict.fromkeys(LINK_STATE_NAMES, 0.0) | {
        "slot": float(slot),
        "capacity_bps": capacity,
        "required_bps": required,
        "distance_m": 3e4,
        "p_com_w": 1.0,
    }
    return link_state_to_msg(state, seconds_to_time(stamp_s))


def test_node_monitors_c8_and_forms_subaperture(ros_context, model_params, tmp_path):
    scene = scene_from_parameters(default_scene())
    circle = Circle.csar(model_params, 22000.0, 2600.0)
    blocks = arc_blocks(EchoSynthesizer(model_params.radar, scene), circle, 9.0, 12.5, 3.0, pulses_per_block=64)
    overrides = [
        Parameter("ground_station.image_size_px", value=400),
        Parameter("ground_station.pixel_spacing_m", value=0.45),
        Parameter("ground_station.output_dir", value=str(tmp_path)),
        Parameter("ground_station.diagnostics_period_s", value=0.0),
    ]
    node = GroundStationNode(context=ros_context, parameter_overrides=overrides)
    peer = __import__("rclpy").create_node("gs_test_peer", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(peer)
    diagnostics, images, finals = [], [], []
    peer.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, diagnostics.append, topics.QOS[topics.DIAGNOSTICS])
    peer.create_subscription(Image, topics.SUBAPERTURE_IMAGE, images.append, topics.QOS[topics.SUBAPERTURE_IMAGE])
    peer.create_subscription(Image, topics.MULTILOOK_IMAGE, finals.append, topics.QOS[topics.MULTILOOK_IMAGE])
    echo_pub = peer.create_publisher(PointCloud2, topics.DOWNLINK_ECHO, topics.QOS[topics.DOWNLINK_ECHO])
    state_pub = peer.create_publisher(JointState, topics.DOWNLINK_STATE, topics.QOS[topics.DOWNLINK_STATE])

    try:
        assert spin_until(
            executor,
            lambda: (
                echo_pub.get_subscription_count() > 0
                and state_pub.get_subscription_count() > 0
                and peer.count_publishers(topics.DIAGNOSTICS) > 0
            ),
            10.0,
        )
        spin_until(executor, lambda: False, 0.3)  # let discovery settle for the subscriptions of the peer
        required = 3.2e7
        state_pub.publish(_link_state(1, 1.5 * required, required, 10.0))
        state_pub.publish(_link_state(2, 0.8 * required, required, 30.0))  # forced C8 violation
        assert spin_until(executor, lambda: len(diagnostics) >= 2, 30.0)
        levels = [d.status[0].level for d in diagnostics]
        assert levels[:2] == [b"\x00", b"\x02"]
        assert "C8 violated" in diagnostics[1].status[0].message

        bad = block_to_msg(blocks[0], 0, 1e6, seconds_to_time(11.0))
        bad.fields[2] = PointField(name="y", offset=16, datatype=PointField.FLOAT64, count=1)
        echo_pub.publish(bad)  # malformed: rejected and counted, node keeps going
        for seq, block in enumerate(blocks):
            echo_pub.publish(block_to_msg(block, seq, 1e6, seconds_to_time(float(block.t_s[-1]))))
        assert spin_until(
            executor, lambda: len(images) >= 1 and node.station.monitor.blocks_received == len(blocks), 60.0
        )
        assert node.station.rejected == 1 and "fields" in node.station.rejections[0]
        image = images[0]
        assert image.encoding == "32FC1" and image.header.frame_id == "map" and image.height == image.width == 400
        magnitude = np.frombuffer(bytes(image.data), dtype="<f4").reshape(400, 400)
        assert np.isfinite(magnitude).all() and magnitude.max() > 0
        # the brightest pixel is a lattice target (row 0 north, col 0 west)
        row, col = np.unravel_index(np.argmax(magnitude), magnitude.shape)
        east, north = (col - 199.5) * 0.45, (199.5 - row) * 0.45
        assert np.min(np.hypot(scene.positions_m[:, 0] - east, scene.positions_m[:, 1] - north)) < 2.0

        result = node.finalize()
        assert spin_until(executor, lambda: len(finals) == 1, 10.0)
        assert result.c8["violations"] == 1 and result.c8["slots_in_violation"] == [2]
        assert result.rejected_blocks == 1 and result.quality["subapertures_formed"] == 1
        assert (tmp_path / "quality.json").exists() and (tmp_path / "final_image.png").exists()
        assert node.finalize() is result
    finally:
        executor.shutdown()
        node.destroy_node()
        peer.destroy_node()


def _magnitude(msg: Image) -> np.ndarray:
    return np.frombuffer(bytes(msg.data), dtype="<f4").reshape(msg.height, msg.width)


def test_node_publishes_every_subaperture_and_the_coherent_image(ros_context, model_params, tmp_path):
    """Three sub-apertures, the last formed only at finalize: all three on the topic, the coherent image so
    far after each on ground_station/image (the last one the full product on disk, reduced to the map grid
    by the max over each pixel's fine pixels), the multi-look once, and the complex products on disk with
    their geometry."""
    from ground_station.products import read_complex

    scene = scene_from_parameters(default_scene())
    circle = Circle.csar(model_params, 22000.0, 2600.0)
    blocks = arc_blocks(EchoSynthesizer(model_params.radar, scene), circle, 0.0, 30.0, 3.0, pulses_per_block=256)
    overrides = [
        Parameter("ground_station.image_size_px", value=200),
        Parameter("ground_station.pixel_spacing_m", value=0.9),
        Parameter("ground_station.output_dir", value=str(tmp_path)),
    ]
    node = GroundStationNode(context=ros_context, parameter_overrides=overrides)
    peer = __import__("rclpy").create_node("gs_test_peer_coherent", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(peer)
    images, coherent_images, multilooks = [], [], []
    peer.create_subscription(Image, topics.SUBAPERTURE_IMAGE, images.append, topics.QOS[topics.SUBAPERTURE_IMAGE])
    peer.create_subscription(Image, topics.IMAGE, coherent_images.append, topics.QOS[topics.IMAGE])
    peer.create_subscription(Image, topics.MULTILOOK_IMAGE, multilooks.append, topics.QOS[topics.MULTILOOK_IMAGE])
    echo_pub = peer.create_publisher(PointCloud2, topics.DOWNLINK_ECHO, topics.QOS[topics.DOWNLINK_ECHO])
    try:
        assert spin_until(executor, lambda: echo_pub.get_subscription_count() > 0, 10.0)
        spin_until(executor, lambda: False, 0.3)
        for seq, block in enumerate(blocks):
            echo_pub.publish(block_to_msg(block, seq, 1e6, seconds_to_time(float(block.t_s[-1]))))
        assert spin_until(executor, lambda: node.station.monitor.blocks_received == len(blocks), 60.0)
        result = node.finalize()
        formed = result.quality["subapertures_formed"]
        assert formed == 3
        spin_until(executor, lambda: len(images) >= formed and len(coherent_images) >= formed and multilooks, 20.0)
        spin_until(executor, lambda: False, 0.3)  # nothing more arrives
        assert (len(images), len(coherent_images), len(multilooks)) == (formed, formed, 1)
        assert node.subapertures_published == node.images_published == formed
        last = _magnitude(coherent_images[-1])
        assert coherent_images[-1].header.frame_id == "map" and coherent_images[-1].encoding == "32FC1"
        np.testing.assert_array_equal(last, node.station.former.coherent.display())
        np.testing.assert_array_equal(_magnitude(multilooks[0]), result.combined_image.astype("<f4"))
        for j in range(formed):
            for name in (f"subaperture_{j:03d}.npy", f"sector_{j:03d}.npy"):
                array, geometry = read_complex(tmp_path / "subapertures" / name)
                assert array.shape == (200, 200) and geometry["pixel_spacing_m"] == 0.9 and geometry["index"] == j
        array, geometry = read_complex(tmp_path / "coherent_image.npy")
        factor = geometry["factor"]
        assert array.shape == (200 * factor, 200 * factor) and geometry["pixel_spacing_m"] == pytest.approx(
            0.9 / factor
        )
        # the last image message is the coherent product on disk, shown on the map grid (max over each pixel's
        # factor x factor fine pixels, docs/imaging.md); the earlier ones are partial sums, not the product
        on_grid = np.abs(array).reshape(200, factor, 200, factor).max(axis=(1, 3))
        np.testing.assert_array_equal(last, on_grid)
        assert not np.array_equal(_magnitude(coherent_images[0]), on_grid)
        assert geometry["report"]["subapertures"] == [0, 1, 2] and not geometry["report"]["full_circle"]
        assert (tmp_path / "coherent_image.png").exists() and (tmp_path / "subapertures.json").exists()
        # every product under its one listed name (the process runner lists them from that table), and
        # quality.json written last: the runner takes its existence for "the products are complete"
        from ground_station.station import OUTPUT_FILES

        assert {key: Path(path).name for key, path in result.outputs.items()} == OUTPUT_FILES
        written_ns = {key: Path(path).stat().st_mtime_ns for key, path in result.outputs.items()}
        assert written_ns["quality_json"] == max(written_ns.values())
        assert not list(tmp_path.glob("*.partial"))
    finally:
        executor.shutdown()
        node.destroy_node()
        peer.destroy_node()


def test_c8_follows_the_plan_the_simulator_flies(ros_context, model_params, tmp_path):
    """plan/schedule until platform_sim/plan arrives; from then on a new plan/schedule (a re-plan the simulator
    may not fly whole) does not change the monitor's D_min, the simulator's next plan in force does."""
    from haps_interfaces.plan_codec import schedule_to_msg
    from haps_model import build_schedule, radar
    from trajectory_msgs.msg import JointTrajectory

    overrides = [Parameter("ground_station.output_dir", value=str(tmp_path))]
    node = GroundStationNode(context=ros_context, parameter_overrides=overrides)
    peer = __import__("rclpy").create_node("gs_plan_peer", context=ros_context)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    executor.add_node(peer)
    planner_pub = peer.create_publisher(JointTrajectory, topics.PLAN_SCHEDULE, topics.QOS[topics.PLAN_SCHEDULE])
    sim_pub = peer.create_publisher(JointTrajectory, topics.PLAN_IN_FORCE, topics.QOS[topics.PLAN_IN_FORCE])
    plans = {z3: build_schedule(model_params, [20000.0, 25000.0, z3], 152) for z3 in (28000.0, 29000.0, 30000.0)}

    def publish_and_wait(pub, z3):
        applied = node.plans_applied
        pub.publish(schedule_to_msg(plans[z3], seconds_to_time(0.0)))
        spin_until(executor, lambda: node.plans_applied > applied or node.plans_applied == applied + 0.5, 2.0)

    def judged_altitude_m():
        required = node.station.monitor.required_by_slot[-1]
        candidates = {z3: float(radar.raw_data_rate_bps(model_params.radar, z3)) for z3 in plans}
        return min(candidates, key=lambda z3: abs(candidates[z3] - required))

    try:
        publish_and_wait(planner_pub, 28000.0)
        assert (node.plans_applied, judged_altitude_m()) == (1, 28000.0)
        publish_and_wait(sim_pub, 29000.0)
        assert (node.plans_applied, judged_altitude_m()) == (2, 29000.0)
        publish_and_wait(planner_pub, 30000.0)  # the planner's re-plan: not applied, the simulator decides
        assert (node.plans_applied, judged_altitude_m()) == (2, 29000.0)
        publish_and_wait(sim_pub, 30000.0)
        assert (node.plans_applied, judged_altitude_m()) == (3, 30000.0)
    finally:
        executor.shutdown()
        node.destroy_node()
        peer.destroy_node()
