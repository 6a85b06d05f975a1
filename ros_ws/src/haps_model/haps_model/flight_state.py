"""A measured flight state and where it lies in the plan in force (re-planning from a state, issue 15).

``FlightState`` is what the platform reports: the sim time and the measured battery energy. Everything
else is derived from the plan in force (``locate``): the slot in progress or the ring transfer in
progress on the slot grid of ``transitions.slot_start_times_s``, the adoption slot (the first slot
boundary at or after the state: a new plan takes over there, never mid-slot) and how many leading
sweeps are committed (flown, in progress, or the sweep the platform is transferring to: its altitude
is the end point of the leg being flown). A state exactly at the mission start commits nothing (the
approach to ring 1 is not part of the mission model), so a re-plan there is the start-up problem.

``battery_from_state_j`` books the battery as flown from the state on: the rest of the slot (or leg)
in progress, then every slot (C9, ``energy.battery_update_j``, capacity clipping) and transfer
(``transitions.leg_battery_change_j``), as ``transitions.mission_battery_j`` does from E_Ini.
``equivalent_initial_j`` is E_Ini' = battery - (model change over the flown part): the C9 recursion
is affine in E_Ini while no level reaches the capacity, so from E_Ini' the model passes through the
measured level at the state's time; ``clip_free`` says whether that condition holds on the flown part.

With a forecast (``params.forecast``) the whole slots keep the schedule's powers (already scaled over each
slot, ``schedule.build_schedule``); a part of a slot or of a leg is booked with the model's powers times the
forecast's mean factor over that part's own time interval, so a factor that starts inside the slot in
progress is booked where it falls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import energy as energy_model
from .params import ModelParams
from .schedule import Schedule
from .transitions import leg_battery_change_j, slot_start_times_s, transition_legs


@dataclass(frozen=True)
class FlightState:
    """The platform's measured state: sim time (s) and battery energy (J)."""

    sim_time_s: float
    battery_j: float

    def __post_init__(self) -> None:
        if not math.isfinite(self.sim_time_s):
            raise ValueError(f"FlightState.sim_time_s={self.sim_time_s!r} must be a finite time (s)")
        if not math.isfinite(self.battery_j) or self.battery_j < 0.0:
            raise ValueError(f"FlightState.battery_j={self.battery_j!r} must be a finite energy >= 0 J")


@dataclass(frozen=True)
class StatePosition:
    """Where a state lies in a schedule's timeline (0-based indices).

    ``slot`` is the slot in progress (start <= t < end; None in a transfer or exactly at a slot start),
    ``transfer`` the transfer in progress (after sweep ``transfer``; None otherwise), ``elapsed_s`` the time
    since the start of that slot or transfer, ``adoption_slot`` the first slot starting at or after t
    (MN when none is left), ``adoption_time_s`` its start, ``committed_sweeps`` how many leading sweeps
    have their altitude fixed.
    """

    slot: int | None
    transfer: int | None
    elapsed_s: float
    adoption_slot: int
    adoption_time_s: float
    committed_sweeps: int


def mission_end_time_s(params: ModelParams, schedule: Schedule) -> float:
    """End of the last slot of the schedule's timeline."""
    return float(slot_start_times_s(params, schedule)[-1] + params.mission.slot_duration_s)


