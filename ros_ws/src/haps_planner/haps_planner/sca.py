"""SCA for (P5) at fixed N and for (P7), in cvxpy with Clarabel, built once per N (DPP).

Each (P5) iteration solves a convex *restriction* of (P2) around the current altitudes z^k: every
non-convex constraint is replaced by a convex one whose feasible set lies inside the original
one and touches it at z^k (docs/planner.md gives each bound and why it holds):

* C8 (paper eq. 52-59): h_i = g1 g_i with g1 = 2^{(1+mu) D_min(z)/B_c} - 1 and g_i the squared
  coordinate offsets to the base station (at the point of the slot's arc farthest from it, so that C8
  holds over the whole slot), written as h_i = 1/2 (s g1 + g_i/s)^2 - 1/2 ((s g1)^2 + (g_i/s)^2) with slacks
  p, q, r >= s g1 + g_i/s; the concave part is replaced by its tangent
  (a convex function lies above its tangent). s > 0 is a balancing scale (g1 g_i = (s g1)(g_i/s)):
  without it the two squares differ by 6 orders of magnitude and the difference drowns in round-off.
* C9 (eq. 63-69): P_Mot = h4 + h5 with the paper's g5..g8, the bank factor 1/cos^2 zeta = 1 +
  (omega V / g)^2 of resolution 3 folded into g6 and g8, the same DC form with slacks t, u. 1/rho
  (g7) is replaced by exp(tangent of ln(1/rho)), an upper bound because ln(1/rho) is concave in z.
  The battery update with charge/discharge efficiencies and capacity is written as
  E(n) <= E(n-1) + Delta min(eta_b P_Re, P_Re / eta_c), E(n) <= E_cap: a relaxation of the
  equality whose least E is attained by the exact update, so the exact battery is never lower.
* P_Har (eq. 34) is concave in z: P_Har <= tangent of I0 A eta exp(-a w) at w^k with w >= p(z).
* C12 (eq. 23): P_Rad >= k z^3 V. The paper's first two 2x2 matrices are valid SOC forms of
  phi >= z^2 and psi >= phi^2 / z (so psi >= z^3); the third is not an LMI and is replaced by the
  AM-GM bound psi V <= (lam psi^2 + V^2 / lam) / 2, lam = V^k / psi^k, which holds for every lam > 0.
* C16 stall: V_min(z) <= V is convex, but V_min ~ rho^{-1/2} is written through the tangent of its
  concave logarithm (an over-estimate), which keeps the problem in exponential cones.

Resolution 3 fixes V_m = omega x_m and the bank from C6, so the decision is the M altitudes plus
powers, energies and slacks; P_Rad is one variable per sweep (C10, docs/model.md deviation 8).

Re-planning from a flight state (``haps_planner.replan``): per-coordinate altitude bounds (a fixed
coordinate, lo = hi, is an equality), the per-sweep rows of the fixed sweeps left out (constants the
caller checks exactly), and the battery booked from a ``feasibility.BookingStart`` instead of E_Ini; the
exact check of record is then the caller's (``check``), which books the battery from the state.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
from haps_model import atmosphere as atm
from haps_model import energy as em
from haps_model import geometry, link, radar
from haps_model.params import ModelParams
from haps_model.schedule import build_schedule, evaluate
from haps_model.transitions import mission_battery_j, sweep_factor_sums
from numpy.typing import NDArray

from .feasibility import (
    FIXED_COMM,
    FIXED_RADAR,
    BookingStart,
    PowerPolicy,
    Restriction,
    SweepEvaluator,
    coverage_km2,
    grid_samples,
)

ZU = 1.0e4  # length unit of the convex programs (10 km): keeps z^3, z^6 and the slacks near 1
KPA = 1.0e3  # pressure unit (kPa)
MJ = 1.0e6  # energy unit


class ModelTerms:
    """Structure constants of the paper's equations, read off haps_model (not re-derived by hand).

    Every function of haps_model that the convex program needs in closed form has a known shape
    (a power or exponential of an affine function of z); the constants of that shape are obtained
    by evaluating haps_model, and ``check`` confirms the shapes reproduce haps_model to 1e-9.
    """

    def __init__(self, params: ModelParams):
        p = params
        self.params = p
        a, pl = p.atmosphere, p.platform
        g = pl.gravity_mps2
        self.h1 = a.base_altitude_m
        self.lapse_per_k = a.lapse_rate_k_per_m / a.base_temperature_k  # d tau / dz, tau = T / T_b
        z_ref = np.array([a.top_altitude_m])
        rho_b = float(atm.density_kg_per_m3(a, np.array([self.h1]), g)[0])
        p_b = float(atm.pressure_pa(a, np.array([self.h1]), g)[0])
        self.rho_b, self.p_b = rho_b, p_b
        rho_t = float(atm.density_kg_per_m3(a, z_ref, g)[0])
        p_t = float(atm.pressure_pa(a, z_ref, g)[0])
        if self.lapse_per_k != 0.0:  # rho = rho_b tau^-n_rho, p = p_b tau^-n_p
            ln_tau = math.log(float(atm.temperature_k(a, z_ref)[0]) / a.base_temperature_k)
            self.n_rho = -math.log(rho_t / rho_b) / ln_tau
            self.n_p = -math.log(p_t / p_b) / ln_tau
        else:  # isothermal: rho = rho_b exp(-(z - H1) / H)
            self.scale_height_m = -(z_ref[0] - self.h1) / math.log(rho_t / rho_b)
        # P_Mot(z, V, 0) = rho A V^3 + B / (rho V): eq. 29's two drag terms at rho = V = 1, over eta_p eta_e
        z0 = np.array([self.h1])
        self.mot_cubic = float(em.parasitic_power_w(pl, 1.0, 1.0)) / pl.propulsive_efficiency
        self.mot_inverse = float(em.induced_power_w(pl, 1.0, 1.0)) / pl.propulsive_efficiency
        # P_Har = C exp(-k p(z)) (eq. 34-35)
        h_b = float(em.harvest_power_w(p.energy, a, z0, g)[0])
        h_t = float(em.harvest_power_w(p.energy, a, z_ref, g)[0])
        self.har_k = math.log(h_t / h_b) / (p_b - p_t)
        self.har_c = h_b * math.exp(self.har_k * p_b)
        # Stall speed V_min = V_b (rho_b / rho)^(1/2) (C16)
        self.stall_b = float(em.stall_speed_mps(pl, a, z0)[0])
        # D_min affine in z (eq. 17); C8 rate with the margin
        d1 = float(radar.raw_data_rate_bps(p.radar, np.array([0.0]))[0])
        d2 = float(radar.raw_data_rate_bps(p.radar, np.array([ZU]))[0])
        factor = (1.0 + p.link.rate_margin) / p.link.bandwidth_hz
        self.rate_intercept = factor * d1  # (1+mu) D_min / B_c at z = 0
        self.rate_slope = factor * (d2 - d1)  # per length unit ZU
        # sigma^2 / rho_0: least P_Com at spectral efficiency 1 and d = 1 m (eq. 27 inverted)
        self.com_coeff = float(link.min_comm_power_w(p.link, np.array([p.link.bandwidth_hz]), np.array([1.0]))[0])
        # least P_Rad = kr z^3 V (eq. 23 inverted)
        self.rad_coeff = float(radar.min_radar_power_w(p.radar, np.array([1.0]), np.array([1.0]))[0])
        m = p.mission.num_sweeps
        self.radius_map = geometry.ring_radii_m(p.radar, np.eye(m)).T  # x = radius_map @ z (linear)
        self.outer = geometry.outer_radius_coefficients(p.radar, m)
        self.check()

    # numpy forms (z in metres)
    def tau(self, z_m: NDArray) -> NDArray:
        return 1.0 + self.lapse_per_k * (np.asarray(z_m, dtype=float) - self.h1)

    def ln_rho(self, z_m: NDArray) -> NDArray:
        if self.lapse_per_k != 0.0:
            return math.log(self.rho_b) - self.n_rho * np.log(self.tau(z_m))
        return math.log(self.rho_b) - (np.asarray(z_m, dtype=float) - self.h1) / self.scale_height_m

    def dln_rho_dz(self, z_m: NDArray) -> NDArray:
        """d ln rho / dz (per metre)."""
        if self.lapse_per_k != 0.0:
            return -self.n_rho * self.lapse_per_k / self.tau(z_m)
        return np.full_like(np.asarray(z_m, dtype=float), -1.0 / self.scale_height_m)

    def pressure(self, z_m: NDArray) -> NDArray:
        if self.lapse_per_k != 0.0:
            return self.p_b * self.tau(z_m) ** (-self.n_p)
        return self.p_b * np.exp(-(np.asarray(z_m, dtype=float) - self.h1) / self.scale_height_m)

    # cvxpy forms (z in units of ZU)
    def rho_expr(self, z_u: cp.Expression) -> cp.Expression:
        """rho(z), convex: rho_b exp(-n ln tau) (exp of a convex function)."""
        if self.lapse_per_k != 0.0:
            tau = 1.0 + self.lapse_per_k * (ZU * z_u - self.h1)
            return self.rho_b * cp.exp(-self.n_rho * cp.log(tau))
        return self.rho_b * cp.exp(-(ZU * z_u - self.h1) / self.scale_height_m)

    def pressure_kpa_expr(self, z_u: cp.Expression) -> cp.Expression:
        if self.lapse_per_k != 0.0:
            tau = 1.0 + self.lapse_per_k * (ZU * z_u - self.h1)
            return (self.p_b / KPA) * cp.exp(-self.n_p * cp.log(tau))
        return (self.p_b / KPA) * cp.exp(-(ZU * z_u - self.h1) / self.scale_height_m)

    def check(self) -> None:
        """The closed shapes must reproduce haps_model; a failure means a model change this code misses."""
        p = self.params
        a, pl, g = p.atmosphere, p.platform, p.platform.gravity_mps2
        z = np.linspace(p.mission.altitude_min_m, p.mission.altitude_max_m, 7)
        v = np.linspace(15.0, 80.0, 7)
        pairs = {
            "density": (np.exp(self.ln_rho(z)), atm.density_kg_per_m3(a, z, g)),
            "pressure": (self.pressure(z), atm.pressure_pa(a, z, g)),
            "P_Mot": (
                np.exp(self.ln_rho(z)) * self.mot_cubic * v**3 + self.mot_inverse / (np.exp(self.ln_rho(z)) * v),
                em.propulsion_power_w(pl, a, z, v, 0.0),
            ),
            "P_Har": (self.har_c * np.exp(-self.har_k * self.pressure(z)), em.harvest_power_w(p.energy, a, z, g)),
            "V_min": (
                self.stall_b * np.exp(0.5 * (math.log(self.rho_b) - self.ln_rho(z))),
                em.stall_speed_mps(pl, a, z),
            ),
        }
        for name, (mine, ref) in pairs.items():
            err = float(np.max(np.abs(mine / ref - 1.0)))
            if err > 1e-9:
                raise RuntimeError(f"planner model shape for {name} departs from haps_model by {err:.2e}")


@dataclass(frozen=True)
class ScaSettings:
    max_iterations: int = 40
    rel_tol: float = 1.0e-6  # stop at relative objective change <= rel_tol (paper's delta_2)
    margin_rel: float = 1.0e-6  # conservative margin on C14/C16/C6/C11 against solver round-off
    solver: str = "CLARABEL"
    canon_backend: str = "SCIPY"  # cvxpy 1.9's default COO backend fails on this problem's parameter products


@dataclass
class ScaResult:
    slots_per_sweep: int
    feasible: bool
    altitudes_m: NDArray | None = None
    coverage_km2: float = 0.0
    history_km2: list[float] = field(default_factory=list)  # exact coverage at the start and after each iteration
    iterations: int = 0
    status: str = ""
    solve_time_s: float = 0.0
    steps: list[str] = field(default_factory=list)  # how each iterate was found: optimal, direction, local

    @property
    def recovered_steps(self) -> int:
        """Iterates found by a recovery (a reduced-accuracy direction or the SLSQP fallback)."""
        return sum(1 for how in self.steps if how != "optimal")


class _Quadratic:
    """a x^2 + b x + c (a >= 0), a convex function of one affine expression; numpy and cvxpy forms."""

    def __init__(self, a: float, b: float, c: float):
        self.a, self.b, self.c = float(a), float(b), float(c)

    def value(self, x: NDArray) -> NDArray:
        return self.a * x**2 + self.b * x + self.c

    def slope(self, x: NDArray) -> NDArray:
        return 2.0 * self.a * x + self.b

    def expr(self, x: cp.Expression) -> cp.Expression:
        if self.a <= 1e-12:
            return self.b * x + self.c
        shift = self.b / (2.0 * self.a)
        return self.a * cp.square(x + shift) + max(self.c - self.a * shift**2, 0.0)


_CORNERS = ((1.0, 1.0), (1.0, -1.0), (-1.0, 1.0), (-1.0, -1.0))


class P5Problem:
    """(P5) at one N, built once with cvxpy Parameters holding the linearisation point (DPP).

    Resolution 3 collapses the per-slot structure: within sweep m every quantity but the link
    distance is constant, and the least P_Com(n) is g1(z_m) d^2(n) sigma^2 / rho_0. So C8 is
    written for the sweep's sum over its slots (energy) and for its worst slot (C11), each with the
    paper's DC form g1 * S = 1/2 (s g1 + S/s)^2 - 1/2 ((s g1)^2 + (S/s)^2), S = sum of squared offsets
    (p, q, r slacks for the x, y, z offsets), and the battery is booked per sweep. The per-sweep
    battery row E_m <= E_{m-1} + Delta min(eta_b S_m, S_m / eta_c) is exact when no slot of the
    sweep charges, which holds on the whole box when (P6) gives min(P_Mot - P_Har) > 0; otherwise the
    exact check of every iterate is the guard.
    """

    def __init__(
        self,
        params: ModelParams,
        slots_per_sweep: int,
        policy: PowerPolicy | None = None,
        settings: ScaSettings = ScaSettings(),
        terms: ModelTerms | None = None,
        transitions: bool = True,
        lower_m: NDArray | None = None,
        upper_m: NDArray | None = None,
        booking: BookingStart | None = None,
    ):
        from .exact import altitude_bounds

        self.params, self.n, self.settings = params, int(slots_per_sweep), settings
        self.policy = policy or PowerPolicy()
        self.terms = terms or ModelTerms(params)
        self.transitions = transitions and params.mission.num_sweeps > 1
        self.restricted = lower_m is not None or upper_m is not None or booking is not None
        self.lower_m, self.upper_m = altitude_bounds(params, lower_m, upper_m)
        self.booking = booking
        self.evaluator = SweepEvaluator(params, self.n, self.policy, transitions=self.transitions, start=booking)
        self.leg_curvature = self._leg_curvature() if self.transitions else None
        self.last_status = ""
        self._build()

    def _leg_curvature(self, samples: int = 48, step_m: float = 25.0, safety: float = 2.0) -> NDArray:
        """Per transfer, an estimate of the largest downward curvature of its battery change (J per ZU^2).

        The largest eigenvalue of minus the finite-difference Hessian over random points of the
        altitude box, times ``safety``. The minorant in the restriction uses it; an iterate whose
        exact check fails doubles it (``solve_step``), so an underestimate costs a retry, never a
        wrong plan.
        """
        mission, m = self.params.mission, self.params.mission.num_sweeps
        rng = np.random.default_rng(12345)
        lo, hi = mission.altitude_min_m + 2 * step_m, mission.altitude_max_m - 2 * step_m  # (i, i) shifts are 2 steps
        points = rng.uniform(lo, hi, size=(samples, m))
        eye = np.eye(m) * step_m
        shifts = np.array([si * eye[i] + sj * eye[j] for i in range(m) for j in range(m) for si, sj in _CORNERS])
        values = self.evaluator.leg_changes_j((points[:, None, :] + shifts[None]).reshape(-1, m))
        values = values.reshape(samples, m, m, 4, m - 1)
        hessian = (values[..., 0, :] - values[..., 1, :] - values[..., 2, :] + values[..., 3, :]) / (4 * step_m**2)
        hessian = np.moveaxis(hessian, -1, 1)  # (samples, legs, M, M)
        hessian = 0.5 * (hessian + np.swapaxes(hessian, -1, -2))
        down = np.max(np.linalg.eigvalsh(-hessian)[..., -1], axis=0)
        return safety * np.maximum(down, 0.0) * ZU**2 + 1e-3

    def _offset_quadratics(self) -> dict[str, tuple[_Quadratic, str]]:
        """Sum over a sweep's slots, and worst slot, of each squared offset to the base station (ZU^2).

        Each slot's offsets are taken at its arc's point farthest from the base station (C8 over the whole
        slot, ``haps_model.link.farthest_arc_angles_rad``); that angle does not depend on the altitudes.
        """
        n = self.n
        phi = link.farthest_arc_angles_rad(self.params.link, geometry.slot_angles_rad(n, 1), geometry.slot_arc_rad(n))
        bs = np.asarray(self.params.link.base_station_m) / ZU
        cos, sin = np.cos(phi), np.sin(phi)
        worst = int(np.argmin(bs[0] * cos + bs[1] * sin))  # farthest slot from the base station
        cw, sw = cos[worst], sin[worst]
        return {
            "sum_x": (_Quadratic(np.sum(cos**2), -2 * bs[0] * np.sum(cos), n * bs[0] ** 2), "x"),
            "sum_y": (_Quadratic(np.sum(sin**2), -2 * bs[1] * np.sum(sin), n * bs[1] ** 2), "x"),
            "sum_z": (_Quadratic(n, -2 * n * bs[2], n * bs[2] ** 2), "z"),
            "max_x": (_Quadratic(cw**2, -2 * bs[0] * cw, bs[0] ** 2), "x"),
            "max_y": (_Quadratic(sw**2, -2 * bs[1] * sw, bs[1] ** 2), "x"),
            "max_z": (_Quadratic(1.0, -2 * bs[2], bs[2] ** 2), "z"),
        }

    def _build(self, constants: dict[str, NDArray] | None = None) -> None:
        """Build (P5) with cvxpy Parameters (DPP); with ``constants`` (name -> value), the same problem
        with those values as plain constants instead (``plain_problem_at``, for the benchmark)."""
        p, T, n = self.params, self.terms, self.n
        mc = p.mission.num_sweeps
        eps = self.settings.margin_rel
        g = p.platform.gravity_mps2
        omega = geometry.angular_rate_rad_s(n, p.mission.slot_duration_s)
        self.omega = omega
        vs = p.platform.speed_max_mps  # speed unit
        z = cp.Variable(mc, name="z_u")
        nu = cp.Variable(mc, pos=True, name="nu")  # V / V_max
        v = vs * nu
        p_mot, p_har = cp.Variable(mc, name="P_Mot"), cp.Variable(mc, name="P_Har")
        p_rad = cp.Variable(mc, name="P_Rad")
        com_sum, com_max = cp.Variable(mc, name="P_Com_sum"), cp.Variable(mc, name="P_Com_max")
        e = cp.Variable(mc, name="E_MJ")
        t, u, w = cp.Variable(mc, name="t"), cp.Variable(mc, name="u"), cp.Variable(mc, name="p_kPa")
        phi_s, psi = cp.Variable(mc, name="phi"), cp.Variable(mc, name="psi")
        g1 = cp.Variable(mc, name="G1")
        self.z, self.nu, self.p_rad, self.e = z, nu, p_rad, e
        par: dict[str, cp.Parameter] = {}

        def param(name: str, nonneg: bool = False, shape: int | tuple[int, int] = mc) -> cp.Parameter:
            par[name] = cp.Parameter(shape, nonneg=nonneg, name=name)
            if constants is not None:
                return cp.Constant(constants[name])  # type: ignore[return-value]
            return par[name]

        x = T.radius_map @ z  # ring radii (ZU), affine in z
        args = {"x": x, "z": z}
        if not self.restricted:
            cons = [v == omega * ZU * x, z >= p.mission.altitude_min_m / ZU, z <= p.mission.altitude_max_m / ZU]
        else:  # per-coordinate bounds; a fixed coordinate is an equality (no empty interior for the solver)
            lo, hi = self.lower_m, self.upper_m
            free, fixed = np.flatnonzero(hi > lo), np.flatnonzero(hi <= lo)
            cons = [v == omega * ZU * x]
            if free.size:
                cons += [z[free] >= lo[free] / ZU, z[free] <= hi[free] / ZU]
            if fixed.size:
                cons.append(z[fixed] == lo[fixed] / ZU)
        # rows of the sweeps whose altitude is free (all without a restriction): the fixed ones are constants
        rows = np.flatnonzero(self.upper_m > self.lower_m) if self.restricted else None

        def sel(expr):
            return expr if rows is None else expr[rows]

        # C6 bank: tan zeta = omega V / g <= tan zeta_max
        cons.append(omega * sel(v) / g <= math.tan(p.platform.bank_angle_max_rad) * (1.0 - eps))
        # C16: V_min(z) <= V (tangent of the concave ln V_min) and V <= V_max
        stall0, stall1 = param("stall0"), param("stall1")
        cons += [
            cp.exp(sel(stall0) + cp.multiply(sel(stall1), sel(z))) <= (1.0 - eps) * sel(v),
            sel(v) <= vs * (1.0 - eps),
        ]
        # P_Mot = h4 + h5 (eq. 63-69) with the bank factor in g6, g8
        bank2 = (omega / g) ** 2
        s4, s4i, s5i = param("s4", True), param("s4_inv", True), param("s5_inv", True)
        g6 = T.mot_cubic * vs**3 * (cp.power(nu, 3) + bank2 * vs**2 * cp.power(nu, 5))
        g8 = T.mot_inverse / vs * (cp.inv_pos(nu) + bank2 * vs**2 * nu)
        g7_0, g7_1 = param("g7_0"), param("g7_1")  # s5 * exp(tangent of ln(1/rho))
        cons += [
            t >= cp.multiply(s4, T.rho_expr(z)) + cp.multiply(s4i, g6),
            u >= cp.exp(g7_0 + cp.multiply(g7_1, z)) + cp.multiply(s5i, g8),
        ]
        lin = {k: (param(k + "_a"), param(k + "_b")) for k in ("l5", "l6", "l7", "l8")}
        linear_parts = (
            lin["l5"][0]
            + cp.multiply(lin["l5"][1], z)
            + lin["l6"][0]
            + cp.multiply(lin["l6"][1], nu)
            + lin["l7"][0]
            + cp.multiply(lin["l7"][1], z)
            + lin["l8"][0]
            + cp.multiply(lin["l8"][1], nu)
        )
        cons.append(p_mot >= 0.5 * cp.square(t) + 0.5 * cp.square(u) - 0.5 * linear_parts)
        # P_Har <= tangent of C exp(-k w) at w^k, w >= p(z) (kPa)
        har0, har1 = param("har0"), param("har1", True)
        cons += [w >= T.pressure_kpa_expr(z), p_har <= har0 - cp.multiply(har1, w)]
        # C12: phi >= z^2, psi >= phi^2 / z (valid SOC forms), AM-GM on psi nu
        lam, lam_inv = param("lam", True), param("lam_inv", True)
        rad_k = T.rad_coeff * ZU**3 * vs
        cons += [
            phi_s >= cp.square(z),
            cp.hstack([cp.quad_over_lin(phi_s[i], z[i]) for i in range(mc)]) <= psi,
            0.5 * rad_k * (cp.multiply(lam, cp.square(psi)) + cp.multiply(lam_inv, cp.square(nu))) <= p_rad,
        ]
        # C11 and the benchmarks' constant powers
        cons += [
            p_rad >= 0.0,
            sel(p_rad) <= p.radar.power_max_w * (1.0 - eps),
            com_sum >= 0.0,
            sel(com_max) <= p.link.power_max_w * (1.0 - eps),
        ]
        if self.policy.mode == FIXED_RADAR:
            cons.append(p_rad == self.policy.value_w)
        if self.policy.mode == FIXED_COMM:
            cons += [com_sum == n * self.policy.value_w, com_max == self.policy.value_w]
        # C8 (eq. 52-59): G1 >= 2^{rate/B_c} - 1; DC of G1 * S for the sweep sum and the worst slot
        cons.append(g1 >= cp.exp(math.log(2.0) * (T.rate_intercept + T.rate_slope * z)) - 1.0)
        self._quads = self._offset_quadratics()
        lhs = {"sum": 0, "max": 0}
        for key, (quad, arg) in self._quads.items():
            slack = cp.Variable(mc, name=f"pqr_{key}")
            s, si = param(f"s_{key}", True), param(f"s_{key}_inv", True)
            cons.append(slack >= cp.multiply(s, g1) + cp.multiply(si, quad.expr(args[arg])))
            ga, gb = param(f"g1_{key}_a"), param(f"g1_{key}_b")  # tangent of (s G1)^2
            oa, ob = param(f"o_{key}_a"), param(f"o_{key}_b")  # tangent of (S / s)^2
            group = key.split("_")[0]
            tangents = ga + cp.multiply(gb, g1) + oa + cp.multiply(ob, args[arg])
            lhs[group] = lhs[group] + 0.5 * cp.square(slack) - 0.5 * tangents
        scale = T.com_coeff * ZU**2
        cons += [lhs["sum"] <= com_sum / scale, lhs["max"] <= com_max / scale]
        zk = param("zk")  # the linearisation point (ZU)
        # C9 per sweep with resolution 7 and the capacity; the ring transfers between sweeps; C13, C14
        en = p.energy
        dt = p.mission.slot_duration_s
        e_start = cp.Constant(np.array([en.battery_initial_j / MJ]))
        reserve = (en.battery_reserve_j + eps * en.battery_initial_j) / MJ
        if self.booking is not None:
            cons += self._booked_battery(e, zk, p_har, p_mot, p_rad, com_sum, param, reserve)
            self.problem = cp.Problem(cp.Maximize(T.outer @ z), cons)
            if constants is None:
                self.par = par
            return
        if self.transitions and mc > 1:
            # level after transfer m: E'_m <= E_m + (tangent of the transfer's change at z^k) - L_m/2 |z - z^k|^2,
            # a concave minorant of the change when L_m bounds its curvature (``leg_curvature``), and <= E_cap
            e_leg = cp.Variable(mc - 1, name="E_after_transfer_MJ")
            radius2 = cp.Variable(nonneg=True, name="step_radius2")
            leg0 = param("leg0", shape=mc - 1)
            leg_grad = param("leg_grad", shape=(mc - 1, mc))
            leg_curv = param("leg_curv", nonneg=True, shape=mc - 1)
            cons += [
                radius2 >= cp.sum_squares(z - zk),
                e_leg <= e[:-1] + leg0 + leg_grad @ z - 0.5 * leg_curv * radius2,
                e_leg <= en.battery_capacity_j / MJ,
                e_leg >= reserve,
            ]
            e_prev: cp.Expression = cp.hstack([e_start, e_leg])
        else:
            e_prev = cp.hstack([e_start, e[:-1]]) if mc > 1 else e_start
        surplus = self._sweep_surplus(p_har, p_mot, p_rad, com_sum, param)  # sum over the sweep's slots (W)
        cons += [
            e - e_prev <= en.charge_efficiency * dt / MJ * surplus,
            e - e_prev <= dt / (en.discharge_efficiency * MJ) * surplus,
            e <= en.battery_capacity_j / MJ,
            e >= reserve,
        ]
        self.problem = cp.Problem(cp.Maximize(T.outer @ z), cons)
        if constants is None:
            self.par = par

    def _sweep_surplus(self, p_har, p_mot, p_rad, com_sum, param) -> cp.Expression:
        """Each sweep's surplus summed over its slots (W): N (P_Har - P_Mot - P_Rad) - sum P_Com, or with a
        forecast H_m P_Har - K_m P_Mot - N P_Rad - sum P_Com, H_m and K_m the sums of the slots' forecast
        factors on the linearisation point's timeline (Parameters, ``set_point``; docs/planner.md "Forecast")."""
        n = self.n
        if not self.params.forecast.active:
            return n * (p_har - p_mot - p_rad) - com_sum
        har_sum, mot_sum = param("forecast_harvest_sum", True), param("forecast_propulsion_sum", True)
        return cp.multiply(har_sum, p_har) - cp.multiply(mot_sum, p_mot) - n * p_rad - com_sum

    def _booked_battery(self, e, zk, p_har, p_mot, p_rad, com_sum, param, reserve: float) -> list:
        """C9, the transfers and C14 from a booking start (a re-plan): sweeps first_sweep.. from its level,
        the transfer into first_sweep booked first when ``from_transfer``; no rows before it."""
        p, mc = self.params, self.params.mission.num_sweeps
        en, dt = p.energy, p.mission.slot_duration_s
        b = self.booking
        assert b is not None
        fs, start = b.first_sweep, cp.Constant(b.level_j / MJ)
        cons: list = []
        prev: list = []
        leg_first = self.evaluator.first_leg
        if self.transitions and mc > 1:
            e_leg = cp.Variable(mc - 1, name="E_after_transfer_MJ")
            radius2 = cp.Variable(nonneg=True, name="step_radius2")
            leg0 = param("leg0", shape=mc - 1)
            leg_grad = param("leg_grad", shape=(mc - 1, mc))
            leg_curv = param("leg_curv", nonneg=True, shape=mc - 1)
            legs = list(range(leg_first, mc - 1))
            if legs:
                before = cp.hstack([start if k < fs else e[k] for k in legs])
                cons += [
                    radius2 >= cp.sum_squares(self.z - zk),
                    e_leg[legs]
                    <= before + leg0[legs] + leg_grad[legs, :] @ self.z - 0.5 * cp.multiply(leg_curv[legs], radius2),
                    e_leg[legs] <= en.battery_capacity_j / MJ,
                    e_leg[legs] >= reserve,
                ]
            prev = [e_leg[fs - 1] if leg_first < fs else start] + [e_leg[k - 1] for k in range(fs + 1, mc)]
        else:
            prev = [start] + [e[k - 1] for k in range(fs + 1, mc)]
        e_prev = cp.hstack(prev)
        booked = slice(fs, mc)
        surplus = self._sweep_surplus(p_har, p_mot, p_rad, com_sum, param)[booked]
        cons += [
            e[booked] - e_prev <= en.charge_efficiency * dt / MJ * surplus,
            e[booked] - e_prev <= dt / (en.discharge_efficiency * MJ) * surplus,
            e[booked] <= en.battery_capacity_j / MJ,
            e[booked] >= reserve,
        ]
        return cons

    def plain_problem_at(self, z_m: NDArray) -> tuple[cp.Problem, cp.Variable]:
        """The restriction around z_m built from scratch with plain constants (no Parameters): what
        a straightforward implementation rebuilds every iteration. Returns the problem and its z."""
        self.set_point(z_m)
        dpp_problem, dpp_z, dpp_nu, dpp_p_rad, dpp_e = self.problem, self.z, self.nu, self.p_rad, self.e
        self._build({name: np.asarray(par.value) for name, par in self.par.items()})
        plain, plain_z = self.problem, self.z
        self.problem, self.z, self.nu, self.p_rad, self.e = dpp_problem, dpp_z, dpp_nu, dpp_p_rad, dpp_e
        return plain, plain_z

    # ---- linearisation ---------------------------------------------------------------------
    def set_point(self, z_m: NDArray) -> None:
        """Write the linearisation point (altitudes in metres) into the Parameters."""
        p, T = self.params, self.terms
        z_m = np.asarray(z_m, dtype=float)
        zk = z_m / ZU
        par = self.par
        par["zk"].value = zk
        vs = p.platform.speed_max_mps
        g = p.platform.gravity_mps2
        x_u = T.radius_map @ zk
        v = self.omega * ZU * x_u
        bank2 = (self.omega / g) ** 2
        ln_rho, dln_rho = T.ln_rho(z_m), T.dln_rho_dz(z_m) * ZU  # per ZU
        rho = np.exp(ln_rho)
        # stall: ln V_min = ln V_b + (ln rho_b - ln rho) / 2, concave in z; tangent at z^k
        ln_stall = math.log(T.stall_b) + 0.5 * (math.log(T.rho_b) - ln_rho)
        slope = -0.5 * dln_rho
        par["stall0"].value, par["stall1"].value = ln_stall - slope * zk, slope
        g6 = T.mot_cubic * (v**3 + bank2 * v**5)
        dg6 = T.mot_cubic * (3 * v**2 + 5 * bank2 * v**4)
        g8 = T.mot_inverse * (1 / v + bank2 * v)
        dg8 = T.mot_inverse * (-1 / v**2 + bank2)
        g7 = np.exp(-ln_rho)
        s4, s5 = np.sqrt(g6 / rho), np.sqrt(g8 / g7)
        par["s4"].value, par["s4_inv"].value, par["s5_inv"].value = s4, 1 / s4, 1 / s5
        par["g7_0"].value = np.log(s5) - ln_rho + dln_rho * zk  # s5 * exp(tangent of -ln rho)
        par["g7_1"].value = -dln_rho
        self._tangent("l5", (s4 * rho) ** 2, 2 * (s4 * rho) ** 2 * dln_rho, zk)
        self._tangent("l6", (g6 / s4) ** 2, 2 * g6 * dg6 * vs / s4**2, v / vs)
        self._tangent("l7", (s5 * g7) ** 2, -2 * (s5 * g7) ** 2 * dln_rho, zk)
        self._tangent("l8", (g8 / s5) ** 2, 2 * g8 * dg8 * vs / s5**2, v / vs)
        w_k = T.pressure(z_m) / KPA
        h = T.har_c * np.exp(-T.har_k * KPA * w_k)
        par["har1"].value = T.har_k * KPA * h
        par["har0"].value = h + T.har_k * KPA * h * w_k
        psi = zk**3  # C12 AM-GM weight lam = nu / psi
        par["lam"].value, par["lam_inv"].value = v / vs / psi, psi * vs / v
        g1 = np.expm1(math.log(2.0) * (T.rate_intercept + T.rate_slope * zk))
        at = {"x": x_u, "z": zk}
        for key, (quad, arg) in self._quads.items():
            sq, dsq = quad.value(at[arg]), quad.slope(at[arg])
            s = np.sqrt(np.clip(sq / g1, 1e-6, 1e6))
            par[f"s_{key}"].value, par[f"s_{key}_inv"].value = s, 1 / s
            par[f"g1_{key}_a"].value, par[f"g1_{key}_b"].value = -((s * g1) ** 2), 2 * s**2 * g1
            self._tangent(f"o_{key}", sq**2 / s**2, 2 * sq * dsq / s**2, at[arg])
        if self.transitions:
            self._set_legs(z_m)
        if p.forecast.active:  # the slots' factors on the timeline of z^k (refreshed every iteration)
            sums = sweep_factor_sums(p, z_m, self.n)
            par["forecast_harvest_sum"].value = sums["harvest_sum"]
            par["forecast_propulsion_sum"].value = sums["propulsion_sum"]

    def _set_legs(self, z_m: NDArray, step_m: float = 1.0) -> None:
        """Tangent of every transfer's battery change at z^k (central differences) and its curvature bound."""
        m, mission = z_m.size, self.params.mission
        up = np.minimum(z_m + step_m, mission.altitude_max_m)
        down = np.maximum(z_m - step_m, mission.altitude_min_m)
        points = np.vstack([z_m, np.where(np.eye(m) > 0, up, z_m), np.where(np.eye(m) > 0, down, z_m)])
        values = self.evaluator.leg_changes_j(points)
        grad = (values[1 : m + 1] - values[m + 1 :]).T / (up - down) * ZU  # (legs, M), J per ZU
        zk = z_m / ZU
        self.par["leg_grad"].value = grad / MJ
        self.par["leg0"].value = (values[0] - grad @ zk) / MJ
        assert self.leg_curvature is not None
        self.par["leg_curv"].value = self.leg_curvature / MJ

    def _tangent(self, key: str, value: NDArray, slope: NDArray, at: NDArray) -> None:
        """Parameters key_a + key_b * x of the tangent of a convex function at x = at."""
        self.par[key + "_a"].value = value - slope * at
        self.par[key + "_b"].value = slope

    def solve_at(self, z_m: NDArray) -> tuple[NDArray | None, bool]:
        """One SCA step: the restriction around z_m solved; (new altitudes in m or None, solved to full accuracy).

        Clarabel is tried as is, without equilibration, and with longer equilibration; the first
        OPTIMAL answer is returned. Otherwise a reduced-accuracy answer (if any) is returned
        flagged False: the caller must not take it as the iterate, only as a search direction
        whose step is verified exactly (``_checked_step``).
        """
        self.set_point(z_m)
        self.last_status = ""
        mission = self.params.mission
        fallback = None
        for options in ({}, {"equilibrate_enable": False}, {"equilibrate_max_iter": 50}):
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)
                    self.problem.solve(
                        solver=self.settings.solver, canon_backend=self.settings.canon_backend, **options
                    )
            except cp.error.SolverError:
                self.last_status = "solver error"
                continue
            self.last_status = str(self.problem.status)
            if self.z.value is None:
                continue
            if self.restricted:
                z_new = np.clip(self.z.value * ZU, self.lower_m, self.upper_m)
            else:
                z_new = np.clip(self.z.value * ZU, mission.altitude_min_m, mission.altitude_max_m)
            if self.problem.status == cp.OPTIMAL:
                return z_new, True
            if self.problem.status == cp.OPTIMAL_INACCURATE and fallback is None:
                fallback = z_new
        return fallback, False

    def widen_curvature(self) -> None:
        """Double the transfers' curvature bounds (an iterate failed the exact check)."""
        if self.leg_curvature is not None:
            self.leg_curvature = 2.0 * self.leg_curvature


