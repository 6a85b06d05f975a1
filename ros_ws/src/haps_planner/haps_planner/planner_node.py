"""The ``planner`` node: solves the mission plan and publishes it (docs/interfaces.md, docs/planner.md).

* Parameters: every model parameter ``model.<section>.<key>`` and the node's own ``planner.*``, declared from
  ``haps_model.schema`` (haps_interfaces.parameters, docs/parameters.md). A change is validated first (a bad
  value is rejected with the reason); ``planner.setpoint_check_period_s`` changes the setpoint timer's period,
  any other change triggers a re-plan.
* Solving runs in a worker thread so the node keeps answering its service and timers; a request
  that arrives while a solve is running is queued (one re-plan after the current one).
* Publishes the plan latched on plan/path and plan/schedule, the status latched on plan/status
  (OK with N* and coverage, ERROR naming the binding constraint), and one setpoint per slot on
  plan/setpoint as the slot starts on the node's (sim) clock; a check that comes late (sim time jumped
  while the node was busy) publishes every slot started since, so each slot gets exactly one.
* ~/replan (std_srvs/Trigger, /planner/replan in the root namespace) starts a re-plan.
* Closed loop (``planner.closed_loop``, docs/planner.md "Closed loop"): once the simulator flies a plan
  (platform_sim/plan) and /battery reports, a re-plan is of the rest of the mission from the flown state
  (``replan.replan_from_state``: the latest /battery sample's time and energy), whatever asked for it: the
  battery watch (``closed_loop.BatteryWatch``: the battery below the plan in force's prediction by more than
  ``planner.replan_deviation_wh``, or a trend that predicts a brown-out), the link watch
  (``closed_loop.LinkWatch`` on /downlink/state: an on-board backlog above ``planner.replan_backlog_bits`` with the
  link up, as after an outage longer than the buffer can hold; the re-plan drains it), a model change such as a
  moved base station, or the service. Every re-plan from a state drains the backlog measured with the link up
  (``replan_from_state(backlog_bits=...)``); an outage that outgrows the buffer is logged and put on plan/status
  (WARN, the plan in force stays). Before the flight (or with the closed loop off) a re-plan is the start-up problem.
  Each published plan has a version (1 = start-up) and its reason on plan/status. A re-plan from a state that
  cannot be flown publishes ERROR with the energy missing and leaves the plan in force.
* Ctrl-C or SIGTERM during a solve ends the node at once (the solve is abandoned, nothing is published).
"""

from __future__ import annotations

import math
import threading
import time
import traceback

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from haps_interfaces import plan_codec, topics
from haps_interfaces.environment import run_node
from haps_interfaces.flow import FLOW_ACK, FLOW_ACK_QOS, FlowAcknowledger
from haps_interfaces.ledger import PublicationLedger, log_info
from haps_interfaces.link_codec import LinkStateError, msg_to_link_state
from haps_interfaces.parameters import declare_parameters, parameter_values
from haps_interfaces.stamps import time_to_seconds
from haps_model import schema
from haps_model.flight_state import FlightState
from haps_model.params import ParameterError, from_flat
from haps_model.schedule import evaluate
from haps_model.transitions import slot_start_times_s
from nav_msgs.msg import Path
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import BatteryState, JointState, TimeReference
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from .algorithm1 import PlanInfeasibleError, plan
from .closed_loop import BatteryWatch, LinkWatch, WatchSettings, replan_under_causes
from .settings import settings_from_values

NODE_NAME = "planner"
PLANNER_PREFIX = "planner."
PERIOD_PARAM = PLANNER_PREFIX + "setpoint_check_period_s"
#: applied to the battery watch at once, no re-plan
WATCH_KEYS = (
    "replan_deviation_wh",
    "replan_trend_window_s",
    "replan_min_interval_s",
    "replan_trend_shortfall_wh",
    "replan_trend_horizon_s",
    "replan_backlog_bits",
)
WATCH_PARAMS = {PLANNER_PREFIX + k for k in WATCH_KEYS}
LOOP_PARAM = PLANNER_PREFIX + "closed_loop"
APPLIED_ONLY = {PERIOD_PARAM, LOOP_PARAM, *WATCH_PARAMS}


