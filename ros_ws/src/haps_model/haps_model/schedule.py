"""A full trajectory and power schedule, and its evaluation against every constraint of (P1).

``evaluate`` is the one truth that planner, simulator and tests check against: it returns, for
each constraint of (P1) (C1-C16, plus the definitions of P_Mot and P_Har and the battery
capacity), its slack per slot; with a forecast (``params.forecast``) P_Mot and P_Har are the model's times the
forecast over each slot. Inequality slacks are >= 0 when satisfied; equality slacks are
the signed residual. ``ConstraintReport.satisfied`` applies a relative tolerance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import energy as energy_model
from . import geometry, link, radar, transitions
from .params import ModelParams


@dataclass(frozen=True)
class Schedule:
    """Per-slot plan for slots n = 1..MN (arrays of length MN, index n - 1). SI units.

    ``energy_j[n-1]`` is the battery energy at the end of slot n; ``energy_initial_j`` is E_Ini.
    """

    slots_per_sweep: int
    num_sweeps: int
    slot_duration_s: float
    x_m: NDArray
    y_m: NDArray
    z_m: NDArray
    speed_mps: NDArray
    bank_rad: NDArray
    p_mot_w: NDArray
    p_rad_w: NDArray
    p_com_w: NDArray
    p_har_w: NDArray
    energy_j: NDArray
    energy_initial_j: float

    COLUMNS = ("x_m", "y_m", "z_m", "speed_mps", "bank_rad", "p_mot_w", "p_rad_w", "p_com_w", "p_har_w", "energy_j")

    @property
    def num_slots(self) -> int:
        return self.slots_per_sweep * self.num_sweeps

    @property
    def sweep_altitudes_m(self) -> NDArray:
        return self.z_m[:: self.slots_per_sweep].copy()

    @property
    def ring_radii_m(self) -> NDArray:
        return self.x_m[:: self.slots_per_sweep].copy()

    def columns(self) -> NDArray:
        """The schedule as an (MN, 10) array in COLUMNS order."""
        return np.stack([getattr(self, name) for name in self.COLUMNS], axis=-1)

    def as_dict(self) -> dict[str, list[float]]:
        return {name: getattr(self, name).tolist() for name in self.COLUMNS}

    @classmethod
    def from_columns(
        cls, values: ArrayLike, slots_per_sweep: int, num_sweeps: int, slot_duration_s: float, energy_initial_j: float
    ) -> Schedule:
        """Inverse of ``columns`` (used to decode a received plan)."""
        table = np.asarray(values, dtype=float)
        if table.shape != (slots_per_sweep * num_sweeps, len(cls.COLUMNS)):
            raise ValueError(
                f"schedule table has shape {table.shape}, expected ({slots_per_sweep * num_sweeps}, {len(cls.COLUMNS)})"
            )
        arrays = {name: table[:, i].copy() for i, name in enumerate(cls.COLUMNS)}
        return cls(slots_per_sweep, num_sweeps, slot_duration_s, energy_initial_j=energy_initial_j, **arrays)


def sweep_kinematics(params: ModelParams, sweep_altitudes_m: ArrayLike, slots_per_sweep: int) -> dict[str, NDArray]:
    """Per-sweep radius, speed, bank, stall speed, P_Mot, P_Har, D_min and least P_Rad.

    Batch-capable: altitudes of shape (..., M) give arrays of shape (..., M).
    """
    z = np.asarray(sweep_altitudes_m, dtype=float)
    radii = geometry.ring_radii_m(params.radar, z)
    speed = geometry.ring_speed_mps(radii, slots_per_sweep, params.mission.slot_duration_s)
    bank = geometry.bank_angle_rad(speed, radii, params.platform.gravity_mps2)
    g = params.platform.gravity_mps2
    return {
        "radius_m": radii,
        "speed_mps": speed,
        "bank_rad": bank,
        "stall_speed_mps": energy_model.stall_speed_mps(params.platform, params.atmosphere, z),
        "p_mot_w": energy_model.propulsion_power_w(params.platform, params.atmosphere, z, speed, bank),
        "p_har_w": energy_model.harvest_power_w(params.energy, params.atmosphere, z, g),
        "data_rate_bps": radar.raw_data_rate_bps(params.radar, z),
        "p_rad_min_w": radar.min_radar_power_w(params.radar, z, speed),
    }


def slot_positions_batch(params: ModelParams, sweep_altitudes_m: ArrayLike, slots_per_sweep: int) -> NDArray:
    """(x, y, z) for every slot, shape (..., MN, 3), for batches of altitude vectors."""
    z = np.asarray(sweep_altitudes_m, dtype=float)
    num_sweeps = z.shape[-1]
    radii = geometry.ring_radii_m(params.radar, z)
    m = geometry.sweep_of_slot(slots_per_sweep, num_sweeps)
    phi = geometry.slot_angles_rad(slots_per_sweep, num_sweeps)
    return geometry.position_on_circle_m(radii[..., m], phi, z[..., m])


def least_powers(
    params: ModelParams,
    sweep_altitudes_m: ArrayLike,
    slots_per_sweep: int,
    extra_rate_bps: ArrayLike | None = None,
) -> dict[str, NDArray]:
    """The least powers meeting C8 and C12 at given altitudes, per slot (closed forms).

    P_Rad of sweep m is the C12 minimum (constant within the sweep, C10); P_Com(n) is the C8
    minimum at the rate (1 + rate_margin) D_min and the slot's largest distance to the base station
    (``link.slot_worst_distance_m``), so C8 holds over the whole slot. Batch-capable over leading axes.
    P_Mot and P_Har are eq. (29) and (34) per slot without the forecast (``build_schedule`` applies it).

    Also returned: ``data_rate_bps`` (D_min per slot), ``com_rate_bps`` (the rate P_Com is sized for) and
    ``com_distance_m`` (the distance it is sized at).

    ``extra_rate_bps`` (per slot, broadcast against (..., M N); None = 0) is carried on top of that rate, so
    P_Com(n) is eq. (27) inverted (``link.min_comm_power_w``) at (1 + rate_margin) D_min + extra(n): the
    closed loop's drain of an on-board backlog (haps_planner.replan). No cap at P_Com^max here (C11 is the
    caller's).
    """
    z = np.asarray(sweep_altitudes_m, dtype=float)
    kin = sweep_kinematics(params, z, slots_per_sweep)
    m = geometry.sweep_of_slot(slots_per_sweep, z.shape[-1])
    positions = slot_positions_batch(params, z, slots_per_sweep)
    distance = link.slot_worst_distance_m(params.link, positions, geometry.slot_arc_rad(slots_per_sweep))
    rate = (1.0 + params.link.rate_margin) * kin["data_rate_bps"][..., m]
    if extra_rate_bps is not None:
        extra = np.asarray(extra_rate_bps, dtype=float)
        if not np.all(np.isfinite(extra) & (extra >= 0.0)):
            raise ValueError(f"extra_rate_bps: must be finite and >= 0 bit/s per slot, got {extra!r}")
        rate = rate + extra
    return {
        "p_rad_w": kin["p_rad_min_w"][..., m],
        "p_com_w": link.min_comm_power_w(params.link, rate, distance),
        "p_mot_w": kin["p_mot_w"][..., m],
        "p_har_w": kin["p_har_w"][..., m],
        "data_rate_bps": kin["data_rate_bps"][..., m],  # D_min of the slot's sweep eq. (17)
        "com_rate_bps": rate,  # the rate P_Com carries at the distance below
        "com_distance_m": distance,  # the slot's largest distance to the base station
    }


def build_schedule(
    params: ModelParams,
    sweep_altitudes_m: ArrayLike,
    slots_per_sweep: int,
    radar_power_w: ArrayLike | None = None,
    comm_power_w: ArrayLike | None = None,
) -> Schedule:
    """The schedule implied by sweep altitudes and powers, every model equation applied exactly.

    ``radar_power_w`` is per sweep (M,) and ``comm_power_w`` per slot (MN,); None takes the least
    powers of ``least_powers``. Positions, speeds, banks, P_Mot, P_Har and E follow from the model.

    With a forecast (``params.forecast``, ``haps_model.power_factors``) each slot's P_Har and P_Mot are
    eq. (34) and (29) times the forecast's mean factor over the slot's time interval on the mission timeline
    (``transitions.slot_factors``: slot starts from the altitudes through the transfer durations), and E
    follows from the scaled powers.
    """
    z = np.asarray(sweep_altitudes_m, dtype=float)
    if z.ndim != 1 or z.size != params.mission.num_sweeps:
        raise ValueError(f"sweep_altitudes_m: expected {params.mission.num_sweeps} altitudes, got shape {z.shape}")
    kin = sweep_kinematics(params, z, slots_per_sweep)
    m = geometry.sweep_of_slot(slots_per_sweep, z.size)
    least = least_powers(params, z, slots_per_sweep)
    p_rad = least["p_rad_w"] if radar_power_w is None else np.asarray(radar_power_w, dtype=float)[m]
    p_com = least["p_com_w"] if comm_power_w is None else np.asarray(comm_power_w, dtype=float)
    positions = slot_positions_batch(params, z, slots_per_sweep)
    p_har, p_mot = kin["p_har_w"][m], kin["p_mot_w"][m]
    factors = transitions.slot_factors(params, z, slots_per_sweep)
    if factors is not None:
        p_har, p_mot = p_har * factors[0], p_mot * factors[1]
    surplus = p_har - p_mot - p_rad - p_com
    energy_j = energy_model.battery_trajectory_j(params.energy, surplus, params.mission.slot_duration_s)
    return Schedule(
        slots_per_sweep=slots_per_sweep,
        num_sweeps=z.size,
        slot_duration_s=params.mission.slot_duration_s,
        x_m=positions[:, 0],
        y_m=positions[:, 1],
        z_m=positions[:, 2],
        speed_mps=kin["speed_mps"][m],
        bank_rad=kin["bank_rad"][m],
        p_mot_w=p_mot,
        p_rad_w=p_rad,
        p_com_w=p_com,
        p_har_w=p_har,
        energy_j=energy_j,
        energy_initial_j=params.energy.battery_initial_j,
    )


@dataclass
class ConstraintReport:
    """Slack per slot for every constraint; ``scale`` makes slacks relative for the tolerance."""

    slack: dict[str, NDArray] = field(default_factory=dict)
    scale: dict[str, float] = field(default_factory=dict)
    equality: set[str] = field(default_factory=set)

    def add(self, name: str, values: ArrayLike, scale: float, equality: bool = False) -> None:
        self.slack[name] = np.atleast_1d(np.asarray(values, dtype=float))
        self.scale[name] = float(scale)
        if equality:
            self.equality.add(name)

    def relative(self, name: str) -> NDArray:
        return self.slack[name] / self.scale[name]

    def violation(self, name: str) -> float:
        """Largest relative violation of one constraint (0 when satisfied)."""
        rel = self.relative(name)
        if rel.size == 0:
            return 0.0
        return float(np.max(np.abs(rel))) if name in self.equality else float(max(0.0, -np.min(rel)))

    def violated(self, rtol: float = 1e-9) -> dict[str, float]:
        return {name: v for name in self.slack if (v := self.violation(name)) > rtol}

    def satisfied(self, rtol: float = 1e-9) -> bool:
        return not self.violated(rtol)

    def worst(self) -> tuple[str, float]:
        """The most violated constraint and its relative violation (or the tightest inequality)."""
        violations = {name: self.violation(name) for name in self.slack}
        name = max(violations, key=violations.__getitem__)
        if violations[name] > 0.0:
            return name, violations[name]
        inequalities = {
            n: float(np.min(self.relative(n))) for n in self.slack if n not in self.equality and self.slack[n].size
        }
        name = min(inequalities, key=inequalities.__getitem__)
        return name, -inequalities[name]

    def summary(self) -> dict[str, dict[str, float | str | bool]]:
        """Per constraint: worst relative slack (or residual) and whether it holds at 1e-9."""
        out = {}
        for name in self.slack:
            rel = self.relative(name)
            if name in self.equality:
                value = float(np.max(np.abs(rel)))
            else:
                value = float(np.min(rel)) if rel.size else math.inf
            out[name] = {
                "kind": "eq" if name in self.equality else "ineq",
                "worst_relative": value,
                "ok": self.violation(name) <= 1e-9,
            }
        return out


def evaluate(params: ModelParams, schedule: Schedule) -> ConstraintReport:
    """Slack of every constraint of (P1) for a full schedule (see module docstring)."""
    p, s = params, schedule
    big_n, m_count = s.slots_per_sweep, s.num_sweeps
    if m_count != p.mission.num_sweeps:
        raise ValueError(f"schedule has {m_count} sweeps, parameters say {p.mission.num_sweeps}")
    starts = np.arange(m_count) * big_n
    sweep = geometry.sweep_of_slot(big_n, m_count)
    inner = np.setdiff1d(np.arange(s.num_slots), starts)  # n in B u C: slots with a predecessor in the sweep
    z_scale = p.mission.altitude_max_m
    rep = ConstraintReport()

    radii = s.x_m[starts]
    z_sweep = s.z_m[starts]
    tan_near = math.tan(p.radar.near_edge_angle_rad)
    rep.add("C1", s.x_m[0] - s.z_m[0] * math.tan(p.radar.look_angle_rad), z_scale, equality=True)
    zdot = (z_sweep[1:] - z_sweep[:-1]) * tan_near
    recursion = radii[:-1] + 2.0 * geometry.swath_half_width_m(p.radar, z_sweep[1:]) + zdot
    rep.add("C2", radii[1:] - recursion, z_scale, equality=True)
    phi = geometry.slot_angles_rad(big_n, m_count)
    on_circle = geometry.position_on_circle_m(radii[sweep], phi, 0.0)
    rep.add("C3", s.x_m - on_circle[:, 0], z_scale, equality=True)
    rep.add("C4", s.y_m - on_circle[:, 1], z_scale, equality=True)
    rep.add("C5", s.z_m[inner] - s.z_m[inner - 1], z_scale, equality=True)

    v_scale = p.platform.speed_max_mps
    g = p.platform.gravity_mps2
    turn_speed = geometry.coordinated_turn_speed_mps(radii, s.bank_rad[starts], g)
    rep.add("C6", s.speed_mps[starts] - turn_speed, v_scale, equality=True)
    revolution_speed = geometry.ring_speed_mps(radii, big_n, s.slot_duration_s)
    rep.add("C6_revolution", s.speed_mps[starts] - revolution_speed, v_scale, equality=True)
    rep.add("C6_bank_max", p.platform.bank_angle_max_rad - s.bank_rad, p.platform.bank_angle_max_rad)
    rep.add("C7", s.speed_mps[inner] - s.speed_mps[inner - 1], v_scale, equality=True)

    positions = np.stack([s.x_m, s.y_m, s.z_m], axis=-1)
    distance = link.slot_worst_distance_m(p.link, positions, geometry.slot_arc_rad(big_n))  # C8 over the whole slot
    required = radar.raw_data_rate_bps(p.radar, s.z_m)
    rep.add("C8", link.capacity_bps(p.link, s.p_com_w, distance) - required, float(np.max(required)))

    surplus = s.p_har_w - s.p_mot_w - s.p_rad_w - s.p_com_w
    previous = np.concatenate([[s.energy_initial_j], s.energy_j[:-1]])
    e_scale = p.energy.battery_initial_j
    expected = energy_model.battery_update_j(p.energy, previous, surplus, s.slot_duration_s)
    rep.add("C9", s.energy_j - expected, e_scale, equality=True)
    rep.add("C10", s.p_rad_w[inner] - s.p_rad_w[inner - 1], p.radar.power_max_w, equality=True)
    rep.add("C11_rad_min", s.p_rad_w, p.radar.power_max_w)
    rep.add("C11_rad_max", p.radar.power_max_w - s.p_rad_w, p.radar.power_max_w)
    rep.add("C11_com_min", s.p_com_w, p.link.power_max_w)
    rep.add("C11_com_max", p.link.power_max_w - s.p_com_w, p.link.power_max_w)
    rep.add("C12", radar.echo_snr(p.radar, s.p_rad_w, s.z_m, s.speed_mps) / p.radar.snr_min - 1.0, 1.0)
    rep.add("C13", s.energy_initial_j - p.energy.battery_initial_j, e_scale, equality=True)
    rep.add("C14", s.energy_j - p.energy.battery_reserve_j, e_scale)
    rep.add("E_capacity", p.energy.battery_capacity_j - s.energy_j, e_scale)
    rep.add("C15_min", s.z_m - p.mission.altitude_min_m, z_scale)
    rep.add("C15_max", p.mission.altitude_max_m - s.z_m, z_scale)
    rep.add("C16_min", s.speed_mps - energy_model.stall_speed_mps(p.platform, p.atmosphere, s.z_m), v_scale)
    rep.add("C16_max", p.platform.speed_max_mps - s.speed_mps, v_scale)

    p_mot_model = energy_model.propulsion_power_w(p.platform, p.atmosphere, s.z_m, s.speed_mps, s.bank_rad)
    p_har_model = energy_model.harvest_power_w(p.energy, p.atmosphere, s.z_m, g)
    mot_scale, har_scale = float(np.max(p_mot_model)), float(np.max(p_har_model))
    if p.forecast.active:  # the model's powers times the forecast over each slot of the schedule's timeline
        starts = transitions.slot_start_times_s(p, s)
        ends = starts + s.slot_duration_s
        p_mot_model = p_mot_model * p.forecast.propulsion_scales(starts, ends)
        p_har_model = p_har_model * p.forecast.harvest_scales(starts, ends)
    rep.add("P_Mot_eq29", s.p_mot_w - p_mot_model, mot_scale, equality=True)
    rep.add("P_Har_eq34", s.p_har_w - p_har_model, har_scale, equality=True)
    return rep
