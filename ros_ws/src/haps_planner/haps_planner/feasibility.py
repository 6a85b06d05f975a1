"""Fast, batch evaluation of every constraint of (P2) at given sweep altitudes, and the N range.

Under docs/model.md deviation 3 a plan at fixed N is determined by the M sweep altitudes: the
radii, speeds, banks, P_Mot and P_Har follow from ``haps_model.sweep_kinematics`` and the least
powers meeting C8 and C12 from the closed forms of ``haps_model`` (``least_powers``). This module
evaluates the constraints of such plans for batches of altitude vectors, shape (B, M), without
building the per-slot arrays, so that the exact solver can afford millions of evaluations.

Per-slot quantities only enter through the downlink distance d(n). The least P_Com(n) is
proportional to d(n)^2 (``haps_model.link.min_comm_power_w``), where d(n) is the slot's largest
distance over the arc it flies (``haps_model.link.slot_worst_distance_m``, so that C8 holds at every
instant), so the sweep's energy uses the mean of d^2 over the sweep's slots and C11 uses the largest
d^2, both of which are exact: on a circle of radius x about the scene centre, d^2(n) = x^2 - 2 x
(x_s cos psi_n + y_s sin psi_n) + x_s^2 + y_s^2 + (z - z_s)^2 with psi_n the angle of slot n's arc
farthest from the base station, which does not depend on the altitudes. The
battery (C9 with resolution 7) is booked through ``haps_model.energy.battery_step_j``; when some
slot could charge, the full per-slot trajectory of ``haps_model`` is used instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from haps_model import atmosphere, geometry, link
from haps_model import energy as energy_model
from haps_model.params import ModelParams
from haps_model.schedule import least_powers, sweep_kinematics
from numpy.typing import ArrayLike, NDArray

ADAPTIVE = "adaptive"
FIXED_RADAR = "fixed_radar"
FIXED_COMM = "fixed_comm"


@dataclass(frozen=True)
class PowerPolicy:
    """How the radar and link powers are chosen: least powers (the proposed method) or constants.

    ``fixed_radar`` (Benchmark 1) holds P_Rad at ``value_w`` in every slot; ``fixed_comm``
    (Benchmark 2) holds P_Com at ``value_w`` in every slot (docs/model.md deviation 10).
    """

    mode: str = ADAPTIVE
    value_w: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in (ADAPTIVE, FIXED_RADAR, FIXED_COMM):
            raise ValueError(f"power policy mode {self.mode!r} is not one of adaptive, fixed_radar, fixed_comm")
        if self.mode != ADAPTIVE and not (math.isfinite(self.value_w) and self.value_w >= 0.0):
            raise ValueError(f"power policy value_w={self.value_w!r} must be a finite non-negative power")


# Names of the margin columns, in order, for messages (m = 1..M appended for per-sweep ones).
PER_SWEEP = ("C16_min", "C16_max", "C6_bank_max", "C11_rad_max", "C11_com_max", "C12")
SCALAR = ("C14",)


class SweepEvaluator:
    """Constraint margins of (P2) for batches of sweep altitudes at one N (see module docstring)."""

    def __init__(self, params: ModelParams, slots_per_sweep: int, policy: PowerPolicy | None = None):
        if slots_per_sweep < 1:
            raise ValueError(f"slots_per_sweep={slots_per_sweep!r} must be a positive integer")
        self.params = params
        self.n = int(slots_per_sweep)
        self.m = params.mission.num_sweeps
        self.policy = policy or PowerPolicy()
        bs = np.asarray(params.link.base_station_m, dtype=float)
        # each slot's farthest point from the base station on its arc: C8 over the whole slot
        starts = geometry.slot_angles_rad(self.n, 1)
        phi = link.farthest_arc_angles_rad(params.link, starts, geometry.slot_arc_rad(self.n))
        projection = bs[0] * np.cos(phi) + bs[1] * np.sin(phi)  # x_s cos phi_n + y_s sin phi_n
        self._proj_mean = float(np.mean(projection))
        self._proj_min = float(np.min(projection))
        self._proj_max = float(np.max(projection))
        self._bs_xy2 = float(bs[0] ** 2 + bs[1] ** 2)
        self._bs_z = float(bs[2])
        self.outer_coeffs = geometry.outer_radius_coefficients(params.radar, self.m)
        self.names = [f"{name}[{k + 1}]" for name in PER_SWEEP for k in range(self.m)] + list(SCALAR)

    # ---- per-sweep quantities -------------------------------------------------------------
    def sweep_terms(self, z: NDArray) -> dict[str, NDArray]:
        """Kinematics and powers per sweep, (B, M) arrays; P_Com as sweep sum, min and max over slots."""
        p = self.params
        kin = sweep_kinematics(p, z, self.n)
        x = kin["radius_m"]
        rate = (1.0 + p.link.rate_margin) * kin["data_rate_bps"]
        dz2 = (z - self._bs_z) ** 2
        d2_mean = x**2 - 2.0 * x * self._proj_mean + self._bs_xy2 + dz2
        d2_max = x**2 - 2.0 * x * self._proj_min + self._bs_xy2 + dz2
        d2_min = x**2 - 2.0 * x * self._proj_max + self._bs_xy2 + dz2
        com_mean = link.min_comm_power_w(p.link, rate, np.sqrt(d2_mean))
        kin["p_com_least_max_w"] = link.min_comm_power_w(p.link, rate, np.sqrt(d2_max))
        kin["p_com_least_min_w"] = link.min_comm_power_w(p.link, rate, np.sqrt(np.maximum(d2_min, 0.0)))
        kin["p_com_least_sum_w"] = self.n * com_mean
        if self.policy.mode == FIXED_RADAR:
            kin["p_rad_w"] = np.full_like(x, self.policy.value_w)
        else:
            kin["p_rad_w"] = kin["p_rad_min_w"]
        if self.policy.mode == FIXED_COMM:
            kin["p_com_sum_w"] = np.full_like(x, self.n * self.policy.value_w)
            kin["p_com_max_w"] = np.full_like(x, self.policy.value_w)
            kin["p_com_min_w"] = np.full_like(x, self.policy.value_w)
        else:
            kin["p_com_sum_w"] = kin["p_com_least_sum_w"]
            kin["p_com_max_w"] = kin["p_com_least_max_w"]
            kin["p_com_min_w"] = kin["p_com_least_min_w"]
        return kin

    def energy_min_j(self, z: NDArray, kin: dict[str, NDArray]) -> NDArray:
        """Least battery level over the mission, (B,): E at the end when no slot charges."""
        p = self.params
        base = kin["p_har_w"] - kin["p_mot_w"] - kin["p_rad_w"]  # (B, M), per slot of the sweep
        total = np.sum(self.n * base - kin["p_com_sum_w"], axis=-1)
        dt = p.mission.slot_duration_s
        # A negative surplus is booked linearly (1 / eta_c), so the sweep sum can be booked at once.
        level = p.energy.battery_initial_j + energy_model.battery_step_j(p.energy, total, dt)
        charging = np.any(base - kin["p_com_min_w"] > 0.0, axis=-1)
        if np.any(charging):
            level = level.copy()
            level[charging] = self._energy_min_slots(z[charging])
        return level

    def _energy_min_slots(self, z: NDArray) -> NDArray:
        """Slow path: the full per-slot battery trajectory of haps_model, its minimum."""
        p = self.params
        least = least_powers(p, z, self.n)
        p_rad, p_com = least["p_rad_w"], least["p_com_w"]
        if self.policy.mode == FIXED_RADAR:
            p_rad = np.full_like(p_rad, self.policy.value_w)
        if self.policy.mode == FIXED_COMM:
            p_com = np.full_like(p_com, self.policy.value_w)
        surplus = least["p_har_w"] - least["p_mot_w"] - p_rad - p_com
        trajectory = energy_model.battery_trajectory_j(p.energy, surplus, p.mission.slot_duration_s)
        return np.min(trajectory, axis=-1)

    # ---- margins ------------------------------------------------------------------------------
    def margins(self, sweep_altitudes_m: ArrayLike) -> NDArray:
        """Normalised constraint margins, shape (B, 6 M + 1); all >= 0 iff the plan is feasible.

        Columns follow ``self.names``. Altitude bounds C15 are not included (the caller's box).
        """
        z = np.atleast_2d(np.asarray(sweep_altitudes_m, dtype=float))
        p = self.params
        kin = self.sweep_terms(z)
        v_max = p.platform.speed_max_mps
        bank_max = p.platform.bank_angle_max_rad
        rad_max, com_max = p.radar.power_max_w, p.link.power_max_w
        cols = [
            (kin["speed_mps"] - kin["stall_speed_mps"]) / v_max,
            (v_max - kin["speed_mps"]) / v_max,
            (bank_max - kin["bank_rad"]) / bank_max,
            (rad_max - kin["p_rad_w"]) / rad_max,
            (com_max - kin["p_com_max_w"]) / com_max,
        ]
        if self.policy.mode == FIXED_RADAR:  # C12 with the constant power
            cols.append((self.policy.value_w - kin["p_rad_min_w"]) / rad_max)
        else:
            cols.append(np.zeros_like(z))  # least P_Rad meets C12 with equality
        if self.policy.mode == FIXED_COMM:  # C8 with the constant power, worst slot of each sweep
            cols[4] = np.minimum(cols[4], (self.policy.value_w - kin["p_com_least_max_w"]) / com_max)
        e_min = self.energy_min_j(z, kin)
        e_col = (e_min - p.energy.battery_reserve_j) / p.energy.battery_initial_j
        return np.concatenate(cols + [e_col[:, None]], axis=-1)

    # ---- rigorous bounds over boxes ------------------------------------------------------------
    def margin_upper_bounds(self, lo_m: ArrayLike, hi_m: ArrayLike) -> NDArray:
        """Upper bounds of every margin over each box [lo, hi] of altitudes, shape (B, 6 M + 1).

        Rigorous by monotonicity (interval arithmetic on the model's terms): every ring radius x_m
        grows with every altitude (C1, C2 have positive coefficients), so V_m = omega x_m and the
        bank angle atan(omega^2 x_m / g) are smallest at the low corner and largest at the high
        one; density falls and stall speed, harvest, D_min and z^3 V rise with altitude; the
        squared distance to the base station is a convex quadratic in x and in z, bounded below
        on an interval by its vertex or an end point; P_Mot >= (parasitic(rho_min, V_lo) +
        induced(rho_max, V_hi)) / (eta_p eta_e) since 1 / cos^2 >= 1; and the least battery level
        is at most E_Ini + (sum of the sweep surpluses) Delta / eta_c whatever slots charge,
        because a charging step stores eta_b p <= p / eta_c. If a bound is < 0 no point of the
        box is feasible.
        """
        p = self.params
        lo = np.atleast_2d(np.asarray(lo_m, dtype=float))
        hi = np.atleast_2d(np.asarray(hi_m, dtype=float))
        kin_lo, kin_hi = sweep_kinematics(p, lo, self.n), sweep_kinematics(p, hi, self.n)
        g = p.platform.gravity_mps2
        stall_lo = energy_model.stall_speed_mps(p.platform, p.atmosphere, lo)
        v_lo, v_hi = kin_lo["speed_mps"], kin_hi["speed_mps"]
        rate_lo = (1.0 + p.link.rate_margin) * kin_lo["data_rate_bps"]
        x_lo, x_hi = kin_lo["radius_m"], kin_hi["radius_m"]
        dz2_min = _quadratic_min(lo, hi, self._bs_z)
        d2_max_min = _linear_quadratic_min(x_lo, x_hi, self._proj_min) + self._bs_xy2 + dz2_min
        d2_mean_min = _linear_quadratic_min(x_lo, x_hi, self._proj_mean) + self._bs_xy2 + dz2_min
        com_max_lo = link.min_comm_power_w(p.link, rate_lo, np.sqrt(np.maximum(d2_max_min, 0.0)))
        com_sum_lo = self.n * link.min_comm_power_w(p.link, rate_lo, np.sqrt(np.maximum(d2_mean_min, 0.0)))
        p_rad_lo = kin_lo["p_rad_min_w"]
        if self.policy.mode == FIXED_RADAR:
            p_rad_lo = np.full_like(lo, self.policy.value_w)
        if self.policy.mode == FIXED_COMM:
            com_sum_lo = np.full_like(lo, self.n * self.policy.value_w)
        v_max, bank_max = p.platform.speed_max_mps, p.platform.bank_angle_max_rad
        rad_max, com_max = p.radar.power_max_w, p.link.power_max_w
        com_col = (com_max - (com_max_lo if self.policy.mode != FIXED_COMM else self.policy.value_w)) / com_max
        if self.policy.mode == FIXED_COMM:
            com_col = np.minimum(com_col, (self.policy.value_w - com_max_lo) / com_max)
        c12 = (
            (self.policy.value_w - kin_lo["p_rad_min_w"]) / rad_max
            if self.policy.mode == FIXED_RADAR
            else np.zeros_like(lo)
        )
        cols = [
            (v_hi - stall_lo) / v_max,
            (v_max - v_lo) / v_max,
            (bank_max - geometry.bank_angle_rad(v_lo, x_lo, g)) / bank_max,
            (rad_max - p_rad_lo) / rad_max,
            com_col,
            c12,
        ]
        rho_min = atmosphere.density_kg_per_m3(p.atmosphere, hi, g)
        rho_max = atmosphere.density_kg_per_m3(p.atmosphere, lo, g)
        p_mot_lo = (
            energy_model.parasitic_power_w(p.platform, rho_min, v_lo)
            + energy_model.induced_power_w(p.platform, rho_max, v_hi)
        ) / p.platform.propulsive_efficiency
        p_har_hi = energy_model.harvest_power_w(p.energy, p.atmosphere, hi, g)
        surplus_hi = np.sum(self.n * (p_har_hi - p_mot_lo - p_rad_lo) - com_sum_lo, axis=-1)
        e_hi = p.energy.battery_initial_j + surplus_hi * p.mission.slot_duration_s / p.energy.discharge_efficiency
        e_hi = np.minimum(e_hi, p.energy.battery_capacity_j)
        e_col = (e_hi - p.energy.battery_reserve_j) / p.energy.battery_initial_j
        return np.concatenate(cols + [e_col[:, None]], axis=-1)

    def energy_used_j(self, sweep_altitudes_m: ArrayLike) -> NDArray:
        """E_Ini minus the least battery level, (B,): the energy a plan needs."""
        z = np.atleast_2d(np.asarray(sweep_altitudes_m, dtype=float))
        return self.params.energy.battery_initial_j - self.energy_min_j(z, self.sweep_terms(z))


def coverage_km2(params: ModelParams, sweep_altitudes_m: ArrayLike) -> float:
    """Exact covered area pi (x_M - z_M tan a2)^2 in km^2."""
    return float(geometry.coverage_exact_m2(params.radar, np.asarray(sweep_altitudes_m, dtype=float))) / 1e6


def coverage_paper_km2(params: ModelParams, sweep_altitudes_m: ArrayLike, slots_per_sweep: int) -> float:
    """The paper's area sum, eq. (13)-(16), in km^2 (reported, not optimised)."""
    return (
        float(geometry.coverage_paper_m2(params.radar, np.asarray(sweep_altitudes_m, dtype=float), slots_per_sweep))
        / 1e6
    )


def kinematic_n_range(params: ModelParams, n_cap: int) -> tuple[int, int]:
    """The N for which some altitude vector meets C6 (bank), C11, C16: (N_lo, N_hi), empty if N_lo > N_hi.

    Radii grow with every altitude, so the lowest altitudes give the slowest outer ring: N_lo is the
    least N with every limit met at z = z_min. The ring-1 stall margin omega x_1(z) - V_min(z) is
    largest at z_min as well (x_1 / V_min falls with altitude), and at z = z_min all outer rings are
    faster than ring 1 at the same stall speed, so for N in [N_lo, N_hi] the point z = z_min meets
    every constraint except possibly the energy (C14). Both ends are found by bisection on the
    haps_model kinematics (speed falls monotonically with N).
    """
    z_min = np.full((1, params.mission.num_sweeps), params.mission.altitude_min_m)

    def fast_ok(n: int) -> bool:  # speed, bank and power limits that loosen as N grows
        margins = SweepEvaluator(params, n).margins(z_min)[0]
        m = params.mission.num_sweeps
        return bool(np.all(margins[m : 5 * m] >= 0.0))

    def slow_ok(n: int) -> bool:  # the stall limit, which tightens as N grows
        margins = SweepEvaluator(params, n).margins(z_min)[0]
        return bool(np.all(margins[: params.mission.num_sweeps] >= 0.0))

    lo = _first_true(fast_ok, 1, n_cap)
    if lo is None:
        return n_cap + 1, n_cap
    if not slow_ok(lo):
        return lo, lo - 1
    hi = _last_true(slow_ok, lo, n_cap)
    return lo, hi


def _first_true(pred, lo: int, hi: int) -> int | None:
    if not pred(hi):
        return None
    while lo < hi:
        mid = (lo + hi) // 2
        if pred(mid):
            hi = mid
        else:
            lo = mid + 1
    return lo


def _last_true(pred, lo: int, hi: int) -> int:
    if pred(hi):
        return hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if pred(mid):
            lo = mid
        else:
            hi = mid
    return lo


def _quadratic_min(lo: NDArray, hi: NDArray, centre: float) -> NDArray:
    """min of (t - centre)^2 over t in [lo, hi] (elementwise)."""
    nearest = np.clip(centre, lo, hi)
    return (nearest - centre) ** 2


def _linear_quadratic_min(lo: NDArray, hi: NDArray, p: float) -> NDArray:
    """min of x^2 - 2 p x over x in [lo, hi] (vertex at x = p)."""
    x = np.clip(p, lo, hi)
    return x**2 - 2.0 * p * x
