"""rosbag2-convention schema text, type hashes and QoS YAML for MCAP channels (no rclpy).

Everything here mirrors what rosbag2 (Jazzy) stores in an MCAP file, so that ``ros2 bag``,
Foxglove and the MCAP tools read our recordings as they read rosbag2's:

* the ``ros2msg`` schema: the root ``.msg`` text, then for every dependency (depth first, each
  node's dependencies in sorted order, every type only once) a line of 80 ``=``, a line
  ``MSG: pkg/Type`` and that type's ``.msg`` text;
* the ``topic_type_hash`` channel metadata (``RIHS01_<sha256>``) read from the ``.json`` type
  description that rosidl installs next to each ``.msg``;
* the ``offered_qos_profiles`` channel metadata, a YAML list of QoS profiles laid out as
  yaml-cpp dumps it (metadata version 9, Jazzy: policy names; version <= 8: integers).
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
PROFILE = "ros2"
DELIMITER = "=" * 80 + "\n"
#: rosbag2 metadata version written by Jazzy (QoS policies as names).
JAZZY_METADATA_VERSION = 9
#: rmw's "infinite" duration (RMW_DURATION_INFINITE), in nanoseconds.
DURATION_INFINITE_NS = 9223372036854775807

# A field line starts with its type (optionally with an array suffix) followed by whitespace.
# Comment lines start with '#', so they never match; constants ("uint8 X=1") match a primitive.
_FIELD_TYPE_RE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset(
    [
        "bool",
        "byte",
        "char",
        "float32",
        "float64",
        "int8",
        "uint8",
        "int16",
        "uint16",
        "int32",
        "uint32",
        "int64",
        "uint64",
        "string",
    ]
)
_TYPE_NAME_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(?:(msg)/)?([A-Za-z][A-Za-z0-9_]*)$")
_MAX_DEPTH = 50

MsgTextLoader = Callable[[str, str], str]
"""Returns the ``.msg`` text of (package, Type); raises FileNotFoundError if unknown."""


class SchemaError(LookupError):
    """A type's definition or hash could not be found in the installed share directories."""


# --------------------------------------------------------------------------- type lookup


def split_type_name(type_name: str) -> tuple[str, str]:
    """Split ``pkg/msg/Type`` or ``pkg/Type`` into (pkg, Type)."""
    match = _TYPE_NAME_RE.match(type_name)
    if not match:
        raise SchemaError(f"not a message type name: {type_name!r} (expected pkg/msg/Type)")
    return match.group(1), match.group(3)


def share_dirs() -> list[Path]:
    """Candidate ``share`` directories: the ament prefixes, then the active virtualenv."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if os.environ.get("VIRTUAL_ENV"):
        prefixes.append(os.environ["VIRTUAL_ENV"])
    return [Path(p) / "share" for p in prefixes]


def find_interface_file(package: str, type_short: str, suffix: str) -> Path:
    """Path of ``share/<package>/msg/<Type><suffix>`` in the first prefix that has it."""
    for share in share_dirs():
        candidate = share / package / "msg" / f"{type_short}{suffix}"
        if candidate.is_file():
            return candidate
    raise SchemaError(f"{package}/msg/{type_short}{suffix} not found under AMENT_PREFIX_PATH/VIRTUAL_ENV share")


def installed_msg_text(package: str, type_short: str) -> str:
    """The installed ``.msg`` text, byte for byte (read as UTF-8, newlines untouched)."""
    path = find_interface_file(package, type_short, ".msg")
    with open(path, encoding="utf-8", newline="") as fh:
        return fh.read()


def type_hash(type_name: str) -> str:
    """The ``RIHS01_...`` hash of ``pkg/msg/Type`` from the installed ``.json`` description."""
    package, short = split_type_name(type_name)
    path = find_interface_file(package, short, ".json")
    data = json.loads(path.read_text(encoding="utf-8"))
    wanted = f"{package}/msg/{short}"
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == wanted:
            return str(entry["hash_string"])
    raise SchemaError(f"{path} has no type hash for {wanted}")


# --------------------------------------------------------------------------- schema text


def msg_dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a ``.msg`` text as ``pkg/Type``, sorted, unique.

    Types without a package are relative to ``package``, as in rosidl.
    """
    deps: set[str] = set()
    for match in _FIELD_TYPE_RE.finditer(text):
        name = match.group(1)
        if name in _PRIMITIVES:
            continue
        deps.add(name if "/" in name else f"{package}/{name}")
    return sorted(deps)


