"""Schema text, type hash and QoS YAML against recordings made by rosbag2 itself."""

from __future__ import annotations

from pathlib import Path

import pytest
from haps_interfaces.mcap_schema import (
    DURATION_INFINITE_NS,
    QosSpec,
    build_schema_text,
    qos_profiles_from_yaml,
    qos_profiles_to_yaml,
    split_schema_text,
    type_hash,
)
from mcap.reader import make_reader

REF_DIR = Path(__file__).resolve().parent / "data"  # recorded by rosbag2 (rosbag2_storage_mcap)
TALKER = REF_DIR / "ref_talker.mcap"
ONLY_TOPICS = REF_DIR / "ref_only_topics.mcap"


def _summary(path: Path):
    with open(path, "rb") as fh:
        return make_reader(fh).get_summary()


def _schemas(path: Path) -> dict[str, str]:
    return {s.name: s.data.decode() for s in _summary(path).schemas.values()}


def _loader_from(schema_name: str, text: str):
    """A .msg loader serving the texts rosbag2 embedded (the ones its machine had)."""
    root, deps = split_schema_text(text)
    root_key = schema_name.replace("/msg/", "/")

    def load(package: str, short: str) -> str:
        key = f"{package}/{short}"
        if key == root_key:
            return root
        if key not in deps:
            raise FileNotFoundError(key)
        return deps[key]

    return load


def test_std_msgs_string_schema_equals_rosbag2_byte_for_byte() -> None:
    assert build_schema_text("std_msgs/msg/String") == _schemas(TALKER)["std_msgs/msg/String"]


@pytest.mark.parametrize("name", sorted(_schemas(ONLY_TOPICS)))
def test_schema_layout_equals_rosbag2(name: str) -> None:
    """Same order, dedup and delimiters as rosbag2, given the .msg texts it had.

    The installed Jazzy .msg comments differ from that rosbag2 machine's (for example
    builtin_interfaces/Time), so the texts come from the reference; the assembly is ours.
    """
    ref = _schemas(ONLY_TOPICS)[name]
    assert build_schema_text(name, _loader_from(name, ref)) == ref


def test_type_hashes_equal_rosbag2() -> None:
    summary = _summary(ONLY_TOPICS)
    checked = 0
    for ch in summary.channels.values():
        name = summary.schemas[ch.schema_id].name
        if name.startswith("rosbag2_interfaces/"):
            continue  # not installed in the pip-only environment
        assert type_hash(name) == ch.metadata["topic_type_hash"]
        checked += 1
    assert checked >= 2
    talker_ids = {s.name for s in _summary(TALKER).schemas.values()}
    assert "std_msgs/msg/String" in talker_ids
    assert type_hash("std_msgs/msg/String").startswith("RIHS01_")


def test_qos_yaml_round_trips_rosbag2_text() -> None:
    """Parsing then writing (integer layout, metadata version 8) gives rosbag2's bytes."""
    for ch in _summary(ONLY_TOPICS).channels.values():
        text = ch.metadata["offered_qos_profiles"]
        assert qos_profiles_to_yaml(qos_profiles_from_yaml(text), version=8) == text


def test_qos_yaml_jazzy_names() -> None:
    offer = QosSpec(
        history=3,
        depth=0,
        reliability=1,
        durability=1,
        deadline_ns=DURATION_INFINITE_NS,
        lifespan_ns=10_000_000_000,
        liveliness=1,
        liveliness_lease_duration_ns=DURATION_INFINITE_NS,
    )
    text = qos_profiles_to_yaml([offer])
    assert text.splitlines()[:4] == [
        "- history: unknown",
        "  depth: 0",
        "  reliability: reliable",
        "  durability: transient_local",
    ]
    assert "  lifespan:\n    sec: 10\n    nsec: 0\n" in text
    assert "  deadline:\n    sec: 9223372036\n    nsec: 854775807\n" in text
    assert qos_profiles_from_yaml(text) == [offer]


def test_nested_schema_has_each_dependency_once() -> None:
    text = build_schema_text("nav_msgs/msg/Odometry")
    deps = [ln for ln in text.splitlines() if ln.startswith("MSG: ")]
    assert len(deps) == len(set(deps))
    assert deps[0] == "MSG: geometry_msgs/PoseWithCovariance"
    assert "MSG: builtin_interfaces/Time" in deps
    assert all(f"\n{'=' * 80}\n{d}\n" in text for d in deps)
