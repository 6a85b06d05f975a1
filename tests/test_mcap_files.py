"""ROS-free writer/reader tests: truncated files, foreign files, rosbag2 metadata."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import pytest
from haps_bringup.mcap_recorder import McapBagWriter
from haps_interfaces.mcap_reader import McapBagReader, McapFormatError, read_messages
from haps_interfaces.mcap_schema import QosSpec
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader


def _cdr_string(text: str) -> bytes:
    """CDR (little endian) of std_msgs/String."""
    raw = text.encode() + b"\x00"
    return b"\x00\x01\x00\x00" + len(raw).to_bytes(4, "little") + raw


def _write_bag(path: Path, n: int = 60, chunk: int = 400) -> list[bytes]:
    payloads = [_cdr_string(f"message {i:03d} " + "x" * (i % 7)) for i in range(n)]
    with McapBagWriter(path, chunk_size_bytes=chunk) as w:
        w.add_channel("/chatter", "std_msgs/msg/String", [QosSpec(history=3, depth=0)])
        for i, data in enumerate(payloads):
            w.write("/chatter", data, 1_000_000_000 + i * 1000, 999_000_000 + i)
    return payloads


def _chunk_ends(path: Path) -> list[tuple[int, int]]:
    """(end offset of each chunk record, messages up to and including it)."""
    ends, count = [], 0
    with open(path, "rb") as fh:
        for record in StreamReader(fh, emit_chunks=True).records:
            if isinstance(record, Chunk):
                count += len(_messages_in_chunk(record))
                ends.append((fh.tell(), count))
    return ends


def _messages_in_chunk(chunk: Chunk):
    from mcap.records import Message
    from mcap.stream_reader import breakup_chunk

    return [r for r in breakup_chunk(chunk) if isinstance(r, Message)]


def test_writer_layout_matches_rosbag2_conventions(tmp_path: Path) -> None:
    bag = tmp_path / "run" / "bag.mcap"
    _write_bag(bag)
    with open(bag, "rb") as fh:
        reader = make_reader(fh)
        header, summary = reader.get_header(), reader.get_summary()
        metadata = list(reader.iter_metadata())
    assert header.profile == "ros2"
    (channel,) = summary.channels.values()
    assert channel.message_encoding == "cdr"
    assert set(channel.metadata) == {"offered_qos_profiles", "topic_type_hash"}
    assert summary.schemas[channel.schema_id].encoding == "ros2msg"
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert len(summary.chunk_indexes) > 3
    assert [m.name for m in metadata] == ["rosbag2", "rosbag2"]
    assert "message_count: 60" in metadata[-1].metadata["serialized_metadata"]
    yaml_text = (bag.parent / "metadata.yaml").read_text()
    assert yaml_text.startswith("rosbag2_bagfile_information:\n  version: 9\n")


def test_truncated_file_returns_every_complete_chunk(tmp_path: Path) -> None:
    bag = tmp_path / "full.mcap"
    payloads = _write_bag(bag)
    data = bag.read_bytes()
    ends = _chunk_ends(bag)
    assert len(ends) >= 4
    cuts = sorted(
        {
            9,
            40,
            ends[0][0] - 1,
            ends[0][0],
            ends[1][0] + 3,
            ends[-1][0] - 5,
            ends[-1][0] + 1,
            len(data) - 20,
            len(data) // 2,
        }
    )
    for cut in cuts:
        part = tmp_path / f"cut_{cut}.mcap"
        part.write_bytes(data[:cut])
        expected = max([count for end, count in ends if end <= cut], default=0)
        reader = McapBagReader(part)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            got = [m.data for m in reader.messages()]
        assert len(got) >= expected, f"cut at {cut}"
        assert got == payloads[: len(got)], f"cut at {cut}"
        if len(got) < len(payloads):
            assert reader.report.truncated
            assert any(str(reader.report.stop_offset) in str(w.message) for w in caught)


def test_foreign_files_raise_clear_errors(tmp_path: Path) -> None:
    text = tmp_path / "notes.txt"
    text.write_text("hello, I am not a bag\n")
    js = tmp_path / "data.mcap"
    js.write_text(json.dumps({"topic": "/x", "data": [1, 2, 3]}))
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    for path in (text, js, empty):
        with pytest.raises(McapFormatError, match="not an MCAP file") as err:
            list(read_messages(path))
        assert str(path) in str(err.value)
    with pytest.raises(McapFormatError, match="no such file"):
        McapBagReader(tmp_path / "missing.mcap")


def test_non_ros2_mcap_is_refused(tmp_path: Path) -> None:
    from mcap.writer import Writer

    path = tmp_path / "json_profile.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        sid = w.register_schema("Foo", "jsonschema", b"{}")
        cid = w.register_channel("/foo", "json", sid)
        w.add_message(cid, 1, b"{}", 1)
        w.finish()
    with pytest.raises(McapFormatError, match="profile") as err:
        list(read_messages(path))
    assert str(path) in str(err.value)

    path2 = tmp_path / "json_channel.mcap"
    with open(path2, "wb") as fh:
        w = Writer(fh)
        w.start(profile="ros2", library="test")
        sid = w.register_schema("Foo", "jsonschema", b"{}")
        cid = w.register_channel("/foo", "json", sid)
        w.add_message(cid, 1, b"{}", 1)
        w.finish()
    with pytest.raises(McapFormatError, match="message encoding 'json'"):
        list(read_messages(path2))


def test_reads_rosbag2_reference_files() -> None:
    ref = Path(__file__).resolve().parent / "data" / "ref_talker.mcap"  # recorded by rosbag2
    msgs = list(read_messages(ref))
    assert len(msgs) == 20
    assert {m.topic for m in msgs} == {"/rosout", "/topic"}
