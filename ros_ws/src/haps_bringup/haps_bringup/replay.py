"""Replay an MCAP recording onto the graph: ``haps-replay <file.mcap> [--rate R] ...``.

Each message is republished (as the recorded CDR bytes) at its recorded log time, scaled by
``rate`` (2.0 = twice as fast; 0 or ``inf`` = as fast as possible, still in order), on a
publisher whose QoS follows the recorded ``offered_qos_profiles`` so latched topics stay
latched. ``/clock`` is republished from the recording if it was recorded; otherwise it is
synthesised from the log times (before each message and at ``clock_rate_hz`` while waiting)
so that ``use_sim_time`` subscribers see the recorded time line.

Publishing runs on a background thread (precise sleeps, independent of any executor); the
:class:`Replayer` node itself has no callbacks, so it can sit in any executor or none.

With ``lockstep=True`` there is no thread: a steady timer of the node publishes the next message, one
per executor turn, in log-time order and as fast as the executor turns (``rate`` is ignored). Put the
node in the subscribers' executor: rclpy's executor runs a ready timer once and takes one message per
ready subscription per turn, so an in-process subscriber never falls behind, however long its callback
takes (a free-running thread would overflow its keep_last queue while it forms an image).
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import rclpy
from haps_interfaces.mcap_reader import BagMessage, ChannelInfo, McapBagReader, McapFormatError
from haps_interfaces.mcap_schema import DURATION_INFINITE_NS, QosSpec
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from haps_bringup.recorder_node import message_class

CLOCK_TOPIC = "/clock"
#: keep_last depth used for volatile topics whose recorded depth is unknown (0).
DEFAULT_VOLATILE_DEPTH = 100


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
    depth = first.depth if first.history == 1 and first.depth > 0 else (
        1 if latched else DEFAULT_VOLATILE_DEPTH)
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


class Replayer(Node):
    """Republish a recording with its original timing; see the module docstring.

    Use: ``r = Replayer(path, context=ctx); r.start(); ...; r.wait(timeout)``. Publishers are
    created in the constructor; ``start()`` waits ``startup_delay_s`` (so subscribers can
    match) and then plays on a thread. ``published`` lists (topic, wall ns) of what was sent.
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
        **node_kwargs: Any,
    ) -> None:
        """Open ``path`` (raises McapFormatError for a foreign file) and create publishers."""
        super().__init__(node_name, **node_kwargs)
        self.path = path
        self.rate = float(rate)
        self._as_fast = self.rate <= 0 or math.isinf(self.rate)
        self._reader = McapBagReader(path)
        self._topics = set(topics) if topics is not None else None
        self._clock_period = 1.0 / clock_rate_hz if clock_rate_hz > 0 else math.inf
        self._startup_delay = startup_delay_s
        self.channels = self._selected_channels(publish_clock)
        self._recorded_clock = CLOCK_TOPIC in self.channels
        self._publishers_by_topic = {
            topic: self.create_publisher(
                message_class(ch.type_name), topic, replay_qos(ch.qos_profiles))
            for topic, ch in self.channels.items()
        }
        self._clock_pub = None
        if publish_clock and not self._recorded_clock:
            from rosgraph_msgs.msg import Clock
            self._clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, 10)
        self._running = threading.Event()
        if not start_paused:
            self._running.set()
        self._stop = threading.Event()
        self._done = threading.Event()
        self._thread: threading.Thread | None = None
        self.published: list[tuple[str, int]] = []
        self.error: BaseException | None = None
        self._lockstep = lockstep
        self._pending_messages: Iterator[BagMessage] | None = None
        self._lockstep_timer = None

    # ----------------------------------------------------------------------- control

    def _selected_channels(self, publish_clock: bool) -> dict[str, ChannelInfo]:
        channels = self._reader.channels()
        return {
            t: ch for t, ch in channels.items()
            # A recorded /clock follows publish_clock, not the topic filter.
            if (t == CLOCK_TOPIC and publish_clock)
            or (t != CLOCK_TOPIC and (self._topics is None or t in self._topics))
        }

    def start(self) -> None:
        """Start playing on a background thread, or on the lockstep timer (no-op if already started)."""
        if self._lockstep:
            if self._lockstep_timer is None:
                self._pending_messages = iter(self._reader.messages(list(self.channels)))
                self._lockstep_begin_s = time.monotonic() + self._startup_delay  # subscribers match first
                steady = Clock(clock_type=ClockType.STEADY_TIME)
                self._lockstep_timer = self.create_timer(0.0, self._publish_next, clock=steady)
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

    # ----------------------------------------------------------------------- playback

    def _publish_next(self) -> None:
        """Lockstep: publish one message per call (paused: none); done after the last."""
        if self._done.is_set() or not self._running.is_set() or time.monotonic() < self._lockstep_begin_s:
            return
        try:
            msg = next(self._pending_messages, None) if not self._stop.is_set() else None
            if msg is None:
                self._lockstep_timer.cancel()
                self._done.set()
                return
            self._publish(msg)
        except Exception as err:  # noqa: BLE001 - reported through self.error, as on the thread
            self.error = err
            self.get_logger().error(f"replay failed: {err!r}")
            self._lockstep_timer.cancel()
            self._done.set()

    def _run_safely(self) -> None:
        try:
            self._play()
        except BaseException as err:  # noqa: BLE001 - reported through self.error
            self.error = err
            self.get_logger().error(f"replay failed: {err!r}")
        finally:
            self._done.set()

    def _play(self) -> None:
        if self._stop.wait(self._startup_delay):
            return
        timeline = _Timeline(self.rate if not self._as_fast else math.inf)
        wanted = list(self.channels)
        for msg in self._reader.messages(wanted):
            if not self._wait_until(timeline, msg.log_time_ns):
                return
            self._publish(msg)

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

    def _publish(self, msg: BagMessage) -> None:
        if self._clock_pub is not None:
            self._publish_clock(msg.log_time_ns)
        self._publishers_by_topic[msg.topic].publish(msg.data)
        self.published.append((msg.topic, time.monotonic_ns()))

    def _publish_clock(self, time_ns: int) -> None:
        if time_ns > getattr(self, "_last_clock_ns", -1):
            self._last_clock_ns = time_ns
            self._clock_pub.publish(clock_message(time_ns))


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

    def recorded_now_ns(self) -> int:
        """The recorded time that corresponds to now."""
        if self.first_log_ns is None or math.isinf(self.rate):
            return self.first_log_ns or 0
        return self.first_log_ns + int((time.monotonic() - self.wall_start) * self.rate * 1e9)


