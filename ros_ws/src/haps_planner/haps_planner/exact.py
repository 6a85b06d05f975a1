"""Exact reference solver (beyond the paper): certified global optimum of (P2) at each N.

At fixed N (docs/model.md deviation 3) the decision is the vector z of M sweep altitudes: the
best powers for given altitudes are the least powers of ``haps_model`` (closed forms), because
the objective does not depend on the powers and every constraint loosens as a power falls. So
(P2) reduces to: maximise the outer radius c . z (linear, docs/model.md deviation 4) over the box
[z_min, z_max]^M subject to g_j(z) >= 0 for the margins of ``feasibility.SweepEvaluator``.

Method: level-synchronous branch and bound on a uniform subdivision of the box, then a local
polish. Each box B (centre z_c, half-widths w) is

* pruned as infeasible if an upper bound of some margin over the whole box is negative
  (``SweepEvaluator.margin_upper_bounds``: interval bounds from the monotonicity of the model's
  terms in the altitudes); then no point of B is feasible;
* pruned as dominated if its largest objective does not exceed the best feasible value found
  (LB). The largest objective of a box is bounded by its best corner, c . z_c + |c| . w, cut by the
  constraints that are linear in z (C16_max and C6 bound every ring radius x_m = r_m . z by one
  constant, ``SweepEvaluator.radius_limit``): max c . z over the box and one such half-space is a
  fractional knapsack, solved exactly (``objective_upper_bounds``). Near the optimum, where C16_max
  is active, the corner bound is far above the face the optimum lies on, and the cut bound prunes
  the boxes along the face: 4.5x fewer boxes on four sweeps, 3x less time;
* set aside if its largest objective is within the tolerance of LB ((1 - tol) x its bound
  <= LB): no point in it beats LB by more than the tolerance, so splitting it cannot change the
  certificate's verdict; its bound stays in UB;
* otherwise split into 2^M children.

Certificate: every feasible point lies in a kept box, a box set aside or a box pruned as dominated,
so the optimum is at most UB = max over kept and set-aside boxes of their objective bound, and the best
feasible point found (a box centre or the polished point, both checked exactly) gives LB. It stops when
(UB - LB) / UB <= tol on the radius (coverage is pi radius^2, so its relative gap is at most
2 tol). Both prunes use only proven bounds (the objective is linear; the margin bounds are
interval bounds), so the certificate is a proof, up to floating-point rounding.

Per-coordinate bounds (re-planning from a flight state: the committed sweeps' altitudes fixed,
lo = hi): a zero-width axis gets one cell in the initial subdivision and is never split, so the
children are 2^(free axes) per box, not 2^M; the polish moves only the free coordinates.

The polish maximises c . z with SLSQP from the best box centre and then bisects back along the
segment to that centre until the exact margins hold, so the returned point is feasible.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
from haps_model.params import ModelParams
from numpy.typing import NDArray
from scipy.optimize import minimize

from .feasibility import BookingStart, PowerPolicy, SweepEvaluator, coverage_km2, grid_samples


@dataclass
class ExactResult:
    """Outcome at one N: the best feasible altitudes and the certified bound on the optimum."""

    slots_per_sweep: int
    feasible: bool
    altitudes_m: NDArray | None = None
    radius_m: float = -math.inf
    radius_upper_m: float = -math.inf
    coverage_km2: float = 0.0
    coverage_upper_km2: float = 0.0
    boxes_evaluated: int = 0
    levels: int = 0
    binding: list[str] = field(default_factory=list)
    status: str = ""  # "certified", or why the search stopped above its tolerance
    tol_coverage_rel: float = 0.0  # the coverage gap the search was asked to certify

    @property
    def certified(self) -> bool:
        """The gap is within the tolerance (or the N is proved infeasible)."""
        return self.status in ("certified", "infeasible")

    @property
    def gap_rel(self) -> float:
        """Certified relative gap of the coverage: 1 - LB / UB."""
        if not self.feasible or self.coverage_upper_km2 <= 0.0:
            return 0.0
        return max(0.0, 1.0 - self.coverage_km2 / self.coverage_upper_km2)


@dataclass(frozen=True)
class ExactSettings:
    initial_cells_per_axis: int = 8  # first subdivision of the altitude box
    tol_radius_rel: float = 2.0e-4  # stop when (UB - LB) / UB <= tol on the radius
    max_levels: int = 24
    max_boxes: int = 400_000  # beyond this the search stops with the bound reached so far (status says so)
    chunk_boxes: int = 50_000  # boxes evaluated at a time (bounded memory)


def solve_exact(
    params: ModelParams,
    slots_per_sweep: int,
    policy: PowerPolicy | None = None,
    settings: ExactSettings = ExactSettings(),
    start_m: NDArray | None = None,
    transitions: bool = True,
    lower_m: NDArray | None = None,
    upper_m: NDArray | None = None,
    booking: BookingStart | None = None,
) -> ExactResult:
    """Certified maximum of the outer radius at one N (see module docstring).

    ``start_m`` (e.g. the optimum of a neighbouring N) seeds LB if it is feasible here.
    ``transitions`` books the ring transfers (functions of the altitudes) in C14.
    ``lower_m``/``upper_m`` (default the mission's altitude box) bound each altitude; lo = hi fixes it.
    ``booking`` books the battery from a flight state (``feasibility.BookingStart``).
    """
    policy = policy or PowerPolicy()
    ev = SweepEvaluator(params, slots_per_sweep, policy, transitions=transitions, start=booking)
    m = params.mission.num_sweeps
    lo, hi = altitude_bounds(params, lower_m, upper_m)
    free = hi > lo
    c = ev.outer_coeffs
    radius_rows, radius_limit = ev.radius_limit()

    k0 = settings.initial_cells_per_axis
    w = (hi - lo) / (2.0 * k0)
    axes = [lo[i] + w[i] * (2 * np.arange(k0) + 1) if free[i] else lo[i : i + 1] for i in range(m)]
    centres = np.array(list(itertools.product(*axes)))
    best_z, best_val = None, -math.inf
    if start_m is not None:
        start = np.clip(np.asarray(start_m, dtype=float), lo, hi)
        if np.all(ev.margins(start)[0] >= 0.0):
            best_z, best_val = start, float(c @ start)
            # polished at once, LB is near the optimum from the first level on and prunes by the objective
            polished = polish(ev, start, lo, hi)
            if polished is not None and c @ polished > best_val:
                best_val, best_z = float(c @ polished), polished
    result = ExactResult(
        slots_per_sweep=slots_per_sweep, feasible=False, tol_coverage_rel=2.0 * settings.tol_radius_rel
    )
    stop = "level limit"
    children = np.array(list(itertools.product(*[(-0.5, 0.5) if free[i] else (0.0,) for i in range(m)])))
    upper = math.inf
    set_aside = -math.inf  # largest objective bound of the boxes set aside as within the tolerance
    for level in range(settings.max_levels):
        # a box dominated by LB needs no margin bounds; of the others, those the bounds prove empty go
        box_upper = objective_upper_bounds(c, centres - w, centres + w, radius_rows, radius_limit)
        open_boxes = np.flatnonzero(box_upper > best_val)
        bounds = _chunked(
            ev.margin_upper_bounds, settings.chunk_boxes, centres[open_boxes] - w, centres[open_boxes] + w
        )
        possibly = np.zeros(len(centres), dtype=bool)
        possibly[open_boxes] = np.all(bounds >= 0.0, axis=1)
        result.boxes_evaluated += len(open_boxes)
        result.levels = level + 1
        # only a centre above LB can raise it (a box proved empty has an infeasible centre)
        candidates = centres[possibly & (centres @ c > best_val)]
        g = _chunked(ev.margins, settings.chunk_boxes, candidates)
        ok = np.all(g >= 0.0, axis=1)
        if np.any(ok):
            vals = candidates[ok] @ c
            i = int(np.argmax(vals))
            if vals[i] > best_val:
                best_val, best_z = float(vals[i]), candidates[ok][i].copy()
                polished = polish(ev, best_z, lo, hi)
                if polished is not None and c @ polished > best_val:
                    best_val, best_z = float(c @ polished), polished
        elif best_z is None and len(candidates) and level in (1, 4):
            # no feasible centre yet (a thin feasible set, C14 active): climb the least margin from the best
            # centre to a feasible point, which gives LB and with it pruning by the objective
            seed = _seek_feasible(ev, candidates[int(np.argmax(_least_margin(ev, g)))], lo, hi)
            if seed is not None:
                best_z, best_val = seed, float(c @ seed)
                polished = polish(ev, best_z, lo, hi)
                if polished is not None and c @ polished > best_val:
                    best_val, best_z = float(c @ polished), polished
        # a box whose largest objective is within the tolerance of LB cannot hold a point better by more
        # than the tolerance: it is set aside (its bound kept in the certificate), not split further
        within = possibly & (box_upper > best_val) & ((1.0 - settings.tol_radius_rel) * box_upper <= best_val)
        if np.any(within):
            set_aside = max(set_aside, float(np.max(box_upper[within])))
        keep = possibly & (box_upper > best_val) & ~within
        upper = max(float(np.max(box_upper[keep])) if np.any(keep) else best_val, set_aside)
        if best_z is not None and upper - best_val <= settings.tol_radius_rel * abs(upper):
            stop = "certified"
            break
        if not np.any(keep):
            stop = "certified" if best_z is not None else "infeasible"
            break
        kept = centres[keep]
        if len(kept) * len(children) > settings.max_boxes:
            stop = f"box limit ({settings.max_boxes} boxes)"
            break
        w = w / 2.0
        centres = (kept[:, None, :] + children[None, :, :] * 2.0 * w).reshape(-1, m)
    if best_z is None:
        result.binding = binding_constraints(ev, lo, hi)
        result.status = stop if stop == "infeasible" else f"no feasible point found, not proved infeasible ({stop})"
        return result
    result.feasible = True
    result.altitudes_m = best_z
    result.radius_m = best_val
    result.radius_upper_m = max(upper, best_val)
    result.coverage_km2 = coverage_km2(params, best_z)
    result.coverage_upper_km2 = math.pi * result.radius_upper_m**2 / 1e6
    gap_ok = result.gap_rel <= result.tol_coverage_rel * (1.0 + 1e-9)
    result.status = "certified" if gap_ok else f"gap {result.gap_rel:.2e} above tolerance ({stop})"
    gm = ev.margins(best_z)[0]
    informative = [j for j in np.argsort(gm) if policy.mode == "fixed_radar" or not ev.names[j].startswith("C12")]
    result.binding = [ev.names[j] for j in informative if gm[j] < 1e-4][:3]
    return result


def altitude_bounds(
    params: ModelParams, lower_m: NDArray | None = None, upper_m: NDArray | None = None
) -> tuple[NDArray, NDArray]:
    """Per-coordinate altitude bounds (M,), default the mission box; checked to lie in it with lo <= hi."""
    m, mission = params.mission.num_sweeps, params.mission
    lo = np.full(m, mission.altitude_min_m) if lower_m is None else np.asarray(lower_m, dtype=float).copy()
    hi = np.full(m, mission.altitude_max_m) if upper_m is None else np.asarray(upper_m, dtype=float).copy()
    if lo.shape != (m,) or hi.shape != (m,):
        raise ValueError(f"altitude bounds: expected {m} values each, got shapes {lo.shape} and {hi.shape}")
    bad = ~((mission.altitude_min_m <= lo) & (lo <= hi) & (hi <= mission.altitude_max_m))
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"altitude bounds of sweep {i + 1}: [{lo[i]!r}, {hi[i]!r}] m must satisfy "
            f"{mission.altitude_min_m:g} <= lo <= hi <= {mission.altitude_max_m:g}"
        )
    return lo, hi


def objective_upper_bounds(c: NDArray, lo: NDArray, hi: NDArray, rows: NDArray, limit: float) -> NDArray:
    """Upper bound of c . z over each box [lo, hi] (B, M) intersected with {rows[k] . z <= limit} for every k.

    The box corner alone gives c . z_c + |c| . w; each linear constraint (rows >= 0) cuts it to a
    fractional knapsack, solved exactly: from the corner that is best for c but lowest in the row
    (z_i = lo_i where c_i <= 0), raise the coordinates with c_i > 0 in decreasing c_i / row_i until
    the row's budget is spent. The least of these bounds holds for the box with all constraints;
    -inf where a row exceeds the limit at the box's low corner (the box holds no feasible point).
    At a point (lo = hi) every bound is c . z if the point meets the rows.
    """
    best = np.where(c > 0.0, hi, lo) @ c
    for row in np.atleast_2d(rows):
        if np.any(row < 0.0):
            raise ValueError(f"objective_upper_bounds: a constraint row has a negative coefficient: {row!r}")
        budget = limit - lo @ row
        value = lo @ c  # every coordinate at lo, raised below
        gainers = [i for i in np.argsort(-np.divide(c, row, out=np.full_like(c, np.inf), where=row > 0)) if c[i] > 0]
        for i in gainers:
            span = hi[:, i] - lo[:, i]
            raise_by = span if row[i] == 0.0 else np.clip(budget / row[i], 0.0, span)
            value = value + c[i] * raise_by
            budget = budget - row[i] * raise_by
        value = np.where(limit - lo @ row < 0.0, -np.inf, value)
        best = np.minimum(best, value)
    return best


def _least_margin(ev: SweepEvaluator, g: NDArray) -> NDArray:
    """Smallest margin per row, the identically zero C12 column of the adaptive policy left out."""
    cols = [j for j, name in enumerate(ev.names) if ev.policy.mode == "fixed_radar" or not name.startswith("C12")]
    return np.min(g[:, cols], axis=1)


def _seek_feasible(ev: SweepEvaluator, z: NDArray, lo: NDArray, hi: NDArray, step_m: float = 1000.0) -> NDArray | None:
    """Compass search that raises the least margin from z until it is >= 0 (a feasible point), or None."""
    m = z.size
    moves = np.vstack([np.eye(m), -np.eye(m)])
    best = float(_least_margin(ev, ev.margins(z))[0])
    while best < 0.0 and step_m >= 1.0:
        trial = np.clip(z + step_m * moves, lo, hi)
        values = _least_margin(ev, ev.margins(trial))
        i = int(np.argmax(values))
        if values[i] > best:
            z, best = trial[i], float(values[i])
        else:
            step_m *= 0.5
    return z if best >= 0.0 and np.all(ev.margins(z)[0] >= 0.0) else None


def _chunked(function, rows: int, *arrays: NDArray) -> NDArray:
    """``function(*arrays)`` evaluated ``rows`` rows at a time (bounded memory), rows concatenated."""
    n = len(arrays[0])
    if n <= rows:
        return function(*arrays)
    return np.concatenate([function(*(a[i : i + rows] for a in arrays)) for i in range(0, n, rows)])


def polish(ev: SweepEvaluator, start: NDArray, lo: NDArray, hi: NDArray) -> NDArray | None:
    """SLSQP on max c . z from a feasible start, pulled back along the segment until exactly feasible."""
    c = ev.outer_coeffs
    free = hi > lo  # fixed coordinates (lo = hi) stay at their value
    if not np.any(free):
        return None
    scale = (hi - lo)[free]

    def to_z(u: NDArray) -> NDArray:
        u = np.asarray(u, dtype=float)
        z = np.broadcast_to(lo, u.shape[:-1] + lo.shape).copy()
        z[..., free] = lo[free] + u * scale
        return z

    u0 = (start[free] - lo[free]) / scale
    try:
        res = minimize(
            lambda u: -float(c @ to_z(u)) / 1e4,
            u0,
            jac=lambda u: -(c[free] * scale) / 1e4,
            bounds=[(0.0, 1.0)] * scale.size,
            method="SLSQP",
            constraints=[batched_constraint(lambda u: ev.smooth_margins(to_z(u)), scale.size)],
            options={"maxiter": 100, "ftol": 1e-12},
        )
    except (ValueError, FloatingPointError):
        return None
    candidate = np.clip(to_z(res.x), lo, hi)
    if np.all(ev.margins(candidate)[0] >= 0.0):
        return candidate
    # the farthest exactly feasible point of the segment start -> candidate: three rounds of 32 samples
    a, b = 0.0, 1.0
    for _ in range(3):
        fractions = np.linspace(a, b, 33)[1:]
        ok = np.all(ev.margins(start + fractions[:, None] * (candidate - start))[:, :] >= 0.0, axis=1)
        if np.any(ok):
            i = int(np.flatnonzero(ok)[-1])
            a, b = fractions[i], fractions[min(i + 1, len(fractions) - 1)]
            if i == len(fractions) - 1:
                break
        else:
            b = fractions[0]
    point = start + a * (candidate - start)
    return point if a > 0.0 else None


def batched_constraint(rows_of, size: int, step: float = 1e-7) -> dict:
    """An SLSQP inequality whose value and forward-difference Jacobian come from one batched call
    ``rows_of(u_batch) -> (B, K)`` on the size + 1 points (the evaluator is vectorised; SLSQP's own
    differences would call it once per coordinate)."""
    cache: dict[bytes, tuple[NDArray, NDArray]] = {}

    def both(u: NDArray) -> tuple[NDArray, NDArray]:
        key = np.asarray(u, dtype=float).tobytes()
        if key not in cache:
            # step inwards near the upper bound of the unit box, so every point stays inside it
            h = np.where(u + step <= 1.0, step, -step)
            rows = rows_of(np.vstack([u, u + np.diag(h)]))
            cache.clear()
            cache[key] = (rows[0], ((rows[1:] - rows[0]) / h[:, None]).T)
        return cache[key]

    return {"type": "ineq", "fun": lambda u: both(u)[0], "jac": lambda u: both(u)[1]}


def binding_constraints(ev: SweepEvaluator, lo: NDArray, hi: NDArray, samples: int = 9) -> list[str]:
    """For an infeasible N: the constraints violated at the grid point that comes closest to feasibility."""
    samples = grid_samples(int(np.sum(hi > lo)) or 1, samples)
    axes = [np.linspace(lo[i], hi[i], samples) if hi[i] > lo[i] else lo[i : i + 1] for i in range(lo.size)]
    grid = np.array(list(itertools.product(*axes)))
    g = ev.margins(grid)
    worst = np.min(g, axis=1)
    best = g[int(np.argmax(worst))]
    return [ev.names[j] for j in np.argsort(best) if best[j] < 0.0][:3]


def least_energy_j(
    params: ModelParams,
    slots_per_sweep: int,
    samples: int = 13,
    transitions: bool = True,
    lower_m: NDArray | None = None,
    upper_m: NDArray | None = None,
    booking: BookingStart | None = None,
) -> tuple[float, NDArray]:
    """The least energy a plan at this N needs, ignoring C14 (grid, then SLSQP), and its altitudes.

    Used to explain an infeasible problem; the other constraints are kept (kinematics, C11), and
    the ring transfers are booked when ``transitions``. With bounds and a booking start (a re-plan from
    a flight state) the fixed coordinates stay put and the energy is E_Ini minus the lowest level after
    the booking start.
    """
    ev = SweepEvaluator(params, slots_per_sweep, transitions=transitions, start=booking)
    m = params.mission.num_sweeps
    lo, hi = altitude_bounds(params, lower_m, upper_m)
    free = hi > lo
    samples = grid_samples(int(np.sum(free)) or 1, samples)
    axes = [np.linspace(lo[i], hi[i], samples) if free[i] else lo[i : i + 1] for i in range(m)]
    grid = np.array(list(itertools.product(*axes)))
    g = ev.margins(grid)[:, :-1]
    ok = np.all(g >= 0.0, axis=1)
    if not np.any(ok):
        return math.inf, grid[int(np.argmax(np.min(g, axis=1)))]
    used = ev.energy_used_j(grid[ok])
    z0 = grid[ok][int(np.argmin(used))]
    if not np.any(free):
        return float(ev.energy_used_j(z0)[0]), z0
    scale = (hi - lo)[free]

    def to_z(u: NDArray) -> NDArray:
        z = lo.copy()
        z[free] = lo[free] + u * scale
        return z

    def feasible(z: NDArray) -> NDArray:
        return np.all(ev.margins(z)[:, :-1] >= 0.0, axis=1)

    res = minimize(
        lambda u: float(ev.energy_used_j(to_z(u))[0]) / params.energy.battery_initial_j,
        (z0[free] - lo[free]) / scale,
        bounds=[(0.0, 1.0)] * scale.size,
        method="SLSQP",
        constraints=[{"type": "ineq", "fun": lambda u: ev.margins(to_z(u))[0][:-1]}],
        options={"maxiter": 100, "ftol": 1e-12},
    )
    z1 = np.clip(to_z(res.x), lo, hi)
    if feasible(z1)[0] and ev.energy_used_j(z1)[0] < ev.energy_used_j(z0)[0]:
        z0 = z1
    z0 = _pattern_search(ev, z0, lo, hi, 0.5 * float(np.max(hi - lo)) / (samples - 1), feasible)
    return float(ev.energy_used_j(z0)[0]), z0


def _pattern_search(ev: SweepEvaluator, z: NDArray, lo: NDArray, hi: NDArray, step_m: float, feasible) -> NDArray:
    """Compass search for least energy from a feasible z: try +-step on every axis (and pairs of
    axes), move to the best feasible improvement, halve the step when none, down to 0.5 m. It does
    not rely on smoothness (the constraints are active at bounds and kinks, where SLSQP stalls)."""
    m = z.size
    eye = np.eye(m)
    moves = np.vstack([eye, -eye] + [eye[i] + s * eye[j] for i in range(m) for j in range(i + 1, m) for s in (1, -1)])
    moves = np.vstack([moves, -moves[2 * m :]])
    best = float(ev.energy_used_j(z)[0])
    while step_m >= 0.5:
        trial = np.clip(z + step_m * moves, lo, hi)
        ok = feasible(trial)
        used = np.where(ok, ev.energy_used_j(trial), np.inf)
        i = int(np.argmin(used))
        if used[i] < best:
            z, best = trial[i], float(used[i])
        else:
            step_m *= 0.5
    return z


# ---- (P6) exactly: the paper's N upper bound -------------------------------------------------------


@dataclass
class BoundResult:
    """N upper bound of Proposition 1: N <= eta (E_Ini - E_res) / (Delta sum_m min [P_Mot - P_Har])."""

    min_net_power_w: float  # min over (z, V) of P_Mot - P_Har for one sweep
    altitude_m: float
    speed_mps: float
    n_upper: int | None  # None: P_Mot <= P_Har is reachable, no bound exists
    history: list[float] = field(default_factory=list)  # (P7) only: objective per iteration


def n_bound_from_net_power(params: ModelParams, net_power_per_sweep_w: float) -> int | None:
    """Proposition 1 with resolution 7: draining |P_Re| costs |P_Re| Delta / eta_c per slot, every slot booked."""
    if net_power_per_sweep_w <= 0.0:
        return None
    e = params.energy
    budget = (e.battery_initial_j - e.battery_reserve_j) * e.discharge_efficiency
    per_slot_set = params.mission.slot_duration_s * params.mission.num_sweeps * net_power_per_sweep_w
    return int(math.floor(budget / per_slot_set))


def p6_exact(params: ModelParams, samples: int = 2001) -> BoundResult:
    """(P6) per sweep: min over z in [z_min, z_max], V in [V_min(z), V_max] of P_Mot(z, V, zeta=0) - P_Har(z).

    V free (the paper's P6) relaxes V_m = omega x_m; zeta = 0 (no bank) gives the least P_Mot, so
    the result is a valid lower bound on the net power of any sweep, hence a valid N bound. With a forecast
    (``params.forecast``) P_Mot is taken at its least factor min(1, f_Mot) and P_Har at its largest max(1, f_Har),
    so the bound stays valid whatever the timing (a fault that lowers harvest or raises propulsion leaves it as is).
    For each z, P_Mot is a V^3 + b / V (convex in V > 0), minimised at V* = (b / 3a)^(1/4) clipped to the
    speed range; the 1-D minimum over z is taken on a dense grid and refined by golden section.
    """
    from haps_model import energy as em

    pl, at = params.platform, params.atmosphere
    g = pl.gravity_mps2
    v_max = pl.speed_max_mps
    forecast = params.forecast

    def net(z: NDArray) -> tuple[NDArray, NDArray]:
        z = np.asarray(z, dtype=float)
        v_stall = em.stall_speed_mps(pl, at, z)
        # P_Mot(V) = a V^3 + b / V: sample two speeds through haps_model to get a, b without re-coding eq. (29)
        p1 = em.propulsion_power_w(pl, at, z, np.ones_like(z), 0.0)
        p2 = em.propulsion_power_w(pl, at, z, np.full_like(z, 2.0), 0.0)
        a = (2.0 * p2 - p1) / 15.0  # p1 = a + b, p2 = 8 a + b / 2
        b = p1 - a
        v_star = np.clip((b / (3.0 * a)) ** 0.25, v_stall, v_max)
        p_mot = em.propulsion_power_w(pl, at, z, v_star, 0.0)
        p_har = em.harvest_power_w(params.energy, at, z, g)
        if forecast.active:  # the least P_Mot factor and the largest P_Har factor of any slot: still a lower bound
            p_mot = p_mot * min(1.0, forecast.propulsion_factor)
            p_har = p_har * max(1.0, forecast.harvest_factor)
        return p_mot - p_har, v_star

    zs = np.linspace(params.mission.altitude_min_m, params.mission.altitude_max_m, samples)
    values, speeds = net(zs)
    feasible = speeds <= v_max  # stall above V_max: no admissible speed
    stall_ok = em.stall_speed_mps(pl, at, zs) <= v_max
    values = np.where(feasible & stall_ok, values, np.inf)
    i = int(np.argmin(values))
    a_z, b_z = zs[max(i - 1, 0)], zs[min(i + 1, samples - 1)]
    for _ in range(60):  # golden section on the bracketing cells
        c1 = b_z - (b_z - a_z) / 1.618033988749895
        c2 = a_z + (b_z - a_z) / 1.618033988749895
        if net(np.array([c1]))[0][0] < net(np.array([c2]))[0][0]:
            b_z = c2
        else:
            a_z = c1
    z_best = 0.5 * (a_z + b_z)
    v_best, (val_best,) = net(np.array([z_best]))[1][0], net(np.array([z_best]))[0]
    if val_best > values[i]:
        z_best, v_best, val_best = zs[i], speeds[i], values[i]
    return BoundResult(
        min_net_power_w=float(val_best),
        altitude_m=float(z_best),
        speed_mps=float(v_best),
        n_upper=n_bound_from_net_power(params, float(val_best) * 1.0),
    )
