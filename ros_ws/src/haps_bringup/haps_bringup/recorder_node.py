"""The ``recorder`` node: every (or a chosen set of) topic(s) into a rosbag2-style MCAP.

Timing convention (same as ``ros2 bag record``):

* ``log_time`` = receive time on the recorder node's clock. With ``use_sim_time`` that is sim
  time (the ``/clock`` the simulator publishes), so a replay reproduces the mission's sim-time
  cadence; without it, wall time. Messages that arrive before the first ``/clock`` sample
  carry sim time 0, exactly as rosbag2 would record them.
* ``publish_time`` = the DDS source timestamp of the sample (the publisher's system clock, so
  always wall time), from the ``MessageInfo`` rclpy hands to two-argument callbacks; receive
  time if the middleware did not provide one.

Discovery runs on a steady-clock timer (so it also works while sim time is paused or has not
started) every ``discovery_period_s``; each new topic is subscribed raw (CDR bytes) with a QoS
compatible with all its publishers: reliable if every publisher is reliable, transient_local
if every publisher is (so latched topics are received), and a deep keep_last history.

Scope: with no ``topics`` given, a recorder in a namespace (``-r __ns:=/haps1``) records that namespace's
topics only, so two graphs on one domain keep two recordings apart; in the root namespace, everything.
The flow-control topic ``flow/ack`` is never recorded (its hellos depend on start-up timing). The recorder
is a flow consumer (haps_interfaces.flow): it acknowledges each ``clock`` sample once it is written, so a
simulator told to wait for it never outruns it.
"""

from __future__ import annotations

import atexit
import fnmatch
import importlib
import weakref
from collections.abc import Sequence
from typing import Any

from haps_interfaces import topics as graph_topics
from haps_interfaces.environment import run_node
from haps_interfaces.flow import FLOW_ACK, FlowAcknowledger
from haps_interfaces.mcap_schema import QosSpec
from haps_interfaces.parameters import declare_parameters, parameter_values
from haps_interfaces.stamps import time_to_seconds
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.serialization import deserialize_message
from rclpy.topic_endpoint_info import TopicEndpointInfo
from rosgraph_msgs.msg import Clock as ClockMsg

from haps_bringup.mcap_recorder import McapBagWriter

ROLE = "recorder"  # its parameters in haps_model.schema
#: keep_last depth of the recorder's subscriptions: deep enough that a burst of echo blocks
#: is not dropped while the executor is busy writing a chunk.
RECORD_DEPTH = 1000


def message_class(type_name: str) -> type:
    """Import the Python class of ``pkg/msg/Type``."""
    package, _, short = type_name.replace("/msg/", "/").partition("/")
    return getattr(importlib.import_module(f"{package}.msg"), short)


