"""Form the image again from a recorded MCAP (no ROS graph): the node's code, fed from the file.

Reads /plan/schedule (if recorded), /downlink/state, /downlink/echo and /odom in log-time order with the
project's reader (haps_interfaces.mcap_reader) and decodes the CDR payloads with
rclpy.serialization (no rclpy context is needed). The CSAR products (GroundStation) and the CTSSAR ones (ring
tiles from the tile gates, the flown coverage from /odom: ring_station.RingStation) are formed as live.

    python -m ground_station.offline run.mcap [--output-dir DIR] [--params user.yaml]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from haps_interfaces import topics
from haps_interfaces.echo_codec import EchoMessageError, msg_to_blocks
from haps_interfaces.environment import default_localhost_discovery
from haps_interfaces.link_codec import msg_to_link_state
from haps_interfaces.mcap_reader import McapBagReader
from haps_interfaces.plan_codec import msg_to_schedule
from haps_interfaces.stamps import time_to_seconds
from haps_model.coverage import CSAR_GATE
from haps_model.jsonio import dumps
from haps_model.params import ModelParams, load_params
from haps_model.scene import Scene, scene_from_parameters
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState, PointCloud2
from trajectory_msgs.msg import JointTrajectory

from .config import GroundStationConfig, config_from_parameters, default_node_parameters, default_scene
from .ring_station import RingStation
from .station import GroundStation, StationResult

_TYPES = {
    topics.DOWNLINK_ECHO: PointCloud2,
    topics.DOWNLINK_STATE: JointState,
    topics.PLAN_SCHEDULE: JointTrajectory,
    topics.ODOM: Odometry,
}


def _relative(recorded_topic: str, namespace: str) -> str:
    """'/m1/downlink/echo' in namespace '/m1' -> 'downlink/echo' (the key of _TYPES)."""
    return recorded_topic.removeprefix(namespace.rstrip("/") + "/")


def form_image_from_mcap(
    path: str | Path,
    params: ModelParams | None = None,
    scene: Scene | None = None,
    config: GroundStationConfig | None = None,
    params_file: str | None = None,
    namespace: str = "/",
) -> StationResult:
    """Replay the recorded echoes, link states and plan of the graph in ``namespace`` through GroundStation;
    returns its result."""
    params = params or load_params(params_file)
    scene = scene or scene_from_parameters(default_scene(params_file))
    config = config or config_from_parameters(default_node_parameters(params_file))
    station = GroundStation(params, scene, config)
    ring = RingStation.from_config(params, default_scene(params_file), config)
    # The project's reader: a foreign file is refused naming it, a truncated one (crashed recorder)
    # is read up to its last complete chunk with a warning naming the byte offset.
    wanted = [topics.absolute(name, namespace) for name in _TYPES]
    for message in McapBagReader(path).messages(topics=wanted, log_time_order=True):
        _feed(station, ring, message, _relative(message.topic, namespace), params, config)
    station.mark_stream_complete()  # the whole recording has been read
    result = station.finalize()
    result.ctssar = ring.finalize()[0]
    return result


def _feed(
    station: GroundStation, ring: RingStation, message, topic: str, params: ModelParams, config: GroundStationConfig
) -> None:
    """One recorded message (``topic`` relative) into the station, as the node's callbacks would hand it over."""
    try:
        msg = deserialize_message(message.data, _TYPES[topic])
    except Exception as exc:  # noqa: BLE001 - rclpy raises RMWError for a corrupt CDR payload
        reason = f"{message.topic} at log time {message.log_time_ns} ns: undecodable CDR payload ({exc})"
        if topic == topics.DOWNLINK_ECHO:
            station.reject(reason)
        else:
            print(reason, file=sys.stderr)
        return
    stamp = time_to_seconds(msg.header.stamp)
    if topic == topics.PLAN_SCHEDULE:
        try:
            schedule = msg_to_schedule(
                msg, params.mission.num_sweeps, params.mission.slot_duration_s, params.energy.battery_initial_j
            )
            station.set_plan(schedule)
            ring.set_plan(schedule)
        except ValueError as exc:
            print(f"plan rejected: {exc}", file=sys.stderr)
    elif topic == topics.ODOM:
        position = msg.pose.pose.position
        ring.on_odom(stamp, (position.x, position.y, position.z))
    elif topic == topics.DOWNLINK_STATE:
        try:
            station.on_link_state(msg_to_link_state(msg), stamp)
        except ValueError as exc:
            print(f"link state rejected: {exc}", file=sys.stderr)
    else:
        try:
            blocks, seq, block_bits = msg_to_blocks(msg, max_bytes=config.max_echo_bytes)
        except EchoMessageError as exc:
            station.reject(str(exc))
            return
        station.account_message(blocks, seq, block_bits, stamp)
        for block in blocks:
            if block.gate == CSAR_GATE:
                station.image_block(block, seq, block_bits, stamp)
            else:
                try:
                    ring.ingest(block)
                except ValueError as exc:
                    station.reject(f"echo gate {block.gate}: {exc}")


def main(argv: list[str] | None = None) -> int:
    default_localhost_discovery()  # reads an MCAP only; whatever touches DDS later stays on loopback
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mcap", help="recorded mission (.mcap)")
    parser.add_argument("--params", default=None, help="user parameter file merged over the defaults")
    parser.add_argument("--output-dir", default=None, help="write final_image.png, subaperture.png, quality.json here")
    parser.add_argument("--namespace", default="/", help="namespace of the recorded graph (default /)")
    args = parser.parse_args(argv)
    config = config_from_parameters(
        {**default_node_parameters(args.params), **({"output_dir": args.output_dir} if args.output_dir else {})}
    )
    result = form_image_from_mcap(args.mcap, config=config, params_file=args.params, namespace=args.namespace)
    print(
        dumps(
            {
                "subapertures": result.quality["subapertures_formed"],
                "ring_tiles_passing": (result.ctssar or {}).get("tiles", {}).get("tiles_passing"),
                "coverage_measured_km2": (result.ctssar or {}).get("coverage", {}).get("measured_km2"),
                "c8": result.c8,
                "rejected_blocks": result.rejected_blocks,
                "outputs": result.outputs,
            },
            indent=2,
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
