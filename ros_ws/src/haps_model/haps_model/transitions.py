"""Ring transitions and the mission timeline (docs/model.md deviation 11; not in the paper).

The paper jumps from ring m to ring m + 1 instantly and for free. The platform flies it: a
straight transfer from the end point of ring m, (x_m, 0, z_m), to the start point of ring m + 1,
(x_{m+1}, 0, z_{m+1}), at constant speed with a linear altitude change, wings level, radar off
and the downlink at the last slot's power. The speed is that of the faster ring,
max(V_m, V_{m+1}): it is at or above the stall speed of both end altitudes and at or below V_max,
because both ring speeds are (C16). The duration is the distance over that speed, rounded down
to a whole ``energy.transition_time_quantum_s`` so that fixed-step simulators land on it.

Planner (battery reserve), simulator (flight and energy books) and ground station (timeline)
use these functions, so the planned and flown transitions are the same.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from . import energy as energy_model
from .params import ModelParams
from .schedule import Schedule


@dataclass(frozen=True)
class TransitionLeg:
    """The transfer from ring ``index`` to ring ``index + 1`` (0-based)."""

    index: int
    start_m: NDArray
    end_m: NDArray
    speed_mps: float
    duration_s: float

    @property
    def velocity_mps(self) -> NDArray:
        return (self.end_m - self.start_m) / self.duration_s

    def position_m(self, t_from_start_s: float | NDArray) -> NDArray:
        frac = np.asarray(t_from_start_s, dtype=float)[..., None] / self.duration_s
        return self.start_m + frac * (self.end_m - self.start_m)


def transition_legs(params: ModelParams, schedule: Schedule) -> list[TransitionLeg]:
    """The M - 1 transfers of a schedule (see the module docstring for the manoeuvre)."""
    radii, z = schedule.ring_radii_m, schedule.sweep_altitudes_m
    speeds = schedule.speed_mps[:: schedule.slots_per_sweep]
    quantum = params.energy.transition_time_quantum_s
    legs = []
    for m in range(schedule.num_sweeps - 1):
        start = np.array([radii[m], 0.0, z[m]])
        end = np.array([radii[m + 1], 0.0, z[m + 1]])
        distance = float(np.linalg.norm(end - start))
        target = float(max(speeds[m], speeds[m + 1]))
        duration = max(quantum, math.floor(distance / target / quantum) * quantum)
        legs.append(TransitionLeg(m, start, end, distance / duration, duration))
    return legs


def slot_start_times_s(params: ModelParams, schedule: Schedule) -> NDArray:
    """Sim time at which each slot n = 1..MN starts, shape (MN,).

    Slot 1 starts at ``mission.start_time_s``; sweep m + 1 starts when the transfer after sweep m
    ends, so the plan's slot grid is shifted by the transitions flown so far.
    """
    n_slots = schedule.slots_per_sweep
    n = np.arange(schedule.num_slots)
    shifts = np.concatenate([[0.0], np.cumsum([leg.duration_s for leg in transition_legs(params, schedule)])])
    return params.mission.start_time_s + n * params.mission.slot_duration_s + shifts[n // n_slots]


def transition_powers_w(
    params: ModelParams, schedule: Schedule, leg: TransitionLeg, t_from_start_s: NDArray
) -> dict[str, NDArray]:
    """P_Mot (eq. 29, level flight, bank 0), P_Com (last slot of the sweep) and P_Har along a leg."""
    z = leg.position_m(t_from_start_s)[..., 2]
    p = params
    p_mot = energy_model.propulsion_power_w(p.platform, p.atmosphere, z, leg.speed_mps, 0.0)
    p_har = energy_model.harvest_power_w(p.energy, p.atmosphere, z, p.platform.gravity_mps2)
    last_slot = (leg.index + 1) * schedule.slots_per_sweep - 1
    p_com = np.full_like(z, float(schedule.p_com_w[last_slot]))
    return {"p_mot_w": p_mot, "p_com_w": p_com, "p_har_w": p_har}


def transition_battery_change_j(params: ModelParams, schedule: Schedule, step_s: float | None = None) -> NDArray:
    """Battery change of each transfer (J, negative when it drains), midpoint rule at ``step_s``
    (default: the time quantum, which is also the simulator's default step)."""
    step = step_s or params.energy.transition_time_quantum_s
    changes = []
    for leg in transition_legs(params, schedule):
        count = max(1, round(leg.duration_s / step))
        dt = leg.duration_s / count
        mid = (np.arange(count) + 0.5) * dt
        powers = transition_powers_w(params, schedule, leg, mid)
        surplus = powers["p_har_w"] - powers["p_mot_w"] - powers["p_com_w"]
        changes.append(float(np.sum(energy_model.battery_step_j(params.energy, surplus, dt))))
    return np.array(changes)
