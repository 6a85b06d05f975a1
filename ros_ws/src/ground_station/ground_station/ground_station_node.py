"""The ``ground_station`` node: C8 monitor on /diagnostics, streaming PFA imaging, the CSAR images.

Subscribes downlink/echo (PointCloud2 echo blocks, decoded and validated by haps_interfaces.echo_codec;
a malformed or oversized block is logged with the reason, counted and skipped), downlink/state (link
telemetry), plan/schedule (latched: the plan until the simulator's arrives), platform_sim/plan (the plan the
simulator flies, after every in-flight adoption: C8 follows it) and clock. Publishes diagnostics (C8 level
per slot) and three image topics, one per product:

* ground_station/subaperture_image: each sub-aperture image as soon as it is formed;
* ground_station/image: the CSAR image so far, one message per sub-aperture formed: the coherent image of
  the sub-apertures added so far (the resolution sharpens as the circle is flown), or, with
  ``ground_station.coherent_image`` false, the running non-coherent multi-look of those formed so far (the
  station's one combination, ``ImageFormer.combined_magnitude``). Its last message is the final product:
  the full coherent image, or the full multi-look (then equal to ground_station/multilook_image). A
  sub-aperture the coherent thread fails to add publishes nothing here (quality.json coherent_errors);
* ground_station/multilook_image: the final non-coherent multi-look (latched, once) when the CSAR sweep is
  over or on ``finalize()``, after the last ground_station/image message.

Threads: the executor thread only decodes, does the link accounting (cheap) and queues each block; one
worker thread images the queue (range compression, PFA, the final combination and the output files), so
a sub-aperture that takes a second never holds up the link telemetry. The node acknowledges on flow/ack
(haps_interfaces.flow) the sim time up to which both threads are done, so the simulator never outruns it.

Images: sensor_msgs/Image 32FC1, magnitude (linear, sqrt(W) echo-amplitude units), header.frame_id 'map';
a square grid of ``ground_station.image_size_px`` pixels of ``ground_station.pixel_spacing_m`` centred on
the map origin, row 0 = north edge (rows run north to south), column 0 = west edge (columns run east).
The coherent image is shown on the same map grid, each pixel the largest magnitude of its factor x factor
pixels of the fine coherent grid (every peak kept); the complex images go to files (docs/imaging.md).
"""

from __future__ import annotations

import math
import queue
import threading
from collections import deque
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from haps_interfaces import topics
from haps_interfaces.echo_codec import EchoMessageError, msg_to_blocks
from haps_interfaces.environment import run_node
from haps_interfaces.flow import FlowAcknowledger
from haps_interfaces.ledger import PublicationLedger, log_info
from haps_interfaces.link_codec import msg_to_link_state
from haps_interfaces.parameters import declare_parameters, parameter_values
from haps_interfaces.plan_codec import msg_to_schedule
from haps_interfaces.stamps import seconds_to_time, time_to_seconds
from haps_model import schema
from haps_model.coverage import CSAR_GATE
from haps_model.params import ParameterError, from_flat
from haps_model.scene import scene_from_parameters
from haps_model.transitions import slot_start_times_s
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Image, JointState, PointCloud2
from trajectory_msgs.msg import JointTrajectory

from . import quality
from .c8_monitor import C8Status
from .config import NODE_SECTION, GroundStationConfig, config_from_parameters
from .ring_station import RingStation
from .station import GroundStation, StationResult

_FINALIZE = object()  # the worker's job that forms the final products (last sub-aperture, multi-look)
_WRITE = object()  # then the products on disk, with the flow released (the simulator flies on meanwhile)
_RING_FINALIZE = object()  # the CTSSAR products once the mission's last echo block is in
_STOP = object()
LOG_THROTTLE_S = 5.0