def _parse_rate(text: str) -> float:
    value = float(text)
    if value < 0 or math.isnan(value):
        raise argparse.ArgumentTypeError("rate must be >= 0 (0 or inf = as fast as possible)")
    return value


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    """Command line of ``haps-replay`` (ROS arguments are stripped beforehand)."""
    ap = argparse.ArgumentParser(prog="haps-replay", description=__doc__.split("\n")[0])
    ap.add_argument("bag", help="recording (.mcap)")
    ap.add_argument("--rate", type=_parse_rate, default=1.0,
                    help="playback speed factor; 0 or inf = as fast as possible")
    ap.add_argument("--topics", nargs="+", default=None, help="only these topics")
    ap.add_argument("--no-clock", action="store_true", help="do not publish /clock")
    ap.add_argument("--start-paused", action="store_true",
                    help="create publishers, then wait for Enter on stdin before playing")
    ap.add_argument("--delay", type=float, default=0.5,
                    help="seconds to wait after creating publishers (discovery)")
    return ap.parse_args(argv)


def main(args: list[str] | None = None) -> None:
    """Console entry ``haps-replay``; a file that is not a ROS 2 MCAP exits 2 with one line naming it."""
    argv = list(sys.argv) if args is None else ["haps-replay", *args]
    rclpy.init(args=argv)
    opts = parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    node = None
    try:
        try:
            McapBagReader(opts.bag).channels()
        except (McapFormatError, OSError) as exc:
            print(f"haps-replay: {exc}", file=sys.stderr)
            raise SystemExit(2) from None
        node = Replayer(opts.bag, rate=opts.rate, topics=opts.topics,
                        publish_clock=not opts.no_clock, start_paused=opts.start_paused,
                        startup_delay_s=opts.delay)
        node.start()
        if opts.start_paused:
            input("paused: press Enter to play ")
            node.resume()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not node.done:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    main()