def build_schema_text(type_name: str, loader: MsgTextLoader = installed_msg_text) -> str:
    """The complete ``ros2msg`` definition of ``type_name`` as rosbag2 stores it.

    ``loader`` supplies each type's ``.msg`` text; the default reads the installed files.
    """
    seen: set[str] = set()

    def expand(name: str, depth: int) -> str:
        if depth <= 0:
            raise SchemaError(f"definition of {type_name} nests deeper than {_MAX_DEPTH} levels")
        package, short = split_type_name(name)
        try:
            text = loader(package, short)
        except FileNotFoundError as err:
            raise SchemaError(f"no .msg definition for {package}/{short}") from err
        parts = [text]
        for dep in msg_dependencies(text, package):
            if dep in seen:
                continue
            seen.add(dep)
            # The extra newline keeps the delimiter on its own line even when a .msg file
            # lacks a final newline (rosbag2 adds it unconditionally).
            parts.append("\n" + DELIMITER + f"MSG: {dep}\n" + expand(dep, depth - 1))
        return "".join(parts)

    return expand(type_name, _MAX_DEPTH)


def split_schema_text(schema_text: str) -> tuple[str, dict[str, str]]:
    """Inverse of :func:`build_schema_text`: (root text, {``pkg/Type``: text}).

    Used by tests and tools to feed a recorded schema back as a loader.
    """
    chunks = schema_text.split("\n" + DELIMITER)
    root = chunks[0]
    deps: dict[str, str] = {}
    for chunk in chunks[1:]:
        header, _, body = chunk.partition("\n")
        deps[header.removeprefix("MSG: ").strip()] = body
    return root, deps


# --------------------------------------------------------------------------- QoS

_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"}
_LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown", 5: "best_available"}
# Infinite durations as older RMWs (Foxy/Humble era) reported them; read back as infinite.
_LEGACY_INFINITE = {(0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF)}


@dataclass(frozen=True)
class QosSpec:
    """A QoS profile with rmw's integer policy values; durations in nanoseconds.

    Policy values (rmw enums): history 0 system_default, 1 keep_last, 2 keep_all,
    3 unknown; reliability 1 reliable, 2 best_effort; durability 1 transient_local,
    2 volatile; liveliness 1 automatic, 3 manual_by_topic. ``depth`` 0 = unknown.
    """

    history: int = 1
    depth: int = 10
    reliability: int = 1
    durability: int = 2
    deadline_ns: int = 0
    lifespan_ns: int = 0
    liveliness: int = 1
    liveliness_lease_duration_ns: int = 0
    avoid_ros_namespace_conventions: bool = False

    @property
    def is_transient_local(self) -> bool:
        """True for latched (transient_local) profiles."""
        return self.durability == 1

    @property
    def is_reliable(self) -> bool:
        """True for reliable profiles."""
        return self.reliability == 1


def _policy(value: int, names: dict[int, str], version: int) -> str:
    return str(value) if version < JAZZY_METADATA_VERSION else names.get(value, "unknown")


def _duration_lines(key: str, ns: int) -> list[str]:
    sec, nsec = divmod(int(ns), 1_000_000_000)
    return [f"  {key}:", f"    sec: {sec}", f"    nsec: {nsec}"]