class PlannerNode(Node):
    def __init__(self, **kwargs):
        cli_args = [*topics.node_arguments()["cli_args"], *(kwargs.pop("cli_args", None) or [])]
        super().__init__(NODE_NAME, cli_args=cli_args, **kwargs)
        period = declare_parameters(self, NODE_NAME)[PERIOD_PARAM]
        self._lock = threading.Lock()
        self._worker: threading.Thread | None = None
        self._pending: str | None = None
        self._plan_in_force = None  # the schedule the simulator flies (platform_sim/plan)
        self._watch: BatteryWatch | None = None
        self._link_watch: LinkWatch | None = None  # created with the first plan's settings
        self._battery_sample: FlightState | None = None  # the latest /battery (sim time, energy)
        self._replan_state: FlightState | None = None  # the state the last re-plan started from
        self._belief: dict[str, float] | None = None  # model.forecast the closed loop inferred (None: the parameters')
        self.plan_version = 0
        self.last_replan = None  # ReplanResult of the last re-plan from a state
        self.plan_history: list = []  # every published schedule, version order
        self._closing = False
        self._schedule = None
        self._slot_starts = None
        self._last_slot = -1
        self.solves_completed = 0
        self.last_result = None  # PlanResult of the last published plan (the mission runner writes plan.json)
        self.last_params = None
        self.last_settings = None
        self.last_status: tuple[str, str] | None = None
        self.ledger = PublicationLedger(self)
        self._pub_path = self.ledger.publisher(Path, topics.PLAN_PATH, topics.QOS[topics.PLAN_PATH])
        self._pub_schedule = self.ledger.publisher(
            JointTrajectory, topics.PLAN_SCHEDULE, topics.QOS[topics.PLAN_SCHEDULE]
        )
        self._pub_setpoint = self.ledger.publisher(
            JointTrajectory, topics.PLAN_SETPOINT, topics.QOS[topics.PLAN_SETPOINT]
        )
        self._pub_status = self.ledger.publisher(DiagnosticArray, topics.PLAN_STATUS, topics.QOS[topics.PLAN_STATUS])
        self.create_service(Trigger, topics.REPLAN_SERVICE, self._on_replan)
        self.create_subscription(BatteryState, topics.BATTERY, self._on_battery, topics.QOS[topics.BATTERY])
        self.create_subscription(
            JointState, topics.DOWNLINK_STATE, self._on_link_state, topics.QOS[topics.DOWNLINK_STATE]
        )
        # a flow consumer of the simulator (haps_interfaces.flow): sim time is acknowledged while no re-plan
        # from a state is due, so the platform cannot fly more than the flow window past the state it started from
        self._holding = False
        self._clock_s = 0.0
        self.flow = FlowAcknowledger(self)
        self._peer_acks: dict[str, float] = {}  # the other flow consumers' acknowledged sim time (_held_clock_s)
        self.create_subscription(TimeReference, FLOW_ACK, self._on_flow_ack, FLOW_ACK_QOS)
        self.create_subscription(ClockMsg, topics.CLOCK, self._on_clock, topics.QOS[topics.CLOCK])
        self.create_subscription(
            JointTrajectory, topics.PLAN_IN_FORCE, self._on_plan_in_force, topics.QOS[topics.PLAN_IN_FORCE]
        )
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._after_parameters)
        self._timer = self.create_timer(period, self._publish_setpoint)
        self.request_replan("start-up")

    # ---- parameters ----------------------------------------------------------------------
    def _current_values(self, changes=()) -> tuple[dict, dict]:
        """(model flat values, planner values without the prefix), with ``changes`` applied."""
        values = parameter_values(self, NODE_NAME)
        values.update({p.name: p.value for p in changes if p.name in values})
        return {k: v for k, v in values.items() if k.startswith("model.")}, schema.subtree(values, "planner")

    def _validate_parameters(self, parameters) -> SetParametersResult:
        """Reject a change that does not give valid model/planner parameters, with the reason."""
        relevant = [p for p in parameters if p.name.startswith("model.") or p.name.startswith(PLANNER_PREFIX)]
        if not relevant:
            return SetParametersResult(successful=True)
        model, planner = self._current_values(relevant)
        try:
            from_flat(model)
            settings_from_values(planner)
        except (ParameterError, ValueError, TypeError) as exc:
            self.get_logger().warning(f"rejected parameter change: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _after_parameters(self, parameters) -> None:
        names = [p.name for p in parameters if p.name.startswith("model.") or p.name.startswith(PLANNER_PREFIX)]
        if PERIOD_PARAM in names:
            self._timer.timer_period_ns = round(parameter_values(self, NODE_NAME)[PERIOD_PARAM] * 1e9)
            self._timer.reset()  # the next check one new period from now
        if WATCH_PARAMS & set(names):
            with self._lock:
                if self._watch is not None:
                    self._watch.settings = self._watch_settings()
                if self._link_watch is not None:
                    self._link_watch.settings = self._watch_settings()
        if any(n.startswith("model.forecast.") for n in names):
            with self._lock:
                self._belief = None  # the user's forecast replaces what the closed loop had inferred
        if any(n not in APPLIED_ONLY for n in names):
            self.request_replan("parameters changed: " + ", ".join(names))

    def _watch_settings(self) -> WatchSettings:
        values = parameter_values(self, NODE_NAME)
        return WatchSettings(**{k.removeprefix("replan_"): values[PLANNER_PREFIX + k] for k in WATCH_KEYS})

    def _closed_loop(self) -> bool:
        return bool(parameter_values(self, NODE_NAME)[LOOP_PARAM])

    # ---- closed loop ----------------------------------------------------------------------
    def _on_plan_in_force(self, msg: JointTrajectory) -> None:
        """The simulator flies this plan: the battery watch predicts from it (from the last re-plan's state)."""
        params = self.last_params
        if params is None:
            return
        try:
            schedule = plan_codec.msg_to_schedule(
                msg, params.mission.num_sweeps, params.mission.slot_duration_s, params.energy.battery_initial_j
            )
        except ValueError as exc:
            self.get_logger().error(f"platform_sim/plan rejected: {exc}")
            return
        with self._lock:
            self._plan_in_force = schedule
            if self._belief is not None:  # the prediction includes what the closed loop inferred
                params = params.replace(forecast=self._belief)
            if self._replan_state is None or self._watch is None:  # a plan from the start: predicted from E_Ini
                self._watch = BatteryWatch(params, schedule, self._watch_settings())
            else:  # a re-plan from a state: predicted from that state
                self._watch.set_reference(params, schedule, self._replan_state)

    def _on_clock(self, msg: ClockMsg) -> None:
        with self._lock:
            self._clock_s = max(self._clock_s, time_to_seconds(msg.clock))
            holding, clock_s = self._holding, self._clock_s
        if not holding:
            self.flow.ack(clock_s)

    def _on_flow_ack(self, msg: TimeReference) -> None:
        if msg.source != self.get_name():
            with self._lock:
                self._peer_acks[msg.source] = time_to_seconds(msg.time_ref)

    def _on_battery(self, msg: BatteryState) -> None:
        params = self.last_params
        if params is None:
            return
        state = FlightState(time_to_seconds(msg.header.stamp), float(msg.percentage) * params.energy.battery_capacity_j)
        with self._lock:
            self._battery_sample = state
            watch = self._watch
        if watch is None or not self._closed_loop() or self.is_solving():
            return
        reason = watch.on_battery(state.sim_time_s, state.battery_j)
        if reason is not None:
            self.get_logger().warning(f"re-plan: {reason}")
            with self._lock:
                self._holding = True  # until the re-plan is out (_solve_loop)
            self.request_replan(reason)

    def _on_link_state(self, msg: JointState) -> None:
        """/downlink/state into the link watch: an outage that outgrew the buffer is reported, a backlog above
        ``planner.replan_backlog_bits`` with the link up starts a re-plan that drains it (closed loop on)."""
        if self.last_params is None:
            return
        try:
            values = msg_to_link_state(msg)
        except LinkStateError as exc:
            self.get_logger().error(f"/downlink/state rejected: {exc}")
            return
        with self._lock:
            if self._link_watch is None:
                self._link_watch = LinkWatch(self._watch_settings())
            event = self._link_watch.on_link_state(time_to_seconds(msg.header.stamp), values)
            flying = self._plan_in_force is not None
        if event is None:
            return
        if event.kind == "overflow":
            self.get_logger().warning(event.message)
            self._publish_status(
                DiagnosticStatus.WARN,
                event.message + "; the plan in force stays until the link is back",
                {"plan_version": str(self.plan_version), "link_event": "overflow", **event.values},
            )
            return
        if not (flying and self._closed_loop()):
            return
        self.get_logger().warning(f"re-plan: {event.message}")
        with self._lock:
            self._holding = True  # until the re-plan is out (_solve_loop)
        self.request_replan(event.message)

    @property
    def setpoint_check_period_s(self) -> float:
        """The setpoint timer's current period (s)."""
        return self._timer.timer_period_ns * 1e-9

    # ---- solving --------------------------------------------------------------------------
    def _on_replan(self, request, response):
        started = self.request_replan("service request")
        response.success = True
        response.message = "re-plan started" if started else "re-plan queued after the running solve"
        return response

    def request_replan(self, reason: str) -> bool:
        """Start a solve in the worker thread, or queue one if a solve is running. True if started now."""
        with self._lock:
            if self._closing:
                return False
            if self._worker is not None and self._worker.is_alive():
                self._pending = reason
                return False
            self._worker = threading.Thread(target=self._solve_loop, args=(reason,), daemon=True, name="planner-solve")
            self._worker.start()
            return True

    def is_solving(self) -> bool:
        with self._lock:
            return self._worker is not None and self._worker.is_alive()

    def _solve_loop(self, reason: str) -> None:
        with self._lock:
            self._holding = self._flight_state_locked() is not None  # a re-plan in flight holds sim time
        while True:
            self._solve_once(reason)
            with self._lock:
                if self._pending is None or self._closing:
                    self._pending = None
                    self._holding = False
                    clock_s = self._clock_s
                    break
                reason, self._pending = self._pending, None
        # the simulator holds while no acknowledgement comes: release it up to the sim time seen (no /clock
        # arrives while it holds, so this one must be sent now)
        self.flow.ack(clock_s)

    def _flight_state(self) -> FlightState | None:
        """The state to re-plan from: the latest /battery sample once a plan is flown and closed loop is on."""
        with self._lock:
            return self._flight_state_locked()

    def _flight_state_locked(self) -> FlightState | None:
        flying = self._plan_in_force is not None and self._battery_sample is not None
        if not flying or self.last_params is None or not self._closed_loop():
            return None
        state = self._battery_sample
        assert state is not None
        # in flight the platform is on ring 1 from the mission start on: a state at the start commits it too
        start = self.last_params.mission.start_time_s
        return FlightState(max(state.sim_time_s, start + 1e-6), state.battery_j)

    def _solve_once(self, reason: str) -> None:
        state = self._flight_state()
        if state is not None:
            self._replan_once(reason, state)
            return
        log = self.get_logger()
        model, planner = self._current_values()
        try:
            params = from_flat(model)
            settings = settings_from_values(planner)
            log.info(f"planning ({reason}) with method {settings.method}")
            result = plan(params, settings, progress=lambda msg: log.debug(msg), with_exact=True)
            report = evaluate(params, result.schedule)  # the check of record before publishing
            violated = report.violated(1e-9)
            if violated:
                name = max(violated, key=violated.__getitem__)
                raise PlanInfeasibleError(f"{name}: plan violates it by {violated[name]:.3e} (relative); not published")
        except (PlanInfeasibleError, ParameterError, ValueError) as exc:
            log.error(f"no plan: {exc}")
            self._publish_status(DiagnosticStatus.ERROR, str(exc), {"binding_constraint": str(exc).split(":")[0]})
            return
        except Exception as exc:  # keep the node up; report the failure
            log.error(f"planner failed: {exc}\n{traceback.format_exc()}")
            self._publish_status(DiagnosticStatus.ERROR, f"internal error: {exc}", {"binding_constraint": "none"})
            return
        with self._lock:
            self._replan_state = None  # this plan starts from E_Ini
        if not self._publish_plan(result.schedule, params, settings, result):
            return
        summary = f"plan published: N*={result.n_star}, coverage {result.coverage_km2:.3f} km2"
        doubts = {
            **{f"exact N={n}": w for n, w in result.uncertified_exact.items()},
            **{f"SCA N={n}": w for n, w in result.unconverged_sca.items()},
        }
        level = DiagnosticStatus.WARN if doubts else DiagnosticStatus.OK
        if doubts:
            summary += f"; {len(doubts)} N not certified: " + "; ".join(
                f"{k}: {w}" for k, w in list(doubts.items())[:3]
            )
            log.warning(summary)
        self._publish_status(
            level,
            summary,
            {
                "plan_version": str(self.plan_version),
                "reason": reason,
                "certified": str(not doubts).lower(),
                "N_star": str(result.n_star),
                "coverage_km2": f"{result.coverage_km2:.6f}",
                "coverage_paper_km2": f"{result.coverage_paper_km2:.6f}",
                "method": result.method,
                "energy_used_wh": f"{result.energy_used_wh:.3f}",
                "altitudes_m": ", ".join(f"{z:.2f}" for z in result.altitudes_m),
            },
        )
        log.info(f"plan published: N*={result.n_star}, coverage {result.coverage_km2:.3f} km2")
        self.solves_completed += 1  # last: a caller that waits on it finds the status in place

    def _publish_plan(self, schedule, params, settings, result=None) -> bool:
        """Publish a plan (latched) and take it as the node's; False if the node is closing."""
        with self._lock:
            if self._closing:
                return False
            self._schedule = schedule
            if result is not None:
                self.last_result = result
            self.last_params, self.last_settings = params, settings
            self._slot_starts = slot_start_times_s(params, schedule)
            now_s = self.get_clock().now().nanoseconds * 1e-9
            # the new plan's setpoint for the slot in progress is published again; earlier slots are history
            self._last_slot = max(-1, int(np.searchsorted(self._slot_starts, now_s, side="right")) - 2)
            stamp = self.get_clock().now().to_msg()
            self.plan_version += 1
            self.plan_history.append(schedule)
            self._pub_schedule.publish(plan_codec.schedule_to_msg(schedule, stamp))
            self._pub_path.publish(plan_codec.schedule_to_path(schedule, stamp))
        return True

    def _replan_once(self, reason: str, state: FlightState) -> None:
        """The rest of the mission from ``state`` (closed_loop.replan_under_causes); else the plan in force stays."""
        log = self.get_logger()
        model, planner = self._current_values()
        with self._lock:
            in_force = self._plan_in_force
            watch = self._watch
            backlog = self._link_watch.backlog_bits() if self._link_watch is not None else 0.0
        assert in_force is not None  # _flight_state gave a state: a plan is flown
        hypotheses = watch.forecast_hypotheses(state.sim_time_s) if watch is not None and self._closed_loop() else []
        try:
            params = from_flat(model)
            settings = settings_from_values(planner)
            log.info(
                f"re-planning from t = {state.sim_time_s:.1f} s, battery {state.battery_j / 3600:.1f} Wh, "
                f"backlog {backlog:.4g} bits ({reason})"
            )
            drain_after = self._held_clock_s() if backlog > 0.0 else None
            with self._lock:
                belief = self._belief
            chosen = replan_under_causes(params, in_force, state, settings, hypotheses, belief, backlog, drain_after)
            for cause, why in chosen.refused:
                log.warning(f"under a {cause} fault the rest of the mission cannot be flown: {why}")
            result, cause, belief = chosen.result, chosen.cause, chosen.forecast
        except (PlanInfeasibleError, ParameterError, ValueError) as exc:
            with self._lock:
                if self._watch is not None:
                    self._watch.hold_off(state.sim_time_s)  # no new trigger before the interval: it would fail alike
                if self._link_watch is not None:
                    self._link_watch.hold_off(state.sim_time_s)
            log.error(f"no re-plan from t = {state.sim_time_s:.1f} s (the plan in force stays): {exc}")
            self._publish_status(
                DiagnosticStatus.ERROR,
                f"re-plan from t = {state.sim_time_s:.1f} s refused, the plan in force stays: {exc}",
                {
                    "binding_constraint": str(exc).split(":")[0],
                    "reason": reason,
                    "plan_version": str(self.plan_version),
                },
            )
            return
        except Exception as exc:  # keep the node up; report the failure
            log.error(f"re-plan failed: {exc}\n{traceback.format_exc()}")
            self._publish_status(DiagnosticStatus.ERROR, f"internal error: {exc}", {"binding_constraint": "none"})
            return
        drain = result.drain
        with self._lock:
            self._replan_state = state
            self._belief = belief
            if self._watch is not None:
                # quiet from the state on: until the simulator's /platform_sim/plan of this re-plan comes back, the
                # watch still predicts with the plan in force, and its samples after the state would trigger again
                self._watch.hold_off(state.sim_time_s)
            if self._link_watch is not None:
                self._link_watch.drain_planned(drain.end_s if drain is not None and drain.num_slots > 0 else None)
        if not self._publish_plan(result.schedule, params, settings):
            return
        self.last_replan = result
        certified = result.exact is None or result.exact.certified
        summary = (
            f"re-plan {self.plan_version} from t = {state.sim_time_s:.1f} s published: from slot "
            f"{result.adoption_slot + 1}, coverage {result.coverage_km2:.3f} km2, lowest battery "
            f"{result.lowest_battery_j / 3600:.1f} Wh ({reason})"
        )
        self._publish_status(
            DiagnosticStatus.OK if certified else DiagnosticStatus.WARN,
            summary,
            {
                "plan_version": str(self.plan_version),
                "reason": reason,
                "state_time_s": f"{state.sim_time_s:.3f}",
                "state_battery_wh": f"{state.battery_j / 3600:.3f}",
                "forecast_cause": cause,
                **{f"forecast_{k}": f"{v:.6g}" for k, v in (belief or {}).items()},
                "adoption_slot": str(result.adoption_slot + 1),
                "coverage_km2": f"{result.coverage_km2:.6f}",
                "predicted_lowest_battery_wh": f"{result.lowest_battery_j / 3600:.3f}",
                "reserve_margin_wh": f"{result.reserve_margin_j / 3600:.3f}",
                "exact_status": result.exact_status,
                "sca_status": result.sca_status,
                "sca_gap_rel": f"{result.sca_gap_rel:.3e}",
                "certified": str(certified).lower(),
                "altitudes_m": ", ".join(f"{z:.2f}" for z in result.schedule.sweep_altitudes_m),
                **_drain_values(drain),
            },
        )
        log.info(summary)
        self.solves_completed += 1  # last: a caller that waits on it finds the status in place

    def _held_clock_s(self, settle_s: float = 0.25, limit_s: float = 30.0) -> float:
        """The sim time at which the simulator holds for this re-plan. The planner stopped acknowledging at the
        trigger, so the simulator flies up to a flow window past the state and stops there; a drain sized from
        the state's adoption slot would lose the slots it flies meanwhile. The simulator is held by the planner
        alone once every other flow consumer has acknowledged the latest /clock and /clock has not advanced for
        ``settle_s`` of wall time; that /clock is returned (after ``limit_s`` of wall time, the latest /clock,
        with a warning: a consumer that does not catch up holds the simulator earlier)."""
        with self._lock:
            last = self._clock_s
        since = start = time.monotonic()
        while (now := time.monotonic()) - start < limit_s:
            with self._lock:
                clock_s, peers = self._clock_s, min(self._peer_acks.values(), default=math.inf)
            if clock_s != last:
                last, since = clock_s, now
            elif now - since >= settle_s and peers >= clock_s - 1e-9:
                return clock_s
            time.sleep(0.05)
        self.get_logger().warning(
            f"the simulator did not settle within {limit_s:g} s of wall time; the drain starts after t = {last:.1f} s"
        )
        return last

    def _publish_status(self, level, message: str, values: dict[str, str]) -> None:
        status = DiagnosticStatus(
            level=level,
            name="planner",
            message=message,
            hardware_id="haps",
            values=[KeyValue(key=k, value=v) for k, v in values.items()],
        )
        msg = DiagnosticArray(status=[status])
        with self._lock:
            if self._closing:
                return
            msg.header.stamp = self.get_clock().now().to_msg()
            self._pub_status.publish(msg)
            names = {DiagnosticStatus.OK: "OK", DiagnosticStatus.WARN: "WARN"}
            self.last_status = (names.get(level, "ERROR"), message)

    # ---- setpoints ------------------------------------------------------------------------
    def _publish_setpoint(self) -> None:
        with self._lock:
            schedule, starts = self._schedule, self._slot_starts
            if schedule is None or starts is None or self._closing:
                return
            now = self.get_clock().now()
            started = int(np.searchsorted(starts, now.nanoseconds * 1e-9, side="right"))  # slots begun by now
            for slot in range(self._last_slot + 1, started):
                self._pub_setpoint.publish(plan_codec.setpoint_to_msg(schedule, slot, now.to_msg()))
            self._last_slot = max(self._last_slot, started - 1)

    def destroy_node(self):
        with self._lock:
            self._closing = True
            worker = self._worker
        if worker is not None:
            # A solve cannot be interrupted; the daemon thread publishes nothing once closing is set and ends
            # with the process, so Ctrl-C does not wait for it.
            worker.join(timeout=0.5)
        return super().destroy_node()


def _drain_values(drain) -> dict[str, str]:
    """/plan/status values of a re-plan's backlog drain (replan.Drain; {} without one). Slots 1-based."""
    if drain is None:
        return {}
    return {
        "backlog_bits": repr(float(drain.backlog_bits)),
        "drain_first_slot": str(drain.first_slot + 1),
        "drain_last_slot": str(drain.last_slot + 1),
        "drain_window_s": f"{drain.start_s:.3f}, {drain.end_s:.3f}",
        "drain_extra_rate_bps": repr(float(drain.extra_rate_bps)),
        "drain_capped_slots": str(len(drain.capped_slots)),
        "drain_residual_bits": f"{drain.residual_bits:.6g}",
        "drain_extra_energy_wh": f"{drain.extra_energy_j / 3600.0:.6g}",
    }


def main(args=None) -> None:
    """``ros2 run haps_planner planner``: plan, publish, answer ~/replan until Ctrl-C or SIGTERM."""
    run_node(args, "planner", PlannerNode, at_exit=lambda node: log_info(node, node.ledger.log_line()))


if __name__ == "__main__":
    main()
