"""Replay an MCAP recording onto the graph: ``haps-replay <file.mcap> [--rate R] ...``.

Each message is republished (as the recorded CDR bytes) at its recorded log time, scaled by
``rate`` (2.0 = twice as fast; 0 or ``inf`` = as fast as possible, still in order), on a
publisher whose QoS follows the recorded ``offered_qos_profiles`` so latched topics stay
latched. ``/clock`` is republished from the recording if it was recorded; otherwise it is
synthesised from the log times (before each message and at ``clock_rate_hz`` while waiting)
so that ``use_sim_time`` subscribers see the recorded time line.

Publishing runs on a background thread (precise sleeps, independent of any executor). The node's only
callbacks are the flow gate's (below), so put it in an executor that someone spins when it has flow
consumers; without them it can sit in any executor or none.

With ``lockstep=True`` there is no thread: a steady timer of the node publishes the next message, one
per executor turn, in log-time order and as fast as the executor turns (``rate`` is ignored). Put the
node in the subscribers' executor: rclpy's executor runs a ready timer once and takes one message per
ready subscription per turn, so an in-process subscriber never falls behind, however long its callback
takes (a free-running thread would overflow its keep_last queue while it forms an image).

Waiting for the graph (both modes; each wait is bounded by ``wait_timeout_s`` and then fails with a
:class:`ReplayWaitError` that says what was missing):

* ``wait_for_subscribers`` ``{topic: n}``: before the first message, until each topic's publisher has
  matched at least ``n`` subscriptions. Discovery between processes takes longer than any fixed
  ``startup_delay_s`` is worth guessing; a volatile sample sent before it is simply lost.
* ``flow_consumers`` (haps_interfaces.flow): the replay never runs more than ``flow_window_s`` of recorded
  sim time ahead of the slowest named consumer's acknowledgement, and ends only once every consumer has
  acknowledged the last /clock it published. The sim time of a message is the latest recorded /clock up
  to it (its log time, in a recording made with ``use_sim_time``; with a synthesised clock, its log time).
  Messages before the first /clock (sim time 0: the latched plan, ...) are a prologue the gate does not
  hold: consumers acknowledge /clock samples only, and the ground station says hello only once it has the
  plan. The gate needs its ``flow/ack`` subscription spun by an executor.

Names: the recording holds absolute names. ``namespace`` moves the recorded graph (its namespace is that
of its ``clock`` topic, or ``recorded_namespace``) to another one: a root-namespace recording replayed
into '/m1' publishes '/m1/downlink/echo' and its '/clock' on '/m1/clock'. The node itself sits in the
target namespace, so the flow gate listens on that graph's ``flow/ack``. ``topics`` and the keys of
``channels`` and ``published`` keep the recorded names.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import signal
import sys
import threading
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from typing import Any

import rclpy
from haps_interfaces import topics as graph_topics
from haps_interfaces.environment import default_localhost_discovery
from haps_interfaces.flow import FLOW_ACK, FlowGate
from haps_interfaces.mcap_reader import BagMessage, ChannelInfo, McapBagReader, McapFormatError
from haps_interfaces.mcap_schema import DURATION_INFINITE_NS, QosSpec
from haps_interfaces.stamps import time_to_seconds
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import InvalidNamespaceException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.timer import Timer
from rclpy.validate_namespace import validate_namespace

from haps_bringup.progress import ProgressLine
from haps_bringup.recorder_node import message_class

CLOCK_TOPIC = "/clock"
CLOCK_TYPE = "rosgraph_msgs/msg/Clock"
#: keep_last depth used for volatile topics whose recorded depth is unknown (0).
DEFAULT_VOLATILE_DEPTH = 100
#: Recorded sim time the replay may run ahead of its slowest flow consumer: 10 steps of the reduced
#: scenario (10 s) as the simulator's own window; 100 steps of the default 1 s step still fit the ground
#: station's /clock queue (100, haps_interfaces.topics).
DEFAULT_FLOW_WINDOW_S = 50.0  # recorded sim s; with 1 s steps, 50 clocks: half the consumers' clock queue (100)
DEFAULT_FLOW_SETTLE_S = 1.0  # as the simulator's platform_sim.flow_settle_s
DEFAULT_WAIT_TIMEOUT_S = 30.0
IDLE_PERIOD_S = 0.05  # how often a held replay looks again (settle time, discovery: no callback tells it)
PROGRESS_PERIOD_S = 5.0  # a progress line this often when stderr is not a terminal


class ReplayWaitError(RuntimeError):
    """The graph was not ready in time: subscribers not matched, a flow consumer silent, or behind at the end."""


def _finite_duration(ns: int) -> Duration:
    # rmw's "infinite" is best left unspecified (0): every RMW accepts that.
    return Duration(nanoseconds=0 if ns >= DURATION_INFINITE_NS else int(ns))


def replay_qos(offers: Sequence[QosSpec]) -> QoSProfile:
    """The publisher QoS for a recorded topic (rosbag2's rule, plus latched depth 1).

    Reliable/transient_local only if every recorded publisher offered it. Depth: the recorded
    keep_last depth if known; else 1 for transient_local (a late subscriber gets the last
    latched sample) and :data:`DEFAULT_VOLATILE_DEPTH` otherwise.
    """
    if not offers:
        return QoSProfile(depth=DEFAULT_VOLATILE_DEPTH)
    reliable = all(q.is_reliable for q in offers)
    latched = all(q.is_transient_local for q in offers)
    first = offers[0]
    depth = first.depth if first.history == 1 and first.depth > 0 else (1 if latched else DEFAULT_VOLATILE_DEPTH)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
        lifespan=_finite_duration(first.lifespan_ns),
    )


def clock_message(time_ns: int) -> Any:
    """A rosgraph_msgs/Clock for ``time_ns``."""
    from rosgraph_msgs.msg import Clock

    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = divmod(int(time_ns), 1_000_000_000)
    return msg


# --------------------------------------------------------------------------- names


def normalize_namespace(namespace: str) -> str:
    """'/m1/' or 'm1' -> '/m1', '' -> '/'; ValueError for a name ROS rejects."""
    ns = "/" + namespace.strip("/")
    try:
        validate_namespace(ns)
    except InvalidNamespaceException as exc:  # rclpy's text has a caret diagram on more lines
        reason = str(exc).splitlines()[0].removeprefix("Invalid namespace: ").rstrip(":")
        raise ValueError(f"namespace {namespace!r} is not a valid ROS namespace ({reason})") from None
    return ns


def recorded_graph_namespace(channels: Mapping[str, ChannelInfo]) -> str:
    """The namespace of the recording's only ``.../clock`` topic (where its simulator published), else '/'."""
    clocks = [t for t, ch in channels.items() if t.rsplit("/", 1)[-1] == "clock" and ch.type_name == CLOCK_TYPE]
    return (clocks[0].rsplit("/", 1)[0] or "/") if len(clocks) == 1 else "/"


def remap_topic(topic: str, recorded_ns: str, target_ns: str) -> str:
    """``topic`` of a graph recorded in ``recorded_ns``, moved to ``target_ns``; names outside it are kept."""
    if recorded_ns == target_ns:
        return topic
    prefix = "" if recorded_ns == "/" else recorded_ns
    if not topic.startswith(prefix + "/"):
        return topic
    return graph_topics.absolute(topic[len(prefix) + 1 :], target_ns)


def _resolve_waits(
    wanted: Mapping[str, int], topic_names: Mapping[str, str], clock_name: str | None, target_ns: str
) -> dict[str, int]:
    """{published name: subscriptions}; a topic may be named as recorded, as published or relative."""
    published = [*topic_names.values(), *([clock_name] if clock_name else [])]
    out: dict[str, int] = {}
    for name, count in wanted.items():
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise ValueError(f"wait for subscribers: {name}: the count must be an integer >= 1, got {count!r}")
        candidates = [topic_names.get(name), name, graph_topics.absolute(name, target_ns)]
        found = next((c for c in candidates if c in published), None)
        if found is None:
            raise ValueError(f"wait for subscribers: {name} is not replayed (replayed: {', '.join(published)})")
        out[found] = count
    return out


def _message_counts(path: str) -> dict[str, int] | None:
    """Messages per topic from the file's summary statistics; None if it has none (truncated file)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as fh:
            summary = make_reader(fh).get_summary()
        if summary is None or summary.statistics is None:
            return None
        counts = summary.statistics.channel_message_counts
        channels = summary.channels
    except Exception:  # noqa: BLE001 - any damage: the total is only for the progress line
        return None
    out: dict[str, int] = {}
    for channel_id, count in counts.items():
        if channel_id in channels:
            topic = channels[channel_id].topic
            out[topic] = out.get(topic, 0) + count
    return out


# --------------------------------------------------------------------------- node


class Replayer(Node):
    """Republish a recording with its original timing; see the module docstring.

    Use: ``r = Replayer(path, context=ctx); r.start(); ...; r.wait(timeout)``. Publishers are
    created in the constructor; ``start()`` waits ``startup_delay_s``, then for the graph (subscribers,
    flow consumers) and plays on a thread. ``published`` lists (recorded topic, wall ns) of what was sent;
    ``error`` holds what ended playback early (a :class:`ReplayWaitError` when the graph was not ready).
    """

    def __init__(
        self,
        path: str,
        *,
        rate: float = 1.0,
        topics: Iterable[str] | None = None,
        publish_clock: bool = True,
        clock_rate_hz: float = 20.0,
        start_paused: bool = False,
        startup_delay_s: float = 0.5,
        lockstep: bool = False,
        node_name: str = "replayer",
        namespace: str | None = None,
        recorded_namespace: str | None = None,
        wait_for_subscribers: Mapping[str, int] | None = None,
        wait_timeout_s: float = DEFAULT_WAIT_TIMEOUT_S,
        flow_consumers: Iterable[str] = (),
        flow_window_s: float = DEFAULT_FLOW_WINDOW_S,
        flow_settle_s: float = DEFAULT_FLOW_SETTLE_S,
        **node_kwargs: Any,
    ) -> None:
        """Open ``path`` (raises McapFormatError for a foreign file) and create publishers.

        ValueError for a bad namespace, a waited-for topic that is not replayed, or flow consumers without
        a clock to acknowledge."""
        # Everything that can refuse the arguments comes before the node exists.
        reader = McapBagReader(path)
        recorded = reader.channels()
        recorded_ns = normalize_namespace(recorded_namespace or recorded_graph_namespace(recorded))
        target_ns = normalize_namespace(namespace) if namespace is not None else recorded_ns
        self._topics = set(topics) if topics is not None else None
        self.recorded_clock_topic = graph_topics.absolute(graph_topics.CLOCK, recorded_ns)
        channels = self._selected_channels(recorded, publish_clock)
        recorded_clock = self.recorded_clock_topic in channels
        #: recorded name -> the name it is published on
        topic_names = {t: remap_topic(t, recorded_ns, target_ns) for t in channels}
        clock_name = (
            None if recorded_clock or not publish_clock else graph_topics.absolute(graph_topics.CLOCK, target_ns)
        )
        wait_counts = _resolve_waits(wait_for_subscribers or {}, topic_names, clock_name, target_ns)
        flow_consumers = list(flow_consumers)
        if flow_consumers and not (recorded_clock or clock_name):
            raise ValueError("flow consumers acknowledge /clock samples: a replay without a clock cannot be gated")
        node_kwargs.setdefault("namespace", target_ns)  # the flow gate's flow/ack is the target graph's
        super().__init__(node_name, **node_kwargs)
        self.path = path
        self.rate = float(rate)
        self._as_fast = self.rate <= 0 or math.isinf(self.rate)
        self._reader = reader
        self._clock_period = 1.0 / clock_rate_hz if clock_rate_hz > 0 else math.inf
        self._startup_delay = startup_delay_s
        self.recorded_namespace = recorded_ns
        self.target_namespace = target_ns
        self.channels = channels
        self._recorded_clock = recorded_clock
        self.topic_names = topic_names
        self._publishers_by_topic = {
            topic: self.create_publisher(
                message_class(ch.type_name), self.topic_names[topic], replay_qos(ch.qos_profiles)
            )
            for topic, ch in self.channels.items()
        }
        self._clock_pub = None
        if clock_name is not None:
            from rosgraph_msgs.msg import Clock

            self._clock_pub = self.create_publisher(Clock, clock_name, 10)
        self._running = threading.Event()
        if not start_paused:
            self._running.set()
        self._stop = threading.Event()
        self._done = threading.Event()
        self._wake = threading.Event()  # set by a flow acknowledgement or stop(): a held thread looks again
        self._thread: threading.Thread | None = None
        self.published: list[tuple[str, int]] = []
        self.error: BaseException | None = None
        self._lockstep = lockstep
        self._pending_messages: Iterator[BagMessage] = iter(())
        self._lockstep_timer: Timer | None = None
        self._next: tuple[BagMessage, float] | None = None  # lockstep: the message due, with its sim time
        counts = _message_counts(path)
        self.total = sum(counts.get(t, 0) for t in self.channels) if counts is not None else None
        self.sim_time_s = 0.0  # the recorded sim time reached (the latest /clock published)
        self.waiting: str | None = None  # what playback waits for now (progress line)
        self.wait_timeout_s = float(wait_timeout_s)
        self._wait_counts = wait_counts
        self._wait_since: dict[str, float] = {}
        self._subscribers_matched = not wait_counts
        self.flow: FlowGate | None = None
        if flow_consumers:
            try:
                self.flow = FlowGate(self, flow_consumers, flow_window_s, flow_settle_s, on_change=self._on_flow_change)
            except ValueError:  # a bad window or settle time: leave no half-made node in the context
                super().destroy_node()
                raise
        self.held_s = 0.0  # wall time the flow gate held playback (its start included)
        self.holds = 0  # times a consumer's pace held playback once it had started
        self.max_lead_s = 0.0  # the most a published /clock was ahead of the slowest acknowledgement
        self._held_since: float | None = None

    # ----------------------------------------------------------------------- construction

    def _selected_channels(self, channels: Mapping[str, ChannelInfo], publish_clock: bool) -> dict[str, ChannelInfo]:
        clock = self.recorded_clock_topic
        return {
            t: ch
            for t, ch in channels.items()
            # A recorded clock follows publish_clock, not the topic filter.
            if (t == clock and publish_clock) or (t != clock and (self._topics is None or t in self._topics))
        }

    def publisher_of(self, recorded_topic: str) -> Any:
        """The publisher that replays ``recorded_topic`` (under its published name, ``topic_names``)."""
        return self._publishers_by_topic[recorded_topic]

    @property
    def clock_publisher(self) -> Any:
        """The publisher of the synthesised /clock (None when the replay publishes no clock of its own)."""
        return self._clock_pub

    def _published_publishers(self) -> dict[str, Any]:
        """Published name -> publisher (the synthesised clock included)."""
        pubs = {self.topic_names[t]: p for t, p in self._publishers_by_topic.items()}
        if self._clock_pub is not None:
            pubs[self._clock_pub.topic_name] = self._clock_pub
        return pubs

    def _on_flow_change(self) -> None:
        self._wake.set()
        if self._lockstep_timer is not None and self._lockstep_timer.is_canceled() and not self._done.is_set():
            self._lockstep_timer.reset()

    # ----------------------------------------------------------------------- control

    def start(self) -> None:
        """Start playing on a background thread, or on the lockstep timer (no-op if already started)."""
        if self._lockstep:
            if self._lockstep_timer is None:
                self._pending_messages = iter(self._reader.messages(list(self.channels)))
                self._lockstep_begin_s = time.monotonic() + self._startup_delay  # subscribers match first
                steady = Clock(clock_type=ClockType.STEADY_TIME)
                self._lockstep_timer = self.create_timer(0.0, self._publish_next, clock=steady)
                # A held turn cancels the 0 s timer (no busy spin); this one, or an acknowledgement, re-arms it.
                self._lockstep_idle = self.create_timer(IDLE_PERIOD_S, self._on_flow_change, clock=steady)
            return
        if self._thread is None:
            self._thread = threading.Thread(target=self._run_safely, name="replay", daemon=True)
            self._thread.start()

    def pause(self) -> None:
        """Hold playback; the recorded time line resumes where it stopped."""
        self._running.clear()

    def resume(self) -> None:
        """Continue after pause() or ``start_paused``."""
        self._running.set()

    def stop(self) -> None:
        """Abort playback and join the thread."""
        self._stop.set()
        self._running.set()
        self._wake.set()
        if self._lockstep:
            self._done.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)

    @property
    def done(self) -> bool:
        """True once every message was published (or playback stopped/failed)."""
        return self._done.is_set()

    def wait(self, timeout: float | None = None) -> bool:
        """Block until playback ends; returns ``done``."""
        return self._done.wait(timeout)

    def destroy_node(self) -> None:
        """Stop playback, then destroy the node."""
        self.stop()
        super().destroy_node()

    def progress_fields(self) -> dict[str, str]:
        """What the progress line shows: messages published (of the total), the recorded sim time reached."""
        of = f" of {self.total}" if self.total is not None else ""
        fields = {"published": f"{len(self.published)}{of}", "sim t": f"{self.sim_time_s:.1f} s"}
        if self.waiting:
            fields["now"] = self.waiting
        return fields

    # ----------------------------------------------------------------------- waiting for the graph

    def _waited_s(self, phase: str) -> float:
        """Wall seconds since ``phase`` started waiting (starts it)."""
        return time.monotonic() - self._wait_since.setdefault(phase, time.monotonic())

    def _subscribers_missing(self) -> bool:
        """Before the first message: True while a waited-for topic lacks subscribers; ReplayWaitError once the
        timeout is spent."""
        if self._subscribers_matched:
            return False
        publishers = self._published_publishers()
        short = [(t, n, publishers[t].get_subscription_count()) for t, n in self._wait_counts.items()]
        short = [s for s in short if s[2] < s[1]]
        if not short:
            self._subscribers_matched = True
            self.waiting = None
            return False
        waited = self._waited_s("subscribers")
        if waited > self.wait_timeout_s:
            raise ReplayWaitError(
                "; ".join(
                    f"{t}: {seen} of {n} expected subscriber(s) matched after {waited:.1f} s" for t, n, seen in short
                )
            )
        self.waiting = "waiting for subscribers on " + ", ".join(f"{t} ({seen}/{n})" for t, n, seen in short)
        return True

    def _flow_holds(self, sim_s: float) -> bool:
        """True while the gate holds a message of sim time ``sim_s``; ReplayWaitError if a consumer never
        says hello within the timeout. Keeps ``held_s``."""
        holds = self.flow is not None and sim_s > 0.0 and not self.flow.may_produce(sim_s)
        now = time.monotonic()
        if not holds:
            if self._held_since is not None:
                self.held_s += now - self._held_since
                self._held_since = None
                self.waiting = None
            return False
        assert self.flow is not None  # holding implies a gate
        if self._held_since is None:
            self._held_since = now
            if self.flow.started:  # held by a consumer's pace, not by the start
                self.holds += 1
        if not self.flow.started and self._waited_s("hello") > self.wait_timeout_s:
            missing = self.flow.missing()
            what = (
                f"no hello from {', '.join(missing)} on {self.resolve_topic_name(FLOW_ACK)}"
                if missing
                else self.flow.describe_wait()
            )
            raise ReplayWaitError(f"flow: {what} after {self.wait_timeout_s:.1f} s")
        self.waiting = self.flow.describe_wait()
        return True

    def _flow_behind(self) -> bool:
        """At the end: True while a consumer has not acknowledged the last /clock; ReplayWaitError after the
        timeout."""
        if self.flow is None or self.flow.caught_up(self.flow.produced_s):
            self.waiting = None
            return False
        waited = self._waited_s("end")
        if waited > self.wait_timeout_s:
            slowest = self.flow.slowest()
            assert slowest is not None  # not caught up: there are consumers
            name, acked = slowest
            raise ReplayWaitError(
                f"flow: {name} acknowledged t = {acked:.1f} s, not the last /clock "
                f"t = {self.flow.produced_s:.1f} s, after {waited:.1f} s"
            )
        self.waiting = f"{self.flow.describe_wait()} (the last /clock)"
        return True

    def _sleep_until(self, ready) -> bool:
        """Thread mode: until ``ready()`` (woken by acknowledgements, else every IDLE_PERIOD_S); False if stopped."""
        while True:
            self._wake.clear()  # before the check: an acknowledgement in between is not lost
            if self._stop.is_set():
                return False
            if ready():
                return True
            self._wake.wait(IDLE_PERIOD_S)

    # ----------------------------------------------------------------------- playback

    def _sim_time_of(self, msg: BagMessage) -> float:
        """The recorded sim time of ``msg`` (module docstring): a /clock's value, else the latest /clock's."""
        if not self._recorded_clock:
            return msg.log_time_ns * 1e-9
        if msg.topic == self.recorded_clock_topic:
            from rosgraph_msgs.msg import Clock as ClockMsg

            return time_to_seconds(deserialize_message(msg.data, ClockMsg).clock)
        return self.sim_time_s

    def _lockstep_hold(self) -> None:
        """Lockstep: nothing to publish this turn; sleep until the idle timer or an acknowledgement."""
        assert self._lockstep_timer is not None  # lockstep turns run on it
        self._lockstep_timer.cancel()

    def _publish_next(self) -> None:
        """Lockstep: publish one message per call (paused or held: none); done after the last."""
        if self._done.is_set():
            return
        if not self._running.is_set() or time.monotonic() < self._lockstep_begin_s:
            return self._lockstep_hold()
        try:
            if self._subscribers_missing():
                return self._lockstep_hold()
            if self._next is None and not self._stop.is_set():
                msg = next(self._pending_messages, None)
                self._next = (msg, self._sim_time_of(msg)) if msg is not None else None
            if self._next is None:
                if self._flow_behind():
                    return self._lockstep_hold()
                self._lockstep_end()
                return
            if self._flow_holds(self._next[1]):
                return self._lockstep_hold()
            self._publish(*self._next)
            self._next = None
        except Exception as err:  # noqa: BLE001 - reported through self.error, as on the thread
            self._fail(err)
            self._lockstep_end()

    def _lockstep_end(self) -> None:
        assert self._lockstep_timer is not None  # lockstep turns run on it
        self._lockstep_timer.cancel()
        self._lockstep_idle.cancel()
        self._done.set()

    def _fail(self, err: BaseException) -> None:
        if not self.context.ok():  # shut down under the thread (Ctrl-C, SIGTERM): not a failure
            self._stop.set()
            return
        self.error = err
        if not isinstance(err, ReplayWaitError):  # a wait error is the caller's to report (one line)
            self.get_logger().error(f"replay failed: {err!r}")

    def _run_safely(self) -> None:
        try:
            self._play()
        except BaseException as err:  # noqa: BLE001 - reported through self.error
            self._fail(err)
        finally:
            self._done.set()

    def _play(self) -> None:
        if self._stop.wait(self._startup_delay):
            return
        if not self._sleep_until(lambda: not self._subscribers_missing()):
            return
        timeline = _Timeline(self.rate if not self._as_fast else math.inf)
        for msg in self._reader.messages(list(self.channels)):
            sim_s = self._sim_time_of(msg)
            if self._flow_holds(sim_s):
                if not self._sleep_until(lambda sim_s=sim_s: not self._flow_holds(sim_s)):
                    return
                timeline.catch_up(msg.log_time_ns)  # resume the time line from here, not with a burst
            if not self._wait_until(timeline, msg.log_time_ns):
                return
            self._publish(msg, sim_s)
        if self._sleep_until(lambda: not self._flow_behind()):
            self._wait_for_delivery()

    def _wait_for_delivery(self) -> None:
        """Until every reliable subscriber has the last samples (a process that exits at once would drop
        what is still in flight); bounded by the wait timeout, a warning then."""
        deadline = time.monotonic() + self.wait_timeout_s
        for topic, publisher in self._published_publishers().items():
            left_s = max(deadline - time.monotonic(), 0.0)
            try:
                acked = publisher.wait_for_all_acked(Duration(seconds=left_s))
            except Exception:  # noqa: BLE001 - the context is shutting down: nobody is waiting any more
                return
            if not acked:
                self.get_logger().warning(
                    f"{topic}: not every subscriber acknowledged the last samples within {self.wait_timeout_s:.1f} s"
                )

    def _wait_until(self, timeline: _Timeline, log_ns: int) -> bool:
        """Sleep until the wall time of ``log_ns``, honouring pause/stop; False if stopped."""
        while True:
            if not self._running.is_set():
                paused_at = time.monotonic()
                self._running.wait()
                timeline.shift(time.monotonic() - paused_at)
            if self._stop.is_set():
                return False
            delay = timeline.delay_s(log_ns)
            if delay <= 0:
                return True
            step = min(delay, self._clock_period, 0.1)
            if self._stop.wait(step):
                return False
            if self._clock_pub is not None and delay > step:
                self._publish_clock(timeline.recorded_now_ns())

    def _publish(self, msg: BagMessage, sim_s: float) -> None:
        if self._clock_pub is not None:
            self._publish_clock(msg.log_time_ns)
        self._publishers_by_topic[msg.topic].publish(msg.data)
        if self._recorded_clock and msg.topic == self.recorded_clock_topic:
            self._clock_published(sim_s)
        self.sim_time_s = max(self.sim_time_s, sim_s)
        self.published.append((msg.topic, time.monotonic_ns()))

    def _publish_clock(self, time_ns: int) -> None:
        if self._clock_pub is not None and time_ns > getattr(self, "_last_clock_ns", -1):
            self._last_clock_ns = time_ns
            self._clock_pub.publish(clock_message(time_ns))
            self._clock_published(time_ns * 1e-9)

    def _clock_published(self, t_s: float) -> None:
        """Book a /clock sample with the flow gate (what the consumers will acknowledge)."""
        if self.flow is None:
            return
        self.flow.produced(t_s)
        slowest = self.flow.slowest()
        if slowest is not None and t_s > 0.0:
            self.max_lead_s = max(self.max_lead_s, t_s - slowest[1])


class _Timeline:
    """Maps recorded log time (ns) to wall time (monotonic s) for a playback rate."""

    def __init__(self, rate: float) -> None:
        self.rate = rate
        self.first_log_ns: int | None = None
        self.wall_start = 0.0

    def delay_s(self, log_ns: int) -> float:
        """Seconds to wait before ``log_ns`` is due (<= 0: now)."""
        if self.first_log_ns is None:
            self.first_log_ns, self.wall_start = log_ns, time.monotonic()
            return 0.0
        if math.isinf(self.rate):
            return 0.0
        due = self.wall_start + (log_ns - self.first_log_ns) * 1e-9 / self.rate
        return due - time.monotonic()

    def shift(self, seconds: float) -> None:
        """Move the time line later by ``seconds`` (after a pause)."""
        self.wall_start += seconds

    def catch_up(self, log_ns: int) -> None:
        """Move the time line so that ``log_ns`` is due now if it is overdue (after the flow gate held it)."""
        if self.first_log_ns is not None and not math.isinf(self.rate):
            self.shift(max(-self.delay_s(log_ns), 0.0))

    def recorded_now_ns(self) -> int:
        """The recorded time that corresponds to now."""
        if self.first_log_ns is None or math.isinf(self.rate):
            return self.first_log_ns or 0
        return self.first_log_ns + int((time.monotonic() - self.wall_start) * self.rate * 1e9)


# --------------------------------------------------------------------------- command line


def _parse_rate(text: str) -> float:
    value = float(text)
    if value < 0 or math.isnan(value):
        raise argparse.ArgumentTypeError("rate must be >= 0 (0 or inf = as fast as possible)")
    return value


def _parse_subscriber_count(text: str) -> tuple[str, int]:
    """'TOPIC=N' (or 'TOPIC': one subscriber)."""
    topic, sep, count = text.rpartition("=") if "=" in text else (text, "", "1")
    try:
        n = int(count)
    except ValueError:
        n = 0
    if not topic or n < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: expected TOPIC=N with N >= 1")
    return topic, n


def _parse_seconds(text: str) -> float:
    value = float(text)
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError("must be a finite number of seconds >= 0")
    return value


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    """Command line of ``haps-replay`` (ROS arguments are stripped beforehand)."""
    ap = argparse.ArgumentParser(prog="haps-replay", description=__doc__.split("\n")[0])
    ap.add_argument("bag", help="recording (.mcap)")
    ap.add_argument(
        "--rate", type=_parse_rate, default=1.0, help="playback speed factor; 0 or inf = as fast as possible"
    )
    ap.add_argument("--topics", nargs="+", default=None, help="only these topics (recorded names)")
    ap.add_argument("--no-clock", action="store_true", help="do not publish /clock")
    ap.add_argument(
        "--start-paused", action="store_true", help="create publishers, then wait for Enter on stdin before playing"
    )
    ap.add_argument(
        "--delay",
        type=_parse_seconds,
        default=0.5,
        help="seconds to wait after creating publishers, before the waits below",
    )
    ap.add_argument(
        "--wait-for-subscribers",
        nargs="+",
        type=_parse_subscriber_count,
        default=[],
        metavar="TOPIC=N",
        help="before the first message, wait until TOPIC has N subscribers",
    )
    ap.add_argument(
        "--wait-timeout",
        type=_parse_seconds,
        default=DEFAULT_WAIT_TIMEOUT_S,
        metavar="S",
        help="give up on each wait (subscribers, flow consumers' hello and final acknowledgement) "
        "after S seconds: exit 1 naming what was missing",
    )
    ap.add_argument(
        "--flow-consumers",
        nargs="+",
        default=[],
        metavar="NAME",
        help="never run more than --flow-window-s ahead of these nodes' flow/ack (e.g. ground_station)",
    )
    ap.add_argument(
        "--flow-window-s",
        type=float,
        default=DEFAULT_FLOW_WINDOW_S,
        help="recorded sim seconds the replay may lead the slowest flow consumer",
    )
    ap.add_argument(
        "--flow-settle-s",
        type=_parse_seconds,
        default=DEFAULT_FLOW_SETTLE_S,
        help="wall seconds with every flow consumer present before the first /clock",
    )
    ap.add_argument(
        "--namespace",
        default=None,
        metavar="NS",
        help="publish the recorded graph in NS (default: the names as recorded)",
    )
    ap.add_argument(
        "--recorded-namespace",
        default=None,
        metavar="NS",
        help="the recorded graph's namespace (default: that of its clock topic, else /)",
    )
    ap.add_argument("--quiet", action="store_true", help="no progress line")
    return ap.parse_args(argv)


def _replayer(opts: argparse.Namespace) -> Replayer:
    return Replayer(
        opts.bag,
        rate=opts.rate,
        topics=opts.topics,
        publish_clock=not opts.no_clock,
        start_paused=opts.start_paused,
        startup_delay_s=opts.delay,
        namespace=opts.namespace,
        recorded_namespace=opts.recorded_namespace,
        wait_for_subscribers=dict(opts.wait_for_subscribers),
        wait_timeout_s=opts.wait_timeout,
        flow_consumers=opts.flow_consumers,
        flow_window_s=opts.flow_window_s,
        flow_settle_s=opts.flow_settle_s,
    )


def _spin_until_done(node: Replayer, opts: argparse.Namespace) -> int:
    """Spin the node (the flow gate's acknowledgements) while it plays; the exit code."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    progress = ProgressLine(enabled=not opts.quiet, log_period_s=PROGRESS_PERIOD_S)
    node.start()
    if opts.start_paused:
        try:
            input("paused: press Enter to play ")
        except EOFError:  # no terminal: play
            pass
        node.resume()
    while rclpy.ok() and not node.done:
        executor.spin_once(timeout_sec=0.1)
        if not node.done:  # the last line is close()'s
            progress.update(node.progress_fields)
    progress.close(node.progress_fields)
    if not rclpy.ok():  # shut down from outside (Ctrl-C, SIGTERM): exit quietly
        return 0
    if node.error is not None:
        err = node.error
        text = str(err) if isinstance(err, ReplayWaitError) else f"replay failed: {type(err).__name__}: {err}"
        print(f"haps-replay: {text}", file=sys.stderr)
        return 1
    return 0


def main(args: list[str] | None = None) -> int:
    """Console entry ``haps-replay``; a file that is not a ROS 2 MCAP exits 2 with one line naming it, a graph
    that is not ready in time exits 1 with one line; Ctrl-C exits 0."""
    default_localhost_discovery()  # before anything touches DDS
    argv = list(sys.argv) if args is None else ["haps-replay", *args]
    node = None
    try:
        opts = parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
        rclpy.init(args=argv)
        try:
            node = _replayer(opts)
        except (McapFormatError, OSError, ValueError) as exc:
            print(f"haps-replay: {exc}", file=sys.stderr)
            return 2
        return _spin_until_done(node, opts)
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        with _sigint_ignored():  # a second Ctrl-C must not interrupt the clean-up with a traceback
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored inside (main thread only: elsewhere Python cannot change handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


if __name__ == "__main__":
    sys.exit(main())