def exactly_feasible(
    params: ModelParams,
    z_m: NDArray,
    n: int,
    policy: PowerPolicy,
    transitions: bool = True,
    restriction: Restriction | None = None,
) -> bool:
    """The check of record: build_schedule with the policy's powers, evaluate every constraint of (P1)
    at 1e-9, and (with ``transitions``) C14 for the flown battery with the ring transfers booked.
    A restriction's own check (a re-plan: the battery booked from the flight state) replaces it."""
    if restriction is not None:
        inside = np.all(z_m >= restriction.lower_m) and np.all(z_m <= restriction.upper_m)
        if not inside:
            return False
        if restriction.check is not None:
            return bool(restriction.check(np.asarray(z_m, dtype=float)))
    schedule = schedule_for(params, z_m, n, policy)
    if not evaluate(params, schedule).satisfied(1e-9):
        return False
    if not transitions or params.mission.num_sweeps < 2:
        return True
    e = params.energy
    return bool(np.min(mission_battery_j(params, schedule)) >= e.battery_reserve_j - 1e-9 * e.battery_initial_j)


def schedule_for(params: ModelParams, z_m: NDArray, n: int, policy: PowerPolicy):
    """The schedule of a policy: least powers, or a constant radar / link power (benchmarks)."""
    m = params.mission.num_sweeps
    if policy.mode == FIXED_RADAR:
        return build_schedule(params, z_m, n, radar_power_w=np.full(m, policy.value_w))
    if policy.mode == FIXED_COMM:
        return build_schedule(params, z_m, n, comm_power_w=np.full(m * n, policy.value_w))
    return build_schedule(params, z_m, n)


