"""Flight of a plan on sim time: phases, exact kinematics, power draw and the battery.

ROS-free. Every paper equation comes from ``haps_model``; this module only decides *where the
platform is* and *which powers apply* at a sim time, and integrates the battery step by step.

Timeline (steps of ``step_s``; a transition lasts distance / speed exactly, so its last step is
shorter and the following sweep starts off the step grid, its slots a whole number of steps apart):

* lead-in ``[0, t_1)``: the graph starts up; the platform circles ring 1 towards phi = 0, radar
  and downlink off, no energy booked (the plan's E_Ini, C13, is the battery at the start of slot 1).
* sweep m ``[S_m, S_m + N Delta)`` with ``S_m`` from ``haps_model.transitions.slot_start_times_s``:
  circle of radius x_m at altitude z_m, counter-clockwise, phi = omega (t - S_m),
  omega = 2 pi / (N Delta); powers P_Rad and P_Com of the current slot.
* transition m -> m+1 (docs/model.md deviation 11): ``haps_model.transitions.transition_legs``, a
  straight line from (x_m, 0, z_m) to (x_{m+1}, 0, z_{m+1}) at the faster ring's speed, altitude
  linear in time, wings level, radar off, downlink kept on at the last slot's P_Com so any backlog
  keeps draining; the planner reserves the same legs' energy.
  Propulsion is eq. (29) at the actual altitude and speed plus, optionally, the climb power
  W dz/dt / (eta_p eta_e) (the paper's P_Mot is level flight only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from haps_model import energy as energy_model
from haps_model import geometry, link
from haps_model.params import EnergyParams, ModelParams, ParameterError, PlatformParams
from haps_model.schedule import Schedule, evaluate
from haps_model.transitions import slot_start_times_s, transition_legs, transition_powers_w
from numpy.typing import NDArray

LEAD_IN, SWEEP, TRANSITION = "lead_in", "sweep", "transition"

#: Relative tolerance for "a whole number of steps" and for plan geometry consistency checks.
_GRID_RTOL = 1e-9
_PLAN_RTOL = 1e-6


def steps_in(duration_s: float, step_s: float, name: str) -> int:
    """``duration_s / step_s`` as an integer; ParameterError if it is not a whole number."""
    ratio = duration_s / step_s
    count = round(ratio)
    if abs(ratio - count) > _GRID_RTOL * max(1.0, ratio):
        raise ParameterError(
            f"{name} = {duration_s!r} s is not a whole number of steps of platform_sim.step_s = {step_s!r} s"
        )
    return count


@dataclass(frozen=True)
class Phase:
    """One stretch of flight between two step-grid instants."""

    kind: str  # LEAD_IN, SWEEP or TRANSITION
    index: int  # sweep index (0-based) for LEAD_IN/SWEEP; departing sweep for TRANSITION
    first_step: int  # step k flies [FlightPlan.step_bounds_s[k], FlightPlan.step_bounds_s[k + 1])
    end_step: int  # exclusive

    @property
    def name(self) -> str:
        if self.kind == TRANSITION:
            return f"transition_{self.index + 1}_{self.index + 2}"
        return f"sweep_{self.index + 1}" if self.kind == SWEEP else LEAD_IN


@dataclass(frozen=True)
class FlightState:
    """Platform state at one instant, in the map frame (ENU, m, s, rad)."""

    t_s: float
    position_m: NDArray  # (3,)
    velocity_mps: NDArray  # (3,) in map
    speed_mps: float
    heading_rad: float  # yaw of the velocity, from +x counter-clockwise
    bank_rad: float  # >= 0, towards the centre of the circle (left wing down)
    flight_path_rad: float  # climb angle, > 0 climbing
    turn_rate_rad_s: float  # yaw rate about map z
    phase: Phase


@dataclass(frozen=True)
class StepPowers:
    """Powers held over one step (W); ``slot`` is the 0-based plan slot or -1 outside sweeps."""

    p_mot_w: float
    p_climb_w: float
    p_rad_w: float
    p_com_w: float
    p_har_w: float
    slot: int

    @property
    def draw_w(self) -> float:
        return self.p_mot_w + self.p_climb_w + self.p_rad_w + self.p_com_w

    @property
    def surplus_w(self) -> float:
        """P_Re = P_Har - draw, the surplus of C9."""
        return self.p_har_w - self.draw_w


def climb_power_w(platform: PlatformParams, climb_rate_mps: float) -> float:
    """Shaft power for the potential-energy rate, W dz/dt / (eta_p eta_e) (not in the paper's eq. 29)."""
    return platform.weight_n * climb_rate_mps / platform.propulsive_efficiency


def check_plan(params: ModelParams, schedule: Schedule) -> None:
    """Reject a plan that cannot be flown as circles (ValueError naming the defect).

    The kinematic constraints C3-C7 must hold; energy or link constraints may be violated (the
    simulator then shows the consequence, e.g. a brown-out or a link deficit).
    """
    if schedule.slot_duration_s != params.mission.slot_duration_s:
        raise ValueError(
            f"plan slot length {schedule.slot_duration_s!r} s differs from "
            f"model.mission.slot_duration_s {params.mission.slot_duration_s!r}"
        )
    report = evaluate(params, schedule)
    for name in ("C3", "C4", "C5", "C6_revolution", "C7"):
        rel = np.abs(report.relative(name))
        if rel.size and float(np.max(rel)) > _PLAN_RTOL:
            slot = int(np.argmax(rel))
            raise ValueError(
                f"plan violates {name} (circular flight) by {float(np.max(rel)):.3g} relative near slot index {slot}"
            )
    lo, hi = params.mission.altitude_min_m, params.mission.altitude_max_m
    bad = np.flatnonzero((schedule.z_m < lo) | (schedule.z_m > hi))
    if bad.size:
        raise ValueError(f"plan slot {bad[0] + 1} altitude {schedule.z_m[bad[0]]!r} m outside [{lo}, {hi}] m")


class FlightPlan:
    """The phases of one mission and the exact state at any sim time."""

    def __init__(self, params: ModelParams, schedule: Schedule, step_s: float, climb_power: bool = False):
        if not (step_s > 0 and math.isfinite(step_s)):
            raise ParameterError(f"platform_sim.step_s: must be a positive number, got {step_s!r}")
        self.params, self.schedule, self.step_s, self.climb_power = params, schedule, step_s, climb_power
        n_slots = schedule.slots_per_sweep
        self.slot_duration_s = params.mission.slot_duration_s
        self.slot_steps = steps_in(self.slot_duration_s, step_s, "model.mission.slot_duration_s")
        steps_in(params.mission.start_time_s, step_s, "model.mission.start_time_s")
        self.legs = transition_legs(params, schedule)
        self.omega_rad_s = geometry.angular_rate_rad_s(n_slots, self.slot_duration_s)
        self.radii_m = schedule.ring_radii_m
        self.altitudes_m = schedule.sweep_altitudes_m
        self.ring_speeds_mps = geometry.ring_speed_mps(self.radii_m, n_slots, self.slot_duration_s)
        self.ring_banks_rad = geometry.bank_angle_rad(self.ring_speeds_mps, self.radii_m, params.platform.gravity_mps2)
        self.slot_start_s = slot_start_times_s(params, schedule)
        self.sweep_start_s = self.slot_start_s[::n_slots]
        self.sweep_duration_s = n_slots * self.slot_duration_s
        self.phases, self.step_bounds_s = self._build_phases()
        self.end_step = self.phases[-1].end_step
        self._phase_of_step = np.concatenate([np.full(p.end_step - p.first_step, i) for i, p in enumerate(self.phases)])

    def _build_phases(self) -> tuple[list[Phase], NDArray]:
        """Phases as step ranges, and the step boundaries (s): whole steps of h, except the last
        step of each transition, which ends at the next sweep's start."""
        h, n_steps = self.step_s, self.schedule.slots_per_sweep * self.slot_steps
        lead_steps = round(self.sweep_start_s[0] / h)
        bounds = [h * np.arange(lead_steps + 1)]
        phases = [Phase(LEAD_IN, 0, 0, lead_steps)]
        for m, start in enumerate(self.sweep_start_s):
            if m:
                t_from = float(bounds[-1][-1])
                count = max(1, math.ceil((start - t_from) / h - 1e-9))
                edges = np.minimum(t_from + h * np.arange(1, count + 1), start)
                edges[-1] = start
                phases.append(Phase(TRANSITION, m - 1, phases[-1].end_step, phases[-1].end_step + count))
                bounds.append(edges)
            first = phases[-1].end_step
            bounds.append(start + h * np.arange(1, n_steps + 1))
            phases.append(Phase(SWEEP, m, first, first + n_steps))
        return [p for p in phases if p.end_step > p.first_step], np.concatenate(bounds)

    @property
    def end_time_s(self) -> float:
        return float(self.step_bounds_s[self.end_step])

    def step_interval_s(self, k: int) -> tuple[float, float]:
        """Start and end time of step k."""
        return float(self.step_bounds_s[k]), float(self.step_bounds_s[k + 1])

    def phase_of_step(self, k: int) -> Phase:
        return self.phases[int(self._phase_of_step[k])]

    def sweep_phase(self, m: int) -> Phase:
        return next(p for p in self.phases if p.kind == SWEEP and p.index == m)

    # ---------------------------------------------------------------- kinematics

    def circle_positions_m(self, m: int, t_s: NDArray) -> NDArray:
        """Exact positions on ring m at times t (any shape -> (..., 3)); phi = 0 at the sweep start."""
        return self.circle_state(m, t_s)[0]

    def circle_state(self, m: int, t_s: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """Exact position (m), velocity (m/s) and acceleration (m/s^2) on ring m at times t, shapes (..., 3)."""
        return geometry.circle_motion(
            float(self.radii_m[m]), float(self.altitudes_m[m]), self.omega_rad_s, t_s, float(self.sweep_start_s[m])
        )

    def boresight_aim_m(self, m: int, apc_m: NDArray) -> NDArray:
        """Ground point the beam centre hits, look angle beta towards the centre (the scene centre on ring 1, C1)."""
        ground_radius = self.radii_m[m] - self.altitudes_m[m] * math.tan(self.params.radar.look_angle_rad)
        aim = np.array(apc_m, dtype=float) * (ground_radius / self.radii_m[m])
        aim[..., 2] = 0.0
        return aim

    def transition_geometry(self, m: int) -> tuple[NDArray, NDArray, float, float]:
        """(start point, end point, duration s, speed m/s) of the transfer from ring m to m + 1."""
        leg = self.legs[m]
        return leg.start_m, leg.end_m, leg.duration_s, leg.speed_mps

    def state_at(self, t_s: float, phase: Phase) -> FlightState:
        """The state at time t within ``phase`` (lead-in extends ring 1 backwards in time)."""
        if phase.kind == TRANSITION:
            start, end, duration, speed = self.transition_geometry(phase.index)
            t0 = self.sweep_start_s[phase.index] + self.sweep_duration_s
            frac = (t_s - t0) / duration
            velocity = (end - start) / duration
            horizontal = math.hypot(velocity[0], velocity[1])
            return FlightState(
                t_s,
                start + frac * (end - start),
                velocity,
                speed,
                math.atan2(velocity[1], velocity[0]),
                0.0,
                math.atan2(velocity[2], horizontal),
                0.0,
                phase,
            )
        m = phase.index
        pos = self.circle_positions_m(m, np.array(t_s))
        phi = math.atan2(pos[1], pos[0])
        speed = float(self.ring_speeds_mps[m])
        heading = phi + 0.5 * math.pi  # counter-clockwise: velocity leads the radius by 90 deg
        velocity = np.array([speed * math.cos(heading), speed * math.sin(heading), 0.0])
        return FlightState(
            t_s, pos, velocity, speed, heading, float(self.ring_banks_rad[m]), 0.0, self.omega_rad_s, phase
        )

    # ---------------------------------------------------------------- powers

    def slot_index(self, t_s: float, m: int) -> int:
        """0-based plan slot of sweep m that contains time t."""
        n = int((t_s - self.sweep_start_s[m]) // self.slot_duration_s)
        return m * self.schedule.slots_per_sweep + min(max(n, 0), self.schedule.slots_per_sweep - 1)

    def step_powers(self, state: FlightState) -> StepPowers:
        """Powers held over the step whose midpoint state is ``state``."""
        p, s = self.params, self.schedule
        if state.phase.kind == LEAD_IN:
            return StepPowers(0.0, 0.0, 0.0, 0.0, 0.0, -1)
        if state.phase.kind == SWEEP:
            z = state.position_m[2]
            p_har = float(energy_model.harvest_power_w(p.energy, p.atmosphere, z, p.platform.gravity_mps2))
            p_mot = float(energy_model.propulsion_power_w(p.platform, p.atmosphere, z, state.speed_mps, state.bank_rad))
            slot = self.slot_index(state.t_s, state.phase.index)
            return StepPowers(p_mot, 0.0, float(s.p_rad_w[slot]), float(s.p_com_w[slot]), p_har, slot)
        # the transfer's rule (radar off, P_Com of the sweep's last slot) is the planner's: haps_model.transitions
        leg = self.legs[state.phase.index]
        leg_start_s = self.sweep_start_s[leg.index] + self.sweep_duration_s
        powers = transition_powers_w(p, s, leg, np.asarray(state.t_s - leg_start_s))
        p_mot = float(powers["p_mot_w"])
        climb = 0.0
        if self.climb_power:
            # Shaft power for the potential-energy rate; descending only idles the motor.
            climb = max(-p_mot, climb_power_w(p.platform, float(state.velocity_mps[2])))
        return StepPowers(p_mot, climb, 0.0, float(powers["p_com_w"]), float(powers["p_har_w"]), -1)

    def link_capacity_bps(self, state: FlightState, p_com_w: float) -> tuple[float, float]:
        """(D_c, distance) at the state for the given communication power (eq. 25-27)."""
        distance = float(link.distance_to_base_station_m(self.params.link, state.position_m))
        return float(link.capacity_bps(self.params.link, p_com_w, distance)), distance


@dataclass(frozen=True)
class BatteryStep:
    """Outcome of one battery update: new level, time actually flown, curtailed energy."""

    level_j: float
    duration_s: float
    curtailed_j: float
    exhausted: bool


def battery_advance(
    energy: EnergyParams, level_j: float, surplus_w: float, duration_s: float, floor_j: float
) -> BatteryStep:
    """C9 over ``duration_s`` at a constant surplus, cut at the instant the level reaches ``floor_j``.

    ``battery_step_j`` is linear in the duration for a fixed surplus, so the cut instant is
    exactly duration * (level - floor) / |step|; the battery never goes below the floor.
    """
    change = float(energy_model.battery_step_j(energy, surplus_w, duration_s))
    if change < 0.0 and level_j + change <= floor_j:
        cut = duration_s * max(level_j - floor_j, 0.0) / -change
        return BatteryStep(floor_j, cut, 0.0, True)
    new_level = float(energy_model.battery_update_j(energy, level_j, surplus_w, duration_s))
    return BatteryStep(new_level, duration_s, level_j + change - new_level, False)
