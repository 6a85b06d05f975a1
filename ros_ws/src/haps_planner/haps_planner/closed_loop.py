"""When to re-plan in flight: the battery watched against the plan in force (issue 15 point 2), ROS-free.

The planner node feeds every /battery sample to ``BatteryWatch.on_battery``; a reason string back means
"re-plan from this state". Two triggers, both on the deviation d(t) = measured - predicted battery, where the
prediction runs the plan in force's model (C9 and the transfers, ``haps_model.flight_state.model_change_to_j``)
from the reference state (the mission start at E_Ini, then the state each re-plan started from):

* level: d(t) < -``deviation_wh`` (the battery is that much below what the plan expected);
* trend: the least-squares slope of d over the last ``trend_window_s`` of samples, carried over the persistence
  horizon (``trend_horizon_s`` or to the mission's end, whichever comes first), takes the lowest level still to
  come (the plan's slot-end levels shifted to the measured one) below the reserve: a harvest or consumption
  trend that predicts a brown-out, caught while the deviation is still small.

What the trend means for the rest of the mission (``forecast_hypotheses``): the battery alone cannot tell a
cloud from a headwind, so the extra draw the slope implies is laid on each cause in turn, a harvest factor over
the persistence horizon or a propulsion factor to the end, on top of the forecast in force (``model.forecast``,
which the prediction already includes). ``replan_under_causes`` re-plans under the more cautious cause that
can be flown (the one that costs the plan in force more battery from the state); the solvers then book the fault
where it falls (the outer rings' faster, costlier propulsion, the cloud's hours),
not a flat rate.

After a re-plan (``set_reference``) no automatic trigger fires for ``min_interval_s`` of sim time, so one
cloud does not start a re-plan per sample; the trend restarts from the new reference.

The link (``LinkWatch.on_link_state``, fed every /downlink/state sample): an outage is a sweep sample with
capacity 0 while the radar produces data (required_bps > 0). It has outgrown the buffer once the buffer is full
(buffer_bits = buffer_capacity_bits) or a block was dropped on board since it began: reported once per outage
(``LinkEvent`` "overflow", for the log and the status; nothing can prevent it, there is no link). The trigger
("drain") is a sample with the link up and the backlog above ``backlog_bits``: after the outage the plan's P_Com
carries only the raw rate (C8), so the backlog would never drain; the re-plan from the state drains it
(``replan.replan_from_state(backlog_bits=...)``). No new trigger for ``min_interval_s`` after one, nor while a
planned drain window is in force (``drain_planned``); one left above the threshold at the window's end triggers
again.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
from haps_model import energy as energy_model
from haps_model.energy import battery_step_j
from haps_model.flight_state import FlightState, battery_from_state_j, mission_end_time_s, model_change_to_j
from haps_model.params import ModelParams
from haps_model.schedule import Schedule, build_schedule
from haps_model.transitions import slot_start_times_s

from .algorithm1 import PlanInfeasibleError, PlannerSettings
from .replan import ReplanResult, replan_from_state

J_PER_WH = 3600.0


@dataclass(frozen=True)
class WatchSettings:
    deviation_wh: float = 20.0  # level trigger: battery this far below the plan's prediction
    trend_window_s: float = 600.0  # sim seconds of samples in the trend fit
    min_interval_s: float = 300.0  # sim seconds after a re-plan before an automatic trigger
    trend_shortfall_wh: float = 5.0  # trend trigger: the predicted lowest level this far below the reserve
    trend_horizon_s: float = 3600.0  # sim seconds a measured deficit trend is assumed to persist
    backlog_bits: float = 1.0e9  # link trigger: on-board backlog above this with the link up

    def __post_init__(self) -> None:
        names = ("deviation_wh", "trend_window_s", "min_interval_s", "trend_shortfall_wh", "trend_horizon_s")
        for name in (*names, "backlog_bits"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"planner.replan_{name}={value!r}: must be a finite value > 0")


class BatteryWatch:
    """The deviation of the measured battery from the plan in force, and whether it calls for a re-plan."""

    def __init__(self, params: ModelParams, schedule: Schedule, settings: WatchSettings = WatchSettings()):
        self.settings = settings
        self.set_reference(params, schedule, FlightState(params.mission.start_time_s, params.energy.battery_initial_j))
        self._quiet_until_s = -math.inf  # no hold-off before the first re-plan

    def set_reference(self, params: ModelParams, schedule: Schedule, state: FlightState) -> None:
        """A new plan in force, predicted from ``state`` on (the state its re-plan started from).

        With a forecast in ``params`` the plan's rows are rebuilt under it (its altitudes and powers): the rows the
        simulator flies before it adopts a re-plan are the old plan's, built without the factor just inferred, and
        would make the next trend read that factor again."""
        if params.forecast.active:
            schedule = build_schedule(
                params,
                schedule.sweep_altitudes_m,
                schedule.slots_per_sweep,
                radar_power_w=schedule.p_rad_w,
                comm_power_w=schedule.p_com_w,
            )
        self.params, self.schedule, self.reference = params, schedule, state
        self._end_s = mission_end_time_s(params, schedule)
        # the model's change at every slot start and end: exact in between (a slot holds its powers, so C9 is
        # linear in the time flown); in a transfer the change is booked directly
        starts = slot_start_times_s(params, schedule)
        self._slot_start_s = starts
        ends = starts + params.mission.slot_duration_s
        self._change_at_start_j = np.array([self._booked_change_j(t) for t in starts])
        self._change_at_end_j = np.array([self._booked_change_j(t) for t in ends[:-1]] + [self._booked_change_j(None)])
        self._reference_change_j = self._model_change_j(state.sim_time_s)
        self._samples: deque[tuple[float, float]] = deque()
        self._quiet_until_s = state.sim_time_s + self.settings.min_interval_s

    def hold_off(self, sim_time_s: float) -> None:
        """No automatic trigger for ``min_interval_s`` from ``sim_time_s`` (after a refused re-plan)."""
        self._quiet_until_s = sim_time_s + self.settings.min_interval_s

    def sweep_start_s(self, sweep: int) -> float:
        """Sim time at which sweep ``sweep`` (0-based) of the plan in force starts."""
        return float(self._slot_start_s[sweep * self.schedule.slots_per_sweep])

    def predicted_j(self, sim_time_s: float) -> float:
        """The plan in force's battery at ``sim_time_s``, from the reference state (no clipping assumed)."""
        return self.reference.battery_j + self._model_change_j(sim_time_s) - self._reference_change_j

    def deviation_j(self, sim_time_s: float, battery_j: float) -> float:
        return battery_j - self.predicted_j(sim_time_s)

    def on_battery(self, sim_time_s: float, battery_j: float) -> str | None:
        """Take a sample; the reason to re-plan from it, or None."""
        t = float(sim_time_s)
        if not (self.params.mission.start_time_s <= t < self._end_s):
            return None  # lead-in or after the end: no plan slot to compare with
        deviation = self.deviation_j(t, battery_j)
        window = self.settings.trend_window_s
        self._samples.append((t, deviation))
        while self._samples and self._samples[0][0] < t - window:
            self._samples.popleft()
        if t < self._quiet_until_s:
            return None
        limit = self.settings.deviation_wh * J_PER_WH
        if deviation < -limit:
            return (
                f"battery {battery_j / J_PER_WH:.1f} Wh at t = {t:.0f} s is {-deviation / J_PER_WH:.1f} Wh below "
                f"the plan's {self.predicted_j(t) / J_PER_WH:.1f} Wh (threshold {self.settings.deviation_wh:g} Wh)"
            )
        slope = self.trend_j_per_s()
        if slope is None or slope >= 0.0:
            return None
        lowest = self.lowest_ahead_j(t, battery_j) + slope * self._horizon_s(t)
        reserve = self.params.energy.battery_reserve_j
        if lowest < reserve - self.settings.trend_shortfall_wh * J_PER_WH:
            return (
                f"battery trend {slope * 3600.0 / J_PER_WH:.2f} Wh/h against the plan at t = {t:.0f} s predicts "
                f"{lowest / J_PER_WH:.1f} Wh at the lowest point, below the reserve {reserve / J_PER_WH:g} Wh"
            )
        return None

    def trend_j_per_s(self) -> float | None:
        """Least-squares slope of the deviation over the window; None until the window is half full."""
        if len(self._samples) < 3:
            return None
        times, values = np.array(self._samples).T
        if times[-1] - times[0] < 0.5 * self.settings.trend_window_s:
            return None
        return float(np.polyfit(times - times[-1], values, 1)[0])

    def forecast_hypotheses(self, sim_time_s: float) -> list[tuple[str, dict[str, float]]]:
        """What the measured deficit trend says about the rest of the mission, one forecast (``model.forecast``
        values) per cause the battery alone cannot tell apart; [] without a falling trend that would cost at least
        ``trend_shortfall_wh`` over the persistence horizon.

        The extra draw the slope implies (through the discharge or charge efficiency, by the sign of the plan's
        surplus at ``sim_time_s``) is laid, on top of the forecast in force, either on the harvest (P_Har of the
        plan's slot at that time scaled down over the persistence horizon: a cloud) or on the propulsion (P_Mot
        scaled up from now to the end: a headwind or a worn propeller). ``replan_under_causes`` re-plans under the
        more cautious that can be flown.
        """
        slope = self.trend_j_per_s()
        t = float(sim_time_s)
        # a trend the trend trigger would not act on (less than ``trend_shortfall_wh`` over the horizon) says nothing
        if slope is None or -slope * self._horizon_s(t) < self.settings.trend_shortfall_wh * J_PER_WH:
            return []
        p_mot_w, p_har_w, surplus_w = self._model_powers_at(t)
        e = self.params.energy
        extra_w = -slope * (e.discharge_efficiency if surplus_w <= 0.0 else 1.0 / e.charge_efficiency)
        now = self.params.forecast
        base = now.as_dict()
        harvest = max(0.0, now.harvest_scale(t, t + 1e-6) - extra_w / p_har_w) if p_har_w > 0.0 else 0.0
        cloud = dict(
            base, harvest_factor=harvest, harvest_factor_start_s=t, harvest_factor_end_s=t + self._horizon_s(t)
        )
        headwind = dict(
            base, propulsion_factor=now.propulsion_scale(t, t + 1e-6) + extra_w / p_mot_w, propulsion_factor_start_s=t
        )
        return [("harvest", cloud), ("propulsion", headwind)]

    def _model_powers_at(self, sim_time_s: float) -> tuple[float, float, float]:
        """(P_Mot, P_Har) of eq. (29)/(34) without any forecast, and the plan's surplus, in the slot at or next
        after ``sim_time_s`` (W)."""
        s, p = self.schedule, self.params
        j = int(np.searchsorted(self._slot_start_s + p.mission.slot_duration_s, sim_time_s, side="right"))
        j = min(j, s.num_slots - 1)
        p_mot = float(
            energy_model.propulsion_power_w(p.platform, p.atmosphere, s.z_m[j], s.speed_mps[j], s.bank_rad[j])
        )
        p_har = float(energy_model.harvest_power_w(p.energy, p.atmosphere, s.z_m[j], p.platform.gravity_mps2))
        surplus = float(s.p_har_w[j] - s.p_mot_w[j] - s.p_rad_w[j] - s.p_com_w[j])
        return p_mot, p_har, surplus

    def _horizon_s(self, sim_time_s: float) -> float:
        return max(0.0, min(self.settings.trend_horizon_s, self._end_s - sim_time_s))

    def lowest_ahead_j(self, sim_time_s: float, battery_j: float) -> float:
        """The lowest level the plan in force books from the measured state on (slot ends, no clipping)."""
        ahead = self._change_at_end_j[self._slot_start_s + self.params.mission.slot_duration_s > sim_time_s]
        lowest_change = float(np.min(ahead)) if ahead.size else self._model_change_j(sim_time_s)
        return battery_j + min(0.0, lowest_change - self._model_change_j(sim_time_s))

    def _model_change_j(self, sim_time_s: float) -> float:
        """The model's change from the mission start (slot 1, E_Ini) to ``sim_time_s``."""
        starts, dt = self._slot_start_s, self.params.mission.slot_duration_s
        if sim_time_s <= starts[0]:
            return 0.0
        if sim_time_s >= self._end_s:
            return float(self._change_at_end_j[-1])
        j = int(np.searchsorted(starts, sim_time_s, side="right") - 1)
        if sim_time_s < starts[j] + dt:  # inside slot j: linear between its start and end
            fraction = (sim_time_s - starts[j]) / dt
            return float(
                self._change_at_start_j[j] + fraction * (self._change_at_end_j[j] - self._change_at_start_j[j])
            )
        return self._booked_change_j(sim_time_s)  # in a transfer

    def _booked_change_j(self, sim_time_s: float | None) -> float:
        """``flight_state.model_change_to_j`` at a time (None: the mission's end)."""
        end = self._end_s
        t = end - 1e-9 * max(1.0, end) if sim_time_s is None else sim_time_s
        change = model_change_to_j(self.params, self.schedule, t)[0]
        if sim_time_s is None:  # the last instant of the last slot: add the sliver left out
            surplus = self.schedule.p_har_w[-1] - self.schedule.p_mot_w[-1] - self.schedule.p_rad_w[-1]
            surplus -= self.schedule.p_com_w[-1]
            change += float(battery_step_j(self.params.energy, surplus, end - t))
        return change