def feasible_start(
    params: ModelParams,
    n: int,
    policy: PowerPolicy,
    warm_m: NDArray | None = None,
    samples: int = 11,
    margin: float = 1.0e-5,
    transitions: bool = True,
    restriction: Restriction | None = None,
) -> NDArray | None:
    """A feasible starting point: the warm start if feasible, else the most interior point of a grid.

    With a restriction (a re-plan) the warm start (the plan in force) is taken when it is feasible at all
    (margins >= 0: at an optimum some are active), and the grid spans the free coordinates only."""
    import itertools

    booking = restriction.booking if restriction is not None else None
    ev = SweepEvaluator(params, n, policy, transitions=transitions, start=booking)

    def ok(z: NDArray) -> bool:
        return exactly_feasible(params, z, n, policy, transitions, restriction)

    if warm_m is not None:
        gm = ev.margins(warm_m)[0]
        if np.all(gm >= (margin if restriction is None else 0.0)) and ok(warm_m):
            return np.asarray(warm_m, dtype=float)
    m = params.mission.num_sweeps
    if restriction is None:
        axis = np.linspace(params.mission.altitude_min_m, params.mission.altitude_max_m, grid_samples(m, samples))
        grid = np.array(list(itertools.product(*([axis] * m))))
    else:
        lo, hi = restriction.lower_m, restriction.upper_m
        k = grid_samples(max(1, int(np.sum(hi > lo))), samples)
        axes = [np.linspace(lo[i], hi[i], k) if hi[i] > lo[i] else lo[i : i + 1] for i in range(m)]
        grid = np.array(list(itertools.product(*axes)))
    gm = ev.margins(grid)
    cols = [j for j, name in enumerate(ev.names) if policy.mode == FIXED_RADAR or not name.startswith("C12")]
    worst = np.min(gm[:, cols], axis=1)
    good = np.flatnonzero(worst >= margin)
    if good.size == 0:
        from .exact import least_energy_j  # a point of least energy, found without the coverage objective

        if restriction is None:
            _, z0 = least_energy_j(params, n, transitions=transitions)
        else:
            _, z0 = least_energy_j(
                params, n, transitions=transitions, lower_m=lo, upper_m=hi, booking=restriction.booking
            )
        if np.all(ev.margins(z0)[0][cols] >= margin) and ok(z0):
            return z0
        return None
    order = good[np.argsort(-worst[good])]
    for i in order[:5]:
        if ok(grid[i]):
            return grid[i]
    return None


