"""Platform simulator benchmark -> benchmarks/results/sim.json.

1. realtime_factor: sim seconds per wall second of the platform_sim node flying a fixed feasible plan
   (build_schedule, all sweeps) in one executor with a subscriber node taking every topic over DDS,
   a) without echoes, b) with echoes synthesised on the CSAR sweep and streamed over DDS.
2. echo_MBps vs baseline_MBps: the same echo blocks pushed through the node's publish path
   (echo codec + publisher, one block per executor turn as in the lockstep) and, in the same run and
   the same way, pre-built PointCloud2 messages of identical bytes through a plain rclpy publisher;
   both received by a separate subscriber node over DDS. Their ratio is what matters (noisy machine).

Run: ``. scripts/bootstrap.sh && ROS_DOMAIN_ID=13 python benchmarks/sim.py``
"""

from __future__ import annotations

import functools
import json
import os
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy  # noqa: E402
from builtin_interfaces.msg import Time  # noqa: E402
from haps_interfaces import topics  # noqa: E402
from haps_interfaces.echo_codec import blocks_to_msg  # noqa: E402
from haps_interfaces.plan_codec import schedule_to_msg  # noqa: E402
from haps_model import load_params  # noqa: E402
from haps_model.jsonio import write_json  # noqa: E402
from haps_model.params import load_document, ros_parameters  # noqa: E402
from haps_model.schedule import evaluate  # noqa: E402
from haps_sim.echo import synthesizer_from_parameters  # noqa: E402
from haps_sim.platform_sim_node import PlatformSimNode  # noqa: E402
from haps_sim.simulator import MissionSimulator, SimConfig  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

ECHO_BLOCKS = 150
RESULTS = Path(__file__).resolve().parent / "results" / "sim.json"


@functools.cache
def default_plan():
    """The planner's default plan (Algorithm 1, ring transitions held in reserve), solved once."""
    from haps_planner.algorithm1 import plan as solve

    return solve(load_params()).schedule


def plan(params):
    schedule = default_plan()
    assert evaluate(params, schedule).satisfied(), "benchmark plan must be feasible"
    return schedule


class Sink(Node):
    """Subscriber node taking every platform_sim topic; counts echo bytes."""

    def __init__(self, context):
        super().__init__("bench_sink", context=context)
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import BatteryState, JointState

        self.echo_count, self.echo_bytes = 0, 0
        for msg_type, topic in (
            (Clock, topics.CLOCK),
            (Odometry, topics.ODOM),
            (BatteryState, topics.BATTERY),
            (JointState, topics.DOWNLINK_STATE),
        ):
            self.create_subscription(msg_type, topic, lambda m: None, topics.QOS[topic])
        self.create_subscription(
            PointCloud2, topics.DOWNLINK_ECHO, self._on_echo, topics.QOS[topics.DOWNLINK_ECHO], raw=True
        )

    def _on_echo(self, data: bytes) -> None:
        self.echo_count += 1
        self.echo_bytes += len(data)


def graph(echo_sweeps: str, synthesizer_factory=None):
    context = Context()
    rclpy.init(context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "13")))
    params = load_params()
    planner = Node("bench_planner", context=context)
    pub = planner.create_publisher(JointTrajectory, topics.PLAN_SCHEDULE, topics.QOS[topics.PLAN_SCHEDULE])
    pub.publish(schedule_to_msg(plan(params), Time(sec=1)))
    # the sink is a plain subscriber, not a flow consumer: the simulator runs as fast as it can
    overrides = [
        Parameter("platform_sim.echo_sweeps", value=echo_sweeps),
        Parameter("platform_sim.flow_consumers", value=[]),
    ]
    sim = PlatformSimNode(context=context, parameter_overrides=overrides, synthesizer_factory=synthesizer_factory)
    sink = Sink(context)
    executor = SingleThreadedExecutor(context=context)
    for node in (planner, sim, sink):
        executor.add_node(node)
    return context, executor, (planner, sim, sink)


def close(context, nodes) -> None:
    for node in nodes:
        node.destroy_node()
    rclpy.shutdown(context=context)


def realtime_factor(echo_sweeps: str) -> dict:
    context, executor, (planner, sim, sink) = graph(echo_sweeps)
    try:
        while sim.sim is None:
            executor.spin_once(timeout_sec=0.05)
        start = time.perf_counter()
        while not sim.finished:
            executor.spin_once(timeout_sec=0.05)
        wall = time.perf_counter() - start
        summary = sim.summary()
        for _ in range(200):
            executor.spin_once(timeout_sec=0.005)
        return {
            "sim_s": summary["time_s"],
            "wall_s": wall,
            "realtime_factor": summary["time_s"] / wall,
            "completed": summary["completed"],
            "echo_blocks_published": summary["published"]["echo"],
            "echo_blocks_received": sink.echo_count,
            "echo_MB": sink.echo_bytes / 1e6,
        }
    finally:
        close(context, (planner, sim, sink))


