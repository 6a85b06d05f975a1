"""Shared pieces of the fault-scenario tests (no tests here): run a scenario, decode recorded messages."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from conftest import domain_id
from haps_model.jsonio import read_json

DATA = Path(__file__).resolve().parent / "data"
SMALL = DATA / "faults_small.yaml"
C8_NAME = "ground_station: C8 downlink rate"


@dataclass
class FaultRun:
    out_dir: Path
    summary: dict[str, Any]
    mission: Any = None  # the Mission object (closed) when the test needs its internals

    @property
    def mcap(self) -> Path:
        return self.out_dir / "mission.mcap"


def scenario_extra(name: str) -> dict[str, Any]:
    return yaml.safe_load((DATA / f"faults_{name}.yaml").read_text())


def run_scenario(name: str, out_root: Path, keep_mission: bool = False) -> FaultRun:
    """Fly faults_small.yaml with faults_<name>.yaml merged over it, in-process (own domain id)."""
    import time

    from haps_bringup.mission import Mission, MissionOptions

    options = MissionOptions(
        params_path=SMALL,
        out_dir=out_root / name,
        progress=False,
        domain_id=domain_id(),
        timeout_s=240.0,
        extra=scenario_extra(name),
        plan_extras=False,
    )
    start = time.monotonic()
    mission = Mission(options)
    try:
        mission.spin()
        mission.finish(time.monotonic() - start)
    finally:
        mission.close()
    summary = read_json(options.out_dir / "summary.json")
    return FaultRun(options.out_dir, summary, mission if keep_mission else None)


def decoded(mcap: Path, topic: str, msg_type) -> list[tuple[int, Any]]:
    """(log_time_ns, message) of every recorded message of ``topic`` (a truncated file reads to its last chunk)."""
    from haps_interfaces.mcap_reader import McapBagReader
    from rclpy.serialization import deserialize_message

    return [
        (m.log_time_ns, deserialize_message(m.data, msg_type))
        for m in McapBagReader(mcap).messages([topic], log_time_order=False)
    ]


def link_states(mcap: Path) -> list[dict[str, float]]:
    from haps_interfaces.stamps import time_to_seconds
    from sensor_msgs.msg import JointState

    out = []
    for _, msg in decoded(mcap, "/downlink/state", JointState):
        values = dict(zip(msg.name, msg.position))
        values["stamp_s"] = time_to_seconds(msg.header.stamp)
        out.append(values)
    return out


def c8_statuses(mcap: Path) -> list[dict[str, Any]]:
    """The ground station's C8 statuses recorded on /diagnostics: slot, level, message."""
    from diagnostic_msgs.msg import DiagnosticArray

    out = []
    for _, msg in decoded(mcap, "/diagnostics", DiagnosticArray):
        for status in msg.status:
            if status.name == C8_NAME:
                values = {kv.key: kv.value for kv in status.values}
                out.append(
                    {
                        "slot": int(values["slot"]),
                        "level": status.level[0] if isinstance(status.level, bytes) else int(status.level),
                        "message": status.message,
                        "values": values,
                    }
                )
    return out


def assert_nothing_lost(summary: dict[str, Any], skip: tuple[str, ...] = ()) -> None:
    """Every topic: recorded count == published count (the nodes' publication ledgers), but those in ``skip``."""
    published = summary["messages"]["published_by_topic"]
    recorded = summary["messages"]["recorded"]
    for topic, count in published.items():
        if topic in skip or topic == "/parameter_events":
            continue
        assert recorded.get(topic, 0) == count, (topic, recorded.get(topic), count)
