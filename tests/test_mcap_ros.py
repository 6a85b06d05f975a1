"""Recorder and replayer on a live in-process graph (fresh rclpy context per test)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import pytest
from haps_bringup.recorder_node import Recorder
from haps_bringup.replay import Replayer
from haps_interfaces.mcap_reader import McapBagReader, read_messages
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from ros_helpers import fresh_context, spin_until

pytestmark = pytest.mark.ros

LATCHED = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, reliability=ReliabilityPolicy.RELIABLE)
VOLATILE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
EXCLUDE = ["/rosout", "/parameter_events"]


def _messages():
    """(topic, message) samples: String, PointCloud2 with a few KB payload, Odometry."""
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2, PointField
    from std_msgs.msg import String

    out = []
    for i in range(8):
        out.append(("/chatter", String(data=f"hello {i}")))
        cloud = PointCloud2(height=1, width=256, point_step=16, row_step=4096, is_dense=True)
        cloud.header.frame_id = "map"
        cloud.header.stamp.sec = i
        cloud.fields = [PointField(name="x", offset=0, datatype=PointField.FLOAT64, count=1)]
        cloud.data = bytes((i * 7 + k) % 256 for k in range(4096))
        out.append(("/cloud", cloud))
        odom = Odometry()
        odom.header.frame_id, odom.child_frame_id = "map", "base_link"
        odom.pose.pose.position.x = float(i)
        out.append(("/odom", odom))
    return out


def _publishers(node):
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import String

    return {
        "/chatter": node.create_publisher(String, "/chatter", VOLATILE),
        "/cloud": node.create_publisher(PointCloud2, "/cloud", VOLATILE),
        "/odom": node.create_publisher(Odometry, "/odom", VOLATILE),
        "/latched": node.create_publisher(String, "/latched", LATCHED),
    }


def _record(ctx, bag: Path) -> dict[str, list]:
    """Run the graph and the recorder; return what was published (messages per topic).

    Messages, not bytes: CDR padding bytes from serialize_message are not guaranteed to be
    what the middleware sends, so content equality is checked on deserialised messages.
    """
    import rclpy
    from std_msgs.msg import String

    talker = rclpy.create_node("talker", context=ctx)
    pubs = _publishers(talker)
    latched = String(data="the plan")
    pubs["/latched"].publish(latched)  # before the recorder exists: only latching saves it
    recorder = Recorder(
        context=ctx, output_path=str(bag), exclude_topics=EXCLUDE, discovery_period_s=0.1, chunk_size_bytes=8192
    )
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(talker)
    ex.add_node(recorder)
    try:
        assert spin_until(ex, lambda: len(recorder.recorded_topics) == 4, 10.0)
        assert spin_until(ex, lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()), 10.0)
        sent: dict[str, list] = {"/latched": [latched]}
        for topic, msg in _messages():
            pubs[topic].publish(msg)
            sent.setdefault(topic, []).append(msg)
            ex.spin_once(timeout_sec=0.005)
            time.sleep(0.02)  # spread the recording so replay timing is measurable
        total = sum(len(v) for v in sent.values())
        assert spin_until(ex, lambda: recorder.writer.message_count >= total, 10.0)
    finally:
        recorder.destroy_node()
        talker.destroy_node()
        ex.shutdown()
    return sent


def _decoded(raw: dict[str, list[bytes]], like: dict[str, list]) -> dict[str, list]:
    """Deserialise recorded CDR with the classes of the sent messages."""
    return {t: [deserialize_message(b, type(like[t][0])) for b in v] for t, v in raw.items()}


def test_round_trip_read_by_mcap_ros2_and_rosbags(tmp_path: Path) -> None:
    from mcap_ros2.reader import read_ros2_messages
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag = tmp_path / "bag.mcap"
    with fresh_context() as ctx:
        sent = _record(ctx, bag)

    ours: dict[str, list] = {}
    for m in read_messages(bag):
        ours.setdefault(m.topic, []).append(m.data)
    assert _decoded(ours, sent) == sent
    channels = McapBagReader(bag).channels()
    assert channels["/latched"].qos_profiles[0].is_transient_local
    assert channels["/cloud"].type_hash.startswith("RIHS01_")

    decoded = {}
    for m in read_ros2_messages(str(bag)):
        decoded.setdefault(m.channel.topic, []).append(m.ros_msg)
    assert [d.data for d in decoded["/chatter"]] == [f"hello {i}" for i in range(8)]
    assert [bytes(c.data) for c in decoded["/cloud"]] == [
        bytes((i * 7 + k) % 256 for k in range(4096)) for i in range(8)
    ]
    assert [o.pose.pose.position.x for o in decoded["/odom"]] == [float(i) for i in range(8)]

    store = get_typestore(Stores.ROS2_JAZZY)
    for source in (bag, tmp_path):  # the .mcap itself, and the bag directory (metadata.yaml)
        with AnyReader([source], default_typestore=store) as reader:
            counts = {c.topic: c.msgcount for c in reader.connections}
            assert counts == {t: len(v) for t, v in sent.items()}
            got: dict[str, list] = {}
            chatter = []
            for conn, _t, raw in reader.messages():
                got.setdefault(conn.topic, []).append(bytes(raw))
                if conn.topic == "/chatter":
                    chatter.append(reader.deserialize(raw, conn.msgtype).data)
            assert got == ours  # same bytes as our reader
            assert chatter == [f"hello {i}" for i in range(8)]
            latched = next(c for c in reader.connections if c.topic == "/latched")
            assert latched.ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"


_CHILD = textwrap.dedent("""
    import sys, time, rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import String
    from haps_bringup.recorder_node import Recorder
    rclpy.init()
    node = rclpy.create_node("sigkill_talker")
    pub = node.create_publisher(String, "/sigkill_topic", 100)
    rec = Recorder(output_path=sys.argv[1], topics=["/sigkill_topic"],
                   discovery_period_s=0.1, chunk_size_bytes=2000, max_chunk_interval_s=0.0)
    ex = SingleThreadedExecutor(); ex.add_node(node); ex.add_node(rec)
    while pub.get_subscription_count() < 1:
        ex.spin_once(timeout_sec=0.05)
    i = 0
    while True:
        pub.publish(String(data="sample %05d " % i + "y" * 100)); i += 1
        ex.spin_once(timeout_sec=0.002)
        if rec.writer.message_count and rec.writer.message_count % 50 == 0:
            print("written", rec.writer.message_count, flush=True)