def run_p5(
    params: ModelParams,
    n: int,
    policy: PowerPolicy | None = None,
    settings: ScaSettings = ScaSettings(),
    start_m: NDArray | None = None,
    problem: P5Problem | None = None,
    terms: ModelTerms | None = None,
    transitions: bool = True,
    restriction: Restriction | None = None,
) -> ScaResult:
    """SCA iterations of (P5) at one N from a feasible start; every iterate is checked exactly.

    An iterate that fails the exact check (possible only through the transfers' curvature
    estimate) doubles that estimate and the step is solved again, up to ``CURVATURE_RETRIES`` times.
    ``restriction`` (a re-plan from a flight state): per-coordinate bounds, booking start, exact check.
    """
    policy = policy or PowerPolicy()
    t0 = time.perf_counter()
    result = ScaResult(slots_per_sweep=n, feasible=False)
    z = feasible_start(params, n, policy, start_m, transitions=transitions, restriction=restriction)
    if z is None:
        result.status = "no feasible start"
        result.solve_time_s = time.perf_counter() - t0
        return result
    if problem is None and restriction is not None:
        problem = P5Problem(
            params,
            n,
            policy,
            settings,
            terms,
            transitions=transitions,
            lower_m=restriction.lower_m,
            upper_m=restriction.upper_m,
            booking=restriction.booking,
        )
    problem = problem or P5Problem(params, n, policy, settings, terms, transitions=transitions)
    obj = coverage_km2(params, z)
    result.history_km2.append(obj)
    result.status = "max iterations"
    for k in range(settings.max_iterations):
        step = _checked_step(problem, params, z, n, policy, settings, transitions, restriction)
        if isinstance(step, str):
            result.status = f"{step} at iteration {k + 1}; kept iterate {k}"
            break
        z_new, how = step
        result.steps.append(how)
        new_obj = coverage_km2(params, z_new)
        if new_obj > obj:
            z, result.iterations = z_new, k + 1
            result.history_km2.append(new_obj)
        if new_obj <= obj * (1.0 + settings.rel_tol):
            # no gain beyond the tolerance from an accurately solved restriction, or from the local
            # solver's KKT point: z^k is a fixed point of the SCA
            drop = max(0.0, obj - new_obj)
            if drop <= settings.rel_tol * obj:
                result.status = "converged"
            else:
                result.status = f"stalled at iteration {k + 1} (the solver's answer is {drop:.2e} km2 lower)"
            break
        obj = new_obj
    result.feasible = True
    result.altitudes_m = z
    result.coverage_km2 = coverage_km2(params, z)
    result.solve_time_s = time.perf_counter() - t0
    return result