@dataclass
class CauseReplan:
    """A closed-loop re-plan (``replan_under_causes``): the plan to fly, the cause it was solved for ("harvest",
    "propulsion", or "none ..." under the forecast in force), the ``model.forecast`` values in force after it (None:
    the parameters' own) and the causes under which no plan could be flown, with the reason."""

    result: ReplanResult
    cause: str
    forecast: dict[str, float] | None
    refused: list[tuple[str, str]]


def replan_under_causes(
    params: ModelParams,
    plan_in_force: Schedule,
    state: FlightState,
    settings: PlannerSettings,
    hypotheses: list[tuple[str, dict[str, float]]],
    belief: dict[str, float] | None = None,
    backlog_bits: float = 0.0,
    drain_after_s: float | None = None,
) -> CauseReplan:
    """The re-plan from ``state`` under the more cautious cause of ``hypotheses`` that can be flown
    (``BatteryWatch.forecast_hypotheses``); with none, or none feasible, under the forecast in force (``belief``,
    else the parameters'). ``backlog_bits`` and ``drain_after_s`` go to every ``replan_from_state`` (the link
    watch's backlog drain). Raises PlanInfeasibleError if that cannot be flown either.

    More cautious = the cause under which the plan in force would reach the lower battery (``cause_cost_j``):
    the causes are solved in that order and the first plan that can be flown is taken, so a re-plan costs one
    solve (plus a quick refusal per cause that admits none). The more energy a cause takes, the less coverage
    its plan keeps; tests/test_closed_loop_watch.py checks that order against both solves on one case.
    """
    refused: list[tuple[str, str]] = []
    ranked = sorted(hypotheses, key=lambda h: -cause_cost_j(params, plan_in_force, state, h[1]))
    for cause, forecast in ranked:
        try:
            result = replan_from_state(
                params.replace(forecast=forecast), plan_in_force, state, settings, backlog_bits, drain_after_s
            )
        except PlanInfeasibleError as exc:
            refused.append((cause, str(exc)))
            continue
        return CauseReplan(result, cause, forecast, refused)
    known = params if belief is None else params.replace(forecast=belief)
    result = replan_from_state(known, plan_in_force, state, settings, backlog_bits, drain_after_s)
    return CauseReplan(result, "none" if not hypotheses else "none (no cause admits a plan)", belief, refused)


