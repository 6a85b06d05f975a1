"""Robust reading of rosbag2-convention MCAP recordings (no rclpy).

* An intact file is read through its index (``mcap.reader.make_reader``), in log-time order.
* A file without a valid summary/footer (the recorder was killed) is read linearly with the
  stream reader; reading stops at the first incomplete record with a warning naming its
  byte offset, after every complete chunk has been returned.
* A foreign file (not MCAP, another profile, non-CDR channels, non-ROS 2 schemas) raises
  :class:`McapFormatError` naming the file and what is wrong.
"""

from __future__ import annotations

import logging
import os
import struct
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Header, Message, Schema
from mcap.stream_reader import StreamReader

from haps_interfaces.mcap_schema import (
    MESSAGE_ENCODING,
    PROFILE,
    QosSpec,
    qos_profiles_from_yaml,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"
_SCHEMA_ENCODINGS = {"ros2msg", "ros2idl", ""}
_log = logging.getLogger(__name__)


class McapFormatError(ValueError):
    """The file is not a ROS 2 MCAP recording we can replay."""


class TruncatedMcapWarning(UserWarning):
    """The file ends inside a record (crash): the messages after that point are lost."""


@dataclass(frozen=True)
class ChannelInfo:
    """One recorded topic: name, ``pkg/msg/Type``, offered QoS, type hash, schema text."""

    topic: str
    type_name: str
    qos_profiles: tuple[QosSpec, ...]
    type_hash: str
    schema_text: str


@dataclass(frozen=True)
class BagMessage:
    """One recorded message; times in nanoseconds (log = receive, publish = send)."""

    topic: str
    type_name: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int
    channel: ChannelInfo
    sequence: int = 0


@dataclass
class ReadReport:
    """What a read found: whether the file was truncated and where reading stopped (bytes)."""

    truncated: bool = False
    stop_offset: int | None = None
    file_size: int = 0
    reason: str = ""
    channels: dict[str, ChannelInfo] = field(default_factory=dict)


# --------------------------------------------------------------------------- validation


def _check_magic(path: Path) -> int:
    """Raise McapFormatError unless ``path`` starts with the MCAP magic; return its size."""
    if not path.is_file():
        raise McapFormatError(f"{path}: no such file")
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        raise McapFormatError(
            f"{path}: not an MCAP file (starts with {head[:8]!r}, expected the MCAP magic {MCAP_MAGIC!r})"
        )
    return size


def _check_header(path: Path, header: Header) -> None:
    if header.profile != PROFILE:
        raise McapFormatError(f"{path}: MCAP profile is {header.profile!r}, expected {PROFILE!r} (a ROS 2 bag)")


def _channel_info(path: Path, channel: Channel, schema: Schema | None) -> ChannelInfo:
    """Validate one channel as ROS 2 CDR and describe it."""
    if channel.message_encoding != MESSAGE_ENCODING:
        raise McapFormatError(
            f"{path}: channel {channel.topic!r} has message encoding "
            f"{channel.message_encoding!r}, expected {MESSAGE_ENCODING!r}"
        )
    if schema is None:
        raise McapFormatError(f"{path}: channel {channel.topic!r} has no schema (type unknown)")
    if schema.encoding not in _SCHEMA_ENCODINGS:
        raise McapFormatError(
            f"{path}: schema {schema.name!r} has encoding {schema.encoding!r}, expected ros2msg or ros2idl"
        )
    try:
        profiles = qos_profiles_from_yaml(channel.metadata.get("offered_qos_profiles", ""))
    except (ValueError, TypeError) as err:
        # Bad QoS metadata only costs the replay its QoS: warn, do not refuse the file.
        _log.warning("%s: channel %s: unreadable offered_qos_profiles (%s)", path, channel.topic, err)
        profiles = []
    return ChannelInfo(
        topic=channel.topic,
        type_name=schema.name,
        qos_profiles=tuple(profiles),
        type_hash=channel.metadata.get("topic_type_hash", ""),
        schema_text=schema.data.decode("utf-8", errors="replace"),
    )


# --------------------------------------------------------------------------- reader


class McapBagReader:
    """Read a recording: ``channels()`` and ``messages()``; see the module docstring.

    After ``messages()`` is exhausted, ``report`` tells whether the file was truncated.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        """Check that ``path`` is an MCAP file (raises McapFormatError otherwise)."""
        self.path = Path(path)
        self.report = ReadReport(file_size=_check_magic(self.path))

    def channels(self) -> dict[str, ChannelInfo]:
        """All recorded topics {topic: ChannelInfo} (scans a truncated file once)."""
        summary = self._summary()
        if summary is not None:
            return {
                ch.topic: _channel_info(self.path, ch, summary.schemas.get(ch.schema_id))
                for ch in summary.channels.values()
            }
        found: dict[str, ChannelInfo] = {}
        for _ in self._stream_messages(None, found):
            pass
        return found

    def messages(self, topics: Iterable[str] | None = None, log_time_order: bool = True) -> Iterator[BagMessage]:
        """Yield the messages (optionally of ``topics`` only).

        Intact files come in log-time order (``log_time_order``); truncated files in file
        order, which for our recorder is receive order.
        """
        wanted = set(topics) if topics is not None else None
        summary = self._summary()
        if summary is None:
            yield from self._stream_messages(wanted, self.report.channels)
            return
        yield from self._indexed_messages(wanted, log_time_order)

    # ------------------------------------------------------------------- internals

    def _summary(self):  # -> mcap.records.Summary | None
        """The file's summary, or None if the footer/summary is missing or damaged."""
        try:
            with open(self.path, "rb") as fh:
                reader = make_reader(fh)
                _check_header(self.path, reader.get_header())
                summary = reader.get_summary()
        except McapFormatError:
            raise
        except (McapError, struct.error, EOFError, ValueError, OSError) as err:
            _log.debug("%s: no usable summary (%s), reading linearly", self.path, err)
            return None
        if summary is None or (summary.statistics and summary.statistics.message_count and not summary.chunk_indexes):
            return None
        return summary

    def _indexed_messages(self, wanted: set[str] | None, log_time_order: bool) -> Iterator[BagMessage]:
        infos: dict[int, ChannelInfo] = {}
        with open(self.path, "rb") as fh:
            reader = make_reader(fh)
            for schema, channel, message in reader.iter_messages(
                topics=list(wanted) if wanted is not None else None,
                log_time_order=log_time_order,
            ):
                info = infos.get(channel.id)
                if info is None:
                    info = infos[channel.id] = _channel_info(self.path, channel, schema)
                    self.report.channels[info.topic] = info
                yield _bag_message(info, message)

    def _stream_messages(self, wanted: set[str] | None, found: dict[str, ChannelInfo]) -> Iterator[BagMessage]:
        schemas: dict[int, Schema] = {}
        infos: dict[int, ChannelInfo] = {}
        with open(self.path, "rb") as fh:
            reader = StreamReader(fh, validate_crcs=True)
            records = reader.records
            last_good = 0
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    break
                except Exception as err:  # noqa: BLE001 - any parse failure is truncation
                    self._note_truncation(last_good, err)
                    return
                last_good = fh.tell()
                if isinstance(record, Header):
                    _check_header(self.path, record)
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    info = _channel_info(self.path, record, schemas.get(record.schema_id))
                    infos[record.id] = found[info.topic] = info
                elif isinstance(record, Message):
                    known = infos.get(record.channel_id)
                    if known is not None and (wanted is None or known.topic in wanted):
                        yield _bag_message(known, record)
                elif isinstance(record, Footer):
                    break

    def _note_truncation(self, offset: int, err: Exception) -> None:
        rep = self.report
        rep.truncated, rep.stop_offset = True, offset
        rep.reason = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
        warnings.warn(
            f"{self.path}: truncated MCAP (file size {rep.file_size} bytes); stopped at byte "
            f"offset {offset}, after the last complete record ({rep.reason}); messages after "
            "that offset are lost",
            TruncatedMcapWarning,
            stacklevel=3,
        )


def _bag_message(info: ChannelInfo, message: Message) -> BagMessage:
    return BagMessage(
        topic=info.topic,
        type_name=info.type_name,
        data=bytes(message.data),
        log_time_ns=message.log_time,
        publish_time_ns=message.publish_time,
        channel=info,
        sequence=message.sequence,
    )


def read_messages(
    path: str | os.PathLike, topics: Iterable[str] | None = None, log_time_order: bool = True
) -> Iterator[BagMessage]:
    """Shortcut: ``McapBagReader(path).messages(topics, log_time_order)``."""
    return McapBagReader(path).messages(topics, log_time_order)


def read_channels(path: str | os.PathLike) -> dict[str, ChannelInfo]:
    """Shortcut: ``McapBagReader(path).channels()``."""
    return McapBagReader(path).channels()
