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


# --------------------------------------------------------------------------- the faults


class Fault:
    """One fault of a FaultPlan with its own state. The driver calls ``attach`` once the nodes exist,
    ``on_turn`` after every executor turn, ``before_finish`` after the flight and ``report`` for summary.json;
    while ``holding`` is true the simulator's time holds."""

    name = ""  # the faults.* key (FaultPlan.active)
    report_key = ""  # its key in summary.json["faults"]

    @property
    def holding(self) -> bool:
        return False

    def attach(self, mission, node: Node) -> None:
        """After the nodes exist (``node``: the mission node)."""

    def on_turn(self, mission, t_s: float) -> None:
        """After every executor turn, ``t_s`` the sim time."""

    def before_finish(self, mission) -> None:
        """After the flight, before the drain."""

    def report(self, mission, station_result) -> dict[str, Any]:
        raise NotImplementedError


def _station_figures(station_result) -> tuple[dict[str, Any], dict[str, Any]]:
    """(C8 summary, imaging quality) of the ground station's result, empty without one."""
    if station_result is None:
        return {}, {}
    return station_result.c8, station_result.quality


class DownlinkOutageFault(Fault):
    name = report_key = "downlink_outage"

    def __init__(self, spec: DownlinkOutage) -> None:
        self.spec = spec

    def attach(self, mission, node: Node) -> None:
        mission.sim.set_link_outage(self.spec.start_slot, self.spec.num_slots)

    def report(self, mission, station_result) -> dict[str, Any]:
        c8, imaging = _station_figures(station_result)
        link = mission.sim.summary().get("link", {})
        last = self.spec.start_slot + self.spec.num_slots - 1
        return {
            "slots": list(range(self.spec.start_slot, last + 1)),
            "time_window_s": list(mission.sim.slot_window_s(self.spec.start_slot, last)),
            "c8_slots_in_violation": c8.get("slots_in_violation"),
            "dropped_blocks_on_board": link.get("dropped_blocks"),
            "dropped_bits": link.get("dropped_bits"),
            "max_backlog_bits": link.get("max_backlog_bits"),
            "max_latency_s": link.get("max_latency_s"),
            "missing_block_spans_at_station": c8.get("missing_spans"),
            "image": _image_gaps(imaging),
        }


class BaseStationMoveFault(Fault):
    """Moves the base station on the planner and the simulator; holds sim time until the new plan is in."""

    name = report_key = "base_station_move"

    def __init__(self, spec: BaseStationMove) -> None:
        self.spec = spec
        self.started_s: float | None = None  # sim time of the move
        self.finished = False  # the new plan is in, the re-plan failed or the move was refused
        self.plans_before = 0  # plans the simulator had received before the move
        self.solves_before = 0  # solves the planner had completed before the move
        self.record: dict[str, Any] = {}

    @property
    def holding(self) -> bool:
        return self.started_s is not None and not self.finished

    def on_turn(self, mission, t_s: float) -> None:
        if self.started_s is None and t_s >= self.spec.time_s:
            self._move(mission, t_s)
        elif self.holding:
            self._check_replan(mission)

    def _move(self, mission, t_s: float) -> None:
        from rclpy.parameter import Parameter

        planner, sim = mission.nodes["planner"], mission.sim
        self.started_s, self.plans_before, self.solves_before = t_s, sim.plans_received, planner.solves_completed
        parameter = [Parameter(BASE_STATION_PARAM, value=list(self.spec.position_m))]
        refused = [r.reason for r in (node.set_parameters(parameter)[0] for node in (sim, planner)) if not r.successful]
        self.record.update(time_s=t_s, position_m=list(self.spec.position_m))
        if refused:
            self.record["error"] = "; ".join(refused)
            self.finished = True

    def _check_replan(self, mission) -> None:
        planner, sim = mission.nodes["planner"], mission.sim
        failed = (
            planner.last_status
            and planner.last_status[0] == "ERROR"
            and not planner.is_solving()
            and planner.solves_completed == self.solves_before
        )
        if sim.plans_received > self.plans_before or failed:
            self.finished = True
            self.record["replanned"] = not failed
            if failed:
                self.record["error"] = planner.last_status[1]
            self.record["adoption"] = sim.last_plan_adoption()

    def report(self, mission, station_result) -> dict[str, Any]:
        return self.record