def cause_cost_j(params: ModelParams, plan_in_force: Schedule, state: FlightState, forecast: dict[str, float]) -> float:
    """How much lower (J) the plan in force's lowest battery from ``state`` on would be under ``forecast`` than
    under the parameters' own (its altitudes and powers rebuilt under each, booked from the measured state by
    ``haps_model.flight_state.battery_from_state_j``): what the cause would take from the rest of the mission."""
    z, n = plan_in_force.sweep_altitudes_m, plan_in_force.slots_per_sweep

    def lowest(p: ModelParams) -> float:
        schedule = build_schedule(p, z, n, radar_power_w=plan_in_force.p_rad_w, comm_power_w=plan_in_force.p_com_w)
        return battery_from_state_j(p, schedule, state).lowest_j

    return lowest(params) - lowest(params.replace(forecast=forecast))


#: a buffer this close to its capacity (relative) is full (the queue holds A - D = capacity exactly when full)
FULL_RTOL = 1e-9


@dataclass(frozen=True)
class LinkEvent:
    """What a /downlink/state sample means: ``kind`` "overflow" (an outage outgrew the buffer: log and status) or
    "drain" (re-plan to drain the backlog), a message, and the values for /plan/status."""

    kind: str
    message: str
    values: dict[str, str]


class LinkWatch:
    """The on-board buffer and the link, from /downlink/state (module docstring), ROS-free."""

    def __init__(self, settings: WatchSettings = WatchSettings()):
        self.settings = settings
        self.last: dict[str, float] | None = None  # the latest sample (its values, and "time_s")
        self.outage_start_s: float | None = None  # the first sample of the outage in progress
        self._dropped_before = 0.0  # dropped_blocks at the last sample before the outage
        self._overflow_reported = False
        self.outages: list[dict[str, float]] = []  # each ended outage: start_s, end_s, peak buffer, blocks dropped
        self._peak_bits = 0.0
        self._quiet_until_s = -math.inf
        self.drain_until_s: float | None = None  # end of the drain window in force

    def backlog_bits(self) -> float:
        """The backlog a re-plan from a state should drain: the latest sample's, 0 during an outage (no link)."""
        last = self.last
        if last is None or last["capacity_bps"] <= 0.0:
            return 0.0
        return float(last["buffer_bits"])

    def drain_planned(self, end_s: float | None) -> None:
        """A re-plan planned a drain window ending at ``end_s`` (None: none is in force)."""
        self.drain_until_s = end_s

    def hold_off(self, sim_time_s: float) -> None:
        """No drain trigger for ``min_interval_s`` from ``sim_time_s``."""
        self._quiet_until_s = sim_time_s + self.settings.min_interval_s

    def on_link_state(self, sim_time_s: float, values: dict[str, float]) -> LinkEvent | None:
        """Take a sample (``haps_interfaces.link_codec`` names); the event it raises, or None."""
        t = float(sim_time_s)
        capacity, required = values["capacity_bps"], values["required_bps"]
        buffer, size, dropped = values["buffer_bits"], values["buffer_capacity_bits"], values["dropped_blocks"]
        previous, self.last = self.last, {**values, "time_s": t}
        if capacity <= 0.0 and required > 0.0:  # no link while the radar records
            if self.outage_start_s is None:
                self.outage_start_s, self._overflow_reported, self._peak_bits = t, False, 0.0
                self._dropped_before = previous["dropped_blocks"] if previous is not None else dropped
            self._peak_bits = max(self._peak_bits, buffer)
            lost = dropped - self._dropped_before
            if self._overflow_reported or not (buffer >= size * (1.0 - FULL_RTOL) or lost > 0):
                return None
            self._overflow_reported = True
            return LinkEvent(
                "overflow",
                f"link outage since t = {self.outage_start_s:.0f} s has outgrown the on-board buffer at t = {t:.0f} s: "
                f"{buffer:.4g} of {size:.4g} bits held, {lost:.0f} echo blocks dropped on board so far",
                {
                    "link_outage_start_s": f"{self.outage_start_s:.3f}",
                    "buffer_bits": f"{buffer:.6g}",
                    "buffer_capacity_bits": f"{size:.6g}",
                    "dropped_blocks_in_outage": f"{lost:.0f}",
                },
            )
        if self.outage_start_s is not None and capacity > 0.0:  # the link is back
            self.outages.append(
                {
                    "start_s": self.outage_start_s,
                    "end_s": t,
                    "peak_buffer_bits": self._peak_bits,
                    "dropped_blocks": dropped - self._dropped_before,
                }
            )
            self.outage_start_s = None
        if capacity <= 0.0 or buffer <= self.settings.backlog_bits or t < self._quiet_until_s:
            return None
        if self.drain_until_s is not None and t <= self.drain_until_s:
            return None  # a drain is under way
        self.hold_off(t)
        after = ""
        if self.outages:
            after = f" after the outage of [{self.outages[-1]['start_s']:.0f}, {self.outages[-1]['end_s']:.0f}] s"
        return LinkEvent(
            "drain",
            f"on-board backlog {buffer:.4g} bits at t = {t:.0f} s{after} is above the threshold "
            f"{self.settings.backlog_bits:.4g} bits (buffer {size:.4g} bits)",
            {"backlog_bits": f"{buffer:.6g}", "buffer_capacity_bits": f"{size:.6g}"},
        )
