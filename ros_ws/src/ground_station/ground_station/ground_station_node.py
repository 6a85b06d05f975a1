"""The ``ground_station`` node: C8 monitor on /diagnostics, streaming PFA imaging, final image.

Subscribes /downlink/echo (PointCloud2 echo blocks, decoded and validated by haps_interfaces.echo_codec;
a malformed or oversized block is logged with the reason, counted and skipped), /downlink/state (link
telemetry) and /plan/schedule (latched). Publishes /diagnostics (C8 level per slot), each sub-aperture
image as soon as it is formed on /ground_station/subaperture_image and the non-coherent combination on
/ground_station/image (latched) when the CSAR sweep is over or on ``finalize()``.

Images: sensor_msgs/Image 32FC1, magnitude (linear, sqrt(W) echo-amplitude units), header.frame_id 'map';
a square grid of ``ground_station.image_size_px`` pixels of ``ground_station.pixel_spacing_m`` centred on
the map origin, row 0 = north edge (rows run north to south), column 0 = west edge (columns run east).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from haps_interfaces import topics
from haps_interfaces.echo_codec import EchoMessageError, msg_to_block
from haps_interfaces.link_codec import msg_to_link_state
from haps_interfaces.plan_codec import msg_to_schedule
from haps_model.params import from_flat, load_params, to_flat
from haps_sim.echo import scene_from_parameters
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState, PointCloud2
from trajectory_msgs.msg import JointTrajectory

from .c8_monitor import C8Status
from .config import NODE_SECTION, config_from_parameters, default_node_parameters, default_scene
from .station import GroundStation, StationResult

SCENE_KEYS = ("target_east_m", "target_north_m", "target_rcs_m2", "scene_diameter_m")


class GroundStationNode(Node):
    def __init__(self, *, context=None, parameter_overrides=None, node_name: str = "ground_station"):
        super().__init__(node_name, context=context, parameter_overrides=parameter_overrides or [])
        for name, value in to_flat(load_params()).items():
            self.declare_parameter(name, value)
        for key, value in default_scene().items():
            self.declare_parameter(f"scene.{key}", value)
        for key, value in default_node_parameters().items():
            self.declare_parameter(f"{NODE_SECTION}.{key}", value)
        params = from_flat({n: self.get_parameter(n).value for n in to_flat(load_params())}, source="ros parameters")
        scene = scene_from_parameters({k: self.get_parameter(f"scene.{k}").value for k in SCENE_KEYS})
        node_values = {k: self.get_parameter(f"{NODE_SECTION}.{k}").value for k in default_node_parameters()}
        self.config = config_from_parameters(node_values)
        self.station = GroundStation(params, scene, self.config)
        self.diagnostics_pub = self.create_publisher(
            DiagnosticArray, topics.DIAGNOSTICS, topics.QOS[topics.DIAGNOSTICS]
        )
        self.subaperture_pub = self.create_publisher(
            Image, topics.SUBAPERTURE_IMAGE, topics.QOS[topics.SUBAPERTURE_IMAGE]
        )
        self.final_pub = self.create_publisher(Image, topics.FINAL_IMAGE, topics.QOS[topics.FINAL_IMAGE])
        self.create_subscription(PointCloud2, topics.DOWNLINK_ECHO, self._on_echo, topics.QOS[topics.DOWNLINK_ECHO])
        self.create_subscription(JointState, topics.DOWNLINK_STATE, self._on_state, topics.QOS[topics.DOWNLINK_STATE])
        self.create_subscription(JointTrajectory, topics.PLAN_SCHEDULE, self._on_plan, topics.QOS[topics.PLAN_SCHEDULE])
        self._last_diag_s: float | None = None
        self._last_level: int | None = None
        self.subapertures_published = 0
        self.result: StationResult | None = None
        self.blocks_received = 0

    # -------------------------------------------------------------- callbacks
    def _on_plan(self, msg: JointTrajectory) -> None:
        p = self.station.params
        try:
            schedule = msg_to_schedule(msg, p.mission.num_sweeps, p.mission.slot_duration_s, p.energy.battery_initial_j)
            self.station.set_plan(schedule)
        except ValueError as exc:
            self.get_logger().error(f"/plan/schedule rejected: {exc}")
            return
        self.get_logger().info(
            f"plan received: {schedule.num_slots} slots, CSAR window {self.station.sweep_window_s} s"
        )

    def _on_state(self, msg: JointState) -> None:
        stamp = _seconds(msg.header.stamp)
        try:
            status = self.station.on_link_state(msg_to_link_state(msg), stamp)
        except ValueError as exc:
            self.get_logger().error(f"/downlink/state rejected: {exc}")
            return
        period = self.config.diagnostics_period_s
        if self._last_diag_s is None or stamp - self._last_diag_s >= period or status.level != self._last_level:
            self._publish_diagnostics(status, msg.header.stamp)
            self._last_diag_s, self._last_level = stamp, status.level
        if self.result is None and self.station.sweep_over(self.blocks_received):
            self.finalize()

    def _on_echo(self, msg: PointCloud2) -> None:
        self.blocks_received += 1  # accepted or rejected: the mission runner drains until all arrived
        try:
            block, seq, raw_bits = msg_to_block(msg, max_bytes=self.config.max_echo_bytes)
        except EchoMessageError as exc:
            self.station.reject(str(exc))
            self.get_logger().error(f"/downlink/echo block rejected ({self.station.rejected} so far): {exc}")
            return
        for result in self.station.on_block(block, seq, raw_bits, _seconds(msg.header.stamp)):
            self.subaperture_pub.publish(self._image_msg(np.abs(result.image), msg.header.stamp))
            self.subapertures_published += 1
            self.get_logger().info(
                f"sub-aperture {result.index} formed from {result.num_pulses} pulses "
                f"({result.missing_pulses} missing); quality "
                f"{'passes' if all(all(t.checks.values()) for t in result.targets) else 'fails'}"
            )
        if self.result is None and self.station.sweep_over(self.blocks_received):
            self.finalize()

    # ------------------------------------------------------------- outputs
    def finalize(self) -> StationResult:
        """Form the last sub-aperture, combine, publish the final image (latched), write outputs."""
        if self.result is None:
            self.result = self.station.finalize()
            stamp = self.get_clock().now().to_msg()
            if self.station.former.results:
                self.final_pub.publish(self._image_msg(self.result.combined_image, stamp))
            self.get_logger().info(
                f"final image from {len(self.station.former.results)} sub-apertures; "
                f"C8 violations {self.result.c8['violations']}, missing blocks "
                f"{self.result.c8['missing_blocks']}, rejected blocks {self.result.rejected_blocks}"
            )
        else:
            self.station.finalize()  # same images and quality; brings the C8 summary up to date
        return self.result

    def _publish_diagnostics(self, status: C8Status, stamp) -> None:
        array = DiagnosticArray()
        array.header.stamp = stamp
        array.status.append(
            DiagnosticStatus(
                level=bytes([status.level]),
                name=status.name,
                message=status.message,
                hardware_id="downlink",
                values=[KeyValue(key=k, value=v) for k, v in status.values.items()],
            )
        )
        self.diagnostics_pub.publish(array)

    def _image_msg(self, magnitude: np.ndarray, stamp) -> Image:
        image = Image()
        image.header.stamp = stamp
        image.header.frame_id = topics.MAP_FRAME
        image.height, image.width = magnitude.shape
        image.encoding = "32FC1"
        image.is_bigendian = 0
        image.step = 4 * magnitude.shape[1]
        image.data = np.ascontiguousarray(magnitude, dtype="<f4").tobytes()
        return image


def _seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def main(args: Any = None) -> None:
    rclpy.init(args=args)
    node = None
    try:
        node = GroundStationNode()
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            try:
                node.station.finalize()  # outputs to output_dir even when the graph is already gone
            except Exception as exc:  # noqa: BLE001 - report, then still shut down cleanly
                node.get_logger().error(f"finalize failed: {exc}")
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