def qos_spec_from_profile(profile: QoSProfile) -> QosSpec:
    """rclpy QoSProfile -> QosSpec (rmw enum values, durations in ns)."""
    return QosSpec(
        history=int(profile.history),
        depth=int(profile.depth),
        reliability=int(profile.reliability),
        durability=int(profile.durability),
        deadline_ns=profile.deadline.nanoseconds,
        lifespan_ns=profile.lifespan.nanoseconds,
        liveliness=int(profile.liveliness),
        liveliness_lease_duration_ns=profile.liveliness_lease_duration.nanoseconds,
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def adapted_subscription_qos(offers: Sequence[QosSpec], depth: int = RECORD_DEPTH) -> QoSProfile:
    """A subscription QoS that matches every offer and still gets latched samples."""
    reliable = bool(offers) and all(q.is_reliable for q in offers)
    latched = bool(offers) and all(q.is_transient_local for q in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def topic_selected(topic: str, include: Sequence[str], exclude: Sequence[str]) -> bool:
    """Include/exclude filter; entries are exact names or fnmatch patterns ('/plan/*')."""

    def hit(patterns: Sequence[str]) -> bool:
        return any(topic == p or fnmatch.fnmatchcase(topic, p) for p in patterns)

    return (not include or hit(include)) and not hit(exclude)


class Recorder(Node):
    """Record topics of the graph to an MCAP file; add it to any executor.

    Keyword arguments set parameter defaults (``--ros-args -p`` still overrides them); None: the schema's default
    (docs/parameters.md). ``discovery_period_s`` may change at runtime; the others are read-only.
    The file is finished by ``close()``, ``destroy_node()`` or at interpreter exit.
    """

    def __init__(
        self,
        node_name: str = "recorder",
        *,
        output_path: str | None = None,
        topics: Sequence[str] | None = None,
        exclude_topics: Sequence[str] | None = None,
        discovery_period_s: float | None = None,
        chunk_size_bytes: int | None = None,
        max_chunk_interval_s: float | None = None,
        **node_kwargs: Any,
    ) -> None:
        """Create the node, open the output file and start discovery."""
        cli_args = [*graph_topics.node_arguments()["cli_args"], *(node_kwargs.pop("cli_args", None) or [])]
        super().__init__(node_name, cli_args=cli_args, **node_kwargs)
        given = {
            "output_path": output_path,
            "topics": topics,
            "exclude_topics": exclude_topics,
            "discovery_period_s": discovery_period_s,
            "chunk_size_bytes": chunk_size_bytes,
            "max_chunk_interval_s": max_chunk_interval_s,
        }
        p = declare_parameters(self, ROLE, {k: v for k, v in given.items() if v is not None})
        self._include: list[str] = list(p["topics"])
        self._exclude: list[str] = list(p["exclude_topics"])
        self._subscriptions_by_topic: dict[str, Any] = {}
        self._warned: set[str] = set()
        namespace = self.get_namespace()
        self._scope = None if namespace == "/" or self._include else namespace.rstrip("/") + "/"
        self._clock_topic = self.resolve_topic_name(graph_topics.CLOCK)
        self._never = {self.resolve_topic_name(FLOW_ACK)}
        self.writer = McapBagWriter(
            p["output_path"],
            chunk_size_bytes=p["chunk_size_bytes"],
            max_chunk_interval_s=p["max_chunk_interval_s"] or None,
        )
        # Close the file at interpreter exit even if nobody calls destroy_node (weakref: the
        # atexit hook must not keep a destroyed node alive).
        ref = weakref.ref(self)

        def close_at_exit() -> None:
            if (node := ref()) is not None:
                node.close()

        self._atexit = close_at_exit
        atexit.register(self._atexit)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._discovery_timer = self.create_timer(p["discovery_period_s"], self.discover, clock=steady)
        self._flush_timer = self.create_timer(0.5, self.writer.poll, clock=steady)
        self.flow = FlowAcknowledger(self, ready=lambda: self._clock_topic in self._subscriptions_by_topic)
        self.add_post_set_parameters_callback(self._apply_parameters)
        self.get_logger().info(f"recording to {self.writer.path}")
        self.discover()

    # ----------------------------------------------------------------------- parameters

    def _apply_parameters(self, parameters: list) -> None:
        """discovery_period_s: the discovery timer's new period, from now."""
        if any(p.name == "discovery_period_s" for p in parameters):
            period_s = parameter_values(self, ROLE)["discovery_period_s"]
            self._discovery_timer.timer_period_ns = round(period_s * 1e9)
            self._discovery_timer.reset()

    # ----------------------------------------------------------------------- discovery

    @property
    def recorded_topics(self) -> list[str]:
        """Topics subscribed so far."""
        return sorted(self._subscriptions_by_topic)

    @property
    def refused_topics(self) -> list[str]:
        """Topics discovered but not recorded (several types, unknown type), each warned about once."""
        return sorted(self._warned)

    @property
    def discovery_period_s(self) -> float:
        """Period of the topic discovery timer (s), as applied (``discovery_period_s`` is dynamic)."""
        return self._discovery_timer.timer_period_ns * 1e-9

    def discover(self) -> None:
        """Subscribe to every selected topic that has publishers and no subscription yet."""
        if self.writer.closed:
            return
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subscriptions_by_topic:
                continue
            if topic in self._never or not topic_selected(topic, self._include, self._exclude):
                continue
            if self._scope is not None and not topic.startswith(self._scope):
                continue
            if len(types) != 1:
                self._warn_once(topic, f"{topic} has several types {types}: not recorded")
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if publishers:  # offered QoS is only known once a publisher is discovered
                self._subscribe(topic, types[0], publishers)

    def _subscribe(self, topic: str, type_name: str, pubs: list[TopicEndpointInfo]) -> None:
        try:
            msg_type = message_class(type_name)
        except (ImportError, AttributeError, ValueError) as err:
            self._warn_once(topic, f"{topic}: type {type_name} not importable ({err})")
            return
        offers = [qos_spec_from_profile(info.qos_profile) for info in pubs]
        self.writer.add_channel(topic, type_name, offers)

        # Two required parameters: rclpy then passes the MessageInfo (source timestamp).
        def on_message(data: bytes, info: dict) -> None:
            self._on_message(topic, data, info)

        # The ignore: rclpy's annotation omits the (message, MessageInfo) callback form it accepts.
        self._subscriptions_by_topic[topic] = self.create_subscription(
            msg_type,
            topic,
            on_message,  # type: ignore[arg-type]
            adapted_subscription_qos(offers),
            raw=True,
        )
        self.get_logger().info(f"recording {topic} [{type_name}]")

    def _on_message(self, topic: str, data: bytes, info: dict | None) -> None:
        if self.writer.closed:
            return
        now_ns = self.get_clock().now().nanoseconds
        sent = (info or {}).get("source_timestamp") or now_ns
        self.writer.write(topic, data, now_ns, int(sent))
        if topic == self._clock_topic:
            self.flow.ack(time_to_seconds(deserialize_message(data, ClockMsg).clock))

    def _warn_once(self, topic: str, text: str) -> None:
        if topic not in self._warned:
            self._warned.add(topic)
            self.get_logger().warning(text)

    # ----------------------------------------------------------------------- shutdown

    def close(self) -> None:
        """Finish the MCAP file (idempotent); the node keeps running but records nothing."""
        self.writer.close()

    def destroy_node(self) -> None:
        """Finish the file, then destroy the node."""
        self.close()
        self.flow.close()
        atexit.unregister(self._atexit)
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Console entry ``recorder``: record until Ctrl-C / SIGTERM, then finish the file."""
    run_node(args, "recorder", Recorder)


if __name__ == "__main__":
    main()