def qos_to_yaml_lines(qos: QosSpec, version: int = JAZZY_METADATA_VERSION) -> list[str]:
    """The lines of one list item (``- history: ...``) as yaml-cpp lays them out."""
    lines = [
        f"- history: {_policy(qos.history, _HISTORY, version)}",
        f"  depth: {qos.depth}",
        f"  reliability: {_policy(qos.reliability, _RELIABILITY, version)}",
        f"  durability: {_policy(qos.durability, _DURABILITY, version)}",
    ]
    lines += _duration_lines("deadline", qos.deadline_ns)
    lines += _duration_lines("lifespan", qos.lifespan_ns)
    lines.append(f"  liveliness: {_policy(qos.liveliness, _LIVELINESS, version)}")
    lines += _duration_lines("liveliness_lease_duration", qos.liveliness_lease_duration_ns)
    lines.append(f"  avoid_ros_namespace_conventions: {str(qos.avoid_ros_namespace_conventions).lower()}")
    return lines


def qos_profiles_to_yaml(profiles: Iterable[QosSpec], version: int = JAZZY_METADATA_VERSION) -> str:
    """The ``offered_qos_profiles`` text (no trailing newline, as rosbag2 stores it)."""
    lines: list[str] = []
    for qos in profiles:
        lines += qos_to_yaml_lines(qos, version)
    return "\n".join(lines) if lines else "[]"


def _parse_policy(value: object, names: dict[int, str]) -> int:
    if isinstance(value, bool):
        raise TypeError(f"bad QoS policy value {value!r}")
    if isinstance(value, int):
        return value
    reverse = {v: k for k, v in names.items()}
    text = str(value).strip().lower()
    if text not in reverse:
        raise ValueError(f"unknown QoS policy name {value!r}")
    return reverse[text]


def _parse_duration(node: object) -> int:
    if not isinstance(node, dict):
        return 0
    sec, nsec = int(node.get("sec", 0)), int(node.get("nsec", 0))
    if (sec, nsec) in _LEGACY_INFINITE:
        return DURATION_INFINITE_NS
    return min(sec * 1_000_000_000 + nsec, DURATION_INFINITE_NS)


def qos_from_dict(item: dict) -> QosSpec:
    """One profile from its parsed YAML mapping (integer or named policies)."""
    return QosSpec(
        history=_parse_policy(item.get("history", 3), _HISTORY),
        depth=int(item.get("depth", 0)),
        reliability=_parse_policy(item.get("reliability", 1), _RELIABILITY),
        durability=_parse_policy(item.get("durability", 2), _DURABILITY),
        deadline_ns=_parse_duration(item.get("deadline")),
        lifespan_ns=_parse_duration(item.get("lifespan")),
        liveliness=_parse_policy(item.get("liveliness", 1), _LIVELINESS),
        liveliness_lease_duration_ns=_parse_duration(item.get("liveliness_lease_duration")),
        avoid_ros_namespace_conventions=bool(item.get("avoid_ros_namespace_conventions", False)),
    )


def qos_profiles_from_yaml(text: str) -> list[QosSpec]:
    """Parse an ``offered_qos_profiles`` text (any rosbag2 version); ``""`` gives ``[]``."""
    import yaml  # local import: only readers need PyYAML

    if not text or not text.strip():
        return []
    items = yaml.safe_load(text)
    if not isinstance(items, list):
        raise TypeError("offered_qos_profiles is not a YAML list")
    return [qos_from_dict(item) for item in items]


def channel_metadata(
    type_name: str, profiles: Sequence[QosSpec], version: int = JAZZY_METADATA_VERSION
) -> dict[str, str]:
    """MCAP channel metadata as rosbag2 Jazzy writes it (QoS YAML and type hash)."""
    meta = {"offered_qos_profiles": qos_profiles_to_yaml(profiles, version)}
    try:
        meta["topic_type_hash"] = type_hash(type_name)
    except SchemaError:
        # Unknown hash: rosbag2 then leaves the key out rather than writing a wrong value.
        pass
    return meta