""")


def test_sigkill_keeps_every_complete_chunk(tmp_path: Path) -> None:
    bag = tmp_path / "killed.mcap"
    env = dict(os.environ)
    proc = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(bag)], env=env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True
    )
    try:
        written = 0
        deadline = time.monotonic() + 30
        while written < 200 and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if line.startswith("written"):
                written = int(line.split()[1])
        assert written >= 200, "recorder subprocess did not record"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    reader = McapBagReader(bag)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        got = [m.data for m in reader.messages()]
    # 2000-byte chunks of ~130-byte messages: at most one unfinished chunk (~16 msgs) lost.
    assert len(got) >= written - 20
    assert reader.report.truncated  # no footer: read linearly up to the kill
    texts = [g[8:-1].decode()[:12] for g in got]
    assert texts == [f"sample {i:05d}" for i in range(len(got))]


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def test_replay_reproduces_bytes_order_timing_and_latching(tmp_path: Path) -> None:
    import rclpy
    from std_msgs.msg import String

    bag = tmp_path / "rec.mcap"
    with fresh_context() as ctx:
        sent = _record(ctx, bag)
    recorded = list(read_messages(bag))
    rate = 2.0

    with fresh_context() as ctx:
        replayer = Replayer(str(bag), rate=rate, context=ctx, startup_delay_s=0.0, start_paused=True)
        listener = rclpy.create_node("listener", context=ctx)
        got: list[tuple[str, bytes, float]] = []
        for topic, ch in replayer.channels.items():
            if topic == "/latched":
                continue
            from haps_bringup.recorder_node import message_class

            def cb(data, topic=topic):
                got.append((topic, data, time.monotonic()))

            listener.create_subscription(message_class(ch.type_name), topic, cb, QoSProfile(depth=100), raw=True)
        clock_seen = []
        from rosgraph_msgs.msg import Clock

        listener.create_subscription(Clock, "/clock", clock_seen.append, 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(listener)
        ex.add_node(replayer)
        try:
            assert spin_until(
                ex,
                lambda: all(
                    replayer.publisher_of(t).get_subscription_count() >= 1 for t in replayer.channels if t != "/latched"
                ),
                10.0,
            )
            replayer.start()
            replayer.resume()
            assert spin_until(ex, lambda: replayer.done, 20.0)
            n_volatile = sum(len(v) for t, v in sent.items() if t != "/latched")
            assert spin_until(ex, lambda: len(got) >= n_volatile, 5.0)
            # synthesised /clock (the recording has none) ends at the last log time
            last_ns = recorded[-1].log_time_ns
            assert spin_until(ex, lambda: clock_seen and _ns(clock_seen[-1].clock) == last_ns, 5.0)
            # a late subscriber still gets the latched sample
            late: list[bytes] = []
            listener.create_subscription(String, "/latched", late.append, LATCHED, raw=True)
            assert spin_until(ex, lambda: late, 5.0)
        finally:
            replayer.destroy_node()
            listener.destroy_node()
            ex.shutdown()

    assert [deserialize_message(b, String) for b in late] == sent["/latched"]
    # bytes and order: per topic exactly the recorded CDR (cross-topic arrival order is not
    # defined by DDS, so the global order is checked on the publish side)
    for topic in ("/chatter", "/cloud", "/odom"):
        assert [d for t, d, _ in got if t == topic] == [m.data for m in recorded if m.topic == topic]
    assert [t for t, _ in replayer.published] == [m.topic for m in recorded]
    clock_ns = [_ns(c.clock) for c in clock_seen]
    assert clock_ns == sorted(clock_ns) and clock_ns[0] >= recorded[0].log_time_ns
    # relative timing: publish instants follow the log-time offsets divided by the rate;
    # tolerance: thread wake-up and GIL latency on a loaded 2-core machine
    tol_s = 0.03
    t0_rec, t0_pub = recorded[0].log_time_ns, replayer.published[0][1]
    for m, (_topic, wall_ns) in zip(recorded, replayer.published):
        want_s = (m.log_time_ns - t0_rec) * 1e-9 / rate
        assert abs((wall_ns - t0_pub) * 1e-9 - want_s) < tol_s
    span_s = (recorded[-1].log_time_ns - t0_rec) * 1e-9
    assert span_s > 0.3
    # receive side: arrival follows too (looser: executor spin granularity 20 ms + delivery)
    first_rx = got[0][2]
    rx_by_data = {d: t_rx for _t, d, t_rx in got}
    for m in recorded[1:]:
        if m.topic != "/latched":
            want_s = (m.log_time_ns - recorded[1].log_time_ns) * 1e-9 / rate
            assert abs((rx_by_data[m.data] - first_rx) - want_s) < 0.1


def test_replay_as_fast_as_possible_keeps_order(tmp_path: Path) -> None:
    import rclpy
    from haps_bringup.mcap_recorder import McapBagWriter
    from haps_interfaces.mcap_schema import QosSpec
    from std_msgs.msg import String

    bag = tmp_path / "fast.mcap"
    payloads = [serialize_message(String(data=f"n{i:03d}")) for i in range(200)]
    with McapBagWriter(bag, chunk_size_bytes=1000) as w:
        w.add_channel("/fast", "std_msgs/msg/String", [QosSpec(history=3, depth=0)])
        for i, data in enumerate(payloads):  # 10 s of recorded time
            w.write("/fast", data, 5_000_000_000 + i * 50_000_000)
    with fresh_context() as ctx:
        replayer = Replayer(str(bag), rate=0.0, context=ctx, startup_delay_s=0.0)
        listener = rclpy.create_node("fast_listener", context=ctx)
        got: list[bytes] = []
        listener.create_subscription(String, "/fast", got.append, QoSProfile(depth=1000), raw=True)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(listener)
        try:
            pub = replayer.publisher_of("/fast")
            assert spin_until(ex, lambda: pub.get_subscription_count() >= 1, 10.0)
            t0 = time.monotonic()
            replayer.start()
            assert spin_until(ex, lambda: replayer.done, 10.0)
            elapsed = time.monotonic() - t0
            assert spin_until(ex, lambda: len(got) >= len(payloads), 5.0)
        finally:
            replayer.destroy_node()
            listener.destroy_node()
            ex.shutdown()
    assert got == payloads
    assert elapsed < 3.0  # far below the 10 s recorded