CURVATURE_RETRIES = 8


def _checked_step(
    problem: P5Problem,
    params: ModelParams,
    z: NDArray,
    n: int,
    policy: PowerPolicy,
    settings: ScaSettings,
    transitions: bool,
    restriction: Restriction | None = None,
) -> tuple[NDArray, str] | str:
    """The next iterate, exactly feasible, and how it was found ("optimal", "direction", "local"); or why none.

    * An OPTIMAL answer that passes the exact check is the iterate. One that fails it (only the
      transfers' curvature estimate can cause that) doubles the estimate and solves again.
    * A reduced-accuracy answer is never the iterate. It gives a direction d from z^k; the iterate
      is z^k + t d with the largest t in (0, 1] whose point passes the exact check with the margin,
      if that gains more than the tolerance.
    * Otherwise (Clarabel cannot solve the restriction accurately, which happens near degenerate
      optima where several constraints are active at once, or its answer is below z^k) the
      fallback solver takes the step:
      SLSQP on (P2) itself from z^k (``local_step``), pulled back to exact feasibility.
    """
    obj = coverage_km2(params, z)
    for retry in range(CURVATURE_RETRIES):
        z_new, accurate = problem.solve_at(z)
        if z_new is not None and accurate:
            if exactly_feasible(params, z_new, n, policy, transitions, restriction):
                if coverage_km2(params, z_new) >= obj * (1.0 - settings.rel_tol):
                    return z_new, "optimal"
                # below z^k, which the restriction contains up to the margins' normalisation: ask the fallback
                z_new = None
            elif problem.transitions and retry < CURVATURE_RETRIES - 1:
                problem.widen_curvature()  # the transfers' curvature estimate was too small here
                continue
            # otherwise an accurate answer outside the exact feasible set (round-off at the margins):
            # used as a direction like a reduced-accuracy one
        if z_new is not None:
            step = _feasible_step(params, z, z_new - z, n, policy, settings.margin_rel, transitions, restriction)
            candidate = z + step * (z_new - z)
            if coverage_km2(params, candidate) > obj * (1.0 + settings.rel_tol):
                return candidate, "direction"
        local = local_step(params, z, n, policy, settings.margin_rel, transitions, restriction)
        if local is None:
            return f"Clarabel {problem.last_status} and the SLSQP fallback failed"
        return local, "local"
    return "iterate failed the exact check"


