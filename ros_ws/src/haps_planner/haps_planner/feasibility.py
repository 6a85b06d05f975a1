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
farthest from the base station, which does not depend on the altitudes.

Battery (C9 with resolution 7, capacity clipping, and the ring transfers of
``haps_model.transitions`` between the sweeps, as functions of the altitudes): a sweep whose slots
all drain lowers the level linearly (the sweep sum booked at once is exact); a sweep whose slots
all charge raises it to at most the capacity (exact too, and its lowest level is its start); only
a sweep with slots of both signs is booked slot by slot, with the closed form
E(n) = min(E_0 + A_n, E_cap + A_n - max_{j<=n} A_j) (A = cumulative steps) in chunks. So the cost
is O(B M) for sign-constant sweeps and O(B M N) only for the mixed rows, in bounded memory.

Re-planning from a flight state (``BookingStart``, docs/planner.md "Re-planning from a flight state"):
the battery is booked from the level at a known point (the end of the sweep in progress, or the start
of the committed next sweep) instead of E_Ini, C14 counts only the checkpoints after it, and the
per-sweep rows of the sweeps before it (flown, with the parameters of their time) are left out (set to
1.0): the caller checks the committed remainder exactly.

Forecast (``ModelParams.forecast``, docs/planner.md "Forecast"): each point's own timeline (sweep starts from
the transfer durations at its altitudes) gives each sweep's sum of slot factors on P_Har and P_Mot and each
transfer's factors (``haps_model.transitions.sweep_factor_sums``), so the margins are exact for the scaled
model; a sweep is booked at once only when every slot has one sign under the least and largest slot factors,
else slot by slot with each slot's factors. The box bounds use interval bounds on the timeline (the transfer
durations' bounds) and the factors' range over it (``PowerFactors.harvest_scale_range``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from haps_model import atmosphere, geometry, link
from haps_model import energy as energy_model
from haps_model.params import ModelParams
from haps_model.power_factors import overlap_s
from haps_model.schedule import sweep_kinematics
from haps_model.transitions import (
    LEG_NODE_FRACTIONS,
    LEG_NODE_WEIGHTS,
    leg_battery_change_j,
    leg_geometry,
    sweep_factor_sums,
)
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


@dataclass(frozen=True)
class BookingStart:
    """Where the battery booking starts in a re-plan from a flight state.

    Sweeps ``first_sweep``.. are booked from ``level_j``: at the start of that sweep, or (``from_transfer``)
    at the start of the transfer into it, the level at the end of sweep ``first_sweep - 1``; that transfer
    then holds ``transfer_comm_w`` (the downlink power of the last slot of the sweep before it, which the
    plan may keep from the plan in force). Per-sweep rows and C14 apply only from the booking start on.
    """

    first_sweep: int
    level_j: float
    from_transfer: bool = False
    transfer_comm_w: float | None = None

    def __post_init__(self) -> None:
        if self.from_transfer and self.first_sweep < 1:
            raise ValueError(f"BookingStart: from_transfer needs first_sweep >= 1, got {self.first_sweep!r}")
        if not math.isfinite(self.level_j):
            raise ValueError(f"BookingStart.level_j={self.level_j!r} must be finite")


@dataclass(frozen=True)
class Restriction:
    """A re-plan's restriction of (P2) at one N: per-coordinate altitude bounds (lo = hi fixes a sweep), the
    battery booking start, and the exact check of record (z -> feasible) that replaces the start-up one."""

    lower_m: NDArray
    upper_m: NDArray
    booking: BookingStart | None = None
    check: Callable[[NDArray], bool] | None = None


# Names of the margin columns, in order, for messages (m = 1..M appended for per-sweep ones).
PER_SWEEP = ("C16_min", "C16_max", "C6_bank_max", "C11_rad_max", "C11_com_max", "C12")
SCALAR = ("C14",)
CHUNK_ROWS = 4096  # rows of per-slot work at a time (bounded memory)
FORECAST = "forecast_"  # prefix of the forecast's terms in ``sweep_terms`` (``transitions.sweep_factor_sums``)


def _forecast_terms(kin: dict[str, NDArray]) -> dict[str, NDArray] | None:
    """The forecast's terms of ``sweep_terms`` without their prefix; None without a forecast."""
    if FORECAST + "harvest_sum" not in kin:
        return None
    return {key.removeprefix(FORECAST): value for key, value in kin.items() if key.startswith(FORECAST)}


class SweepEvaluator:
    """Constraint margins of (P2) for batches of sweep altitudes at one N (see module docstring)."""

    def __init__(
        self,
        params: ModelParams,
        slots_per_sweep: int,
        policy: PowerPolicy | None = None,
        transitions: bool = True,
        start: BookingStart | None = None,
    ):
        if slots_per_sweep < 1:
            raise ValueError(f"slots_per_sweep={slots_per_sweep!r} must be a positive integer")
        self.params = params
        self.n = int(slots_per_sweep)
        self.m = params.mission.num_sweeps
        self.policy = policy or PowerPolicy()
        self.transitions = bool(transitions) and self.m > 1  # book the ring transfers in C14
        if start is not None and not 0 <= start.first_sweep < self.m:
            raise ValueError(f"BookingStart.first_sweep={start.first_sweep!r} must be in 0..{self.m - 1}")
        self.start = start
        self.forecast = params.forecast.active  # the forecast's factors enter the battery (module docstring)
        fs = 0 if start is None else start.first_sweep
        # public for the SCA's restriction: sweeps before the booking start (their rows are left out) and the
        # first transfer booked
        self.unchecked_sweeps = np.arange(self.m) < fs
        leg_first = fs - 1 if (start is not None and start.from_transfer and self.transitions) else fs
        self.first_leg = leg_first
        self.num_checkpoints = (2 * (self.m - fs) - 1 + (fs - leg_first)) if self.transitions else self.m - fs
        bs = np.asarray(params.link.base_station_m, dtype=float)
        # each slot's farthest point from the base station on its arc: C8 over the whole slot
        starts = geometry.slot_angles_rad(self.n, 1)
        phi = link.farthest_arc_angles_rad(params.link, starts, geometry.slot_arc_rad(self.n))
        projection = bs[0] * np.cos(phi) + bs[1] * np.sin(phi)  # x_s cos phi_n + y_s sin phi_n
        self._proj_mean = float(np.mean(projection))
        self._proj_min = float(np.min(projection))
        self._proj_max = float(np.max(projection))
        self._proj_slots = projection
        self._proj_last = float(projection[-1])  # the downlink keeps the last slot's power on the transfer
        self._radius_map = geometry.ring_radii_m(params.radar, np.eye(self.m)).T  # x = radius_map @ z
        self._bs_xy2 = float(bs[0] ** 2 + bs[1] ** 2)
        self._bs_z = float(bs[2])
        self.outer_coeffs = geometry.outer_radius_coefficients(params.radar, self.m)
        self.names = [f"{name}[{k + 1}]" for name in PER_SWEEP for k in range(self.m)] + list(SCALAR)

    def radius_limit(self) -> tuple[NDArray, float]:
        """The constraints of (P2) that are linear in the altitudes: x_m = rows[m] . z <= limit_m.

        C16_max (V_m = omega x_m <= V_max) and C6 (tan zeta_m = omega^2 x_m / g <= tan zeta_max) both
        bound every ring radius by one constant at this N; ``rows`` (M, M) is the ring-radius map of
        C1-C2 (non-negative coefficients). The exact search bounds its boxes' objective with them.
        """
        omega = float(geometry.angular_rate_rad_s(self.n, self.params.mission.slot_duration_s))
        pl = self.params.platform
        limit = min(pl.speed_max_mps / omega, pl.gravity_mps2 * math.tan(pl.bank_angle_max_rad) / omega**2)
        return self._radius_map.copy(), float(limit)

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
        d2_last = x**2 - 2.0 * x * self._proj_last + self._bs_xy2 + dz2
        kin["p_com_least_last_w"] = link.min_comm_power_w(p.link, rate, np.sqrt(np.maximum(d2_last, 0.0)))
        kin["rate_bps"] = rate
        if self.policy.mode == FIXED_RADAR:
            kin["p_rad_w"] = np.full_like(x, self.policy.value_w)
        else:
            kin["p_rad_w"] = kin["p_rad_min_w"]
        if self.policy.mode == FIXED_COMM:
            kin["p_com_sum_w"] = np.full_like(x, self.n * self.policy.value_w)
            kin["p_com_max_w"] = np.full_like(x, self.policy.value_w)
            kin["p_com_min_w"] = np.full_like(x, self.policy.value_w)
            kin["p_com_last_w"] = np.full_like(x, self.policy.value_w)
        else:
            kin["p_com_last_w"] = kin["p_com_least_last_w"]
            kin["p_com_sum_w"] = kin["p_com_least_sum_w"]
            kin["p_com_max_w"] = kin["p_com_least_max_w"]
            kin["p_com_min_w"] = kin["p_com_least_min_w"]
        if self.forecast:  # the forecast over each sweep and transfer of this point's timeline
            kin.update({FORECAST + key: value for key, value in sweep_factor_sums(p, z, self.n).items()})
        return kin

    def leg_changes_j(self, z: NDArray, kin: dict[str, NDArray] | None = None) -> NDArray:
        """Battery change of each ring transfer, (B, M - 1) (``haps_model.transitions``)."""
        z = np.atleast_2d(np.asarray(z, dtype=float))
        kin = kin if kin is not None else self.sweep_terms(z)
        legs = leg_geometry(self.params, z, self.n)
        factors = _forecast_terms(kin)
        scales = (
            {}
            if factors is None
            else {"harvest_scale": factors["leg_harvest"], "propulsion_scale": factors["leg_propulsion"]}
        )
        return leg_battery_change_j(
            self.params,
            legs["z0"],
            legs["z1"],
            legs["speed_mps"],
            legs["duration_s"],
            self._held_transfer_comm(kin["p_com_last_w"]),
            **scales,
        )

    def _held_transfer_comm(self, p_com_last: NDArray) -> NDArray:
        """Each transfer's P_Com (..., M - 1); the transfer into the booking start's sweep held if asked."""
        p_com = p_com_last[..., :-1]
        if self.start is not None and self.start.from_transfer and self.start.transfer_comm_w is not None:
            p_com = p_com.copy()
            p_com[..., self.start.first_sweep - 1] = self.start.transfer_comm_w
        return p_com

    def energy_min_j(self, z: NDArray, kin: dict[str, NDArray]) -> NDArray:
        """Least battery level over the mission (slot ends and transfer ends), (B,)."""
        return np.min(self.energy_levels_j(z, kin), axis=1)

    def energy_levels_j(self, z: NDArray, kin: dict[str, NDArray]) -> NDArray:
        """Battery levels at the checkpoints, (B, 2 M - 1): each sweep's lowest level (its end when it
        drains), and each transfer's end; their minimum is the mission's lowest level."""
        p, e = self.params, self.params.energy
        dt = p.mission.slot_duration_s
        fac = _forecast_terms(kin)
        if fac is None:
            base = kin["p_har_w"] - kin["p_mot_w"] - kin["p_rad_w"]  # (B, M): every slot of the sweep but P_Com
            sweep_sum = self.n * base - kin["p_com_sum_w"]
            drains = base - kin["p_com_min_w"] <= 0.0  # every slot of the sweep drains
            charges = base - kin["p_com_max_w"] >= 0.0  # every slot charges
        else:  # the slots' factors: their sums for the sweep, their least and largest for the signs
            p_har, p_mot, p_rad = kin["p_har_w"], kin["p_mot_w"], kin["p_rad_w"]
            base = np.zeros_like(p_har)  # unused: a mixed sweep recomputes its slots with their factors
            sweep_sum = fac["harvest_sum"] * p_har - fac["propulsion_sum"] * p_mot - self.n * p_rad - kin["p_com_sum_w"]
            drains = fac["harvest_max"] * p_har - fac["propulsion_min"] * p_mot - p_rad - kin["p_com_min_w"] <= 0.0
            charges = fac["harvest_min"] * p_har - fac["propulsion_max"] * p_mot - p_rad - kin["p_com_max_w"] >= 0.0
        legs = self.leg_changes_j(z, kin) if self.transitions else None
        checkpoints = []
        if self.start is None:
            level = np.full(z.shape[0], e.battery_initial_j)
            first = 0
        else:  # a re-plan from a flight state: from the known level, checkpoints after it only
            level = np.full(z.shape[0], self.start.level_j)
            first = self.start.first_sweep
            if legs is not None and self.first_leg < first:
                level = np.minimum(e.battery_capacity_j, level + legs[:, first - 1])
                checkpoints.append(level)
        for m in range(first, self.m):
            end = np.where(
                drains[:, m],
                level + sweep_sum[:, m] * dt / e.discharge_efficiency,
                np.minimum(e.battery_capacity_j, level + e.charge_efficiency * sweep_sum[:, m] * dt),
            )
            low = np.minimum(level, end)  # a sweep of one sign is monotone
            mixed = np.flatnonzero(~drains[:, m] & ~charges[:, m])
            if mixed.size:
                end[mixed], low[mixed] = self._mixed_sweep(z[mixed], m, base[mixed, m], level[mixed])
            level = end
            checkpoints.append(low)
            if legs is not None and m < self.m - 1:
                level = np.minimum(e.battery_capacity_j, level + legs[:, m])
                checkpoints.append(level)
        return np.stack(checkpoints, axis=1)

    def smooth_margins(self, sweep_altitudes_m: ArrayLike) -> NDArray:
        """``margins`` with C14 split into one column per checkpoint (``energy_levels_j``), for local solvers."""
        z = np.atleast_2d(np.asarray(sweep_altitudes_m, dtype=float))
        e = self.params.energy
        levels = self.energy_levels_j(z, self.sweep_terms(z))
        return np.concatenate([self.margins(z)[:, :-1], (levels - e.battery_reserve_j) / e.battery_initial_j], axis=1)

    def slot_comm_powers_w(self, z: NDArray, kin: dict[str, NDArray], m: int) -> NDArray:
        """P_Com of every slot of sweep m, (B, N), for altitudes z (B, M) and their ``sweep_terms``."""
        if self.policy.mode == FIXED_COMM:
            return np.full((z.shape[0], self.n), self.policy.value_w)
        x = kin["radius_m"][:, m, None]
        d2 = x**2 - 2.0 * x * self._proj_slots + self._bs_xy2 + (z[:, m, None] - self._bs_z) ** 2
        return link.min_comm_power_w(self.params.link, kin["rate_bps"][:, m, None], np.sqrt(d2))

    def _mixed_sweep(self, z: NDArray, m: int, base: NDArray, start: NDArray) -> tuple[NDArray, NDArray]:
        """End and lowest level of sweep m booked slot by slot: E(n) = min(E_0 + A_n, E_cap + A_n - max A_j)."""
        e = self.params.energy
        end, low = np.empty(len(z)), np.empty(len(z))
        for lo in range(0, len(z), CHUNK_ROWS):
            rows = slice(lo, lo + CHUNK_ROWS)
            zc = z[rows]
            kc = self.sweep_terms(zc)
            if self.forecast:  # every slot with its own factors on this point's timeline
                f, dt = self.params.forecast, self.params.mission.slot_duration_s
                t0 = kc[FORECAST + "sweep_start_s"][:, m, None] + dt * np.arange(self.n)
                own = (
                    f.harvest_scales(t0, t0 + dt) * kc["p_har_w"][:, m, None]
                    - f.propulsion_scales(t0, t0 + dt) * kc["p_mot_w"][:, m, None]
                    - kc["p_rad_w"][:, m, None]
                )
                surplus = own - self.slot_comm_powers_w(zc, kc, m)
            else:
                surplus = base[rows, None] - self.slot_comm_powers_w(zc, kc, m)
            steps = np.cumsum(energy_model.battery_step_j(e, surplus, self.params.mission.slot_duration_s), axis=1)
            levels = np.minimum(
                start[rows, None] + steps, e.battery_capacity_j + steps - np.maximum.accumulate(steps, axis=1)
            )
            end[rows], low[rows] = levels[:, -1], np.min(levels, axis=1)
        return end, low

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
        return np.concatenate(self._mask_unchecked(cols) + [e_col[:, None]], axis=-1)

    def _mask_unchecked(self, cols: list[NDArray]) -> list[NDArray]:
        """Per-sweep columns of the sweeps before a booking start set to 1.0 (left out, see module docstring)."""
        if not np.any(self.unchecked_sweeps):
            return cols
        return [np.where(self.unchecked_sweeps, 1.0, col) for col in cols]

    # ---- rigorous bounds over boxes ------------------------------------------------------------
    def margin_upper_bounds(self, lo_m: ArrayLike, hi_m: ArrayLike) -> NDArray:
        """Upper bounds of every margin over each box [lo, hi] of altitudes, shape (B, 6 M + 1).

        Rigorous by monotonicity (interval arithmetic on the model's terms): every ring radius x_m
        grows with every altitude (C1, C2 have positive coefficients), so V_m = omega x_m and the
        bank angle atan(omega^2 x_m / g) are smallest at the low corner and largest at the high
        one; density falls and stall speed, harvest, D_min and z^3 V rise with altitude; the
        squared distance to the base station is a convex quadratic in x and in z, bounded below
        on an interval by its vertex or an end point; P_Mot >= (parasitic(rho_min, V_lo) +
        induced(rho_max, V_hi)) / (cos^2(zeta_lo) eta_p eta_e) (the bank grows with the radius);
        the least battery level is bounded through the exact, monotone battery recursion
        (``_energy_upper``). If a bound is < 0 no point of the box is feasible. At a point
        (lo = hi) every bound equals the margin, so the bounds tighten as the boxes shrink.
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
        bank_lo = geometry.bank_angle_rad(v_lo, x_lo, g)  # the bank grows with the radius (tan = omega^2 x / g)
        p_mot_lo = (
            energy_model.parasitic_power_w(p.platform, rho_min, v_lo)
            + energy_model.induced_power_w(p.platform, rho_max, v_hi)
        ) / (np.cos(bank_lo) ** 2 * p.platform.propulsive_efficiency)
        p_har_hi = energy_model.harvest_power_w(p.energy, p.atmosphere, hi, g)
        timing = self._timing_bounds(lo, hi, kin_lo, kin_hi) if self.forecast else None
        if timing is not None:  # the sweep's mean slot factors bounded over the box's timeline
            p_har_hi = p_har_hi * timing["sweep_harvest_hi"]
            p_mot_lo = p_mot_lo * timing["sweep_propulsion_lo"]
        mean_surplus_hi = p_har_hi - p_mot_lo - p_rad_lo - com_sum_lo / self.n  # per slot, sweep mean
        com_last_lo = self._com_last_lower(lo, hi, x_lo, x_hi, rate_lo, dz2_min)
        e_hi = self._energy_upper(lo, hi, kin_lo, kin_hi, mean_surplus_hi, com_last_lo, timing)
        e_col = (e_hi - p.energy.battery_reserve_j) / p.energy.battery_initial_j
        return np.concatenate(self._mask_unchecked(cols) + [e_col[:, None]], axis=-1)

    def _com_last_lower(
        self, lo: NDArray, hi: NDArray, x_lo: NDArray, x_hi: NDArray, rate_lo: NDArray, dz2_min: NDArray
    ) -> NDArray:
        """Lower bound of each sweep's last-slot P_Com (kept on the following transfer) over the boxes."""
        if self.policy.mode == FIXED_COMM:
            return np.full_like(lo, self.policy.value_w)
        d2 = _linear_quadratic_min(x_lo, x_hi, self._proj_last) + self._bs_xy2 + dz2_min
        least = link.min_comm_power_w(self.params.link, rate_lo, np.sqrt(np.maximum(d2, 0.0)))
        if self.start is not None and self.start.from_transfer and self.start.transfer_comm_w is not None:
            least = least.copy()
            least[..., self.start.first_sweep - 1] = self.start.transfer_comm_w
        return least

    def _energy_upper(
        self,
        lo: NDArray,
        hi: NDArray,
        kin_lo: dict[str, NDArray],
        kin_hi: dict[str, NDArray],
        mean_surplus_hi: NDArray,
        com_last_lo: NDArray,
        timing: dict[str, NDArray] | None = None,
    ) -> NDArray:
        """Upper bound of the least battery level over each box, through the exact (monotone) recursion.

        A sweep changes the level by sum_n step(s_n) <= N step(mean s_n) <= N step(mean surplus bound)
        (step is increasing and concave, Jensen), then clipped at E_cap; its lowest level is at most
        min(start, end). A transfer's change is bounded node by node of its quadrature.
        """
        e = self.params.energy
        dt = self.params.mission.slot_duration_s
        sweep_hi = self.n * energy_model.battery_step_j(e, mean_surplus_hi, dt)
        legs_hi = self._leg_upper(lo, hi, kin_lo, kin_hi, com_last_lo, timing) if self.transitions else None
        if self.start is None:
            level = np.full(lo.shape[0], e.battery_initial_j)
            lowest, first = level.copy(), 0
        else:  # from the booking start's level; only later checkpoints count
            level = np.full(lo.shape[0], self.start.level_j)
            lowest, first = np.full(lo.shape[0], np.inf), self.start.first_sweep
            if legs_hi is not None and self.first_leg < first:
                level = np.minimum(e.battery_capacity_j, level + legs_hi[:, first - 1])
                lowest = np.minimum(lowest, level)
        for m in range(first, self.m):
            level = np.minimum(e.battery_capacity_j, level + sweep_hi[:, m])
            lowest = np.minimum(lowest, level)
            if legs_hi is not None and m < self.m - 1:
                level = np.minimum(e.battery_capacity_j, level + legs_hi[:, m])
                lowest = np.minimum(lowest, level)
        return lowest

    def _leg_upper(
        self,
        lo: NDArray,
        hi: NDArray,
        kin_lo: dict[str, NDArray],
        kin_hi: dict[str, NDArray],
        com_lo: NDArray,
        timing: dict[str, NDArray] | None = None,
    ) -> NDArray:
        """Upper bound of each transfer's battery change over the boxes, (B, M - 1).

        Every quadrature node's altitude (1 - t) z_m + t z_{m+1}, the speed max(V_m, V_{m+1}) and the
        length grow or shrink monotonically with the end altitudes, so each node's C9 rate is bounded
        as in the sweeps; the change is duration x weighted rate, bounded with the duration's bounds.
        """
        p, g = self.params, self.params.platform.gravity_mps2
        t = LEG_NODE_FRACTIONS
        node_lo = (1.0 - t) * lo[:, :-1, None] + t * lo[:, 1:, None]
        node_hi = (1.0 - t) * hi[:, :-1, None] + t * hi[:, 1:, None]
        v_lo = np.maximum(kin_lo["speed_mps"][:, :-1], kin_lo["speed_mps"][:, 1:])[..., None]
        v_hi = np.maximum(kin_hi["speed_mps"][:, :-1], kin_hi["speed_mps"][:, 1:])[..., None]
        p_mot_lo = (
            energy_model.parasitic_power_w(p.platform, atmosphere.density_kg_per_m3(p.atmosphere, node_hi, g), v_lo)
            + energy_model.induced_power_w(p.platform, atmosphere.density_kg_per_m3(p.atmosphere, node_lo, g), v_hi)
        ) / p.platform.propulsive_efficiency
        p_har_hi = energy_model.harvest_power_w(p.energy, p.atmosphere, node_hi, g)
        if timing is not None:  # the transfer's factors bounded over the box's timeline
            p_har_hi = p_har_hi * timing["leg_harvest_hi"][..., None]
            p_mot_lo = p_mot_lo * timing["leg_propulsion_lo"][..., None]
        rate_hi = energy_model.battery_step_j(p.energy, p_har_hi - p_mot_lo - com_lo[:, :-1, None], 1.0)
        mean_rate_hi = rate_hi @ LEG_NODE_WEIGHTS
        duration_lo, duration_hi = self._leg_duration_bounds(lo, hi, kin_lo, kin_hi)
        return np.where(mean_rate_hi > 0.0, duration_hi, duration_lo) * mean_rate_hi

    def _leg_duration_bounds(
        self, lo: NDArray, hi: NDArray, kin_lo: dict[str, NDArray], kin_hi: dict[str, NDArray]
    ) -> tuple[NDArray, NDArray]:
        """Least and largest duration of every transfer over the boxes, (B, M - 1): length over speed, the
        length's bounds from the end points' (radius, altitude) intervals, the speed max(V_m, V_{m+1})."""
        v_lo = np.maximum(kin_lo["speed_mps"][:, :-1], kin_lo["speed_mps"][:, 1:])
        v_hi = np.maximum(kin_hi["speed_mps"][:, :-1], kin_hi["speed_mps"][:, 1:])
        dx = self._radius_map[1:] - self._radius_map[:-1]  # (M - 1, M): x_{m+1} - x_m = dx @ z
        dx_lo = lo @ np.maximum(dx, 0.0).T + hi @ np.minimum(dx, 0.0).T
        dx_hi = hi @ np.maximum(dx, 0.0).T + lo @ np.minimum(dx, 0.0).T
        dz_lo, dz_hi = lo[:, 1:] - hi[:, :-1], hi[:, 1:] - lo[:, :-1]
        length_lo = np.hypot(_abs_min(dx_lo, dx_hi), _abs_min(dz_lo, dz_hi))
        length_hi = np.hypot(np.maximum(np.abs(dx_lo), np.abs(dx_hi)), np.maximum(np.abs(dz_lo), np.abs(dz_hi)))
        return length_lo / v_hi, length_hi / v_lo

    def _timing_bounds(
        self, lo: NDArray, hi: NDArray, kin_lo: dict[str, NDArray], kin_hi: dict[str, NDArray]
    ) -> dict[str, NDArray]:
        """Bounds of the forecast's factors over the boxes' timelines: every sweep's start lies between the
        cumulative least and largest transfer durations before it, so its mean slot factor lies in the
        factor's range over those starts (``PowerFactors.*_scale_range``); a transfer's factor is bounded by
        the window [least start, largest start + largest duration): 1 where the fault misses it, the fault's
        factor where the fault covers it, else between 1 and the factor."""
        p, f = self.params, self.params.forecast
        mission, n = p.mission, self.n
        sweep_len = n * mission.slot_duration_s
        base = mission.start_time_s + np.arange(self.m) * sweep_len
        if self.m > 1:
            d_lo, d_hi = self._leg_duration_bounds(lo, hi, kin_lo, kin_hi)
        else:
            d_lo = d_hi = np.zeros((lo.shape[0], 0))
        zeros = np.zeros((lo.shape[0], 1))
        t_lo = base + np.concatenate([zeros, np.cumsum(d_lo, axis=1)], axis=1)
        t_hi = base + np.concatenate([zeros, np.cumsum(d_hi, axis=1)], axis=1)
        out = {
            "sweep_harvest_hi": f.harvest_scale_range(t_lo, t_hi, sweep_len)[1],
            "sweep_propulsion_lo": f.propulsion_scale_range(t_lo, t_hi, sweep_len)[0],
        }
        a, b = t_lo[:, :-1] + sweep_len, t_hi[:, :-1] + sweep_len + d_hi  # every transfer's window
        for key, factor, window, pick in (
            ("leg_harvest_hi", f.harvest_factor, f.harvest_window_s, max),
            ("leg_propulsion_lo", f.propulsion_factor, f.propulsion_window_s, min),
        ):
            ov = overlap_s(*window, a, b)
            edge = np.where(ov >= b - a, factor, pick(1.0, factor))
            out[key] = np.where(ov > 0.0, edge, 1.0)
        return out

    def energy_used_j(self, sweep_altitudes_m: ArrayLike) -> NDArray:
        """E_Ini minus the least battery level, (B,): the energy a plan needs (with a booking start the
        lowest level counted is after it, so E_Ini - energy_used is still the lowest level)."""
        z = np.atleast_2d(np.asarray(sweep_altitudes_m, dtype=float))
        return self.params.energy.battery_initial_j - self.energy_min_j(z, self.sweep_terms(z))


def grid_samples(num_sweeps: int, wanted: int, max_points: int = 20_000) -> int:
    """Samples per axis of an M-dimensional altitude grid: ``wanted``, fewer if the grid would exceed
    ``max_points`` (a full grid is exponential in M), never below 3."""
    return max(3, min(wanted, int(math.floor(max_points ** (1.0 / num_sweeps) + 1e-9))))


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


def _abs_min(lo: NDArray, hi: NDArray) -> NDArray:
    """min of |t| over t in [lo, hi] (elementwise)."""
    return np.where((lo <= 0.0) & (hi >= 0.0), 0.0, np.minimum(np.abs(lo), np.abs(hi)))


def _quadratic_min(lo: NDArray, hi: NDArray, centre: float) -> NDArray:
    """min of (t - centre)^2 over t in [lo, hi] (elementwise)."""
    nearest = np.clip(centre, lo, hi)
    return (nearest - centre) ** 2


def _linear_quadratic_min(lo: NDArray, hi: NDArray, p: float) -> NDArray:
    """min of x^2 - 2 p x over x in [lo, hi] (vertex at x = p)."""
    x = np.clip(p, lo, hi)
    return x**2 - 2.0 * p * x
