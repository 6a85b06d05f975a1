"""The ``platform_sim`` node: flies the latched plan on sim time and publishes what the platform does.

Translation only: ``MissionSimulator`` (ROS-free) does the work; this node turns the plan message
into a ``Schedule``, each ``StepReport`` into /clock, /odom, /battery, /downlink/state,
/downlink/echo and /diagnostics messages. Stepping: one step per call of ``step()``; with
``platform_sim.autostep`` a steady-clock timer calls it once per executor turn (period
step_s / real_time_factor, or 0 for as fast as possible). Across processes nothing paces the sim but
its consumers: it never runs more than ``flow_window_steps`` ahead of the slowest of
``platform_sim.flow_consumers`` (haps_interfaces.flow, docs/integration.md), and it finishes only once
every consumer has acknowledged the last step.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from haps_interfaces import topics
from haps_interfaces.environment import run_node
from haps_interfaces.flow import FlowGate
from haps_interfaces.ledger import PublicationLedger, log_info
from haps_interfaces.link_codec import link_state_to_msg
from haps_interfaces.parameters import declare_parameters
from haps_interfaces.plan_codec import msg_to_schedule, schedule_to_msg
from haps_interfaces.stamps import seconds_to_time
from haps_model.params import ParameterError, from_flat
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import BatteryState, JointState, PointCloud2
from trajectory_msgs.msg import JointTrajectory

from .attitude import body_twist, quaternion_xyzw, rpy_of_state
from .parameters import NODE_NAME, split_parameters
from .simulator import Delivery, MissionSimulator, StepReport, coverage_for_plan, default_tile_synthesizer

POWER_STATUS = "platform_sim: power"
PLAN_STATUS = "platform_sim: plan"
TRANSITION_STATUS = "platform_sim: transition"
BASE_STATION_PARAM = "model.link.base_station_m"
FLOW_CONSUMERS_PARAM = "platform_sim.flow_consumers"


def default_synthesizer_factory(radar, scene_values: dict[str, Any], seed: int):
    """The real echo synthesiser of haps_sim.echo for the YAML scene."""
    from haps_model.scene import scene_from_parameters

    from .echo import EchoSynthesizer

    return EchoSynthesizer(radar, scene_from_parameters(scene_values), seed=seed)


@dataclass(frozen=True)
class SimProgress:
    """Where the flight is, for a progress display (the runner reads it instead of the simulator's internals)."""

    time_s: float
    end_time_s: float
    phase: str
    battery_ratio: float  # battery / capacity
    min_margin_bps: float  # smallest link margin so far (inf before the first sweep)
    echo_published: int


class PlatformSimNode(Node):
    """Platform simulator node; constructible in-process (``context=``, ``parameter_overrides=``)."""

    def __init__(
        self,
        node_name: str = NODE_NAME,
        *,
        synthesizer_factory: Callable[[Any, dict[str, Any], int], Any] | None = None,
        tile_synthesizer_factory: Callable[[Any, Any, int, int | None], Any] | None = None,
        **node_kwargs: Any,
    ):
        """``synthesizer_factory(radar, scene values, seed)`` makes the CSAR gate's synthesiser and
        ``tile_synthesizer_factory(radar, tile, seed, Ns)`` each coverage tile's (MissionSimulator). Without a tile
        factory: the real one (``default_tile_synthesizer``), unless a stand-in ``synthesizer_factory`` is given,
        which then stands in for the tiles too, called as ``synthesizer_factory(radar, scene values, seed)``."""
        cli_args = [*topics.node_arguments()["cli_args"], *(node_kwargs.pop("cli_args", None) or [])]
        super().__init__(node_name, cli_args=cli_args, **node_kwargs)
        values = declare_parameters(self, NODE_NAME)  # read-only but for the two applied below
        model_flat, self._scene, self.sim_config, self.node_config = split_parameters(values)
        self.params = from_flat(model_flat, source=f"{node_name} parameters")
        self._synthesizer_factory = synthesizer_factory or default_synthesizer_factory
        if tile_synthesizer_factory is None and synthesizer_factory is not None:
            stand_in = synthesizer_factory

            def tile_synthesizer_factory(radar, tile, seed, num_samples):
                return stand_in(radar, self._scene, seed)

        self._tile_synthesizer_factory = tile_synthesizer_factory or default_tile_synthesizer
        self.sim: MissionSimulator | None = None
        self._pending: deque[Delivery] = deque()
        self._telemetry_steps = round(self.node_config.telemetry_period_s / self.sim_config.step_s)
        self._last_battery_j = self.params.energy.battery_initial_j
        self.published = {"clock": 0, "odom": 0, "battery": 0, "link": 0, "echo": 0}
        self._done = False
        self._last_echo_wall_s = -math.inf  # steady clock of the last echo publication
        self._waiting_since_s: float | None = None  # steady clock since the flow gate holds the sim
        self.paused = False  # the mission runner holds sim time (e.g. while the planner re-plans)
        self.plans_received = 0
        self._link_outage: tuple[int, int] | None = None
        qos = topics.QOS
        self.ledger = PublicationLedger(self)
        self._pub_clock = self.ledger.publisher(ClockMsg, topics.CLOCK, qos[topics.CLOCK])
        self._pub_odom = self.ledger.publisher(Odometry, topics.ODOM, qos[topics.ODOM])
        self._pub_battery = self.ledger.publisher(BatteryState, topics.BATTERY, qos[topics.BATTERY])
        self._pub_link = self.ledger.publisher(JointState, topics.DOWNLINK_STATE, qos[topics.DOWNLINK_STATE])
        self._pub_echo = self.ledger.publisher(PointCloud2, topics.DOWNLINK_ECHO, qos[topics.DOWNLINK_ECHO])
        self._pub_diag = self.ledger.publisher(DiagnosticArray, topics.DIAGNOSTICS, qos[topics.DIAGNOSTICS])
        self._pub_plan = self.ledger.publisher(JointTrajectory, topics.PLAN_IN_FORCE, qos[topics.PLAN_IN_FORCE])
        self.create_subscription(JointTrajectory, topics.PLAN_SCHEDULE, self._on_plan, qos[topics.PLAN_SCHEDULE])
        self.flow = FlowGate(
            self,
            self.node_config.flow_consumers,
            self.node_config.flow_window_steps * self.sim_config.step_s,
            self.node_config.flow_settle_s,
            on_change=self._wake,
        )
        if self.node_config.autostep:
            rtf = self.node_config.real_time_factor
            period = self.sim_config.step_s / rtf if rtf > 0 else 0.0
            steady = Clock(clock_type=ClockType.STEADY_TIME)
            # The stepping timer runs only while there is work: an as-fast-as-possible timer with nothing to
            # do (no plan yet, paused for a re-plan, done) would busy-spin the executor and starve other
            # threads of the GIL (the planner solves in one). A 20 Hz idle timer re-arms it.
            self._step_timer = self.create_timer(period, self._autostep, clock=steady)
            self._idle_timer = self.create_timer(0.05, self._wake, clock=steady)
        self.add_on_set_parameters_callback(self._check_runtime_change)
        self.add_post_set_parameters_callback(self._apply_runtime_change)
        consumers = ", ".join(self.node_config.flow_consumers) or "none"
        self.get_logger().info(
            f"waiting for the plan on {self.resolve_topic_name(topics.PLAN_SCHEDULE)} (step "
            f"{self.sim_config.step_s} s, echo sweeps {self.sim_config.echo_sweeps!r}, "
            f"never ahead of: {consumers})"
        )

    # ------------------------------------------------------------------ plan

    @property
    def finished(self) -> bool:
        """True once the mission is over (end of plan or brown-out), every echo is published and every flow
        consumer has acknowledged the last step."""
        return self._done and not self._pending and self.flow.caught_up(self.flow.produced_s)

    @property
    def time_s(self) -> float | None:
        """Sim time flown so far (s); None until a plan is accepted."""
        return None if self.sim is None else self.sim.time_s

    def progress(self) -> SimProgress | None:
        """The flight's progress; None until a plan is accepted."""
        sim = self.sim
        if sim is None:
            return None
        return SimProgress(
            time_s=sim.time_s,
            end_time_s=sim.end_time_s,
            phase=sim.phase_name,
            battery_ratio=sim.battery_j / self.params.energy.battery_capacity_j,
            min_margin_bps=sim.min_margin_bps,
            echo_published=self.published.get("echo", 0),
        )

    def last_plan_adoption(self) -> dict[str, Any] | None:
        """How the last plan received in flight was adopted (MissionSimulator.adopt_plan); None if none was."""
        adoptions = self.sim.plan_adoptions if self.sim is not None else []
        return adoptions[-1] if adoptions else None

    def slot_window_s(self, first_slot: int, last_slot: int) -> tuple[float, float]:
        """Sim time from the start of plan slot ``first_slot`` to the end of ``last_slot`` (1-based, s)."""
        if self.sim is None:
            raise RuntimeError("platform_sim: no plan yet, so no slot times")
        return self.sim.slot_window_s(first_slot, last_slot)

    def echo_subscribers(self) -> int:
        """How many subscriptions downlink/echo has (the mission runner's faults wait for a restarted station)."""
        return self._pub_echo.get_subscription_count()

    def set_link_outage(self, first_slot: int, num_slots: int) -> None:
        """Fault injection: link capacity 0 on those plan slots (1-based); applied once the plan is in."""
        self._link_outage = (first_slot, num_slots)
        if self.sim is not None:
            self.sim.set_link_outage(first_slot, num_slots)

    def _check_runtime_change(self, parameters) -> SetParametersResult:
        """A new base station must give valid model parameters (flow consumers: the schema checks the names)."""
        for p in parameters:
            if p.name == BASE_STATION_PARAM:
                try:
                    self.params.replace(link={"base_station_m": tuple(p.value)})
                except (ParameterError, TypeError, ValueError) as err:
                    return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply_runtime_change(self, parameters) -> None:
        """The two parameters this node applies while flying: the flow consumers (at once) and
        model.link.base_station_m (the link distance uses the new position from the next step)."""
        for p in parameters:
            if p.name == FLOW_CONSUMERS_PARAM:  # e.g. a consumer that died for good is let go
                self.flow.set_consumers(p.value or [])
                self.get_logger().info(f"flow consumers now: {', '.join(self.flow.consumers) or 'none'}")
                self._wake()
            if p.name == BASE_STATION_PARAM:
                self.params = self.params.replace(link={"base_station_m": tuple(float(v) for v in p.value)})
                position = self.params.link.base_station_m
                if self.sim is not None:
                    self.sim.move_base_station(position)
                self.get_logger().info(
                    f"base station moved to {position} m at t = {self.sim.time_s if self.sim else 0.0:.1f} s"
                )

    def _on_plan(self, msg: JointTrajectory) -> None:
        self.plans_received += 1
        if self.sim is not None and self.sim.step_index > 0:
            self._adopt_plan(msg)
            return
        try:
            p = self.params
            schedule = msg_to_schedule(msg, p.mission.num_sweeps, p.mission.slot_duration_s, p.energy.battery_initial_j)
            synthesizer = coverage = None
            if self.sim_config.echo_sweeps.strip().lower() not in ("none", ""):
                synthesizer = self._synthesizer_factory(p.radar, self._scene, self.sim_config.seed)
                coverage = coverage_for_plan(p, schedule, self._scene)  # once, from the start-up plan
            self.sim = MissionSimulator(
                p, schedule, self.sim_config, synthesizer, coverage, self._tile_synthesizer_factory
            )
            if self._link_outage is not None:
                self.sim.set_link_outage(*self._link_outage)
        except (ValueError, ParameterError, ImportError) as err:
            text = f"plan rejected: {err}"
            self.get_logger().error(text)
            self._diagnose(DiagnosticStatus.ERROR, PLAN_STATUS, text, 0.0)
            return
        self.get_logger().info(
            f"plan accepted: {schedule.num_sweeps} sweeps x {schedule.slots_per_sweep} slots, "
            f"mission ends at t = {self.sim.end_time_s:.0f} s"
        )
        self._publish_plan_in_force()
        for check in self.sim.transition_checks():
            if not check["ok"]:
                text = (
                    f"{check['name']}: speed {check['speed_mps']:.1f} m/s outside "
                    f"[{check['stall_speed_mps']:.1f}, {check['speed_max_mps']:.1f}] m/s over "
                    f"{check['duration_s']:.0f} s (flown anyway)"
                )
                self.get_logger().warning(text)
                self._diagnose(DiagnosticStatus.WARN, TRANSITION_STATUS, text, 0.0)

    def _adopt_plan(self, msg: JointTrajectory) -> None:
        """A plan in flight: adopted from the next slot on, whole or its P_Com only (MissionSimulator.adopt_plan)."""
        assert self.sim is not None  # a plan is being flown
        p = self.params
        try:
            schedule = msg_to_schedule(msg, p.mission.num_sweeps, p.mission.slot_duration_s, p.energy.battery_initial_j)
            record = self.sim.adopt_plan(schedule)
        except ValueError as err:
            text = f"new plan not adopted at t = {self.sim.time_s:.1f} s: {err}"
            self.get_logger().warning(text)
            self._diagnose(DiagnosticStatus.WARN, PLAN_STATUS, text, self.sim.time_s)
            return
        level = DiagnosticStatus.OK
        if record["kind"] == "full":
            text = (
                f"new plan (adoption {record['version']}) adopted at t = {record['time_s']:.1f} s from slot "
                f"{record['first_slot']} on: powers, the remaining rings and their transfers "
                f"({record['committed_sweeps']} committed rings kept)"
            )
        else:
            text = (
                f"new plan (adoption {record['version']}) at t = {record['time_s']:.1f} s: P_Com from slot "
                f"{record['first_slot']} on (largest change {record['p_com_change_max_w']:.4g} W); geometry and P_Rad "
                f"kept, since it moves a committed ring by {record['committed_ring_change_max_m']:.1f} m"
            )
            if record["geometry_difference_max_m"] > 1.0:
                level = DiagnosticStatus.WARN
                text += (
                    f"; the new plan's geometry differs by up to {record['geometry_difference_max_m']:.1f} m "
                    "from the flown one, so its P_Com may not meet C8 here"
                )
        self.get_logger().info(text) if level == DiagnosticStatus.OK else self.get_logger().warning(text)
        self._diagnose(level, PLAN_STATUS, text, self.sim.time_s)
        self._publish_plan_in_force()

    def _publish_plan_in_force(self) -> None:
        """The plan being flown on platform_sim/plan, stamped with the sim time it took effect."""
        assert self.sim is not None
        self._pub_plan.publish(schedule_to_msg(self.sim.schedule, seconds_to_time(self.sim.time_s)))

    # ------------------------------------------------------------------ stepping

    def has_work(self) -> bool:
        """True when ``step()`` would publish or fly (not waiting for a plan, a consumer or a re-plan)."""
        if self._pending:
            return True
        if self._done or self.paused or self.sim is None:
            return False
        return self._flow_open()

    def _flow_open(self) -> bool:
        """May the next step be flown? Logs (throttled) what the sim waits for while it may not."""
        assert self.sim is not None  # has_work() and step() ask only with a plan
        if self.flow.may_produce(self.sim.time_s + self.sim_config.step_s):
            self._waiting_since_s = None
            return True
        now = time.monotonic()
        if self._waiting_since_s is None:
            self._waiting_since_s = now
        elif now - self._waiting_since_s > 2.0:
            self.get_logger().info(
                f"holding sim time at t = {self.sim.time_s:.1f} s: {self.flow.describe_wait()}",
                throttle_duration_sec=5.0,
            )
        return False

    def _autostep(self) -> None:
        if self.has_work():
            self.step()
        else:
            self._step_timer.cancel()

    def _wake(self) -> None:
        if self._step_timer.is_canceled() and self.has_work():
            self._step_timer.reset()

    def step(self) -> bool:
        """Advance one step (or publish held-back echoes); False once the mission is over."""
        if self._pending:
            self._publish_pending()
            return True
        if self._done:
            return False
        if self.paused:
            return True
        if self.sim is None or not self._flow_open():
            return True
        report = self.sim.step()
        if report is None:
            self._done = True
            return False
        self._publish_step(report)
        if self.sim.finished:
            self._finish(report)
        return True

    def wait_for_delivery(self, timeout_s: float) -> None:
        """Until every subscriber (viewers too, not only the flow consumers) has the last messages."""
        for publisher in (
            self._pub_echo,
            self._pub_clock,
            self._pub_odom,
            self._pub_battery,
            self._pub_link,
            self._pub_diag,
        ):
            try:
                publisher.wait_for_all_acked(Duration(seconds=timeout_s))
            except Exception:  # noqa: BLE001 - a shutdown in between: nothing left to wait for
                return

    @property
    def flown_schedule(self):
        """The plan being flown (the adopted remainder after any in-flight adoption); None before a plan."""
        return self.sim.schedule if self.sim is not None else None

    def summary(self) -> dict[str, Any]:
        """The simulator's summary (energies, battery, link, brown-out) and message counts."""
        out: dict[str, Any] = self.sim.summary() if self.sim else {"finished": False, "plan": None}
        out["published"] = dict(self.published)
        return out

    def _publish_step(self, report: StepReport) -> None:
        stamp = seconds_to_time(report.t_end_s)
        self.flow.produced(report.t_end_s)
        self._pub_clock.publish(ClockMsg(clock=stamp))
        self.published["clock"] += 1
        self._pending.extend(report.deliveries)
        self._publish_pending()
        assert self.sim is not None  # steps are flown only with a plan
        if self.sim.step_index % self._telemetry_steps == 0 or self.sim.finished:
            self._publish_telemetry(report, stamp)
        if report.drops:
            self.get_logger().warning(
                f"on-board buffer full: echo blocks {[seq for seq, _ in report.drops]} dropped",
                throttle_duration_sec=5.0,
            )

    def queue_echo_deliveries(self, deliveries) -> None:
        """Queue echo blocks for the downlink topic (the path the flown blocks take; benchmarks/sim.py)."""
        self._pending.extend(deliveries)

    def publish_queued_echo(self) -> int:
        """Publish what one step may of the queued blocks; returns how many are still queued."""
        self._publish_pending()
        return len(self._pending)

    def _publish_pending(self) -> None:
        from haps_interfaces.echo_codec import blocks_to_msg

        rate = self.node_config.max_echo_rate_hz
        for _ in range(min(self.node_config.max_echo_per_step, len(self._pending))):
            # An optional wall-clock bound on the echo rate (for a viewer); the block waits, sim time holds.
            if rate > 0 and time.monotonic() - self._last_echo_wall_s < 1.0 / rate:
                return
            self._last_echo_wall_s = time.monotonic()
            delivery = self._pending.popleft()
            assert delivery.block_raw_bits is not None  # Delivery fills it in
            stamp = seconds_to_time(delivery.t_s)
            self._pub_echo.publish(blocks_to_msg(delivery.blocks, delivery.seq, delivery.block_raw_bits, stamp))
            self.published["echo"] += 1

    def _publish_telemetry(self, report: StepReport, stamp: Time) -> None:
        self._pub_odom.publish(self._odometry(report, stamp))
        self._pub_battery.publish(self._battery(report, stamp))
        self._pub_link.publish(link_state_to_msg(report.link, stamp))
        for key in ("odom", "battery", "link"):
            self.published[key] += 1

    def _finish(self, report: StepReport) -> None:
        self._done = True
        if report.brownout:
            self.get_logger().error(report.brownout)
            self._diagnose(DiagnosticStatus.ERROR, POWER_STATUS, report.brownout, report.t_end_s)
        else:
            assert self.sim is not None  # a flown plan finished
            s = self.sim.summary()
            text = (
                f"mission complete at t = {report.t_end_s:.0f} s, "
                f"battery {100 * s['battery']['final_ratio']:.1f} %, "
                f"{s['link']['delivered_blocks']} echo blocks delivered, {s['link']['dropped_blocks']} dropped"
            )
            self.get_logger().info(text)
            self._diagnose(DiagnosticStatus.OK, POWER_STATUS, text, report.t_end_s)

    # ------------------------------------------------------------------ messages

    def _odometry(self, report: StepReport, stamp: Time) -> Odometry:
        state = report.state
        msg = Odometry()
        msg.header.stamp, msg.header.frame_id, msg.child_frame_id = stamp, topics.MAP_FRAME, topics.BASE_FRAME
        position = msg.pose.pose.position
        position.x, position.y, position.z = (float(v) for v in state.position_m)
        q = msg.pose.pose.orientation
        q.x, q.y, q.z, q.w = quaternion_xyzw(*rpy_of_state(state))
        linear, angular = body_twist(state)
        msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.linear.z = (float(v) for v in linear)
        msg.twist.twist.angular.x, msg.twist.twist.angular.y, msg.twist.twist.angular.z = (float(v) for v in angular)
        return msg

    def _battery(self, report: StepReport, stamp: Time) -> BatteryState:
        e = self.params.energy
        dt = report.t_end_s - report.t_start_s
        flow_w = (report.battery_j - self._last_battery_j) / dt if dt > 0 else 0.0
        self._last_battery_j = report.battery_j
        volts = self.node_config.battery_nominal_voltage_v
        nan = math.nan
        msg = BatteryState()
        msg.header.stamp = stamp
        msg.header.frame_id = topics.BASE_FRAME
        msg.voltage = volts if volts > 0 else nan
        msg.temperature = nan
        msg.current = flow_w / volts if volts > 0 else nan  # < 0 discharging
        msg.charge = report.battery_j / 3600.0 / volts if volts > 0 else nan
        msg.capacity = e.battery_capacity_j / 3600.0 / volts if volts > 0 else nan
        msg.design_capacity = msg.capacity
        msg.percentage = min(max(report.battery_j / e.battery_capacity_j, 0.0), 1.0)
        if report.battery_j >= e.battery_capacity_j and report.powers.surplus_w >= 0:
            msg.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_FULL
        elif flow_w > 0:
            msg.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_CHARGING
        elif flow_w < 0:
            msg.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
        else:
            msg.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_NOT_CHARGING
        msg.power_supply_health = (
            BatteryState.POWER_SUPPLY_HEALTH_DEAD if report.brownout else BatteryState.POWER_SUPPLY_HEALTH_GOOD
        )
        msg.power_supply_technology = BatteryState.POWER_SUPPLY_TECHNOLOGY_LION
        msg.present = True
        msg.location = topics.BASE_FRAME
        return msg

    def _diagnose(self, level: bytes, name: str, message: str, t_s: float) -> None:
        msg = DiagnosticArray()
        msg.header.stamp = seconds_to_time(t_s)
        battery = self.sim.battery_j if self.sim else self.params.energy.battery_initial_j
        msg.status = [
            DiagnosticStatus(
                level=level,
                name=name,
                message=message,
                hardware_id="haps",
                values=[KeyValue(key="time_s", value=f"{t_s:.6f}"), KeyValue(key="battery_j", value=f"{battery:.3f}")],
            )
        ]
        self._pub_diag.publish(msg)


def main(args: list[str] | None = None) -> None:
    """``ros2 run haps_sim platform_sim``: fly the plan, then exit once every flow consumer has acknowledged
    it; Ctrl-C or SIGTERM at any moment ends it cleanly (exit 0)."""
    run_node(
        args, "platform_sim", PlatformSimNode, spin=_fly, at_exit=lambda node: log_info(node, node.ledger.log_line())
    )


def _fly(node: PlatformSimNode) -> None:
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    while rclpy.ok() and not node.finished:
        executor.spin_once(timeout_sec=0.1)
        if not node.node_config.autostep:
            node.step()
    if rclpy.ok():
        node.wait_for_delivery(5.0)


if __name__ == "__main__":
    main()
