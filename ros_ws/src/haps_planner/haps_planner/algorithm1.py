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
from haps_model.transitions import transition_battery_change_j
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
from .sca import ModelTerms, ScaResult, ScaSettings, run_p5, run_p7, schedule_for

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
    reserve_transitions: bool = True  # keep the ring transitions' energy in reserve (C14), haps_model.transitions
    transition_iterations: int = 6  # re-plans at most until that reserve covers the transitions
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
    transition_reserve_wh: float = 0.0  # energy held back for them in C14 (>= transition_energy_wh)
    transition_iterations: int = 0
    planning_params: ModelParams | None = None  # the parameters solved (reserve raised for the transitions)

    @property
    def energy_used_wh(self) -> float:
        return float(self.schedule.energy_initial_j - np.min(self.schedule.energy_j)) / 3600.0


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
        res = run_p5(params, n, policy, settings.sca, start_m=warm, terms=terms)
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
        res = solve_exact(params, n, policy, settings.exact, start_m=warm)
        results[n] = res
        if progress and res.feasible:
            progress(f"exact N={n}: coverage {res.coverage_km2:.3f} km2 (certified gap {res.gap_rel:.1e})")
        if res.feasible:
            warm = res.altitudes_m
    return results


def explain_infeasible(params: ModelParams, rng: SearchRange) -> PlanInfeasibleError:
    """The binding constraint of an infeasible problem, with the value, for the error message."""
    pl, e = params.platform, params.energy
    if rng.n_lo > rng.n_hi_kinematic or rng.n_lo > rng.n_last:
        return PlanInfeasibleError(
            f"C16/C6: no N meets the speed limits: the outer ring needs N >= {rng.n_lo} for "
            f"speed_max_mps={pl.speed_max_mps:g} and bank_angle_max_deg={pl.bank_angle_max_deg:g}, but ring 1 "
            f"stalls (lift_coefficient_max={pl.lift_coefficient_max:g}) for N > {rng.n_hi_kinematic}"
            + (f" (search capped at {rng.n_last})" if rng.n_last < rng.n_hi_kinematic else "")
        )
    best_energy, best_n = math.inf, None
    for n in range(rng.n_lo, rng.n_last + 1):
        used, _ = least_energy_j(params, n, samples=9)
        if used < best_energy:
            best_energy, best_n = used, n
    budget_wh = (e.battery_initial_j - e.battery_reserve_j) / 3600.0
    return PlanInfeasibleError(
        f"C14: battery_initial_wh={e.battery_initial_wh:g} too small (usable {budget_wh:.1f} Wh above the "
        f"reserve {e.battery_reserve_wh:g} Wh): the least energy any N in {rng.n_lo}..{rng.n_last} needs is "
        f"{best_energy / 3600.0:.1f} Wh at N={best_n}"
    )


def plan(
    params: ModelParams,
    settings: PlannerSettings = PlannerSettings(),
    progress: Progress | None = None,
    policy: PowerPolicy | None = None,
    with_exact: bool = False,
) -> PlanResult:
    """Solve (P1) and keep the ring transitions' energy in reserve.

    The paper's plan jumps between rings for free; the platform flies the transfers of
    ``haps_model.transitions``. With ``settings.reserve_transitions`` the plan is solved with C14
    raised to E(n) >= reserve + (energy of the transfers at the plan's altitudes) and solved again
    until that reserve covers the transfers, so the flown battery never drops below the user's reserve.
    """
    base_reserve_wh = params.energy.battery_reserve_wh
    reserve_wh, result = base_reserve_wh, None
    iterations = max(1, settings.transition_iterations) if settings.reserve_transitions else 1
    for iteration in range(1, iterations + 1):
        planned = params if reserve_wh == base_reserve_wh else _with_reserve(params, reserve_wh)
        result = _plan_once(planned, settings, progress, policy, with_exact)
        need_wh = -float(np.sum(transition_battery_change_j(params, result.schedule))) / 3600.0
        result.transition_energy_wh, result.transition_reserve_wh = need_wh, reserve_wh - base_reserve_wh
        result.transition_iterations, result.planning_params = iteration, planned
        if not settings.reserve_transitions or base_reserve_wh + need_wh <= reserve_wh + 1e-9:
            return result
        if progress:
            progress(f"transitions need {need_wh:.2f} Wh beyond the reserve: re-planning with it held back")
        reserve_wh = base_reserve_wh + need_wh * (1.0 + 1e-4)  # a hair above, so the next check passes
    assert result is not None  # the loop ran at least once
    raise PlanInfeasibleError(
        f"C14: the ring transitions' reserve did not settle after {iterations} plans "
        f"(last need {result.transition_energy_wh:.2f} Wh, reserve {result.transition_reserve_wh:.2f} Wh)"
    )


def _with_reserve(params: ModelParams, reserve_wh: float) -> ModelParams:
    if reserve_wh >= params.energy.battery_initial_wh:
        raise PlanInfeasibleError(
            f"C14: battery_initial_wh={params.energy.battery_initial_wh:g} cannot pay for the ring transitions "
            f"({reserve_wh - params.energy.battery_reserve_wh:.1f} Wh) on top of the reserve"
        )
    return params.replace(energy={"battery_reserve_wh": reserve_wh})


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
        raise explain_infeasible(params, rng)
    n_star = _select(coverages, settings.coverage_rtol)
    z_star = altitudes[n_star]
    assert z_star is not None  # feasible results carry their altitudes
    schedule = schedule_for(params, z_star, n_star, policy)
    report = evaluate(params, schedule)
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
        res = run_p5(params, result.n_star, policy, settings.sca)
        bench = BenchmarkResult(name=name, policy=policy, slots_per_sweep=result.n_star, feasible=res.feasible, sca=res)
        if res.feasible and res.altitudes_m is not None:
            sched = schedule_for(params, res.altitudes_m, result.n_star, policy)
            if not evaluate(params, sched).satisfied(1e-9):
                bench.feasible = False
            else:
                bench.altitudes_m, bench.coverage_km2, bench.schedule = res.altitudes_m, res.coverage_km2, sched
                bench.energy_used_wh = float(sched.energy_initial_j - np.min(sched.energy_j)) / 3600.0
        out[name] = bench
    return out
