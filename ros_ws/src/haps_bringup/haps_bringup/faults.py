"""Fault scenarios of a mission run, selected in the mission YAML (docs/faults.md).

Section ``mission: ros__parameters: faults:`` of the params file (defaults in haps_mission.yaml: no fault).
``parse_faults`` validates it (ROS-free; each value against its ``faults.*`` field of haps_model.schema, errors
name ``faults.<group>.<key>`` and the value);
``FaultDriver`` injects the faults into the composed graph of ``haps_bringup.mission.Mission``:

* ``downlink_outage``: link capacity 0 on plan slots start_slot .. start_slot + num_slots - 1 (the simulator's
  ``set_link_outage``; P_Com is still drawn);
* ``base_station_move``: at sim time ``time_s`` ``model.link.base_station_m`` is set on the planner (it
  re-plans) and on the simulator (distances use the new position); sim time holds until the new plan is in,
  and the simulator adopts its P_Com from the next slot (``MissionSimulator.adopt_plan``);
* ``sim_battery_wh``: the simulator's battery (initial = capacity) differs from the planner's E_Ini;
* ``ground_station_restart``: the ground station node is destroyed at ``stop_time_s`` and a new one created at
  ``restart_time_s`` (sim time holds until it is subscribed and has the latched plan);
* ``recorder_kill_time_s``: the recorder's MCAP writer is abandoned without close, as after SIGKILL;
* ``bad_echo``: at ``time_s`` malformed and oversized echo blocks are published on /downlink/echo.

Times are sim seconds; an action happens at the first simulator step boundary at or after its time.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import TYPE_CHECKING, Any

from haps_model import schema
from haps_model.params import ParameterError, ros_parameters

if TYPE_CHECKING:  # rclpy is imported when the driver attaches
    from haps_interfaces.ledger import CountedPublisher
    from rclpy.node import Node

SECTION = "mission"  # node-name section of the params file that holds ``faults``
PREFIX = "faults"
BASE_STATION_PARAM = "model.link.base_station_m"


# --------------------------------------------------------------------------- specification


@dataclass(frozen=True)
class DownlinkOutage:
    start_slot: int = 0  # first plan slot (1-based) with no link
    num_slots: int = 0  # 0 = no outage

    @property
    def active(self) -> bool:
        return self.num_slots > 0


@dataclass(frozen=True)
class BaseStationMove:
    time_s: float = 0.0  # 0 = the base station stays
    position_m: tuple[float, float, float] = (20000.0, 20000.0, 0.0)

    @property
    def active(self) -> bool:
        return self.time_s > 0


@dataclass(frozen=True)
class GroundStationRestart:
    stop_time_s: float = 0.0  # 0 = no restart
    restart_time_s: float = 0.0

    @property
    def active(self) -> bool:
        return self.stop_time_s > 0


@dataclass(frozen=True)
class BadEcho:
    time_s: float = 0.0  # 0 = none injected
    malformed: int = 0  # blocks whose field layout is wrong
    oversized: int = 0  # blocks one byte above ground_station.max_echo_bytes

    @property
    def active(self) -> bool:
        return self.time_s > 0 and self.malformed + self.oversized > 0


@dataclass(frozen=True)
class FaultPlan:
    downlink_outage: DownlinkOutage = field(default_factory=DownlinkOutage)
    base_station_move: BaseStationMove = field(default_factory=BaseStationMove)
    sim_battery_wh: float = 0.0  # 0 = the simulator's battery is the planner's E_Ini
    ground_station_restart: GroundStationRestart = field(default_factory=GroundStationRestart)
    recorder_kill_time_s: float = 0.0  # 0 = the recorder closes its file normally
    bad_echo: BadEcho = field(default_factory=BadEcho)

    @property
    def active(self) -> list[str]:
        """Names of the faults this plan injects."""
        names = [
            name
            for name in ("downlink_outage", "base_station_move", "ground_station_restart", "bad_echo")
            if getattr(self, name).active
        ]
        if self.sim_battery_wh > 0:
            names.append("sim_battery_wh")
        if self.recorder_kill_time_s > 0:
            names.append("recorder_kill_time_s")
        return names


_GROUPS = {
    "downlink_outage": DownlinkOutage,
    "base_station_move": BaseStationMove,
    "ground_station_restart": GroundStationRestart,
    "bad_echo": BadEcho,
}
_SCALARS = ("sim_battery_wh", "recorder_kill_time_s")


def parse_faults(tree: Mapping[str, Any] | None) -> FaultPlan:
    """The ``faults`` mapping -> FaultPlan; ParameterError naming the key and value of any defect."""
    tree = tree or {}
    if not isinstance(tree, Mapping):
        raise ParameterError(f"{PREFIX}: expected a mapping, got {tree!r}")
    values = schema.subtree(schema.validate(schema.flatten(tree, PREFIX), PREFIX, partial=True), PREFIX)
    kwargs: dict[str, Any] = {name: values[name] for name in _SCALARS if name in values}
    for name, cls in _GROUPS.items():
        kwargs[name] = cls(**{f.name: values[f"{name}.{f.name}"] for f in fields(cls) if f"{name}.{f.name}" in values})
    plan = FaultPlan(**kwargs)
    outage = plan.downlink_outage
    if outage.active and outage.start_slot < 1:
        raise ParameterError(
            f"{PREFIX}.downlink_outage.start_slot: must be >= 1 (1-based slot) when num_slots > 0, "
            f"got {outage.start_slot!r}"
        )
    restart = plan.ground_station_restart
    if restart.active and not restart.restart_time_s > restart.stop_time_s:
        raise ParameterError(
            f"{PREFIX}.ground_station_restart.restart_time_s: must be after stop_time_s = "
            f"{restart.stop_time_s!r} s, got {restart.restart_time_s!r}"
        )
    return plan


def set_flow_consumers(sim, names: list[str]) -> None:
    """Change whom the simulator waits for, through its runtime parameter (applied or refused, never lost)."""
    from rclpy.parameter import Parameter

    result = sim.set_parameters([Parameter("platform_sim.flow_consumers", value=list(names))])[0]
    if not result.successful:
        raise RuntimeError(f"platform_sim.flow_consumers refused: {result.reason}")


def faults_from_document(document: Mapping[str, Any]) -> FaultPlan:
    """The fault plan of a params document (``mission: ros__parameters: faults``)."""
    return parse_faults(ros_parameters(document, SECTION).get("faults"))


def flat_parameters(plan: FaultPlan) -> dict[str, Any]:
    """``faults.<group>.<key>`` -> value, as the ``mission`` node declares them."""
    flat: dict[str, Any] = {}
    for name, value in asdict(plan).items():
        if isinstance(value, dict):
            flat.update({f"faults.{name}.{k}": list(v) if isinstance(v, tuple) else v for k, v in value.items()})
        else:
            flat[f"faults.{name}"] = value
    return flat


# --------------------------------------------------------------------------- bad echo blocks


def malformed_echo(stamp) -> Any:
    """A PointCloud2 on /downlink/echo whose fields are not the echo layout (``x, y, z`` only)."""
    from sensor_msgs.msg import PointCloud2, PointField

    msg = PointCloud2()
    msg.header.stamp, msg.header.frame_id = stamp, "map"
    msg.height, msg.width, msg.point_step, msg.row_step = 1, 4, 24, 96
    msg.fields = [PointField(name=n, offset=8 * i, datatype=PointField.FLOAT64, count=1) for i, n in enumerate("xyz")]
    msg.data = bytes(96)
    msg.is_dense = True
    return msg


def oversized_echo(stamp, size_bytes: int) -> Any:
    """A PointCloud2 whose data holds ``size_bytes`` bytes (the size check comes before the layout check)."""
    msg = malformed_echo(stamp)
    msg.data = bytes(size_bytes)
    return msg


# --------------------------------------------------------------------------- recorder kill


class ChunkWatch:
    """Wraps an McapBagWriter: logs (topic, log_time_ns) of each write and how many are in complete chunks.

    The writer flushes the file when (and only when) a chunk is complete, so after a write or flush that moved
    the file position every message written so far is on disk.
    """

    def __init__(self, writer) -> None:
        self.writer = writer
        self.log: list[tuple[str, int]] = []
        self.on_disk = 0
        write, flush = writer.write, writer.flush

        def watched_write(topic, cdr_bytes, log_time_ns, publish_time_ns=None):
            write(topic, cdr_bytes, log_time_ns, publish_time_ns)
            self.log.append((topic, int(log_time_ns)))
            self._check()

        def watched_flush():
            flush()
            self._check()

        writer.write, writer.flush = watched_write, watched_flush
        self._position = self._tell()

    def _tell(self) -> int:
        return self.writer.bytes_on_disk

    def _check(self) -> None:
        position = self._tell()
        if position != self._position:
            self._position = position
            self.on_disk = len(self.log)

    def abandon(self) -> dict[str, Any]:
        """Stop the writer as SIGKILL would: no summary, no footer, the chunk in progress is lost."""
        self.writer.abandon()  # the recorder node drops every later message (writer.closed)
        return {
            "messages_written": len(self.log),
            "messages_in_complete_chunks": self.on_disk,
            "messages_lost_in_open_chunk": len(self.log) - self.on_disk,
            "file_bytes": self._position,
        }


# --------------------------------------------------------------------------- driver


class FaultDriver:
    """Injects a FaultPlan into a running ``Mission`` (called by its spin loop); ``report()`` for summary.json."""

    def __init__(self, plan: FaultPlan):
        self.plan = plan
        self.node: Node | None = None
        self._publisher: CountedPublisher | None = None
        self._held_by: set[str] = set()
        self._done: set[str] = set()
        self._bs_state: dict[str, Any] = {}
        self._gs_state: dict[str, Any] = {}
        self._recorder_watch: ChunkWatch | None = None
        self.records: dict[str, Any] = {name: {} for name in plan.active}
        self.injected_echo = 0

    # ---------------------------------------------------------------- set-up

    def overrides(self, node_name: str) -> list:
        """Parameter overrides a fault needs on a node at construction."""
        from rclpy.parameter import Parameter

        if node_name == "platform_sim" and self.plan.sim_battery_wh > 0:
            wh = self.plan.sim_battery_wh
            return [
                Parameter("model.energy.battery_initial_wh", value=wh),
                Parameter("model.energy.battery_capacity_wh", value=wh),
            ]
        return []

    def attach(self, mission) -> None:
        """After the nodes exist: the ``mission`` node (fault parameters, echo injection), outage, recorder watch."""
        from haps_interfaces import topics
        from haps_interfaces.ledger import PublicationLedger
        from haps_interfaces.parameters import declare_parameters
        from rclpy.node import Node
        from sensor_msgs.msg import PointCloud2

        node = self.node = Node(SECTION, context=mission.context)
        declare_parameters(node, SECTION, flat_parameters(self.plan))  # read-only (docs/parameters.md)
        if self.plan.bad_echo.active:
            ledger = PublicationLedger(node)  # injected blocks count as published on downlink/echo
            self._publisher = ledger.publisher(PointCloud2, topics.DOWNLINK_ECHO, topics.QOS[topics.DOWNLINK_ECHO])
            mission.ledgers.append(ledger)
        mission.nodes[SECTION] = node  # Mission.close() destroys it with the others
        mission.executor.add_node(node)
        outage = self.plan.downlink_outage
        if outage.active:
            mission.sim.set_link_outage(outage.start_slot, outage.num_slots)
        if self.plan.recorder_kill_time_s > 0 and "recorder" in mission.nodes:
            self._recorder_watch = ChunkWatch(mission.nodes["recorder"].writer)
        if self.plan.active:
            node.get_logger().warning(f"fault scenario: {', '.join(self.plan.active)}")

    # ---------------------------------------------------------------- during the run

    def on_turn(self, mission) -> None:
        """Called after every executor turn: start the faults that are due, release held sim time."""
        sim = mission.sim
        if sim.sim is None:
            return
        t = sim.sim.time_s
        p = self.plan
        if p.base_station_move.active:
            self._base_station(mission, t)
        if p.ground_station_restart.active:
            self._ground_station(mission, t)
        if p.recorder_kill_time_s > 0 and t >= p.recorder_kill_time_s and "recorder" not in self._done:
            self._kill_recorder(mission, t)
        if p.bad_echo.active and t >= p.bad_echo.time_s and "bad_echo" not in self._done:
            self._inject_echo(mission, t)
        sim.paused = bool(self._held_by)

    def _hold(self, why: str, on: bool) -> None:
        (self._held_by.add if on else self._held_by.discard)(why)

    def _base_station(self, mission, t: float) -> None:
        from rclpy.parameter import Parameter

        move, state = self.plan.base_station_move, self._bs_state
        planner, sim = mission.nodes["planner"], mission.sim
        if "started" not in state and t >= move.time_s:
            state.update(started=t, plans=sim.plans_received, solves=planner.solves_completed)
            self._hold("base_station_move", True)
            parameter = [Parameter(BASE_STATION_PARAM, value=list(move.position_m))]
            results = [node.set_parameters(parameter)[0] for node in (sim, planner)]
            refused = [r.reason for r in results if not r.successful]
            self.records["base_station_move"].update(time_s=t, position_m=list(move.position_m))
            if refused:
                self.records["base_station_move"]["error"] = "; ".join(refused)
                self._hold("base_station_move", False)
                state["finished"] = True
        elif "started" in state and "finished" not in state:
            failed = (
                planner.last_status
                and planner.last_status[0] == "ERROR"
                and not planner.is_solving()
                and planner.solves_completed == state["solves"]
            )
            if sim.plans_received > state["plans"] or failed:
                state["finished"] = True
                self._hold("base_station_move", False)
                record = self.records["base_station_move"]
                record["replanned"] = not failed
                if failed:
                    record["error"] = planner.last_status[1]
                adoptions = sim.sim.plan_adoptions
                record["adoption"] = adoptions[-1] if adoptions else None

    def _ground_station(self, mission, t: float) -> None:
        restart, state = self.plan.ground_station_restart, self._gs_state
        sim = mission.sim
        if "stopped" not in state and t >= restart.stop_time_s:
            self.stop_ground_station(mission, t)
        elif "stopped" in state and "created" not in state and t >= restart.restart_time_s:
            self.start_ground_station(mission, t)
        elif "created" in state and "resumed" not in state:
            station = mission.nodes["ground_station"]
            if sim.echo_subscribers() >= state["subscribers"] and station.station.sweep_window_s:
                state["resumed"] = True
                state["echo_at_resume"] = sim.published.get("echo", 0)
                self.records["ground_station_restart"]["resumed_time_s"] = t
                self._hold("ground_station_restart", False)

    def stop_ground_station(self, mission, t: float) -> None:
        """Destroy the ground station node (its in-memory state is lost, as in a crash)."""
        station = mission.nodes.pop("ground_station")
        monitor = station.station.monitor
        self._gs_state.update(stopped=t, subscribers=mission.sim.echo_subscribers())
        self.records["ground_station_restart"].update(
            stop_time_s=t,
            killed_station={
                "blocks_received": station.blocks_received,
                "last_block_seq": monitor.last_seq,
                "echo_published_by_sim": mission.sim.published.get("echo", 0),
            },
        )
        mission.executor.remove_node(station)
        station.destroy_node()
        # the platform flies on while the station is down: it is no flow consumer until it is back
        set_flow_consumers(mission.sim, [c for c in mission.sim.flow.consumers if c != "ground_station"])

    def start_ground_station(self, mission, t: float) -> None:
        """A new ground station node; sim time holds until it is subscribed and has the latched plan."""
        from ground_station.ground_station_node import GroundStationNode
        from rclpy.parameter import Parameter

        station = GroundStationNode(
            context=mission.context,
            parameter_overrides=[Parameter("ground_station.output_dir", value=str(mission.out_dir))],
        )
        mission.ledgers.append(station.ledger)  # the dead station's ledger stays: it published too
        mission.nodes["ground_station"] = station
        mission.executor.add_node(station)
        # back as a consumer: its hello (a restart) lets the sim go on from the present
        set_flow_consumers(mission.sim, [*mission.sim.flow.consumers, "ground_station"])
        self._gs_state["created"] = t
        self.records["ground_station_restart"]["restart_time_s"] = t
        self._hold("ground_station_restart", True)

    def _kill_recorder(self, mission, t: float) -> None:
        self._done.add("recorder")
        if self._recorder_watch is None:
            return
        record = self._recorder_watch.abandon()
        record["time_s"] = t
        # a dead recorder acknowledges nothing more: the simulator lets it go, as an operator would
        set_flow_consumers(mission.sim, [c for c in mission.sim.flow.consumers if c != "recorder"])
        self.records["recorder_kill_time_s"] = record
        mission.nodes["recorder"].get_logger().error(
            f"recorder killed at t = {t:.1f} s (fault injection): {record['messages_in_complete_chunks']} of "
            f"{record['messages_written']} messages are in complete chunks on disk"
        )

    def _inject_echo(self, mission, t: float) -> None:
        from haps_interfaces.stamps import seconds_to_time

        self._done.add("bad_echo")
        bad = self.plan.bad_echo
        station = mission.nodes.get("ground_station")
        limit = station.config.max_echo_bytes if station is not None else 64 * 1024 * 1024
        stamp = seconds_to_time(t)
        assert self._publisher is not None  # attach() made it: bad_echo is active
        for _ in range(bad.malformed):
            self._publisher.publish(malformed_echo(stamp))
        for _ in range(bad.oversized):
            self._publisher.publish(oversized_echo(stamp, limit + 1))
        self.injected_echo += bad.malformed + bad.oversized
        self.records["bad_echo"].update(
            time_s=t, malformed=bad.malformed, oversized=bad.oversized, oversized_bytes=limit + 1
        )

    # ---------------------------------------------------------------- end of the run

    def echo_expected_at_station(self, mission) -> int:
        """Echo messages the current ground station should have received by now (drain target)."""
        published = mission.sim.published.get("echo", 0) + self.injected_echo
        return published - self._gs_state.get("echo_at_resume", 0) if self._gs_state else published

    def before_finish(self, mission) -> None:
        """A ground station still down at the end is restarted so that the run still has its outputs."""
        state = self._gs_state
        if state and "created" not in state:
            self.start_ground_station(mission, mission.sim.sim.time_s)
            self.records["ground_station_restart"]["restarted_after_the_mission"] = True
        while state and "resumed" not in state and "created" in state:
            mission.executor.spin_once(timeout_sec=0.05)
            self._ground_station(mission, mission.sim.sim.time_s)
        mission.sim.paused = False

    def report(self, mission, station_result) -> dict[str, Any]:
        """summary.json["faults"]: what was injected and what the graph saw."""
        out: dict[str, Any] = {"active": self.plan.active, "plan": flat_parameters(self.plan)}
        sim_summary = mission.sim.summary()
        link = sim_summary.get("link", {})
        c8 = station_result.c8 if station_result is not None else {}
        imaging = station_result.quality if station_result is not None else {}
        if self.plan.downlink_outage.active:
            outage = self.plan.downlink_outage
            starts = mission.sim.sim.flight.slot_start_s
            slot_s = mission.sim.sim.flight.slot_duration_s
            last = outage.start_slot + outage.num_slots - 1
            out["downlink_outage"] = {
                "slots": list(range(outage.start_slot, last + 1)),
                "time_window_s": [float(starts[outage.start_slot - 1]), float(starts[last - 1] + slot_s)],
                "c8_slots_in_violation": c8.get("slots_in_violation"),
                "dropped_blocks_on_board": link.get("dropped_blocks"),
                "dropped_bits": link.get("dropped_bits"),
                "max_backlog_bits": link.get("max_backlog_bits"),
                "max_latency_s": link.get("max_latency_s"),
                "missing_block_spans_at_station": c8.get("missing_spans"),
                "image": _image_gaps(imaging),
            }
        if self.plan.base_station_move.active:
            out["base_station_move"] = self.records["base_station_move"]
        if self.plan.sim_battery_wh > 0:
            battery = sim_summary.get("battery", {})
            planner_wh = mission.nodes["planner"].last_params.energy.battery_initial_wh
            out["sim_battery_wh"] = {
                "sim_battery_wh": self.plan.sim_battery_wh,
                "planner_battery_wh": planner_wh,
                "brownout": sim_summary.get("brownout"),
                "battery_min_j": battery.get("min_j"),
                "completed": sim_summary.get("completed"),
            }
        if self.plan.ground_station_restart.active:
            record = self.records["ground_station_restart"]
            killed = record.get("killed_station", {})
            first = c8.get("first_block_seq")
            last_seen = killed.get("last_block_seq")
            never = None
            if first is not None:
                start = 0 if last_seen is None else last_seen + 1
                never = [start, first - 1] if first > start else None
            record.update(
                restarted_station_first_block_seq=first,
                restarted_station_missing_spans=c8.get("missing_spans"),
                blocks_never_processed_span=never,
                echo_published_while_down=self._gs_state.get("echo_at_resume", 0)
                - killed.get("echo_published_by_sim", 0),
                image=_image_gaps(imaging),
            )
            out["ground_station_restart"] = record
        if self.plan.recorder_kill_time_s > 0:
            out["recorder_kill"] = self.records.get("recorder_kill_time_s") or {"error": "no recorder in this run"}
        if self.plan.bad_echo.active:
            out["bad_echo"] = dict(
                self.records["bad_echo"], rejected_by_station=station_result.rejected_blocks if station_result else None
            )
        return out


def _image_gaps(imaging: Mapping[str, Any]) -> dict[str, Any]:
    """Sub-apertures formed / skipped and the zero-filled pulses, from the station's quality report."""
    subs = imaging.get("subapertures", [])
    skipped = imaging.get("subapertures_skipped", [])
    return {
        "subapertures_formed": len(subs),
        "subapertures_skipped": len(skipped) if isinstance(skipped, list) else skipped,
        "missing_pulses_zero_filled": int(sum(s.get("missing_pulses", 0) for s in subs)),
    }
