"""Algorithm 1 of the paper: the N upper bound (P7, and P6 exactly), the finite search over N with
(P5) by SCA at each N, the N* rule, the two benchmarks, and the exact reference search.

``plan(params, settings)`` is the entry point for the CLI, the node and the mission runner: it
returns a ``PlanResult`` whose ``schedule`` is built by ``haps_model.build_schedule`` from the
chosen altitudes (least powers, so every equality of (P1) holds exactly) and checked with
``haps_model.evaluate``; an infeasible problem raises ``PlanInfeasibleError`` naming the binding
constraint and the value.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from haps_model.params import ModelParams
from haps_model.schedule import ConstraintReport, Schedule, evaluate
from haps_model.transitions import mission_battery_j, transition_battery_change_j
from numpy.typing import NDArray

from .exact import BoundResult, ExactResult, ExactSettings, least_energy_j, p6_exact, solve_exact
from .feasibility import (
    FIXED_COMM,
    FIXED_RADAR,
    PowerPolicy,
    coverage_km2,
    coverage_paper_km2,
    kinematic_n_range,
)
from .sca import ModelTerms, ScaResult, ScaSettings, exactly_feasible, run_p5, run_p7, schedule_for

METHODS = ("algorithm1", "exact")


class PlanInfeasibleError(ValueError):
    """No N admits a plan; the message names the binding constraint and the offending value."""


@dataclass(frozen=True)
class PlannerSettings:
    method: str = "algorithm1"  # algorithm1 (the paper's SCA) or exact (certified reference)
    coverage_rtol: float = 1.0e-4  # N* = least N whose coverage is within this of the best (SCA stops at 1e-4)
    n_max: int = 2000  # search cap when Proposition 1 gives no bound (P_Mot <= P_Har reachable)
    n_min: int = 1  # lower end of the search, raised to the kinematic N_lo
    n_limit: int | None = None  # optional extra cap on the search (tests, quick runs)
    reserve_transitions: bool = True  # book the ring transfers (functions of the altitudes) in C14
    sca: ScaSettings = ScaSettings()
    exact: ExactSettings = ExactSettings()

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"planner.method={self.method!r}: must be one of {METHODS}")
        if not 0.0 <= self.coverage_rtol < 1.0:
            raise ValueError(f"planner.coverage_rtol={self.coverage_rtol!r}: must be in [0, 1)")
        if self.n_max < 1 or self.n_min < 1:
            raise ValueError(f"planner.n_max={self.n_max!r}, n_min={self.n_min!r}: must be positive")


@dataclass
class SearchRange:
    n_lo: int
    n_hi_kinematic: int
    n_up_sca: int | None
    n_up_exact: int | None
    p6: BoundResult
    p7: BoundResult
    n_last: int = 0  # last N searched

    @property
    def bound_exists(self) -> bool:
        return self.n_up_exact is not None


@dataclass
class PlanResult:
    method: str
    n_star: int
    altitudes_m: NDArray
    schedule: Schedule
    report: ConstraintReport
    coverage_km2: float
    coverage_paper_km2: float
    search: SearchRange
    sca_per_n: dict[int, ScaResult] = field(default_factory=dict)
    exact_per_n: dict[int, ExactResult] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)
    transition_energy_wh: float = 0.0  # battery drawn by the ring transfers the plan implies
    transitions_booked: bool = True  # the transfers were part of C14 in the optimisation
    lowest_battery_wh: float = 0.0  # lowest flown level, transfers included (C14 holds when >= the reserve)

    @property
    def energy_used_wh(self) -> float:
        """Battery drawn on the sweeps (the paper's plan, transfers excluded)."""
        return float(self.schedule.energy_initial_j - np.min(self.schedule.energy_j)) / 3600.0

    @property
    def uncertified_exact(self) -> dict[int, str]:
        """N whose exact search stopped above its tolerance (or did not settle feasibility), with the reason."""
        return {n: r.status for n, r in self.exact_per_n.items() if not r.certified}

    @property
    def unconverged_sca(self) -> dict[int, str]:
        """N whose SCA did not end converged (or infeasible from the start), with the status."""
        ok = ("converged", "no feasible start")
        return {n: r.status for n, r in self.sca_per_n.items() if not r.status.startswith(ok)}


Progress = Callable[[str], None]


def stderr_progress(message: str) -> None:
    print(f"[haps-plan] {message}", file=sys.stderr, flush=True)


def search_range(params: ModelParams, settings: PlannerSettings, terms: ModelTerms | None = None) -> SearchRange:
    """N range of Algorithm 1: the kinematic N_lo..N_hi and the Proposition 1 bound (P7 by SCA, P6 exactly)."""
    cap = settings.n_max
    n_lo, n_hi = kinematic_n_range(params, cap)
    p6 = p6_exact(params)
    p7 = run_p7(params, terms=terms)
    rng = SearchRange(
        n_lo=max(n_lo, settings.n_min), n_hi_kinematic=n_hi, n_up_sca=p7.n_upper, n_up_exact=p6.n_upper, p6=p6, p7=p7
    )
    # P7 is a restriction (its optimum can only overestimate min P_Mot - P_Har), so the exact P6 bound
    # is the safe one; search to the larger of the two so no N the paper would try is skipped.
    bounds = [b for b in (p7.n_upper, p6.n_upper) if b is not None]
    n_up = max(bounds) if len(bounds) == 2 else cap
    last = min(n_hi, n_up, cap)
    if settings.n_limit is not None:
        last = min(last, settings.n_limit)
    rng.n_last = last
    return rng


def _select(coverages: dict[int, float], rtol: float) -> int:
    best = max(coverages.values())
    return min(n for n, c in coverages.items() if c >= (1.0 - rtol) * best)


def run_algorithm1(
    params: ModelParams,
    settings: PlannerSettings,
    rng: SearchRange,
    policy: PowerPolicy | None = None,
    progress: Progress | None = None,
    terms: ModelTerms | None = None,
) -> dict[int, ScaResult]:
    """(P5) by SCA for every N of the range, each warm-started from its neighbour's solution."""
    policy = policy or PowerPolicy()
    terms = terms or ModelTerms(params)
    results: dict[int, ScaResult] = {}
    warm = None
    for n in range(rng.n_lo, rng.n_last + 1):
        res = run_p5(
            params, n, policy, settings.sca, start_m=warm, terms=terms, transitions=settings.reserve_transitions
        )
        results[n] = res
        if progress:
            detail = (
                f"coverage {res.coverage_km2:.3f} km2 in {res.iterations} iterations" if res.feasible else res.status
            )
            progress(f"N={n} ({n - rng.n_lo + 1}/{rng.n_last - rng.n_lo + 1}): {detail}")
        if res.feasible:
            warm = res.altitudes_m
    return results


def run_exact(
    params: ModelParams,
    settings: PlannerSettings,
    rng: SearchRange,
    policy: PowerPolicy | None = None,
    progress: Progress | None = None,
) -> dict[int, ExactResult]:
    """The certified optimum for every N of the range (neighbour's optimum seeds the lower bound)."""
    policy = policy or PowerPolicy()
    results: dict[int, ExactResult] = {}
    warm = None
    for n in range(rng.n_lo, rng.n_last + 1):
        res = solve_exact(params, n, policy, settings.exact, start_m=warm, transitions=settings.reserve_transitions)
        results[n] = res
        if progress and res.feasible:
            progress(f"exact N={n}: coverage {res.coverage_km2:.3f} km2 (gap {res.gap_rel:.1e}, {res.status})")
        if res.feasible:
            warm = res.altitudes_m
    return results


def explain_infeasible(params: ModelParams, settings: PlannerSettings, rng: SearchRange) -> PlanInfeasibleError:
    """The binding constraint of an infeasible problem, with the value, for the error message.

    The least energy is searched over the whole kinematic N range (not the range cut by the
    Proposition 1 bound, which shrinks with the battery), transfers booked as in the plan.
    """
    pl, e = params.platform, params.energy
    if rng.n_lo > rng.n_hi_kinematic:
        return PlanInfeasibleError(
            f"C16/C6: no N meets the speed limits: the outer ring needs N >= {rng.n_lo} for "
            f"speed_max_mps={pl.speed_max_mps:g} and bank_angle_max_deg={pl.bank_angle_max_deg:g}, but ring 1 "
            f"stalls (lift_coefficient_max={pl.lift_coefficient_max:g}) for N > {rng.n_hi_kinematic}"
        )
    n_hi = min(rng.n_hi_kinematic, settings.n_max)
    best_energy, best_n = least_energy_over_n(params, rng.n_lo, n_hi, settings.reserve_transitions)
    budget_wh = (e.battery_initial_j - e.battery_reserve_j) / 3600.0
    return PlanInfeasibleError(
        f"C14: battery_initial_wh={e.battery_initial_wh:g} too small (usable {budget_wh:.1f} Wh above the "
        f"reserve {e.battery_reserve_wh:g} Wh): the least energy any N in {rng.n_lo}..{n_hi} needs is "
        f"{best_energy / 3600.0:.1f} Wh at N={best_n}"
    )


def least_energy_over_n(params: ModelParams, n_lo: int, n_hi: int, transitions: bool = True) -> tuple[float, int]:
    """The least energy (J) any plan needs over N in n_lo..n_hi (C14 ignored), and that N."""
    best_energy, best_n = math.inf, n_lo
    for n in range(n_lo, n_hi + 1):
        used, _ = least_energy_j(params, n, samples=9, transitions=transitions)
        if used < best_energy:
            best_energy, best_n = used, n
    return best_energy, best_n


def plan(
    params: ModelParams,
    settings: PlannerSettings = PlannerSettings(),
    progress: Progress | None = None,
    policy: PowerPolicy | None = None,
    with_exact: bool = False,
) -> PlanResult:
    """Solve (P1) with the ring transfers booked in C14 (``settings.reserve_transitions``).

    The paper's plan jumps between rings for free; the platform flies the transfers of
    ``haps_model.transitions``. Their battery change is a smooth function of the altitudes and is
    part of the problem solved (SCA and exact alike), so the plan's certificate covers the mission
    that is flown: the lowest flown level, transfers included, is at or above the reserve.
    """
    result = _plan_once(params, settings, progress, policy, with_exact)
    result.transitions_booked = settings.reserve_transitions
    result.transition_energy_wh = -float(np.sum(transition_battery_change_j(params, result.schedule))) / 3600.0
    result.lowest_battery_wh = float(np.min(mission_battery_j(params, result.schedule))) / 3600.0
    return result


def _plan_once(
    params: ModelParams,
    settings: PlannerSettings,
    progress: Progress | None,
    policy: PowerPolicy | None,
    with_exact: bool,
) -> PlanResult:
    """Algorithm 1 (or the exact search) for one parameter set: pick N*, build and check the schedule.

    ``with_exact`` also runs the exact search when the method is algorithm1 (for the gap report).
    """
    policy = policy or PowerPolicy()
    terms = ModelTerms(params)
    t0 = time.perf_counter()
    rng = search_range(params, settings, terms)
    timings = {"n_bound": time.perf_counter() - t0}
    if progress:
        progress(
            f"N range {rng.n_lo}..{rng.n_last} (kinematic N_hi={rng.n_hi_kinematic}, "
            f"N_up P7={rng.n_up_sca}, P6 exact={rng.n_up_exact})"
        )
    sca_results: dict[int, ScaResult] = {}
    exact_results: dict[int, ExactResult] = {}
    if rng.n_lo <= rng.n_last:
        if settings.method == "algorithm1":
            t = time.perf_counter()
            sca_results = run_algorithm1(params, settings, rng, policy, progress, terms)
            timings["algorithm1"] = time.perf_counter() - t
        if settings.method == "exact" or with_exact:
            t = time.perf_counter()
            exact_results = run_exact(params, settings, rng, policy, progress)
            timings["exact"] = time.perf_counter() - t
    if settings.method == "algorithm1":
        coverages = {n: r.coverage_km2 for n, r in sca_results.items() if r.feasible}
        altitudes = {n: r.altitudes_m for n, r in sca_results.items() if r.feasible}
    else:
        coverages = {n: r.coverage_km2 for n, r in exact_results.items() if r.feasible}
        altitudes = {n: r.altitudes_m for n, r in exact_results.items() if r.feasible}
    if not coverages:
        raise explain_infeasible(params, settings, rng)
    n_star = _select(coverages, settings.coverage_rtol)
    z_star = altitudes[n_star]
    assert z_star is not None  # feasible results carry their altitudes
    schedule = schedule_for(params, z_star, n_star, policy)
    report = evaluate(params, schedule)
    if settings.reserve_transitions and params.mission.num_sweeps > 1:
        e = params.energy
        report.add("C14_flown", mission_battery_j(params, schedule) - e.battery_reserve_j, e.battery_initial_j)
    violated = report.violated(1e-9)
    if violated:
        name = max(violated, key=violated.__getitem__)
        raise PlanInfeasibleError(
            f"{name}: the plan at N={n_star} violates it by {violated[name]:.3e} (relative); refusing to return it"
        )
    return PlanResult(
        method=settings.method,
        n_star=n_star,
        altitudes_m=z_star,
        schedule=schedule,
        report=report,
        coverage_km2=coverage_km2(params, z_star),
        coverage_paper_km2=coverage_paper_km2(params, z_star, n_star),
        search=rng,
        sca_per_n=sca_results,
        exact_per_n=exact_results,
        timings_s=timings,
    )


@dataclass
class BenchmarkResult:
    name: str
    policy: PowerPolicy
    slots_per_sweep: int
    feasible: bool
    altitudes_m: NDArray | None = None
    coverage_km2: float = 0.0
    energy_used_wh: float = 0.0
    schedule: Schedule | None = None
    sca: ScaResult | None = None


def run_benchmarks(
    params: ModelParams, result: PlanResult, settings: PlannerSettings = PlannerSettings()
) -> dict[str, BenchmarkResult]:
    """Benchmarks 1 and 2 (docs/model.md deviation 10) at the proposed method's N*, by the same SCA machinery.

    Benchmark 1 holds P_Rad at the peak of the proposed profile in every slot; Benchmark 2 holds
    P_Com at its peak. Neither adapts per slot, so both spend more energy for the same altitudes.
    """
    s = result.schedule
    cases = {
        "benchmark1_constant_radar": PowerPolicy(FIXED_RADAR, float(np.max(s.p_rad_w))),
        "benchmark2_constant_comm": PowerPolicy(FIXED_COMM, float(np.max(s.p_com_w))),
    }
    out = {}
    for name, policy in cases.items():
        res = run_p5(params, result.n_star, policy, settings.sca, transitions=settings.reserve_transitions)
        bench = BenchmarkResult(name=name, policy=policy, slots_per_sweep=result.n_star, feasible=res.feasible, sca=res)
        if res.feasible and res.altitudes_m is not None:
            sched = schedule_for(params, res.altitudes_m, result.n_star, policy)
            if not exactly_feasible(params, res.altitudes_m, result.n_star, policy, settings.reserve_transitions):
                bench.feasible = False
            else:
                bench.altitudes_m, bench.coverage_km2, bench.schedule = res.altitudes_m, res.coverage_km2, sched
                bench.energy_used_wh = float(sched.energy_initial_j - np.min(sched.energy_j)) / 3600.0
        out[name] = bench
    return out