def local_step(
    params: ModelParams,
    z: NDArray,
    n: int,
    policy: PowerPolicy,
    margin_rel: float,
    transitions: bool,
    restriction: Restriction | None = None,
) -> NDArray | None:
    """Fallback step: SLSQP on max c . z subject to every margin of (P2) >= margin_rel (the battery at
    each checkpoint, ``SweepEvaluator.smooth_margins``) from the feasible z, pulled back along the
    segment until exactly feasible. None if SLSQP reports failure and gives no better point."""
    from scipy.optimize import minimize

    from .exact import batched_constraint

    ev = SweepEvaluator(
        params, n, policy, transitions=transitions, start=None if restriction is None else restriction.booking
    )
    mission = params.mission
    if restriction is None:
        lo, hi = np.full(z.size, mission.altitude_min_m), np.full(z.size, mission.altitude_max_m)
    else:
        lo, hi = restriction.lower_m, restriction.upper_m
    free = hi > lo
    if not np.any(free):
        return z
    scale, c = (hi - lo)[free], ev.outer_coeffs
    names = ev.names[:-1]
    cols = [j for j, name in enumerate(names) if policy.mode == FIXED_RADAR or not name.startswith("C12")]
    if restriction is not None:  # the fixed sweeps' rows are the constant 1.0 (left out)
        cols = [j for j in cols if not ev.unchecked_sweeps[j % z.size]]
    cols += list(range(len(names), len(names) + ev.num_checkpoints))

    def to_z(u: NDArray) -> NDArray:
        u = np.asarray(u, dtype=float)
        out = np.broadcast_to(lo, u.shape[:-1] + lo.shape).copy()
        out[..., free] = lo[free] + u * scale
        return out

    res = minimize(
        lambda u: -float(c @ to_z(u)) / 1e4,
        (z[free] - lo[free]) / scale,
        jac=lambda u: -(c[free] * scale) / 1e4,
        bounds=[(0.0, 1.0)] * scale.size,
        method="SLSQP",
        constraints=[batched_constraint(lambda u: ev.smooth_margins(to_z(u))[:, cols] - margin_rel, scale.size)],
        options={"maxiter": 200, "ftol": 1e-14},
    )
    candidate = np.clip(to_z(res.x), lo, hi)
    step = _feasible_step(params, z, candidate - z, n, policy, margin_rel, transitions, restriction)
    point = z + step * (candidate - z)
    if c @ point <= c @ z:
        # no gain: z is SLSQP's KKT point (success), or its line search found no ascent from z (status 8,
        # at a KKT point within the finite differences' accuracy); anything else is a failure
        return z if res.success or res.status == 8 else None
    return point


