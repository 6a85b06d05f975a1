"""Ring transitions and the mission timeline (docs/model.md deviation 11; not in the paper).

The paper jumps from ring m to ring m + 1 instantly and for free. The platform flies it: a
straight transfer from the end point of ring m, (x_m, 0, z_m), to the start point of ring m + 1,
(x_{m+1}, 0, z_{m+1}), at constant speed with a linear altitude change, wings level, radar off
and the downlink at the last slot's power. The speed is that of the faster ring,
max(V_m, V_{m+1}): it is at or above the stall speed of both end altitudes and at or below V_max,
because both ring speeds are (C16). The duration is the distance over that speed, exactly (no
rounding to a time grid, so the transfer's energy is a smooth function of the altitudes; a
fixed-step simulator shortens the transfer's last step).

The battery change of a transfer is the integral of the C9 rate (``energy.battery_step_j`` per
second) along the leg, by ``LEG_QUADRATURE_NODES``-point Gauss-Legendre quadrature: the integrand
is a smooth function of the altitude (eq. 29 at the leg speed and zero bank, eq. 34), so the rule
is exact to round-off for one sign of the surplus, and a fixed-step midpoint rule (the simulator)
agrees with it to O(step^2). The battery is clipped at the capacity once, at the leg's end.

Planner (the energy of the legs as a function of the altitudes inside the optimisation),
simulator (flight and energy books) and ground station (timeline) use these functions, so the
planned and flown transitions are the same.

Forecast (``ModelParams.forecast``, ``power_factors``): the planner's model scales a leg's P_Har and P_Mot by
the forecast's mean factor over the leg's time interval on the mission timeline (``leg_factors``) and each
slot's by the mean over the slot (``slot_factors``); the timeline depends only on the altitudes (the leg
durations), so the factors are functions of the altitudes too. ``transition_powers_w`` stays the unscaled
physics (the simulator flies it and applies its own disturbances).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import energy as energy_model
from . import geometry
from .params import ModelParams
from .power_factors import overlap_s

if TYPE_CHECKING:  # schedule imports this module (the forecast factors of build_schedule)
    from .schedule import Schedule

LEG_QUADRATURE_NODES = 6
_GL_X, _GL_W = np.polynomial.legendre.leggauss(LEG_QUADRATURE_NODES)
#: Quadrature nodes as fractions of the leg (0..1) and their weights (sum 1).
LEG_NODE_FRACTIONS: NDArray = 0.5 * (_GL_X + 1.0)
LEG_NODE_WEIGHTS: NDArray = 0.5 * _GL_W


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


def leg_geometry(params: ModelParams, sweep_altitudes_m: ArrayLike, slots_per_sweep: int) -> dict[str, NDArray]:
    """Start/end radius and altitude, length, speed and duration of every leg, shapes (..., M - 1).

    Batch-capable over leading axes of the altitudes (..., M).
    """
    z = np.asarray(sweep_altitudes_m, dtype=float)
    radii = geometry.ring_radii_m(params.radar, z)
    speeds = geometry.ring_speed_mps(radii, slots_per_sweep, params.mission.slot_duration_s)
    x0, x1, z0, z1 = radii[..., :-1], radii[..., 1:], z[..., :-1], z[..., 1:]
    distance = np.hypot(x1 - x0, z1 - z0)
    speed = np.maximum(speeds[..., :-1], speeds[..., 1:])
    return {
        "x0": x0,
        "x1": x1,
        "z0": z0,
        "z1": z1,
        "distance_m": distance,
        "speed_mps": speed,
        "duration_s": distance / speed,
    }


def leg_battery_change_j(
    params: ModelParams,
    altitude_from_m: ArrayLike,
    altitude_to_m: ArrayLike,
    speed_mps: ArrayLike,
    duration_s: ArrayLike,
    p_com_w: ArrayLike,
    harvest_scale: ArrayLike = 1.0,
    propulsion_scale: ArrayLike = 1.0,
) -> NDArray:
    """Battery change over a leg (J, negative when it drains): duration x the quadrature mean of
    the C9 rate for P_Re = P_Har(z) - P_Mot(z, V, 0) - P_Com along the straight leg (elementwise).

    ``harvest_scale`` / ``propulsion_scale``: the forecast's mean factors over the leg's time interval
    (``leg_factors``), applied to P_Har and P_Mot at every node (elementwise like the altitudes)."""
    p = params
    z0, z1 = np.asarray(altitude_from_m, dtype=float), np.asarray(altitude_to_m, dtype=float)
    z = z0[..., None] + LEG_NODE_FRACTIONS * (z1 - z0)[..., None]
    v = np.asarray(speed_mps, dtype=float)[..., None]
    p_mot = energy_model.propulsion_power_w(p.platform, p.atmosphere, z, v, 0.0)
    p_har = energy_model.harvest_power_w(p.energy, p.atmosphere, z, p.platform.gravity_mps2)
    if not (np.ndim(harvest_scale) == 0 and harvest_scale == 1.0):
        p_har = p_har * np.asarray(harvest_scale, dtype=float)[..., None]
    if not (np.ndim(propulsion_scale) == 0 and propulsion_scale == 1.0):
        p_mot = p_mot * np.asarray(propulsion_scale, dtype=float)[..., None]
    surplus = p_har - p_mot - np.asarray(p_com_w, dtype=float)[..., None]
    rate = energy_model.battery_step_j(p.energy, surplus, 1.0)
    return np.asarray(duration_s, dtype=float) * (rate @ LEG_NODE_WEIGHTS)


def transition_legs(params: ModelParams, schedule: Schedule) -> list[TransitionLeg]:
    """The M - 1 transfers of a schedule (see the module docstring for the manoeuvre)."""
    legs = leg_geometry(params, schedule.sweep_altitudes_m, schedule.slots_per_sweep)
    out = []
    for m in range(schedule.num_sweeps - 1):
        start = np.array([legs["x0"][m], 0.0, legs["z0"][m]])
        end = np.array([legs["x1"][m], 0.0, legs["z1"][m]])
        out.append(TransitionLeg(m, start, end, float(legs["speed_mps"][m]), float(legs["duration_s"][m])))
    return out


def slot_start_times_s(params: ModelParams, schedule: Schedule) -> NDArray:
    """Sim time at which each slot n = 1..MN starts, shape (MN,).

    Slot 1 starts at ``mission.start_time_s``; sweep m + 1 starts when the transfer after sweep m
    ends, so the plan's slot grid is shifted by the transitions flown so far.
    """
    legs = leg_geometry(params, schedule.sweep_altitudes_m, schedule.slots_per_sweep)
    return _slot_starts(params, legs["duration_s"], schedule.slots_per_sweep)


def slot_start_times_for_s(params: ModelParams, sweep_altitudes_m: ArrayLike, slots_per_sweep: int) -> NDArray:
    """``slot_start_times_s`` from the altitudes alone (no schedule), shape (..., MN) for altitudes (..., M)."""
    legs = leg_geometry(params, np.asarray(sweep_altitudes_m, dtype=float), slots_per_sweep)
    return _slot_starts(params, legs["duration_s"], slots_per_sweep)


def _sweep_shifts_s(durations_s: NDArray) -> NDArray:
    """How late each sweep starts against back-to-back sweeps: the transfers flown before it, (..., M)."""
    zeros = np.zeros(durations_s.shape[:-1] + (1,))
    return np.concatenate([zeros, np.cumsum(durations_s, axis=-1)], axis=-1)


def _slot_starts(params: ModelParams, durations_s: NDArray, slots_per_sweep: int) -> NDArray:
    num_sweeps = durations_s.shape[-1] + 1
    n = np.arange(slots_per_sweep * num_sweeps)
    shifts = _sweep_shifts_s(durations_s)
    return params.mission.start_time_s + n * params.mission.slot_duration_s + shifts[..., n // slots_per_sweep]


def leg_start_times_s(params: ModelParams, slot_starts_s: NDArray, slots_per_sweep: int) -> NDArray:
    """Start of every transfer (the end of its sweep's last slot), (..., M - 1), from the slot start times."""
    last = np.arange(slots_per_sweep - 1, slot_starts_s.shape[-1] - 1, slots_per_sweep)
    return slot_starts_s[..., last] + params.mission.slot_duration_s


def slot_factors(
    params: ModelParams, sweep_altitudes_m: ArrayLike, slots_per_sweep: int
) -> tuple[NDArray, NDArray] | None:
    """The forecast's mean harvest and propulsion factors over every slot, (..., MN) each; None without a
    forecast (every factor 1)."""
    f = params.forecast
    if not f.active:
        return None
    starts = slot_start_times_for_s(params, sweep_altitudes_m, slots_per_sweep)
    ends = starts + params.mission.slot_duration_s
    return f.harvest_scales(starts, ends), f.propulsion_scales(starts, ends)


def leg_factors(
    params: ModelParams, sweep_altitudes_m: ArrayLike, slots_per_sweep: int
) -> tuple[NDArray, NDArray] | None:
    """The forecast's mean harvest and propulsion factors over every transfer's time interval, (..., M - 1)
    each; None without a forecast."""
    f = params.forecast
    if not f.active:
        return None
    z = np.asarray(sweep_altitudes_m, dtype=float)
    legs = leg_geometry(params, z, slots_per_sweep)
    t0 = leg_start_times_s(params, _slot_starts(params, legs["duration_s"], slots_per_sweep), slots_per_sweep)
    t1 = t0 + legs["duration_s"]
    return f.harvest_scales(t0, t1), f.propulsion_scales(t0, t1)


def sweep_factor_sums(params: ModelParams, sweep_altitudes_m: ArrayLike, slots_per_sweep: int) -> dict[str, NDArray]:
    """Per sweep, (..., M): the sum over its slots of the forecast's harvest and propulsion factors (the sum of
    the slots' overlaps is the sweep's overlap, so no per-slot array is built), and the least and largest slot
    factor (bounds: the sweep's factor where the fault covers all or none of it, else [min(1, f), max(1, f)]);
    the transfers' factors (``leg_factors``). Without a forecast: N, 1, 1 and 1."""
    f, mission = params.forecast, params.mission
    z = np.asarray(sweep_altitudes_m, dtype=float)
    n, dt = int(slots_per_sweep), mission.slot_duration_s
    legs = leg_geometry(params, z, n)
    durations = legs["duration_s"]
    sweep_len = n * dt
    start = mission.start_time_s + np.arange(z.shape[-1]) * sweep_len + _sweep_shifts_s(durations)
    end = start + sweep_len
    out: dict[str, NDArray] = {"sweep_start_s": start, "leg_duration_s": durations}
    for key, factor, window in (
        ("harvest", f.harvest_factor, f.harvest_window_s),
        ("propulsion", f.propulsion_factor, f.propulsion_window_s),
    ):
        overlap = overlap_s(*window, start, end)
        out[f"{key}_sum"] = n + (factor - 1.0) * overlap / dt
        partial = np.where(overlap >= sweep_len, factor, 1.0)
        edge = (overlap > 0.0) & (overlap < sweep_len)
        out[f"{key}_min"] = np.where(edge, min(1.0, factor), partial)
        out[f"{key}_max"] = np.where(edge, max(1.0, factor), partial)
    legs_f = leg_factors(params, z, n)
    ones = np.ones(durations.shape)
    out["leg_harvest"], out["leg_propulsion"] = legs_f if legs_f is not None else (ones, ones.copy())
    return out


def transition_powers_w(
    params: ModelParams, schedule: Schedule, leg: TransitionLeg, t_from_start_s: NDArray
) -> dict[str, NDArray]:
    """P_Mot (eq. 29, level flight, bank 0), P_Com (last slot of the sweep) and P_Har along a leg: the physics,
    without the forecast (the simulator flies this and applies its own disturbances)."""
    z = leg.position_m(t_from_start_s)[..., 2]
    p = params
    p_mot = energy_model.propulsion_power_w(p.platform, p.atmosphere, z, leg.speed_mps, 0.0)
    p_har = energy_model.harvest_power_w(p.energy, p.atmosphere, z, p.platform.gravity_mps2)
    last_slot = (leg.index + 1) * schedule.slots_per_sweep - 1
    p_com = np.full_like(z, float(schedule.p_com_w[last_slot]))
    return {"p_mot_w": p_mot, "p_com_w": p_com, "p_har_w": p_har}


def transition_battery_change_j(params: ModelParams, schedule: Schedule) -> NDArray:
    """Battery change of each transfer (J, negative when it drains), ``leg_battery_change_j`` at
    the schedule's altitudes with the downlink at each sweep's last-slot P_Com, P_Har and P_Mot scaled by the
    forecast over each leg's time interval (``leg_factors``)."""
    legs = leg_geometry(params, schedule.sweep_altitudes_m, schedule.slots_per_sweep)
    last_slots = (np.arange(1, schedule.num_sweeps) * schedule.slots_per_sweep) - 1
    p_com = np.asarray(schedule.p_com_w, dtype=float)[last_slots]
    factors = leg_factors(params, schedule.sweep_altitudes_m, schedule.slots_per_sweep)
    scales = {} if factors is None else {"harvest_scale": factors[0], "propulsion_scale": factors[1]}
    return leg_battery_change_j(params, legs["z0"], legs["z1"], legs["speed_mps"], legs["duration_s"], p_com, **scales)


def mission_battery_j(params: ModelParams, schedule: Schedule) -> NDArray:
    """Battery level after every slot and every transfer as flown, in time order, shape (MN + M - 1,).

    C9 slot by slot (``energy.battery_update_j``, capacity clipping) with each transfer's change
    (``transition_battery_change_j``) booked between its sweeps and clipped at the capacity. The
    schedule's own ``energy_j`` leaves the transfers out (the paper's plan); C14 for the flown
    mission is ``min(mission_battery_j) >= battery_reserve``.
    """
    e, dt = params.energy, params.mission.slot_duration_s
    surplus = schedule.p_har_w - schedule.p_mot_w - schedule.p_rad_w - schedule.p_com_w
    legs = transition_battery_change_j(params, schedule)
    level, pieces = schedule.energy_initial_j, []
    for m in range(schedule.num_sweeps):
        sweep = slice(m * schedule.slots_per_sweep, (m + 1) * schedule.slots_per_sweep)
        levels = clipped_levels_j(level, energy_model.battery_step_j(e, surplus[sweep], dt), e.battery_capacity_j)
        pieces.append(levels)
        level = float(levels[-1])
        if m < schedule.num_sweeps - 1:
            level = min(e.battery_capacity_j, level + float(legs[m]))
            pieces.append(np.array([level]))
    return np.concatenate(pieces)


def clipped_levels_j(start_j: float, steps_j: NDArray, capacity_j: float) -> NDArray:
    """E(n) = min(E_cap, E(n-1) + step(n)) for n = 1..len(steps) from E(0) = start, in closed form:
    E(n) = min(start + A_n, E_cap + A_n - max_{1<=j<=n} A_j), A the cumulative steps (C9 with the
    capacity; the same recursion as ``energy.battery_update_j``)."""
    cumulative = np.cumsum(steps_j)
    return np.minimum(start_j + cumulative, capacity_j + cumulative - np.maximum.accumulate(cumulative))