def echo_blocks(count: int):
    """Real synthesised blocks of sweep 1 (default pulses_per_block), with their sequence and raw bits."""
    params = load_params()
    scene = ros_parameters(load_document())["scene"]
    sim = MissionSimulator(params, plan(params), SimConfig(), synthesizer_from_parameters(params.radar, scene, 0))
    out = []
    while len(out) < count:
        out += sim.step().deliveries
    return out[:count]


def throughput(deliveries) -> dict:
    """MB/s of the node's echo publish path and of a plain publisher of identical messages."""
    context, executor, (planner, sim, sink) = graph("none")
    try:
        plain_node = Node("bench_plain", context=context)
        plain = plain_node.create_publisher(PointCloud2, topics.DOWNLINK_ECHO, topics.QOS[topics.DOWNLINK_ECHO])
        executor.add_node(plain_node)
        prebuilt = [blocks_to_msg(d.blocks, d.seq, d.block_raw_bits, Time(sec=int(d.t_s))) for d in deliveries]
        for _ in range(100):  # discovery
            executor.spin_once(timeout_sec=0.01)
        rates = {"node": [], "plain": []}
        for _ in range(3):  # interleaved repetitions, best of each
            for name in ("node", "plain"):
                sink.echo_count = sink.echo_bytes = 0
                start = time.perf_counter()
                if name == "node":
                    sim.queue_echo_deliveries(deliveries)  # publish path only: no stepping
                    while sim.publish_queued_echo():  # one step's worth per turn, as in the mission
                        executor.spin_once(timeout_sec=0.0)
                    executor.spin_once(timeout_sec=0.0)
                else:
                    for msg in prebuilt:
                        plain.publish(msg)
                        executor.spin_once(timeout_sec=0.0)
                while sink.echo_count < len(deliveries):
                    executor.spin_once(timeout_sec=0.01)
                rates[name].append(sink.echo_bytes / (time.perf_counter() - start) / 1e6)
        plain_node.destroy_node()
        return {
            "echo_MBps": max(rates["node"]),
            "baseline_MBps": max(rates["plain"]),
            "runs": rates,
            "block_bytes": len(prebuilt[0].data),
            "blocks": len(deliveries),
        }
    finally:
        close(context, (planner, sim, sink))


def default_outcome() -> dict:
    """The default parameters and plan flown ROS-free: where the mission ends."""
    params = load_params()
    sim = MissionSimulator(params, plan(params))
    sim.run()
    s = sim.summary()
    return {
        "completed": s["completed"],
        "brownout": s["brownout"],
        "battery_final_ratio": s["battery"]["final_ratio"],
        "plan_final_j": s["battery"]["plan_final_j"],
        "transitions": s["transitions"],
        "transition_battery_change_j": s["energy_totals"]["transitions"]["battery_change_j"],
    }


def main() -> None:
    no_echo = realtime_factor("none")
    with_echo = realtime_factor("1")
    rates = throughput(echo_blocks(ECHO_BLOCKS))
    result = {
        "plan": {
            "altitudes_m": default_plan().sweep_altitudes_m.tolist(),
            "slots_per_sweep": default_plan().slots_per_sweep,
            "battery_wh": load_params().energy.battery_initial_wh,
            "step_s": 1.0,
        },
        "realtime_factor": {"no_echo": no_echo["realtime_factor"], "echo_dds": with_echo["realtime_factor"]},
        "runs": {"no_echo": no_echo, "echo_dds": with_echo},
        "echo_MBps": rates["echo_MBps"],
        "baseline_MBps": rates["baseline_MBps"],
        "echo_to_baseline_ratio": rates["echo_MBps"] / rates["baseline_MBps"],
        "throughput": rates,
        "targets": {"realtime_factor_min": 100.0, "echo_to_baseline_ratio_min": 0.5},
        "default_parameters_outcome": default_outcome(),
        "machine": {"cpus": os.cpu_count()},
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    write_json(RESULTS, result, indent=2)
    print(
        json.dumps(
            {k: result[k] for k in ("realtime_factor", "echo_MBps", "baseline_MBps", "echo_to_baseline_ratio")},
            indent=2,
        )
    )


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