def locate(params: ModelParams, schedule: Schedule, sim_time_s: float) -> StatePosition:
    """The slot or transfer in progress at ``sim_time_s`` and what it commits (see the module docstring)."""
    starts = slot_start_times_s(params, schedule)
    dt = params.mission.slot_duration_s
    n_per, t = schedule.slots_per_sweep, float(sim_time_s)
    end = float(starts[-1] + dt)
    if not (starts[0] <= t < end):
        raise ValueError(
            f"FlightState.sim_time_s={t!r} is outside the mission [{starts[0]:g}, {end:g}) s of the plan in force"
        )
    j = int(np.searchsorted(starts, t, side="right") - 1)  # last slot starting at or before t
    if t == starts[j]:  # exactly at a slot start: nothing of slot j flown
        committed = 0 if j == 0 else j // n_per + 1  # a sweep's first slot: the transfer into it is done
        return StatePosition(None, None, 0.0, j, float(starts[j]), committed)
    if t < starts[j] + dt:  # inside slot j
        nxt = j + 1
        adoption_time = float(starts[nxt]) if nxt < len(starts) else end  # after the transfer if one follows
        return StatePosition(j, None, t - float(starts[j]), nxt, adoption_time, j // n_per + 1)
    if (j + 1) % n_per:  # not a sweep's last slot: t is the round-off between this slot's end and the next start
        committed = (j + 1) // n_per + 1
        return StatePosition(None, None, 0.0, j + 1, float(starts[j + 1]), committed)
    m = j // n_per  # after the last slot of sweep m, before sweep m + 1: in transfer m
    leg_start = float(starts[j] + dt)
    return StatePosition(None, m, t - leg_start, (m + 1) * n_per, float(starts[(m + 1) * n_per]), m + 2)


@dataclass(frozen=True)
class FlownBattery:
    """Battery levels as flown from a state, in time order; entry 0 is the state itself.

    ``slot[i]`` is the slot whose end entry i is (-1 otherwise), ``transfer[i]`` the transfer whose end
    it is (-1 otherwise).
    """

    levels_j: NDArray
    slot: NDArray
    transfer: NDArray

    @property
    def lowest_j(self) -> float:
        return float(np.min(self.levels_j))


def battery_from_state_j(params: ModelParams, schedule: Schedule, state: FlightState) -> FlownBattery:
    """The battery booked from the state's measured level to the end of the mission (module docstring).

    The slot in progress keeps its power for the rest of the slot (C9 for the remaining time); the
    transfer in progress is booked from the platform's point on the leg to its end.
    """
    p, e = params, params.energy
    dt, n_per = p.mission.slot_duration_s, schedule.slots_per_sweep
    pos = locate(p, schedule, state.sim_time_s)
    surplus = schedule.p_har_w - schedule.p_mot_w - schedule.p_rad_w - schedule.p_com_w
    legs = transition_legs(p, schedule)
    levels: list[float] = [state.battery_j]
    slots: list[int] = [-1]
    transfers: list[int] = [-1]
    level = state.battery_j
    first = pos.adoption_slot
    starts = slot_start_times_s(p, schedule)
    if pos.slot is not None:  # the rest of the slot in progress
        t_here = float(starts[pos.slot]) + pos.elapsed_s
        rest = _part_surplus_w(p, schedule, pos.slot, t_here, float(starts[pos.slot]) + dt, surplus[pos.slot])
        step = energy_model.battery_step_j(e, rest, dt - pos.elapsed_s)
        level = min(e.battery_capacity_j, level + float(step))
        _push(levels, slots, transfers, level, pos.slot, -1)
        if (pos.slot + 1) % n_per == 0 and pos.slot + 1 < schedule.num_slots:
            level = _book_leg(p, schedule, legs[pos.slot // n_per], 0.0, level, starts)
            _push(levels, slots, transfers, level, -1, pos.slot // n_per)
    elif pos.transfer is not None:  # the rest of the transfer in progress
        level = _book_leg(p, schedule, legs[pos.transfer], pos.elapsed_s, level, starts)
        _push(levels, slots, transfers, level, -1, pos.transfer)
    for n in range(first, schedule.num_slots):
        level = float(energy_model.battery_update_j(e, level, surplus[n], dt))
        _push(levels, slots, transfers, level, n, -1)
        if (n + 1) % n_per == 0 and n + 1 < schedule.num_slots:
            level = _book_leg(p, schedule, legs[n // n_per], 0.0, level, starts)
            _push(levels, slots, transfers, level, -1, n // n_per)
    return FlownBattery(np.array(levels), np.array(slots, dtype=int), np.array(transfers, dtype=int))


def _push(levels: list[float], slots: list[int], transfers: list[int], level: float, slot: int, transfer: int) -> None:
    levels.append(level)
    slots.append(slot)
    transfers.append(transfer)


def _part_surplus_w(
    params: ModelParams, schedule: Schedule, slot: int, t0_s: float, t1_s: float, whole_slot_w: float
) -> float:
    """P_Re over the part [t0, t1) of a slot: the schedule's (whole-slot) surplus without a forecast, else
    eq. (34) and (29) at the slot's altitude and speed times the forecast over the part."""
    p = params
    f = p.forecast
    if not f.active:
        return float(whole_slot_w)
    z, v, bank = float(schedule.z_m[slot]), float(schedule.speed_mps[slot]), float(schedule.bank_rad[slot])
    p_har = float(energy_model.harvest_power_w(p.energy, p.atmosphere, z, p.platform.gravity_mps2))
    p_mot = float(energy_model.propulsion_power_w(p.platform, p.atmosphere, z, v, bank))
    p_har *= f.harvest_scale(t0_s, t1_s)
    p_mot *= f.propulsion_scale(t0_s, t1_s)
    return p_har - p_mot - float(schedule.p_rad_w[slot]) - float(schedule.p_com_w[slot])


def _leg_part_change_j(
    params: ModelParams, schedule: Schedule, leg, from_s: float, to_s: float, starts: NDArray
) -> float:
    """Battery change over [from_s, to_s) after a transfer's start (unclipped), the forecast over that part."""
    z_from, z_to = float(leg.position_m(from_s)[2]), float(leg.position_m(to_s)[2])
    last = (leg.index + 1) * schedule.slots_per_sweep - 1
    p_com = float(schedule.p_com_w[last])
    scales = {}
    f = params.forecast
    if f.active:
        t_leg = float(starts[last]) + params.mission.slot_duration_s
        scales = {
            "harvest_scale": f.harvest_scale(t_leg + from_s, t_leg + to_s),
            "propulsion_scale": f.propulsion_scale(t_leg + from_s, t_leg + to_s),
        }
    return float(leg_battery_change_j(params, z_from, z_to, leg.speed_mps, to_s - from_s, p_com, **scales))


def _book_leg(params: ModelParams, schedule: Schedule, leg, from_s: float, level: float, starts: NDArray) -> float:
    """Level after flying a transfer from ``from_s`` after its start to its end (capacity at the end)."""
    remaining = leg.duration_s - from_s
    if remaining <= 0.0:
        return level
    if not params.forecast.active:  # the form of record without a forecast (bit for bit as before)
        z_here = float(leg.position_m(from_s)[2])
        p_com = float(schedule.p_com_w[(leg.index + 1) * schedule.slots_per_sweep - 1])
        change = float(leg_battery_change_j(params, z_here, float(leg.end_m[2]), leg.speed_mps, remaining, p_com))
    else:
        change = _leg_part_change_j(params, schedule, leg, from_s, leg.duration_s, starts)
    return min(params.energy.battery_capacity_j, level + change)


def model_change_to_j(params: ModelParams, schedule: Schedule, sim_time_s: float) -> tuple[float, NDArray]:
    """The model's battery change (unclipped) from the mission start to ``sim_time_s``, and the
    cumulative change at every slot end and transfer end before it (for the clipping check)."""
    p, e = params, params.energy
    dt, n_per = p.mission.slot_duration_s, schedule.slots_per_sweep
    pos = locate(p, schedule, sim_time_s)
    surplus = schedule.p_har_w - schedule.p_mot_w - schedule.p_rad_w - schedule.p_com_w
    steps = energy_model.battery_step_j(e, surplus, dt)
    legs = transition_legs(p, schedule)
    starts = slot_start_times_s(p, schedule)
    total, marks = 0.0, [0.0]
    whole = pos.adoption_slot if pos.slot is None else pos.slot  # slots fully flown
    for n in range(whole):
        total += float(steps[n])
        marks.append(total)
        if (n + 1) % n_per == 0 and (n + 1) // n_per <= (pos.committed_sweeps - 1) and n + 1 < schedule.num_slots:
            leg = legs[n // n_per]
            in_this_leg = pos.transfer == n // n_per
            duration = pos.elapsed_s if in_this_leg else leg.duration_s
            if duration > 0.0 and p.forecast.active:
                total += _leg_part_change_j(p, schedule, leg, 0.0, duration, starts)
            elif duration > 0.0:
                p_com = float(schedule.p_com_w[n])
                z_to = float(leg.position_m(duration)[2])
                total += float(leg_battery_change_j(p, float(leg.start_m[2]), z_to, leg.speed_mps, duration, p_com))
            marks.append(total)
    if pos.slot is not None and pos.elapsed_s > 0.0:
        t0 = float(starts[pos.slot])
        part = _part_surplus_w(p, schedule, pos.slot, t0, t0 + pos.elapsed_s, surplus[pos.slot])
        total += float(energy_model.battery_step_j(e, part, pos.elapsed_s))
        marks.append(total)
    return total, np.array(marks)


def equivalent_initial_j(params: ModelParams, schedule: Schedule, state: FlightState) -> tuple[float, bool]:
    """E_Ini' = battery - (model change over the flown part), and whether no flown level of the model
    from E_Ini' reaches the capacity (then the model from E_Ini' passes through the measured level)."""
    change, marks = model_change_to_j(params, schedule, state.sim_time_s)
    e_ini = state.battery_j - change
    clip_free = bool(np.all(e_ini + marks <= params.energy.battery_capacity_j * (1.0 + 1e-12)))
    return e_ini, clip_free