class SimBatteryFault(Fault):
    """The simulator's initial battery differs from the planner's E_Ini (same capacity: a battery charged less
    than planned). The report compares the coverage flown closed loop with an oracle plan that knew the
    battery from the start (the same solver and settings) and with the open-loop flight of the start-up plan
    (``haps_bringup.closed_loop_report``)."""

    name = report_key = "sim_battery_wh"

    def __init__(self, battery_wh: float) -> None:
        self.battery_wh = battery_wh

    def overrides(self) -> list:
        from rclpy.parameter import Parameter

        return [Parameter("model.energy.battery_initial_wh", value=self.battery_wh)]

    def report(self, mission, station_result) -> dict[str, Any]:
        from .closed_loop_report import compare_with_oracle

        sim_summary = mission.sim.summary()
        planner = mission.nodes["planner"]
        return {
            "sim_battery_wh": self.battery_wh,
            "planner_battery_wh": planner.last_params.energy.battery_initial_wh,
            "brownout": sim_summary.get("brownout"),
            "battery_min_j": sim_summary.get("battery", {}).get("min_j"),
            "completed": sim_summary.get("completed"),
            "coverage": compare_with_oracle(
                planner.last_params,
                planner.last_settings,
                mission.sim.flown_schedule,
                planner.last_params.replace(energy={"battery_initial_wh": self.battery_wh}),
                planner.plan_history[0],
                completed=bool(sim_summary.get("completed")),
                step_s=mission.sim.sim_config.step_s,
            ),
        }


class GroundStationRestartFault(Fault):
    """Destroys the ground station node at stop_time_s and creates a new one at restart_time_s; sim time holds
    from the restart until the new station is subscribed and has the latched plan."""

    name = report_key = "ground_station_restart"

    def __init__(self, spec: GroundStationRestart) -> None:
        self.spec = spec
        self.stopped_s: float | None = None
        self.created_s: float | None = None
        self.resumed = False
        self.subscribers_before = 0  # downlink/echo subscriptions while the first station lived
        self.echo_at_resume = 0  # echo messages the simulator had published when the new station took over
        self.record: dict[str, Any] = {}

    @property
    def holding(self) -> bool:
        return self.created_s is not None and not self.resumed

    def on_turn(self, mission, t_s: float) -> None:
        if self.stopped_s is None and t_s >= self.spec.stop_time_s:
            self.stop(mission, t_s)
        elif self.stopped_s is not None and self.created_s is None and t_s >= self.spec.restart_time_s:
            self.start(mission, t_s)
        elif self.holding:
            sim, station = mission.sim, mission.nodes["ground_station"]
            if sim.echo_subscribers() >= self.subscribers_before and station.has_plan:
                self.resumed = True
                self.echo_at_resume = sim.published.get("echo", 0)
                self.record["resumed_time_s"] = t_s

    def stop(self, mission, t_s: float) -> None:
        """Destroy the ground station node (its in-memory state is lost, as in a crash)."""
        station = mission.nodes.pop("ground_station")
        self.stopped_s, self.subscribers_before = t_s, mission.sim.echo_subscribers()
        self.record.update(
            stop_time_s=t_s,
            killed_station={
                "blocks_received": station.blocks_received,
                "last_block_seq": station.last_block_seq,
                "echo_published_by_sim": mission.sim.published.get("echo", 0),
            },
        )
        mission.executor.remove_node(station)
        station.destroy_node()
        # the platform flies on while the station is down: it is no flow consumer until it is back
        set_flow_consumers(mission.sim, [c for c in mission.sim.flow.consumers if c != "ground_station"])

    def start(self, mission, t_s: float) -> None:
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
        self.created_s = t_s
        self.record["restart_time_s"] = t_s

    def before_finish(self, mission) -> None:
        """A ground station still down at the end is restarted so that the run still has its outputs."""
        if self.stopped_s is None:
            return
        if self.created_s is None:
            self.start(mission, mission.sim.time_s)
            self.record["restarted_after_the_mission"] = True
        while not self.resumed:
            mission.executor.spin_once(timeout_sec=0.05)
            self.on_turn(mission, mission.sim.time_s)

    def report(self, mission, station_result) -> dict[str, Any]:
        c8, imaging = _station_figures(station_result)
        killed = self.record.get("killed_station", {})
        first = c8.get("first_block_seq")
        last_seen = killed.get("last_block_seq")
        never = None
        if first is not None:
            start = 0 if last_seen is None else last_seen + 1
            never = [start, first - 1] if first > start else None
        self.record.update(
            restarted_station_first_block_seq=first,
            restarted_station_missing_spans=c8.get("missing_spans"),
            blocks_never_processed_span=never,
            echo_published_while_down=self.echo_at_resume - killed.get("echo_published_by_sim", 0),
            image=_image_gaps(imaging),
        )
        return self.record


