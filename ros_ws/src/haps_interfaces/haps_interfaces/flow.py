"""Flow control between a sim-time producer (the simulator, a replay) and the consumers it must not outrun.

Separate processes have no executor lockstep: a producer that runs ahead overflows the keep_last queues of
a slow subscriber. So every consumer that must see every message (the ground station, the recorder)
acknowledges on ``flow/ack`` (sensor_msgs/TimeReference, relative to the graph's namespace) the sim time up
to which it has handled the stream, and the producer holds sim time while any consumer it was told to wait
for is more than a window behind (docs/integration.md gives the argument and the queue depths it needs):

* ``source``: the consumer's node name (``ground_station``, ``recorder``);
* ``time_ref``: the sim time (the ``/clock`` stamp) of everything it has taken and handled. 0 is a hello:
  "I am up, my subscriptions are matched, I have handled nothing yet". A hello from a consumer that had
  acknowledged a later time means it restarted: it takes the stream from the producer's present on;
* ``header.stamp``: on a hello, the wall time the consumer started (it tells one instance from the next, so
  a repeated hello is not a restart); on an acknowledgement, the consumer's clock when it sent it.

The producer starts only once every consumer has said hello and nothing has changed for a settle time
(a consumer's subscriptions, and the recorder's discovery of every publisher, must be in place first).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import TimeReference

from .stamps import seconds_to_time, time_to_seconds

FLOW_ACK = "flow/ack"
#: Reliable keep_last 100 both ways: a consumer sends at most one acknowledgement per /clock sample, and the
#: producer never gets more than a window (<= 100 samples, checked by the producer) ahead of any consumer.
FLOW_ACK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
HELLO_PERIOD_S = 0.25


class FlowAcknowledger:
    """The consumer side: says hello until the first acknowledgement, then acknowledges handled sim time.

    ``ready`` tells whether the consumer's subscriptions are in place (no hello before that). ``ack`` may be
    called from any thread (a worker that finishes a heavy job acknowledges at once; rclpy publishers are
    thread-safe).
    """

    def __init__(self, node: Node, ready: Callable[[], bool] = lambda: True):
        self._node = node
        self._ready = ready
        self._publisher = node.create_publisher(TimeReference, FLOW_ACK, FLOW_ACK_QOS)
        self.acked_s = 0.0
        self.sent = 0
        self._started = Clock(clock_type=ClockType.SYSTEM_TIME).now().to_msg()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._hello_timer = node.create_timer(HELLO_PERIOD_S, self._hello, clock=steady)

    def _hello(self) -> None:
        if self.acked_s > 0.0:
            self._hello_timer.cancel()
        elif self._ready():
            self._send(0.0)

    def ack(self, t_s: float) -> None:
        """Acknowledge every message stamped up to ``t_s`` (only an advance is sent)."""
        if t_s > self.acked_s:
            self.acked_s = t_s
            self._send(t_s)

    def _send(self, t_s: float) -> None:
        msg = TimeReference(time_ref=seconds_to_time(t_s), source=self._node.get_name())
        msg.header.stamp = self._node.get_clock().now().to_msg() if t_s > 0.0 else self._started
        try:
            self._publisher.publish(msg)
            self.sent += 1
        except Exception:  # noqa: BLE001 - the context is shutting down: nobody is waiting any more
            pass

    def close(self) -> None:
        self._hello_timer.cancel()


class FlowGate:
    """The producer side: may the producer publish sim time ``t``?

    ``consumers`` are node names; an empty set never holds the producer. ``window_s`` is how far (sim s) the
    producer may run ahead of the slowest consumer's acknowledgement; ``settle_s`` the wall time with every
    consumer present and nothing changed before the first step. ``on_change`` is called (in the executor) on
    every acknowledgement that may release the producer, so it can re-arm its stepping timer at once.
    """

    def __init__(
        self,
        node: Node,
        consumers: Iterable[str],
        window_s: float,
        settle_s: float,
        on_change: Callable[[], None] | None = None,
    ):
        self.consumers = tuple(dict.fromkeys(consumers))
        if not (window_s > 0 and math.isfinite(window_s)):
            raise ValueError(f"flow window: must be a positive number of sim seconds, got {window_s!r}")
        if not (settle_s >= 0 and math.isfinite(settle_s)):
            raise ValueError(f"flow settle time: must be >= 0 s, got {settle_s!r}")
        self.window_s = window_s
        self.settle_s = settle_s
        self._on_change = on_change
        self.acked_s: dict[str, float] = {}
        self.restarts: dict[str, int] = {}
        self._instances: dict[str, tuple[int, int]] = {}  # the start stamp of each consumer's last hello
        self.produced_s = 0.0  # the latest sim time the producer published
        self._changed_wall_s = time.monotonic()
        self.started = not self.consumers
        self._subscription = node.create_subscription(TimeReference, FLOW_ACK, self._on_ack, FLOW_ACK_QOS)

    def _on_ack(self, msg: TimeReference) -> None:
        name = msg.source
        if name not in self.consumers:
            return
        t_s = time_to_seconds(msg.time_ref)
        previous = self.acked_s.get(name)
        if t_s == 0.0:
            # a hello from a new instance (a consumer joining, or restarted) takes the stream from the
            # producer's present on (0 before the first step); the same instance's repeated hellos change nothing
            instance = (msg.header.stamp.sec, msg.header.stamp.nanosec)
            if self._instances.get(name) != instance:
                if name in self._instances:
                    self.restarts[name] = self.restarts.get(name, 0) + 1
                self._instances[name] = instance
                self.acked_s[name] = self.produced_s
                self._changed_wall_s = time.monotonic()
        elif previous is None or t_s > previous:
            self.acked_s[name] = t_s
        if self._on_change is not None:
            self._on_change()

    def set_consumers(self, consumers: Iterable[str]) -> None:
        """Change whom the producer waits for (a consumer that is gone for good is let go)."""
        self.consumers = tuple(dict.fromkeys(consumers))

    def missing(self) -> list[str]:
        """Consumers not heard from yet."""
        return [c for c in self.consumers if c not in self.acked_s]

    def slowest(self) -> tuple[str, float] | None:
        """(name, acknowledged sim time) of the consumer furthest behind; None without consumers."""
        if not self.consumers:
            return None
        name = min(self.consumers, key=lambda c: self.acked_s.get(c, -math.inf))
        return name, self.acked_s.get(name, -math.inf)

    def may_produce(self, t_s: float) -> bool:
        """True if publishing messages stamped up to ``t_s`` keeps every consumer within the window."""
        if not self.started:
            if self.missing() or time.monotonic() - self._changed_wall_s < self.settle_s:
                return False
            self.started = True
        slowest = self.slowest()
        return slowest is None or t_s - slowest[1] <= self.window_s + 1e-9

    def caught_up(self, t_s: float) -> bool:
        """True once every consumer has acknowledged ``t_s`` (the producer's last message)."""
        return all(self.acked_s.get(c, -math.inf) >= t_s - 1e-9 for c in self.consumers)

    def produced(self, t_s: float) -> None:
        self.produced_s = max(self.produced_s, t_s)

    def describe_wait(self) -> str:
        """What the producer is waiting for, for a throttled log line."""
        missing = self.missing()
        if missing:
            return f"waiting for {', '.join(missing)} on {FLOW_ACK}"
        if not self.started:
            return f"consumers present; settling {self.settle_s:.1f} s"
        slowest = self.slowest()
        if slowest is None:
            return "no flow consumers"
        name, acked = slowest
        return f"waiting for {name} (acknowledged t = {acked:.1f} s, window {self.window_s:.1f} s)"