def _feasible_step(
    params: ModelParams,
    z: NDArray,
    direction: NDArray,
    n: int,
    policy: PowerPolicy,
    margin_rel: float,
    transitions: bool,
    restriction: Restriction | None = None,
) -> float:
    """The largest t in [0, 1] (to 1/32^3) with every margin of ``SweepEvaluator`` at z + t d at least
    ``margin_rel`` (the convex program's own margin), found on three rounds of 32 batched samples, and
    that point passing the exact check; 0 if none does.

    A margin that z itself holds only to within the solver's round-off (an accurate Clarabel step
    lands on an active constraint at margin_rel minus ~1e-8) is required to stay at z's value
    instead: demanding the full margin there would refuse every step along that constraint and
    stall the SCA short of the optimum (four sweeps, N = 147: 1.7e-4)."""
    ev = SweepEvaluator(
        params, n, policy, transitions=transitions, start=None if restriction is None else restriction.booking
    )
    cols = [j for j, name in enumerate(ev.names) if policy.mode == FIXED_RADAR or not name.startswith("C12")]
    required = np.minimum(margin_rel, ev.margins(z)[0, cols])
    a, b = 0.0, 1.0
    for _ in range(3):
        fractions = np.linspace(a, b, 33)[1:]
        ok = np.all(ev.margins(z + fractions[:, None] * direction)[:, cols] >= required, axis=1)
        if not np.any(ok):
            b = fractions[0]
            continue
        i = int(np.flatnonzero(ok)[-1])
        a = fractions[i]
        if i == len(fractions) - 1:
            break
        b = fractions[i + 1]
    if a > 0.0 and not exactly_feasible(params, z + a * direction, n, policy, transitions, restriction):
        return 0.0
    return a