class ChunkWatch:
    """Logs (topic, log_time_ns) of every message an McapBagWriter writes (its write observer); with the
    writer's ``messages_on_disk`` it tells which of them a reader finds after a crash."""

    def __init__(self, writer) -> None:
        self.writer = writer
        self.log: list[tuple[str, int]] = []
        writer.add_write_observer(lambda topic, log_time_ns: self.log.append((topic, log_time_ns)))

    @property
    def on_disk(self) -> int:
        """Messages in complete chunks on disk."""
        return self.writer.messages_on_disk

    def abandon(self) -> dict[str, Any]:
        """Stop the writer as SIGKILL would: no summary, no footer, the chunk in progress is lost."""
        file_bytes = self.writer.bytes_on_disk
        self.writer.abandon()  # the recorder node drops every later message (writer.closed)
        return {
            "messages_written": len(self.log),
            "messages_in_complete_chunks": self.on_disk,
            "messages_lost_in_open_chunk": len(self.log) - self.on_disk,
            "file_bytes": file_bytes,
        }


class RecorderKillFault(Fault):
    """Abandons the recorder's MCAP writer without close at time_s, as after SIGKILL."""

    name = "recorder_kill_time_s"
    report_key = "recorder_kill"

    def __init__(self, time_s: float) -> None:
        self.time_s = time_s
        self.watch: ChunkWatch | None = None  # None: no recorder in this run
        self.done = False
        self.record: dict[str, Any] | None = None

    def attach(self, mission, node: Node) -> None:
        if "recorder" in mission.nodes:
            self.watch = ChunkWatch(mission.nodes["recorder"].writer)

    def on_turn(self, mission, t_s: float) -> None:
        if self.done or t_s < self.time_s:
            return
        self.done = True
        if self.watch is None:
            return
        record = self.record = {**self.watch.abandon(), "time_s": t_s}
        # a dead recorder acknowledges nothing more: the simulator lets it go, as an operator would
        set_flow_consumers(mission.sim, [c for c in mission.sim.flow.consumers if c != "recorder"])
        mission.nodes["recorder"].get_logger().error(
            f"recorder killed at t = {t_s:.1f} s (fault injection): {record['messages_in_complete_chunks']} of "
            f"{record['messages_written']} messages are in complete chunks on disk"
        )

    def report(self, mission, station_result) -> dict[str, Any]:
        return self.record or {"error": "no recorder in this run"}


class BadEchoFault(Fault):
    """Publishes malformed and oversized echo blocks on downlink/echo at time_s."""

    name = report_key = "bad_echo"

    def __init__(self, spec: BadEcho) -> None:
        self.spec = spec
        self.publisher: CountedPublisher | None = None
        self.injected = 0  # blocks published so far
        self.record: dict[str, Any] = {}

    def attach(self, mission, node: Node) -> None:
        from haps_interfaces import topics
        from haps_interfaces.ledger import PublicationLedger
        from sensor_msgs.msg import PointCloud2

        ledger = PublicationLedger(node)  # injected blocks count as published on downlink/echo
        self.publisher = ledger.publisher(PointCloud2, topics.DOWNLINK_ECHO, topics.QOS[topics.DOWNLINK_ECHO])
        mission.ledgers.append(ledger)

    def on_turn(self, mission, t_s: float) -> None:
        from haps_interfaces.stamps import seconds_to_time

        if self.injected or t_s < self.spec.time_s:
            return
        station = mission.nodes.get("ground_station")
        limit = station.config.max_echo_bytes if station is not None else 64 * 1024 * 1024
        stamp = seconds_to_time(t_s)
        assert self.publisher is not None  # attach() made it
        for _ in range(self.spec.malformed):
            self.publisher.publish(malformed_echo(stamp))
        for _ in range(self.spec.oversized):
            self.publisher.publish(oversized_echo(stamp, limit + 1))
        self.injected = self.spec.malformed + self.spec.oversized  # > 0: the spec is active
        self.record.update(
            time_s=t_s, malformed=self.spec.malformed, oversized=self.spec.oversized, oversized_bytes=limit + 1
        )

    def report(self, mission, station_result) -> dict[str, Any]:
        rejected = station_result.rejected_blocks if station_result is not None else None
        return dict(self.record, rejected_by_station=rejected)


def build_faults(plan: FaultPlan) -> list[Fault]:
    """The active faults of ``plan``, in summary.json's order."""
    faults: list[Fault] = []
    if plan.downlink_outage.active:
        faults.append(DownlinkOutageFault(plan.downlink_outage))
    if plan.base_station_move.active:
        faults.append(BaseStationMoveFault(plan.base_station_move))
    if plan.sim_battery_wh > 0:
        faults.append(SimBatteryFault(plan.sim_battery_wh))
    if plan.ground_station_restart.active:
        faults.append(GroundStationRestartFault(plan.ground_station_restart))
    if plan.recorder_kill_time_s > 0:
        faults.append(RecorderKillFault(plan.recorder_kill_time_s))
    if plan.bad_echo.active:
        faults.append(BadEchoFault(plan.bad_echo))
    return faults


