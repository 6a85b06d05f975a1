"""Propulsion, solar harvest and battery: eq. (29)-(38) of the paper, and the stall speed of C16."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .atmosphere import density_kg_per_m3, pressure_pa
from .params import AtmosphereParams, EnergyParams, PlatformParams


def propulsion_power_w(
    platform: PlatformParams,
    atmosphere: AtmosphereParams,
    altitude_m: ArrayLike,
    speed_mps: ArrayLike,
    bank_rad: ArrayLike,
) -> NDArray:
    """P_Mot = [rho V^3 S C / 2 + eps 2 W^2 / (rho S V)] / (cos^2(zeta) eta_p eta_e), eq. (29).

    The paper divides both drag terms by cos^2(zeta); that form is kept (for the shallow banks of
    the default mission the difference from dividing only the induced term is below 0.1 %).
    """
    rho = density_kg_per_m3(atmosphere, altitude_m, platform.gravity_mps2)
    drag_power = parasitic_power_w(platform, rho, speed_mps) + induced_power_w(platform, rho, speed_mps)
    return drag_power / (np.cos(bank_rad) ** 2 * platform.propulsive_efficiency)


def parasitic_power_w(platform: PlatformParams, density_kg_per_m3: ArrayLike, speed_mps: ArrayLike) -> NDArray:
    """rho V^3 S C / 2: the zero-lift drag term of eq. (29) (before the cos^2 and efficiency factors)."""
    v = np.asarray(speed_mps, dtype=float)
    return 0.5 * np.asarray(density_kg_per_m3, dtype=float) * v**3 * platform.wing_area_m2 * platform.zero_lift_drag


def induced_power_w(platform: PlatformParams, density_kg_per_m3: ArrayLike, speed_mps: ArrayLike) -> NDArray:
    """eps 2 W^2 / (rho S V): the induced drag term of eq. (29) (before the cos^2 and efficiency factors)."""
    rho, v = np.asarray(density_kg_per_m3, dtype=float), np.asarray(speed_mps, dtype=float)
    return platform.induced_drag_factor * 2.0 * platform.weight_n**2 / (rho * platform.wing_area_m2 * v)


def stall_speed_mps(platform: PlatformParams, atmosphere: AtmosphereParams, altitude_m: ArrayLike) -> NDArray:
    """V_min = sqrt(2 W / (rho(z) S C_L^max)), C16 with air density (docs/model.md deviation 2)."""
    rho = density_kg_per_m3(atmosphere, altitude_m, platform.gravity_mps2)
    return np.sqrt(2.0 * platform.weight_n / (rho * platform.wing_area_m2 * platform.lift_coefficient_max))


def solar_irradiance_w_per_m2(
    energy: EnergyParams, atmosphere: AtmosphereParams, altitude_m: ArrayLike, gravity_mps2: float
) -> NDArray:
    """I(z) = I_0 exp(-p_R(z) alpha_int), p_R = p_h(z) / p_0, eq. (35)."""
    p_ratio = pressure_pa(atmosphere, altitude_m, gravity_mps2) / atmosphere.sea_level_pressure_pa
    return energy.solar_constant_w_per_m2 * np.exp(-p_ratio * energy.extinction_coefficient)


def harvest_power_w(
    energy: EnergyParams, atmosphere: AtmosphereParams, altitude_m: ArrayLike, gravity_mps2: float
) -> NDArray:
    """P_Har = eta_h A I(z), eq. (34)."""
    return energy.solar_efficiency_area_m2 * solar_irradiance_w_per_m2(energy, atmosphere, altitude_m, gravity_mps2)


def battery_step_j(energy: EnergyParams, surplus_power_w: ArrayLike, duration_s: ArrayLike) -> NDArray:
    """Battery change for a surplus P_Re held for a duration, C9 with docs/model.md deviation 7.

    Charging stores eta_b P_Re dt; discharging draws |P_Re| dt / eta_c from the battery (the paper's
    form, E += eta_c P_Re dt, would make losses reduce the draw).
    """
    p = np.asarray(surplus_power_w, dtype=float)
    dt = np.asarray(duration_s, dtype=float)
    return np.where(p > 0.0, energy.charge_efficiency * p * dt, p * dt / energy.discharge_efficiency)


def battery_update_j(
    energy: EnergyParams, previous_j: ArrayLike, surplus_power_w: ArrayLike, duration_s: ArrayLike
) -> NDArray:
    """E(n) = min(E_cap, E(n-1) + step(P_Re(n))), C9 (eq. 37-38) with a full battery curtailing harvest.

    The paper has no capacity; without one a surplus on a full battery would be stored beyond it.
    """
    stored = np.asarray(previous_j, dtype=float) + battery_step_j(energy, surplus_power_w, duration_s)
    return np.minimum(stored, energy.battery_capacity_j)


def battery_trajectory_j(energy: EnergyParams, surplus_power_w: ArrayLike, slot_duration_s: float) -> NDArray:
    """E(n) at the end of every slot n = 1..MN from E(0) = E_Ini (C13) and C9, eq. (36)-(38).

    Every slot is booked, slot 1 included (the paper's C9 starts at n = 2 and so never books slot 1).
    Batch-capable: surplus of shape (..., MN).
    """
    surplus = np.asarray(surplus_power_w, dtype=float)
    trajectory = np.empty_like(surplus)
    level = np.full(surplus.shape[:-1], energy.battery_initial_j)
    for n in range(surplus.shape[-1]):
        level = battery_update_j(energy, level, surplus[..., n], slot_duration_s)
        trajectory[..., n] = level
    return trajectory
