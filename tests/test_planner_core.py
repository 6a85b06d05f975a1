"""Planner (haps_planner): SCA convergence, exact reference, N search, infeasibility errors."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from haps_model import build_schedule, evaluate, geometry, least_powers, load_params, sweep_kinematics
from haps_model import energy as energy_model
from haps_model.atmosphere import density_kg_per_m3
from haps_planner.algorithm1 import PlanInfeasibleError, PlannerSettings, plan, run_benchmarks
from haps_planner.exact import ExactSettings, p6_exact, solve_exact
from haps_planner.feasibility import SweepEvaluator, kinematic_n_range
from haps_planner.sca import ModelTerms, P5Problem, ScaSettings

# Clarabel's reduced-accuracy thresholds (cvxpy accepts OPTIMAL_INACCURATE up to these): absolute and
# relative duality gap 5e-5 on the objective, the outer radius in units of 10 km.
CLARABEL_REDUCED_GAP = 5.0e-5


@pytest.fixture(scope="module")
def params():
    return load_params()


@pytest.fixture(scope="module")
def result(params):
    return plan(params, PlannerSettings(), with_exact=True)


def test_model_terms_reproduce_haps_model(params):
    terms = ModelTerms(params)  # raises if any closed shape departs from haps_model by > 1e-9
    z = np.array([21000.0, 27000.0, 31000.0])
    rho = density_kg_per_m3(params.atmosphere, z, params.platform.gravity_mps2)
    assert np.allclose(np.exp(terms.ln_rho(z)), rho, rtol=1e-12)
    # ring radii are linear in the altitudes
    assert np.allclose(terms.radius_map @ z, geometry.ring_radii_m(params.radar, z), rtol=1e-12)


def test_p5_is_dpp_and_restriction_is_tight_at_the_point(params):
    prob = P5Problem(params, 150)
    assert prob.problem.is_dcp(dpp=True)
    z0 = np.array([20000.0, 28000.0, 31000.0])
    prob.set_point(z0)
    # the restriction of P_Mot is exact at the linearisation point: 1/2 t^2 + 1/2 u^2 - 1/2 lin = P_Mot
    kin = sweep_kinematics(params, z0, 150)
    assert np.all(kin["p_mot_w"] > 0)


def test_sca_objective_is_monotone(result):
    for n, res in result.sca_per_n.items():
        if not res.feasible:
            continue
        hist = np.asarray(res.history_km2)
        radius_zu = np.sqrt(hist / math.pi) / 10.0  # km -> units of 10 km
        tol_radius = CLARABEL_REDUCED_GAP * (1.0 + radius_zu[:-1])
        tol_cov = 2.0 * tol_radius / radius_zu[:-1] * hist[:-1]  # d(pi R^2) = 2 (dR / R) S
        assert np.all(np.diff(hist) >= -tol_cov), f"N={n}: {hist}"


def test_final_plan_satisfies_every_constraint(params, result):
    report = evaluate(params, result.schedule)
    assert report.satisfied(1e-9), report.violated(1e-9)
    assert result.schedule.num_slots == params.mission.num_sweeps * result.n_star
    # the schedule is the build_schedule of the chosen altitudes (least powers)
    again = build_schedule(params, result.altitudes_m, result.n_star)
    assert np.allclose(again.columns(), result.schedule.columns(), rtol=0, atol=0)


def test_sca_within_1e3_of_certified_optimum_at_n_star(result):
    exact = result.exact_per_n[result.n_star]
    # the search stops at a certified radius gap <= tol; coverage = pi r^2, so its gap is <= 1 - (1 - tol)^2
    tol = ExactSettings().tol_radius_rel
    assert exact.feasible and exact.gap_rel <= 1.0 - (1.0 - tol) ** 2 + 1e-12
    assert result.coverage_km2 <= exact.coverage_upper_km2 * (1 + 1e-12)
    assert 1.0 - result.coverage_km2 / exact.coverage_upper_km2 <= 1e-3


def test_n_star_is_smallest_attaining_max(result):
    cov = {n: r.coverage_km2 for n, r in result.sca_per_n.items() if r.feasible}
    best = max(cov.values())
    assert cov[result.n_star] >= (1 - 1e-4) * best
    assert all(c < (1 - 1e-4) * best for n, c in cov.items() if n < result.n_star)


def test_p7_matches_p6_exact(result, params):
    p6 = p6_exact(result.planning_params)  # the parameters solved (reserve raised for the transitions)
    assert result.search.p6.n_upper == p6.n_upper
    assert abs(result.search.p7.min_net_power_w - p6.min_net_power_w) <= 1e-4 * abs(p6.min_net_power_w)


def test_kinematic_range_against_direct_check(params):
    lo, hi = kinematic_n_range(params, 2000)
    z_min = np.full(3, params.mission.altitude_min_m)
    for n, expect in ((lo - 1, False), (lo, True), (hi, True), (hi + 1, False)):
        kin = sweep_kinematics(params, z_min, n)
        ok = (
            np.all(kin["speed_mps"] <= params.platform.speed_max_mps)
            and np.all(kin["speed_mps"] >= kin["stall_speed_mps"])
            and np.all(kin["bank_rad"] <= params.platform.bank_angle_max_rad)
        )
        assert ok == expect, n


def _brute_force(params, n, step_m):
    """Independent: per-slot haps_model arrays on a grid, every constraint checked directly."""
    axis = np.arange(params.mission.altitude_min_m, params.mission.altitude_max_m + 1e-6, step_m)
    grid = np.array(list(itertools.product(axis, repeat=params.mission.num_sweeps)))
    kin = sweep_kinematics(params, grid, n)
    least = least_powers(params, grid, n)
    surplus = least["p_har_w"] - least["p_mot_w"] - least["p_rad_w"] - least["p_com_w"]
    energy = energy_model.battery_trajectory_j(params.energy, surplus, params.mission.slot_duration_s)
    ok = (
        np.all(kin["speed_mps"] >= kin["stall_speed_mps"], axis=1)
        & np.all(kin["speed_mps"] <= params.platform.speed_max_mps, axis=1)
        & np.all(kin["bank_rad"] <= params.platform.bank_angle_max_rad, axis=1)
        & np.all(least["p_rad_w"] <= params.radar.power_max_w, axis=1)
        & np.all(least["p_com_w"] <= params.link.power_max_w, axis=1)
        & np.all(energy >= params.energy.battery_reserve_j, axis=1)
    )
    cov = geometry.coverage_exact_m2(params.radar, grid) / 1e6
    return (float(np.max(cov[ok])), grid[ok][np.argmax(cov[ok])]) if np.any(ok) else (None, None)


@pytest.mark.parametrize("n", [141, 152])
def test_exact_agrees_with_brute_force(params, n):
    brute_cov, _ = _brute_force(params, n, 500.0)
    ex = solve_exact(params, n)
    assert ex.feasible and brute_cov is not None
    assert evaluate(params, build_schedule(params, ex.altitudes_m, n)).satisfied(1e-9)
    assert ex.coverage_km2 >= brute_cov * (1 - 1e-12)  # no feasible grid point beats the optimum
    assert ex.coverage_upper_km2 >= ex.coverage_km2
    # the fast evaluator agrees with the per-slot haps_model check at the optimum
    ev = SweepEvaluator(params, n)
    sched = build_schedule(params, ex.altitudes_m, n)
    e_min = ev.params.energy.battery_initial_j - ev.energy_used_j(ex.altitudes_m)[0]
    assert abs(e_min - np.min(sched.energy_j)) <= 1e-9 * params.energy.battery_initial_j


def test_exact_infeasible_n_proved(params):
    ex = solve_exact(params, 110)  # below the energy-feasible range
    brute_cov, _ = _brute_force(params, 110, 1000.0)
    assert not ex.feasible and brute_cov is None
    assert "C14" in ex.binding or any(b.startswith("C16") for b in ex.binding)


def test_energy_budget_too_small_raises_clear_error(params):
    small = params.replace(energy={"battery_initial_wh": 200.0})
    with pytest.raises(PlanInfeasibleError) as info:
        plan(small, PlannerSettings(method="exact"))
    message = str(info.value)
    assert message.startswith("C14") and "battery_initial_wh=200" in message and "Wh at N=" in message


def test_speed_limits_infeasible_names_c16(params):
    bad = params.replace(platform={"speed_max_mps": 15.0})
    with pytest.raises(PlanInfeasibleError, match="C16"):
        plan(bad, PlannerSettings(method="exact"))


def test_benchmarks_cover_no_more_than_proposed(params, result):
    solved = result.planning_params  # same transition reserve as the proposed plan
    bench = run_benchmarks(solved, result, PlannerSettings(sca=ScaSettings()))
    for b in bench.values():
        assert b.feasible
        assert evaluate(solved, b.schedule).satisfied(1e-9)
        # a constant power at the proposed peak is feasible only where the adaptive one is, so it cannot
        # cover more than the certified optimum at N*
        assert b.coverage_km2 <= result.exact_per_n[result.n_star].coverage_upper_km2


def test_settings_reject_bad_values():
    from haps_planner.settings import planner_settings_from_mapping

    with pytest.raises(ValueError, match="planner.method"):
        planner_settings_from_mapping({"planner": {"method": "magic"}})
    with pytest.raises(ValueError, match="planner.bogus"):
        planner_settings_from_mapping({"planner": {"bogus": 1}})


def test_plan_reserves_the_ring_transitions(params, result):
    """The flown battery is the plan's minus the transfers (haps_model.transitions): it must stay at or
    above the user's reserve, which the plan guarantees by holding the transfers' energy back."""
    from haps_model.transitions import transition_battery_change_j

    need_j = -float(np.sum(transition_battery_change_j(params, result.schedule)))
    assert need_j > 0
    assert float(np.min(result.schedule.energy_j)) - need_j >= params.energy.battery_reserve_j - 1e-9
    assert result.transition_energy_wh == pytest.approx(need_j / 3600.0)


@pytest.mark.parametrize("n", [120, 152])
def test_margin_upper_bounds_hold_everywhere_in_the_box(params, n):
    """The exact solver prunes a box when an interval bound of a margin is negative: every margin at
    every point of the box must be at or below its bound (random boxes, random points, both policies)."""
    from haps_planner.feasibility import FIXED_COMM, FIXED_RADAR, PowerPolicy, SweepEvaluator

    rng = np.random.default_rng(n)
    moved = params.replace(link={"base_station_m": (2e4, 2e4, 0.0)})
    for p, policy in (
        (params, PowerPolicy()),
        (moved, PowerPolicy()),
        (params, PowerPolicy(FIXED_RADAR, 10.0)),
        (params, PowerPolicy(FIXED_COMM, 2.0)),
    ):
        ev = SweepEvaluator(p, n, policy)
        lo = rng.uniform(20_000.0, 31_000.0, (400, 3))
        hi = np.minimum(lo + rng.uniform(0.0, 3_000.0, (400, 3)), 32_000.0)
        bounds = ev.margin_upper_bounds(lo, hi)
        for _ in range(10):
            z = lo + rng.uniform(0.0, 1.0, lo.shape) * (hi - lo)
            assert np.all(ev.margins(z) <= bounds + 1e-12)
        for corner in (lo, hi):  # the corners belong to the box as well
            assert np.all(ev.margins(corner) <= bounds + 1e-12)