# ---- (P7): the N upper bound by SCA ---------------------------------------------------------------


class P7Problem:
    """(P7): min sum_m [P_Mot - P_Har] over free (z_m, V_m), V in [V_min(z), V_max], zero bank."""

    def __init__(self, params: ModelParams, terms: ModelTerms | None = None, solver: str = "CLARABEL"):
        self.params, self.terms, self.solver = params, terms or ModelTerms(params), solver
        p, T = params, self.terms
        m = p.mission.num_sweeps
        vs = p.platform.speed_max_mps
        z, nu = cp.Variable(m, name="z_u"), cp.Variable(m, pos=True, name="nu")
        v = vs * nu
        t, u, w = cp.Variable(m), cp.Variable(m), cp.Variable(m)
        par = {
            name: cp.Parameter(m, name=name, nonneg=name in ("s4", "s4_inv", "s5_inv", "har1"))
            for name in (
                "stall0",
                "stall1",
                "s4",
                "s4_inv",
                "s5_inv",
                "g7_0",
                "g7_1",
                "har0",
                "har1",
                "l5_a",
                "l5_b",
                "l6_a",
                "l6_b",
                "l7_a",
                "l7_b",
                "l8_a",
                "l8_b",
            )
        }
        cons = [
            z >= p.mission.altitude_min_m / ZU,
            z <= p.mission.altitude_max_m / ZU,
            cp.exp(par["stall0"] + cp.multiply(par["stall1"], z)) <= v,
            v <= p.platform.speed_max_mps,
            t
            >= (
                cp.multiply(par["s4"], T.rho_expr(z))
                + cp.multiply(par["s4_inv"], T.mot_cubic * vs**3 * cp.power(nu, 3))
            ),
            u
            >= (
                cp.exp(par["g7_0"] + cp.multiply(par["g7_1"], z))
                + cp.multiply(par["s5_inv"], T.mot_inverse / vs * cp.inv_pos(nu))
            ),
            w >= T.pressure_kpa_expr(z),
        ]
        lin = (
            par["l5_a"]
            + cp.multiply(par["l5_b"], z)
            + par["l6_a"]
            + cp.multiply(par["l6_b"], nu)
            + par["l7_a"]
            + cp.multiply(par["l7_b"], z)
            + par["l8_a"]
            + cp.multiply(par["l8_b"], nu)
        )
        p_har = par["har0"] - cp.multiply(par["har1"], w)
        objective = cp.sum(0.5 * cp.square(t) + 0.5 * cp.square(u) - 0.5 * lin - p_har)
        self.problem = cp.Problem(cp.Minimize(objective), cons)
        self.z, self.nu, self.par, self.vs = z, nu, par, vs

    def set_point(self, z_m: NDArray, v: NDArray) -> None:
        T, par = self.terms, self.par
        zk = z_m / ZU
        vs = self.vs
        ln_rho, dln_rho = T.ln_rho(z_m), T.dln_rho_dz(z_m) * ZU
        rho = np.exp(ln_rho)
        slope = -0.5 * dln_rho
        par["stall0"].value = math.log(T.stall_b) + 0.5 * (math.log(T.rho_b) - ln_rho) - slope * zk
        par["stall1"].value = slope
        g6, dg6 = T.mot_cubic * v**3, 3 * T.mot_cubic * v**2
        g8, dg8 = T.mot_inverse / v, -T.mot_inverse / v**2
        g7 = np.exp(-ln_rho)
        s4, s5 = np.sqrt(g6 / rho), np.sqrt(g8 / g7)
        par["s4"].value, par["s4_inv"].value, par["s5_inv"].value = s4, 1 / s4, 1 / s5
        par["g7_0"].value, par["g7_1"].value = np.log(s5) - ln_rho + dln_rho * zk, -dln_rho
        for key, value, sl, at in (
            ("l5", (s4 * rho) ** 2, 2 * (s4 * rho) ** 2 * dln_rho, zk),
            ("l6", (g6 / s4) ** 2, 2 * g6 * dg6 * vs / s4**2, v / vs),
            ("l7", (s5 * g7) ** 2, -2 * (s5 * g7) ** 2 * dln_rho, zk),
            ("l8", (g8 / s5) ** 2, 2 * g8 * dg8 * vs / s5**2, v / vs),
        ):
            par[key + "_a"].value, par[key + "_b"].value = value - sl * at, sl
        w_k = T.pressure(z_m) / KPA
        h = T.har_c * np.exp(-T.har_k * KPA * w_k)
        par["har1"].value, par["har0"].value = T.har_k * KPA * h, h + T.har_k * KPA * h * w_k


def run_p7(params: ModelParams, max_iterations: int = 50, rel_tol: float = 1.0e-6, terms: ModelTerms | None = None):
    """Algorithm 1 lines 1-7: SCA on (P7) from the middle of the box; N^k after every iteration."""
    from .exact import BoundResult, n_bound_from_net_power

    p = params
    prob = P7Problem(p, terms)
    m = p.mission.num_sweeps
    z = np.full(m, 0.5 * (p.mission.altitude_min_m + p.mission.altitude_max_m))
    v = np.minimum(1.05 * em.stall_speed_mps(p.platform, p.atmosphere, z), p.platform.speed_max_mps)
    history: list[float] = []
    n_history: list[float] = []
    value = math.inf
    for _ in range(max_iterations):
        prob.set_point(z, v)
        prob.problem.solve(solver=prob.solver, canon_backend="SCIPY")
        if prob.problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            break
        z_value, nu_value = prob.z.value, prob.nu.value
        assert z_value is not None and nu_value is not None  # an optimal solve sets them
        z = np.clip(z_value * ZU, p.mission.altitude_min_m, p.mission.altitude_max_m)
        v = np.clip(nu_value * prob.vs, 1e-3, p.platform.speed_max_mps)
        new_value = float(prob.problem.value)
        history.append(new_value)
        bound = n_bound_from_net_power(p, new_value / m)
        n_history.append(float(bound) if bound is not None else math.inf)
        if abs(new_value - value) <= rel_tol * max(abs(new_value), 1.0):
            break
        value = new_value
    net = history[-1] / m if history else math.inf
    res = BoundResult(
        min_net_power_w=net,
        altitude_m=float(z[0]),
        speed_mps=float(v[0]),
        n_upper=n_bound_from_net_power(p, net),
        history=history,
    )
    res.n_history = n_history  # type: ignore[attr-defined]
    return res