# --------------------------------------------------------------------------- driver


class FaultDriver:
    """Injects a FaultPlan into a running ``Mission`` (called by its spin loop); ``report()`` for summary.json."""

    def __init__(self, plan: FaultPlan):
        self.plan = plan
        self.node: Node | None = None
        self.faults = {fault.name: fault for fault in build_faults(plan)}

    def overrides(self, node_name: str) -> list:
        """Parameter overrides a fault needs on a node at construction."""
        battery = self.faults.get("sim_battery_wh")
        if node_name == "platform_sim" and isinstance(battery, SimBatteryFault):
            return battery.overrides()
        return []

    def attach(self, mission) -> None:
        """After the nodes exist: the ``mission`` node (fault parameters, echo injection), then each fault."""
        from haps_interfaces.parameters import declare_parameters
        from rclpy.node import Node

        node = self.node = Node(SECTION, context=mission.context)
        declare_parameters(node, SECTION, flat_parameters(self.plan))  # read-only (docs/parameters.md)
        mission.nodes[SECTION] = node  # Mission.close() destroys it with the others
        mission.executor.add_node(node)
        for fault in self.faults.values():
            fault.attach(mission, node)
        if self.plan.active:
            node.get_logger().warning(f"fault scenario: {', '.join(self.plan.active)}")

    def on_turn(self, mission) -> None:
        """Called after every executor turn: start the faults that are due, hold or release sim time."""
        t_s = mission.sim.time_s
        if t_s is None:  # no plan yet
            return
        for fault in self.faults.values():
            fault.on_turn(mission, t_s)
        mission.sim.paused = any(fault.holding for fault in self.faults.values())

    def echo_expected_at_station(self, mission) -> int:
        """Echo messages the current ground station should have received by now (drain target)."""
        bad, restart = self.faults.get("bad_echo"), self.faults.get("ground_station_restart")
        injected = bad.injected if isinstance(bad, BadEchoFault) else 0
        taken_over = restart.echo_at_resume if isinstance(restart, GroundStationRestartFault) else 0
        return mission.sim.published.get("echo", 0) + injected - taken_over

    def before_finish(self, mission) -> None:
        for fault in self.faults.values():
            fault.before_finish(mission)
        mission.sim.paused = False

    def report(self, mission, station_result) -> dict[str, Any]:
        """summary.json["faults"]: what was injected and what the graph saw."""
        out: dict[str, Any] = {"active": self.plan.active, "plan": flat_parameters(self.plan)}
        for fault in self.faults.values():
            out[fault.report_key] = fault.report(mission, station_result)
        power = power_disturbance_report(mission)
        if power is not None:
            out["active"] = [*out["active"], "power_disturbances"]
            out["power_disturbances"] = power
        return out


def power_disturbance_report(mission) -> dict[str, Any] | None:
    """The weather and efficiency faults (``platform_sim.harvest_factor``, ``propulsion_factor``: set on the
    simulator, not in ``faults``): the flight, and the coverage closed loop against an oracle plan that had the
    faults in its forecast (``model.forecast``) and the start-up plan flown open loop through them. None when
    the simulator flies without them."""
    sim = mission.sim
    disturbances = sim.sim_config.disturbances()
    if not disturbances.active:
        return None
    from .closed_loop_report import compare_with_oracle, oracle_params

    planner = mission.nodes["planner"]
    summary = sim.summary()
    settings = {f.name: getattr(disturbances, f.name) for f in fields(disturbances)}
    return {
        "disturbances": settings,
        "completed": summary.get("completed"),
        "brownout": summary.get("brownout"),
        "battery_min_j": summary.get("battery", {}).get("min_j"),
        "plan_versions": planner.plan_version,
        "coverage": compare_with_oracle(
            planner.last_params,
            planner.last_settings,
            sim.flown_schedule,
            oracle_params(planner.last_params, disturbances),
            planner.plan_history[0],
            completed=bool(summary.get("completed")),
            step_s=sim.sim_config.step_s,
            sim_overrides=settings,
        ),
    }


def _image_gaps(imaging: Mapping[str, Any]) -> dict[str, Any]:
    """Sub-apertures formed / skipped and the zero-filled pulses, from the station's quality report."""
    subs = imaging.get("subapertures", [])
    skipped = imaging.get("subapertures_skipped", [])
    return {
        "subapertures_formed": len(subs),
        "subapertures_skipped": len(skipped) if isinstance(skipped, list) else skipped,
        "missing_pulses_zero_filled": int(sum(s.get("missing_pulses", 0) for s in subs)),
    }
