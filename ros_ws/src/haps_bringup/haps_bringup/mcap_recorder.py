"""MCAP bag writer in rosbag2's convention (no rclpy): CDR bytes in, one ``.mcap`` out.

Crash discipline: messages accumulate in an in-memory chunk; as soon as a chunk is complete
(``chunk_size_bytes`` reached, or ``max_chunk_interval_s`` elapsed since the chunk's first
message) it is compressed, written and the file is flushed to the OS. A process killed with
SIGKILL therefore loses at most the chunk in progress; everything before it is on disk and
readable by :mod:`haps_interfaces.mcap_reader` (or ``mcap recover``). ``close()`` writes the summary,
the final rosbag2 metadata record and, optionally, a rosbag2 ``metadata.yaml`` beside the file.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Self

import mcap
from haps_interfaces.mcap_schema import (
    JAZZY_METADATA_VERSION,
    MESSAGE_ENCODING,
    PROFILE,
    SCHEMA_ENCODING,
    QosSpec,
    build_schema_text,
    channel_metadata,
    qos_to_yaml_lines,
)
from mcap.writer import CompressionType, Writer

DEFAULT_CHUNK_SIZE_BYTES = 1024 * 1024
LIBRARY = f"haps_bringup mcap_recorder 0.1.0 (python mcap {getattr(mcap, '__version__', '?')})"
#: time value rosbag2 stores as starting time of a bag without messages.
_NO_START = 9223372036854775807
_EMPTY = '""'  # an empty YAML string, as yaml-cpp quotes it


@dataclass
class _TopicStats:
    type_name: str
    channel_id: int
    qos_profiles: list[QosSpec]
    type_hash: str
    count: int = 0


@dataclass
class _Stats:
    start_ns: int | None = None
    end_ns: int | None = None
    count: int = 0
    topics: dict[str, _TopicStats] = field(default_factory=dict)


class McapBagWriter:
    """Write a rosbag2-style MCAP: profile ``ros2``, zstd chunks, QoS and hash per channel.

    Thread-safe (one lock): subscription callbacks of a multi-threaded executor may write
    concurrently. Times are integer nanoseconds.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        chunk_size_bytes: int = DEFAULT_CHUNK_SIZE_BYTES,
        max_chunk_interval_s: float | None = 5.0,
        write_metadata_yaml: bool = True,
        ros_distro: str = "jazzy",
    ) -> None:
        """Open ``path`` (truncating it) and write the header and an initial metadata record.

        :param chunk_size_bytes: uncompressed chunk size that triggers a write (bytes).
        :param max_chunk_interval_s: also close a chunk once its oldest message is this old
            (wall seconds), bounding what a crash loses on slow topics; None disables it.
        :param write_metadata_yaml: on close, write rosbag2's ``metadata.yaml`` next to the file
            so the directory is a rosbag2 bag (``ros2 bag info <dir>``, rosbags' directory reader).
        """
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._chunk_size = max(int(chunk_size_bytes), 1)
        self._max_interval = max_chunk_interval_s
        self._write_yaml = write_metadata_yaml
        self._ros_distro = ros_distro
        self._lock = threading.RLock()
        self._stats = _Stats()
        self._schemas: dict[str, int] = {}
        self._chunk_opened_at: float | None = None
        self._closed = False
        self._synced_pos = 0
        self._synced_count = 0  # messages written when the file was last synced
        self._write_observers: list[Callable[[str, int], None]] = []
        # The file outlives this call (closed in close()), so no context manager here.
        self._fh: IO[bytes] = open(self.path, "wb")  # noqa: SIM115
        self._writer = Writer(self._fh, chunk_size=self._chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library=LIBRARY)
        # Like rosbag2: a metadata record at open marks the file as a rosbag2 bag even if the
        # process dies before close() writes the final one.
        self._writer.add_metadata("rosbag2", {"serialized_metadata": self._bag_metadata_yaml(0)})
        self._sync_file()

    # ----------------------------------------------------------------------- public API

    @property
    def closed(self) -> bool:
        """True once close() has run."""
        return self._closed

    @property
    def bytes_on_disk(self) -> int:
        """File position after the last complete chunk (what a reader finds if the process dies now)."""
        with self._lock:
            return self._fh.tell() if not self._fh.closed else self._synced_pos

    @property
    def messages_on_disk(self) -> int:
        """Messages in complete chunks handed to the OS (what a reader finds if the process dies now)."""
        with self._lock:
            return self._synced_count

    def add_write_observer(self, observer: Callable[[str, int], None]) -> None:
        """Call ``observer(topic, log_time_ns)`` after each message written (under the writer's lock: keep it
        short). The recorder-kill fault logs what was written with it."""
        with self._lock:
            self._write_observers.append(observer)

    def abandon(self) -> bool:
        """Stop as SIGKILL would (fault injection): no summary, no footer, the chunk in progress is lost;
        later writes are dropped by the recorder (``closed``). True if Python's file buffer was empty, i.e. the
        file on disk ends at the last complete chunk."""
        with self._lock:
            if self._closed:
                return False
            self._closed = True
            unbuffered = self._fh.tell() == self._synced_pos
            if unbuffered:  # closing adds no byte: nothing was written since the last chunk's sync
                self._fh.close()
            return unbuffered

    @property
    def topics(self) -> dict[str, str]:
        """Registered topics: {topic: type name}."""
        with self._lock:
            return {t: s.type_name for t, s in self._stats.topics.items()}

    @property
    def message_count(self) -> int:
        """Messages written so far (including the chunk in progress)."""
        return self._stats.count

    def add_channel(
        self,
        topic: str,
        type_name: str,
        qos_profiles: Sequence[QosSpec] | None = None,
        schema_text: str | None = None,
    ) -> int:
        """Register ``topic`` (idempotent) and return its channel id.

        :param type_name: ``pkg/msg/Type``.
        :param qos_profiles: offered QoS of the topic's publishers (for replay).
        :param schema_text: full ``ros2msg`` text; built from the installed .msg files if None.
        """
        with self._lock:
            self._check_open()
            if topic in self._stats.topics:
                return self._stats.topics[topic].channel_id
            schema_id = self._schema_id(type_name, schema_text)
            profiles = list(qos_profiles or [])
            meta = channel_metadata(type_name, profiles)
            channel_id = self._writer.register_channel(
                topic=topic,
                message_encoding=MESSAGE_ENCODING,
                schema_id=schema_id,
                metadata=meta,
            )
            self._stats.topics[topic] = _TopicStats(type_name, channel_id, profiles, meta.get("topic_type_hash", ""))
            return channel_id

    def write(self, topic: str, cdr_bytes: bytes, log_time_ns: int, publish_time_ns: int | None = None) -> None:
        """Append one message of a registered topic.

        :param log_time_ns: receive time (ns, recorder clock).
        :param publish_time_ns: send time (ns); defaults to ``log_time_ns``.
        """
        with self._lock:
            self._check_open()
            stats = self._stats.topics.get(topic)
            if stats is None:
                raise KeyError(f"topic {topic!r} has no channel: call add_channel first")
            publish = log_time_ns if publish_time_ns is None else publish_time_ns
            stats.count += 1
            self._count_message(int(log_time_ns))
            self._writer.add_message(
                channel_id=stats.channel_id,
                log_time=int(log_time_ns),
                data=bytes(cdr_bytes),
                publish_time=int(publish),
                sequence=stats.count,
            )
            self._after_message()
            for observer in self._write_observers:
                observer(topic, int(log_time_ns))

    def flush(self) -> None:
        """Close the chunk in progress now and push it to the OS (costs compression ratio)."""
        with self._lock:
            if self._closed:
                return
            self._writer.flush()
            self._chunk_opened_at = None
            self._sync_file()

    def poll(self) -> None:
        """Close the chunk in progress if it is older than ``max_chunk_interval_s``.

        Call it from a timer: write() only checks age when a message arrives.
        """
        with self._lock:
            if self._chunk_is_stale():
                self.flush()

    def close(self) -> None:
        """Finish the file (summary, indexes, final metadata); safe to call more than once."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.flush()
                self._writer.add_metadata("rosbag2", {"serialized_metadata": self._bag_metadata_yaml(0)})
                self._writer.finish()
                self._sync_file()
            finally:
                self._fh.close()
            if self._write_yaml:
                self._write_metadata_file()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ----------------------------------------------------------------------- internals

    def _check_open(self) -> None:
        if self._closed:
            raise ValueError(f"{self.path}: writer is closed")

    def _schema_id(self, type_name: str, schema_text: str | None) -> int:
        if type_name not in self._schemas:
            text = schema_text if schema_text is not None else build_schema_text(type_name)
            self._schemas[type_name] = self._writer.register_schema(
                name=type_name, encoding=SCHEMA_ENCODING, data=text.encode("utf-8")
            )
        return self._schemas[type_name]

    def _count_message(self, log_time_ns: int) -> None:
        st = self._stats
        st.count += 1
        st.start_ns = log_time_ns if st.start_ns is None else min(st.start_ns, log_time_ns)
        st.end_ns = log_time_ns if st.end_ns is None else max(st.end_ns, log_time_ns)

    def _after_message(self) -> None:
        # mcap's Writer touches the stream only when it finalises a chunk (the message just
        # added is part of it), so a moved file position means a complete chunk to sync.
        if self._fh.tell() != self._synced_pos:
            self._chunk_opened_at = None
            self._sync_file()
            return
        if self._chunk_opened_at is None:
            self._chunk_opened_at = time.monotonic()
        elif self._chunk_is_stale():
            self.flush()

    def _chunk_is_stale(self) -> bool:
        return (
            self._max_interval is not None
            and self._chunk_opened_at is not None
            and time.monotonic() - self._chunk_opened_at >= self._max_interval
        )

    def _sync_file(self) -> None:
        # flush() hands the bytes to the kernel: enough to survive SIGKILL of this process.
        # (fsync would also survive power loss, at a cost per chunk we do not need here.)
        self._fh.flush()
        self._synced_pos = self._fh.tell()
        self._synced_count = self._stats.count

    # ----------------------------------------------------------------------- rosbag2 metadata

    def _bag_metadata_yaml(self, indent: int) -> str:
        """rosbag2's BagMetadata (version 9) as YAML, ``indent`` spaces deep."""
        st = self._stats
        start = _NO_START if st.start_ns is None else st.start_ns
        duration = 0 if st.start_ns is None or st.end_ns is None else st.end_ns - st.start_ns
        name = self.path.name
        lines = [
            f"version: {JAZZY_METADATA_VERSION}",
            "storage_identifier: mcap",
            "duration:",
            f"  nanoseconds: {duration}",
            "starting_time:",
            f"  nanoseconds_since_epoch: {start}",
            f"message_count: {st.count}",
            "topics_with_message_count:",
        ]
        lines += self._topics_yaml() or ["  []"]
        lines += [
            'compression_format: ""',
            'compression_mode: ""',
            "relative_file_paths:",
            f"  - {name}",
            "files:",
            f"  - path: {name}",
            "    starting_time:",
            f"      nanoseconds_since_epoch: {start}",
            "    duration:",
            f"      nanoseconds: {duration}",
            f"    message_count: {st.count}",
            "custom_data: ~",
            f"ros_distro: {self._ros_distro}",
        ]
        pad = " " * indent
        return "\n".join(pad + line for line in lines)

    def _topics_yaml(self) -> list[str]:
        lines: list[str] = []
        for topic, ts in self._stats.topics.items():
            lines += [
                "  - topic_metadata:",
                f"      name: {topic}",
                f"      type: {ts.type_name}",
                f"      serialization_format: {MESSAGE_ENCODING}",
            ]
            if ts.qos_profiles:
                lines.append("      offered_qos_profiles:")
                for qos in ts.qos_profiles:
                    lines += ["        " + ln for ln in qos_to_yaml_lines(qos)]
            else:
                lines.append("      offered_qos_profiles: []")
            lines += [
                f"      type_description_hash: {ts.type_hash or _EMPTY}",
                f"    message_count: {ts.count}",
            ]
        return lines

    def _write_metadata_file(self) -> None:
        text = "rosbag2_bagfile_information:\n" + self._bag_metadata_yaml(2) + "\n"
        target = self.path.with_name("metadata.yaml")
        tmp = target.with_name(".metadata.yaml.tmp")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, target)
