"""What a node has published, per topic: the other half of "recorded = published".

Nodes create their publishers through ``PublicationLedger.publisher``; the returned object is the rclpy
publisher itself behind a ``publish`` that counts. The mission runners read ``counts`` (in-process) or the
line ``log_line()`` writes at exit (separate processes, ``parse_log_line``), and compare with the recording.
"""

from __future__ import annotations

import json
import threading
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # a type only: parse_log_line (mission runners) must not need rclpy
    from rclpy.node import Node

LOG_PREFIX = "published per topic: "


class CountedPublisher:
    """An rclpy publisher whose ``publish`` is counted in its ledger; everything else is the publisher's."""

    def __init__(self, publisher: Any, ledger: PublicationLedger):
        self._publisher = publisher
        self._ledger = ledger

    def publish(self, msg: Any) -> None:
        self._publisher.publish(msg)
        self._ledger.count(self._publisher.topic_name)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._publisher, name)


class PublicationLedger:
    """Per-topic publication counts of one node (thread-safe: the ground station publishes from a worker)."""

    def __init__(self, node: Node):
        self._node = node
        self._lock = threading.Lock()
        self.counts: dict[str, int] = {}

    def publisher(self, msg_type: Any, topic: str, qos: Any) -> CountedPublisher:
        publisher = self._node.create_publisher(msg_type, topic, qos)
        with self._lock:
            self.counts.setdefault(publisher.topic_name, 0)
        return CountedPublisher(publisher, self)

    def count(self, topic: str) -> None:
        with self._lock:
            self.counts[topic] = self.counts.get(topic, 0) + 1

    def log_line(self) -> str:
        """One machine-readable line for the node's exit log."""
        with self._lock:
            return LOG_PREFIX + json.dumps(dict(sorted(self.counts.items())))


def parse_log_line(text: str) -> dict[str, int] | None:
    """The counts of the last ``log_line`` in a node's log text; None if it never wrote one."""
    found = None
    for line in text.splitlines():
        at = line.find(LOG_PREFIX)
        if at >= 0:
            try:
                found = {str(k): int(v) for k, v in json.loads(line[at + len(LOG_PREFIX) :]).items()}
            except (ValueError, AttributeError):
                continue
    return found


def log_info(node: Any, text: str) -> None:
    """An INFO line through the node's ROS logger, or, once its context is shut down (Ctrl-C, SIGTERM), the same
    line on stderr: the logger would also try /rosout and print an rcl error about the invalid context."""
    if node.context.ok():
        node.get_logger().info(text)
    else:
        import sys

        print(f"[INFO] [{node.get_name()}]: {text}", file=sys.stderr, flush=True)