class GroundStationNode(Node):
    def __init__(
        self,
        *,
        context=None,
        parameter_overrides=None,
        node_name: str = "ground_station",
        cli_args: list[str] | None = None,
    ):
        super().__init__(
            node_name,
            context=context,
            parameter_overrides=parameter_overrides or [],
            cli_args=[*topics.node_arguments()["cli_args"], *(cli_args or [])],
        )
        values = declare_parameters(self, NODE_SECTION)  # read-only but for the two applied in _apply_parameters
        params = from_flat(values, source="ros parameters")
        scene = scene_from_parameters(schema.subtree(values, "scene"))
        self.config = config_from_parameters(schema.subtree(values, NODE_SECTION))
        self.station = GroundStation(params, scene, self.config)
        self.station.start_coherent_worker(self._publish_coherent)
        self.ring = RingStation.from_config(params, schema.subtree(values, "scene"), self.config)
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._lock = threading.Lock()  # the queue's stamps; the station has locks of its own
        self._jobs: queue.Queue = queue.Queue()
        self._outstanding: deque[float] = deque()  # stamps of the queued blocks, oldest first
        self._clock_s = 0.0  # the latest /clock taken
        self._state_s = 0.0  # the latest downlink/state taken
        self._mission_end_s = math.inf  # the plan's last slot end: its telemetry closes the stream
        self.ledger = PublicationLedger(self)
        self.diagnostics_pub = self.ledger.publisher(
            DiagnosticArray, topics.DIAGNOSTICS, topics.QOS[topics.DIAGNOSTICS]
        )
        self.subaperture_pub = self.ledger.publisher(
            Image, topics.SUBAPERTURE_IMAGE, topics.QOS[topics.SUBAPERTURE_IMAGE]
        )
        self.image_pub = self.ledger.publisher(Image, topics.IMAGE, topics.QOS[topics.IMAGE])
        self.multilook_pub = self.ledger.publisher(Image, topics.MULTILOOK_IMAGE, topics.QOS[topics.MULTILOOK_IMAGE])
        self.ring_tile_pub = self.ledger.publisher(Image, topics.RING_TILE_IMAGE, topics.QOS[topics.RING_TILE_IMAGE])
        self._sweeps_reported = 0  # per-sweep streamed C8 statuses published so far
        self._sweep_lock = threading.Lock()
        self._ring_expected_blocks: int | None = None  # generated - dropped by the mission's last telemetry
        self._ring_finalize_queued = False
        self.ring_tiles_published = 0
        self._plan_in_force_seen = False  # once the simulator says which plan it flies, C8 follows that one
        self.plans_applied = 0
        self._subs = [
            self.create_subscription(
                PointCloud2, topics.DOWNLINK_ECHO, self._on_echo, topics.QOS[topics.DOWNLINK_ECHO]
            ),
            self.create_subscription(
                JointState, topics.DOWNLINK_STATE, self._on_state, topics.QOS[topics.DOWNLINK_STATE]
            ),
            self.create_subscription(
                JointTrajectory, topics.PLAN_SCHEDULE, self._on_plan, topics.QOS[topics.PLAN_SCHEDULE]
            ),
        ]
        # not a readiness condition: a replayed recording from before this topic existed has no such publisher
        self.create_subscription(
            JointTrajectory, topics.PLAN_IN_FORCE, self._on_plan_in_force, topics.QOS[topics.PLAN_IN_FORCE]
        )
        self.create_subscription(ClockMsg, topics.CLOCK, self._on_clock, topics.QOS[topics.CLOCK])
        # the flown positions for the footprint (not a readiness condition: the map covers what was seen)
        self.create_subscription(Odometry, topics.ODOM, self._on_odom, topics.QOS[topics.ODOM])
        self.flow = FlowAcknowledger(self, ready=self._ready)
        self._last_diag_s: float | None = None
        self._last_level: int | None = None
        self.subapertures_published = 0
        self.images_published = 0  # on ground_station/image (coherent or running multi-look)
        self.result: StationResult | None = None
        self.blocks_received = 0
        self._finalize_queued = False
        self._closing = False  # the graph is gone (Ctrl-C): image what is queued, write files, publish nothing
        self._worker = threading.Thread(target=self._work, name="ground-station-imaging", daemon=True)
        self._worker.start()

    # -------------------------------------------------------------- parameters
    def _config(self, changes=()) -> GroundStationConfig:
        values = schema.subtree(parameter_values(self, NODE_SECTION), NODE_SECTION)
        values.update(schema.subtree({p.name: p.value for p in changes}, NODE_SECTION))
        return config_from_parameters(values)

    def _check_parameters(self, parameters) -> SetParametersResult:
        """ground_station.diagnostics_period_s and max_echo_bytes may change (the schema checks each value)."""
        try:
            self._config(parameters)
        except ParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters) -> None:
        """Read at every /downlink/state and /downlink/echo: the new values apply from the next message."""
        if any(p.name.startswith(NODE_SECTION + ".") for p in parameters):
            self.config = self._config()
            self.get_logger().info(
                f"diagnostics every {self.config.diagnostics_period_s} s, echo messages up to "
                f"{self.config.max_echo_bytes} bytes"
            )

    @property
    def has_plan(self) -> bool:
        """True once the latched plan is in (the imaging window is known)."""
        return self.station.sweep_window_s is not None

    @property
    def last_block_seq(self) -> int | None:
        """Sequence number of the last echo block received (None before the first)."""
        return self.station.monitor.last_seq

    # -------------------------------------------------------------- flow control
    def _ready(self) -> bool:
        """Hello only with the plan in and a publisher matched on every subscribed stream."""
        return self.has_plan and all(s.get_publisher_count() > 0 for s in self._subs)

    def _handled_s(self) -> float:
        """Sim time up to which every message taken is handled (the worker's queue included). The mission's
        end is acknowledged only with its last telemetry taken, so the sim cannot exit before it is handled."""
        with self._lock:
            handled = min(self._clock_s, self._outstanding[0] - 1e-6) if self._outstanding else self._clock_s
        if handled >= self._mission_end_s - 1e-6 > self._state_s:
            handled = min(handled, self._state_s)
        return handled

    def _on_clock(self, msg: ClockMsg) -> None:
        self._clock_s = max(self._clock_s, time_to_seconds(msg.clock))
        self.flow.ack(self._handled_s())

    # -------------------------------------------------------------- callbacks
    def _on_plan(self, msg: JointTrajectory) -> None:
        """plan/schedule: the plan until the simulator says which one it flies (then its re-plans wait for that)."""
        if self._plan_in_force_seen:
            self.get_logger().info("plan/schedule: a new plan; C8 follows platform_sim/plan, the one flown")
            return
        self._set_plan(msg, "plan/schedule")

    def _on_plan_in_force(self, msg: JointTrajectory) -> None:
        """platform_sim/plan: the plan the simulator flies (its first one, then after every in-flight adoption)."""
        self._plan_in_force_seen = True
        self._set_plan(msg, "platform_sim/plan")

    def _set_plan(self, msg: JointTrajectory, topic: str) -> None:
        p = self.station.params
        try:
            schedule = msg_to_schedule(msg, p.mission.num_sweeps, p.mission.slot_duration_s, p.energy.battery_initial_j)
            self.station.set_plan(schedule)
            self.ring.set_plan(schedule)
            starts = slot_start_times_s(p, schedule)
            self._mission_end_s = float(starts[-1] + schedule.slot_duration_s)
        except ValueError as exc:
            self.get_logger().error(f"{topic} rejected: {exc}")
            return
        self.plans_applied += 1
        self.get_logger().info(
            f"plan received on {topic}: {schedule.num_slots} slots, CSAR window {self.station.sweep_window_s} s"
        )

    def _on_state(self, msg: JointState) -> None:
        stamp = time_to_seconds(msg.header.stamp)
        self._state_s = max(self._state_s, stamp)
        try:
            status = self.station.on_link_state(msg_to_link_state(msg), stamp)
        except ValueError as exc:
            self.get_logger().error(f"downlink/state rejected: {exc}", throttle_duration_sec=LOG_THROTTLE_S)
        else:
            period = self.config.diagnostics_period_s
            if self._last_diag_s is None or stamp - self._last_diag_s >= period or status.level != self._last_level:
                self._publish_diagnostics(status, msg.header.stamp)
                self._last_diag_s, self._last_level = stamp, status.level
            self._publish_sweep_statuses(msg.header.stamp)
            if self._ring_expected_blocks is None and stamp >= self._mission_end_s - 1e-6:
                values = msg_to_link_state(msg)
                generated, dropped = values.get("generated_blocks"), values.get("dropped_blocks", 0.0)
                if generated is not None:  # else: the products wait for finalize() or shutdown
                    self._ring_expected_blocks = int(round(generated - dropped))
            self._finalize_if_over()
        self.flow.ack(self._handled_s())

    def _on_echo(self, msg: PointCloud2) -> None:
        self.blocks_received += 1  # accepted or rejected: the sweep is over once all generated ones arrived
        try:
            blocks, seq, block_bits = msg_to_blocks(msg, max_bytes=self.config.max_echo_bytes)
        except EchoMessageError as exc:
            self.station.reject(str(exc))
            count = self.station.rejected
            self.get_logger().error(
                f"downlink/echo block rejected ({count} so far): {exc}", throttle_duration_sec=LOG_THROTTLE_S
            )
            self._finalize_if_over()
            return
        stamp_s = time_to_seconds(msg.header.stamp)
        self.station.account_message(blocks, seq, block_bits, stamp_s)
        csar = next((b for b in blocks if b.gate == CSAR_GATE), None)
        tiles = [b for b in blocks if b.gate != CSAR_GATE]
        with self._lock:  # every message: the ring former closes the passes that ended before it
            self._outstanding.append(stamp_s)
        self._jobs.put((csar, tiles, seq, block_bits, stamp_s))
        self._finalize_if_over()

    def _on_odom(self, msg: Odometry) -> None:
        position = msg.pose.pose.position
        self.ring.on_odom(time_to_seconds(msg.header.stamp), (position.x, position.y, position.z))

    def _finalize_if_over(self) -> None:
        if not self._finalize_queued and self.station.sweep_over(self.blocks_received):
            self._finalize_queued = True
            with self._lock:  # held in the acknowledgement until the final images are out
                self._outstanding.append(self._clock_s)
            self._jobs.put(_FINALIZE)
        expected = self._ring_expected_blocks
        # blocks accounted on the link (decoded: an injected malformed message does not count as the simulator's)
        accounted = self.station.monitor.blocks_received
        if not self._ring_finalize_queued and expected is not None and accounted >= expected:
            self._ring_finalize_queued = True  # after every queued block: the worker takes jobs in order
            with self._lock:
                self._outstanding.append(self._clock_s)
            self._jobs.put(_RING_FINALIZE)

    # -------------------------------------------------------------- worker
    def _work(self) -> None:
        while (job := self._jobs.get()) is not _STOP:
            try:
                if job is _FINALIZE:
                    with self._lock:
                        trigger_s = self._outstanding[0]
                    self.finalize(stamp=seconds_to_time(trigger_s), write_outputs=False)
                    self._jobs.put(_WRITE)
                elif job is _WRITE:
                    self.result = self.station.finalize()
                elif job is _RING_FINALIZE:
                    self._finalize_ring()
                else:
                    self._image(*job)
            except Exception as exc:  # noqa: BLE001 - one bad job must not end imaging; say what it was
                self.get_logger().error(
                    f"imaging failed: {type(exc).__name__}: {exc}", throttle_duration_sec=LOG_THROTTLE_S
                )
            finally:
                with self._lock:
                    if job is not _WRITE:  # the only job not held in the acknowledgement
                        self._outstanding.popleft()
                self._jobs.task_done()
                self.flow.ack(self._handled_s())
        self._jobs.task_done()

    def _image(self, csar, tiles, seq: int, block_bits: float, stamp_s: float) -> None:
        if csar is not None:
            results = self.station.image_block(csar, seq, block_bits, stamp_s)
            self._publish_subapertures(results, seconds_to_time(stamp_s))
        self._ring_blocks(tiles, stamp_s)

    def _ring_blocks(self, tiles, stamp_s: float) -> None:
        """Tile gates of one message to the ring former, then its time (a delivery stamp is never earlier than
        the data it carries): publish the tiles whose pass is over."""
        formed = []
        for block in tiles:
            try:
                formed += self.ring.ingest(block)
            except ValueError as exc:
                self.station.reject(f"echo gate {block.gate}: {exc}")
        formed += self.ring.note_time(stamp_s)
        self._publish_tiles(formed, seconds_to_time(stamp_s))

    def _publish_tiles(self, results, stamp) -> None:
        for result in results:
            if result.image is not None and not self._closing:
                image = self._image_msg(np.abs(result.image), stamp)
                image.header.frame_id = f"ring_tile_{result.gate}"
                self.ring_tile_pub.publish(image)
                self.ring_tiles_published += 1
            verdict = "passes" if result.passed else f"fails ({'; '.join(result.reasons)[:200]})"
            log_info(self, f"ring tile {result.gate} at {np.round(result.centre_m[:2]).tolist()} m: {verdict}")

    def _finalize_ring(self) -> dict:
        """The tiles left, the flown footprint, the CTSSAR products (once; later calls return the report)."""
        if self.ring.report is not None:
            return self.ring.report
        if self._ring_finalize_queued:  # the mission's last block is in (not a Ctrl-C before it)
            self.station.mark_stream_complete()
            if self.result is not None:
                self.result = self.station.finalize()  # the C8 summary with every sweep (quality.json rewritten)
        report, formed = self.ring.finalize()
        stamp = seconds_to_time(self._clock_s)
        self._publish_tiles(formed, stamp)
        self._publish_sweep_statuses(stamp)
        coverage = report.get("coverage", {})
        log_info(
            self,
            f"CTSSAR: {report['tiles'].get('tiles_passing')} of {report['tiles'].get('tiles_formed')} ring tiles pass; "
            f"flown coverage {coverage.get('measured_km2')} km^2 (plan {coverage.get('plan_km2')})",
        )
        return report

    def _publish_sweep_statuses(self, stamp) -> None:
        """Each sweep's streamed C8 check on /diagnostics, once, when it is over (executor and worker both call)."""
        if self._closing:
            return
        with self._sweep_lock:
            for status in self.station.sweep_statuses(self._sweeps_reported):
                self._publish_diagnostics(status, stamp)
                self._sweeps_reported += 1

    def _publish_subapertures(self, results, stamp) -> None:
        for result in results:
            if not self._closing:
                self.subaperture_pub.publish(self._image_msg(np.abs(result.image), stamp))
                self.subapertures_published += 1
                if result.multilook is not None:  # coherent image off: the multi-look so far is the image
                    self.image_pub.publish(self._image_msg(result.multilook, stamp))
                    self.images_published += 1
            passes = quality.all_pass(result.targets)
            log_info(
                self,
                f"sub-aperture {result.index} formed from {result.num_pulses} pulses "
                f"({result.missing_pulses} missing); quality {'passes' if passes else 'fails'}",
            )

    def _publish_coherent(self, sectors) -> None:
        """From the station's coherent thread: the coherent image with the sub-apertures just added, on
        ground_station/image (``finalize`` waits for this thread, so the last one precedes the multi-look)."""
        coherent = self.station.former.coherent
        if self._closing or coherent is None:
            return
        display = coherent.display()
        assert display is not None  # a sub-aperture was added
        self.image_pub.publish(self._image_msg(display, seconds_to_time(self._clock_s)))
        self.images_published += 1
        log_info(self, f"coherent image: {coherent.count} sub-apertures (last {sectors[-1].index})")

    def wait_idle(self, timeout_s: float = 60.0) -> bool:
        """Until the worker has imaged every queued block (tests, the in-process runner)."""
        done = threading.Event()

        def wait() -> None:
            self._jobs.join()
            done.set()

        waiter = threading.Thread(target=wait, daemon=True)
        waiter.start()
        return done.wait(timeout_s)

    # ------------------------------------------------------------- outputs
    def finalize(self, stamp=None, write_outputs: bool = True) -> StationResult:
        """Form the last sub-aperture, combine, publish the multi-look image (latched), write outputs.

        Called from the worker when the sweep is over (the outputs then follow as a job of their own, so the
        flow acknowledgement waits for the images only); called directly (the runner, shutdown) it first
        waits for the worker to image and write what is queued."""
        if threading.current_thread() is not self._worker:
            self.wait_idle()
        if stamp is None:  # the worker stamps the final products with the sweep's end
            stamp = self.get_clock().now().to_msg() if self.context.ok() else seconds_to_time(self._clock_s)
        if self.result is None:  # the last sub-aperture is published like every other
            self._publish_subapertures(self.station.flush(), stamp)
        first = self.result is None
        if write_outputs and threading.current_thread() is not self._worker:
            self.station.mark_stream_complete()  # the runner calls this once the last blocks are in
        self.result = self.station.finalize(write_outputs)  # later calls bring the C8 summary up to date
        if write_outputs:
            self.result.ctssar = self._finalize_ring()
        if first:
            if self.station.former.results and not self._closing:
                self.multilook_pub.publish(self._image_msg(self.result.combined_image, stamp))
            log_info(
                self,
                f"multi-look image from {len(self.station.former.results)} sub-apertures; "
                f"C8 violations {self.result.c8['violations']}, missing blocks "
                f"{self.result.c8['missing_blocks']}, rejected blocks {self.result.rejected_blocks}",
            )
        return self.result

    def shutdown(self) -> None:
        """Stop the worker after the queued blocks and write what has arrived (Ctrl-C, SIGTERM, end)."""
        self._closing = not self.context.ok()
        self._stop_worker()
        self.result = self.station.finalize()
        self.result.ctssar = self._finalize_ring()

    def _stop_worker(self) -> None:
        """The worker images what is queued, then ends."""
        if self._worker.is_alive():
            self._jobs.put(_STOP)
            self._worker.join(timeout=60.0)

    def destroy_node(self) -> None:
        self._stop_worker()
        self.station.close()
        self.flow.close()
        super().destroy_node()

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


def main(args: Any = None) -> None:
    """``ros2 run ground_station ground_station``: image until Ctrl-C or SIGTERM, then write what arrived."""
    run_node(args, "ground_station", GroundStationNode, at_exit=_write_outputs_and_log)


def _write_outputs_and_log(node: GroundStationNode) -> None:
    try:
        node.shutdown()  # outputs to output_dir even when the graph is already gone
    except Exception as exc:  # noqa: BLE001 - say it, then still shut down cleanly
        node.get_logger().error(f"writing the outputs failed: {type(exc).__name__}: {exc}")
    log_info(node, node.ledger.log_line())


if __name__ == "__main__":
    main()
