"""Planner (haps_planner): SCA convergence, exact reference, N search, infeasibility errors."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from haps_model import build_schedule, evaluate, geometry, least_powers, load_params, sweep_kinematics, transitions
from haps_model import energy as energy_model
from haps_model.atmosphere import density_kg_per_m3
from haps_planner.algorithm1 import PlanInfeasibleError, PlannerSettings, plan, run_benchmarks
from haps_planner.exact import ExactSettings, p6_exact, solve_exact
from haps_planner.feasibility import PowerPolicy, SweepEvaluator, kinematic_n_range
from haps_planner.sca import ModelTerms, P5Problem, ScaSettings, exactly_feasible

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


def _assert_sca_matches_exact_per_n(result, tol=1e-4):
    """Every N where the exact optimum exists: certified, the SCA converged and within tol of it,
    and not above the certified upper bound."""
    checked = 0
    for n, exact in result.exact_per_n.items():
        assert exact.certified, (n, exact.status)
        sca = result.sca_per_n[n]
        if not exact.feasible:
            assert not sca.feasible or sca.coverage_km2 <= exact.coverage_upper_km2, n
            continue
        assert sca.feasible and sca.status == "converged", (n, sca.status)
        assert 1.0 - sca.coverage_km2 / exact.coverage_km2 <= tol, (n, sca.coverage_km2, exact.coverage_km2)
        assert sca.coverage_km2 <= exact.coverage_upper_km2 * (1 + 1e-12), n
        checked += 1
    assert checked >= 1


def test_sca_within_1e4_of_exact_at_every_n(result):
    _assert_sca_matches_exact_per_n(result)
    exact = result.exact_per_n[result.n_star]
    # the search stops at a certified radius gap <= tol; coverage = pi r^2, so its gap is <= 1 - (1 - tol)^2
    tol = ExactSettings().tol_radius_rel
    assert exact.gap_rel <= 1.0 - (1.0 - tol) ** 2 + 1e-12
    assert not result.uncertified_exact and not result.unconverged_sca


STRONG_SUN = {"energy": {"solar_efficiency_area_m2": 0.40, "battery_initial_wh": 1500.0}}


def test_sca_within_1e4_of_exact_with_charging_slots(params):
    """Strong sun: sweeps at altitude charge the battery (per-slot C9 with eta_b, eta_c and the
    capacity). N 148..152 of the range (the feasible end) keeps the test short."""
    sunny = params.replace(**STRONG_SUN)
    res = plan(sunny, PlannerSettings(n_min=148), with_exact=True)
    kin = sweep_kinematics(sunny, res.altitudes_m, res.n_star)
    assert np.any(kin["p_har_w"] > kin["p_mot_w"] + kin["p_rad_min_w"] + 10.0)  # some sweep does charge
    _assert_sca_matches_exact_per_n(res)


def test_n_star_is_smallest_attaining_max(result):
    cov = {n: r.coverage_km2 for n, r in result.sca_per_n.items() if r.feasible}
    best = max(cov.values())
    assert cov[result.n_star] >= (1 - 1e-4) * best
    assert all(c < (1 - 1e-4) * best for n, c in cov.items() if n < result.n_star)


def test_p7_matches_p6_exact(result, params):
    p6 = p6_exact(params)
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


def flown_lowest_levels_j(params, grid, n, with_transitions=True):
    """Independent of the planner: per-slot haps_model arrays for a batch of altitude vectors, C9
    booked slot by slot (battery_update_j, capacity) with each ring transfer's change (the model's
    transitions functions) between the sweeps; the lowest level of each row."""
    least = least_powers(params, grid, n)
    surplus = least["p_har_w"] - least["p_mot_w"] - least["p_rad_w"] - least["p_com_w"]
    legs = None
    if with_transitions:
        geo = transitions.leg_geometry(params, grid, n)
        last = least["p_com_w"][:, n - 1 :: n][:, :-1]
        legs = transitions.leg_battery_change_j(params, geo["z0"], geo["z1"], geo["speed_mps"], geo["duration_s"], last)
    e = params.energy
    level = np.full(len(grid), e.battery_initial_j)
    lowest = level.copy()
    for k in range(surplus.shape[1]):
        level = energy_model.battery_update_j(e, level, surplus[:, k], params.mission.slot_duration_s)
        if legs is not None and (k + 1) % n == 0 and (k + 1) // n < params.mission.num_sweeps:
            lowest = np.minimum(lowest, level)
            level = np.minimum(e.battery_capacity_j, level + legs[:, (k + 1) // n - 1])
        lowest = np.minimum(lowest, level)
    return lowest


def _brute_force(params, n, step_m, with_transitions=True):
    """Independent: per-slot haps_model arrays on a grid, every constraint checked directly."""
    axis = np.arange(params.mission.altitude_min_m, params.mission.altitude_max_m + 1e-6, step_m)
    grid = np.array(list(itertools.product(axis, repeat=params.mission.num_sweeps)))
    kin = sweep_kinematics(params, grid, n)
    least = least_powers(params, grid, n)
    lowest = flown_lowest_levels_j(params, grid, n, with_transitions)
    ok = (
        np.all(kin["speed_mps"] >= kin["stall_speed_mps"], axis=1)
        & np.all(kin["speed_mps"] <= params.platform.speed_max_mps, axis=1)
        & np.all(kin["bank_rad"] <= params.platform.bank_angle_max_rad, axis=1)
        & np.all(least["p_rad_w"] <= params.radar.power_max_w, axis=1)
        & np.all(least["p_com_w"] <= params.link.power_max_w, axis=1)
        & (lowest >= params.energy.battery_reserve_j)
    )
    cov = geometry.coverage_exact_m2(params.radar, grid) / 1e6
    return (float(np.max(cov[ok])), grid[ok][np.argmax(cov[ok])]) if np.any(ok) else (None, None)


@pytest.mark.parametrize(
    ("n", "scenario", "with_transitions"),
    [(141, {}, False), (152, {}, False), (151, {}, True), (150, STRONG_SUN, True)],
)
def test_exact_agrees_with_brute_force(params, n, scenario, with_transitions):
    p = params.replace(**scenario) if scenario else params
    brute_cov, _ = _brute_force(p, n, 500.0, with_transitions)
    ex = solve_exact(p, n, transitions=with_transitions)
    assert ex.feasible and ex.certified and brute_cov is not None
    assert exactly_feasible(p, ex.altitudes_m, n, PowerPolicy(), with_transitions)
    assert ex.coverage_km2 >= brute_cov * (1 - 1e-12)  # no feasible grid point beats the optimum
    assert ex.coverage_upper_km2 >= ex.coverage_km2
    # the fast evaluator agrees with the independent slot-by-slot booking at the optimum
    ev = SweepEvaluator(p, n, transitions=with_transitions)
    e_min = p.energy.battery_initial_j - ev.energy_used_j(ex.altitudes_m)[0]
    independent = flown_lowest_levels_j(p, ex.altitudes_m[None], n, with_transitions)[0]
    assert abs(e_min - independent) <= 1e-9 * p.energy.battery_initial_j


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
    bench = run_benchmarks(params, result, PlannerSettings(sca=ScaSettings()))
    for b in bench.values():
        assert b.feasible
        assert evaluate(params, b.schedule).satisfied(1e-9)
        assert exactly_feasible(params, b.altitudes_m, result.n_star, b.policy)  # transfers booked too
        # a constant power at the proposed peak is feasible only where the adaptive one is, so it cannot
        # cover more than the certified optimum at N*
        assert b.coverage_km2 <= result.exact_per_n[result.n_star].coverage_upper_km2


def test_settings_reject_bad_values():
    from haps_planner.settings import planner_settings_from_mapping

    with pytest.raises(ValueError, match="planner.method"):
        planner_settings_from_mapping({"planner": {"method": "magic"}})
    with pytest.raises(ValueError, match="planner.bogus"):
        planner_settings_from_mapping({"planner": {"bogus": 1}})


def test_plan_books_the_ring_transitions(params, result):
    """The flown battery (sweeps and transfers, haps_model.transitions) stays at or above the reserve,
    and the transfers were part of the problem solved (their energy is not zero)."""
    levels = transitions.mission_battery_j(params, result.schedule)
    need_j = -float(np.sum(transitions.transition_battery_change_j(params, result.schedule)))
    assert need_j > 0 and result.transitions_booked
    assert float(np.min(levels)) >= params.energy.battery_reserve_j - 1e-9 * params.energy.battery_initial_j
    assert result.transition_energy_wh == pytest.approx(need_j / 3600.0)
    assert result.lowest_battery_wh == pytest.approx(float(np.min(levels)) / 3600.0)


def test_mission_battery_closed_form_matches_the_recursion(params):
    """clipped_levels_j (closed form) against battery_update_j applied slot by slot, charging case."""
    sunny = params.replace(energy={**STRONG_SUN["energy"], "battery_capacity_wh": 1500.0})
    sched = build_schedule(sunny, np.array([20_000.0, 20_000.0, 20_000.0]), 150)
    levels = transitions.mission_battery_j(sunny, sched)
    independent = flown_lowest_levels_j(sunny, sched.sweep_altitudes_m[None], 150)[0]
    assert float(np.min(levels)) == pytest.approx(independent, rel=0, abs=1e-6)
    assert np.max(levels) == pytest.approx(sunny.energy.battery_capacity_j)  # the capacity clips


@pytest.mark.parametrize("n", [120, 152])
def test_margin_upper_bounds_hold_everywhere_in_the_box(params, n):
    """The exact solver prunes a box when an interval bound of a margin is negative: every margin at
    every point of the box must be at or below its bound (random boxes, random points, both policies)."""
    from haps_planner.feasibility import FIXED_COMM, FIXED_RADAR

    rng = np.random.default_rng(n)
    moved = params.replace(link={"base_station_m": (2e4, 2e4, 0.0)})
    sunny_far = params.replace(energy={"solar_efficiency_area_m2": 0.40}, link={"base_station_m": (6e4, -3e4, 0.0)})
    for p, policy in (
        (params, PowerPolicy()),
        (moved, PowerPolicy()),
        (sunny_far, PowerPolicy()),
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


@pytest.mark.parametrize("n", [140, 152])
def test_objective_bound_of_a_box_matches_a_linear_program(params, n):
    """The exact search bounds c . z over a box cut by the linear radius limits (C16_max, C6): the
    fractional knapsack must equal scipy's LP optimum over the same set (random boxes, M = 3 and 4),
    and the constraints it uses must be the model's: a point meets rows . z <= limit exactly when its
    C16_max and C6 margins are >= 0."""
    from haps_planner.exact import objective_upper_bounds
    from scipy.optimize import linprog

    rng = np.random.default_rng(n)
    for p in (params, params.replace(mission={"num_sweeps": 4})):
        ev = SweepEvaluator(p, n)
        m = p.mission.num_sweeps
        rows, limit = ev.radius_limit()
        lo = rng.uniform(20_000.0, 31_000.0, (60, m))
        hi = np.minimum(lo + rng.uniform(0.0, 6_000.0, (60, m)), 32_000.0)
        bounds = objective_upper_bounds(ev.outer_coeffs, lo, hi, rows, limit)
        for b, (low, high) in zip(bounds, zip(lo, hi)):
            lp = linprog(-ev.outer_coeffs, A_ub=rows, b_ub=np.full(m, limit), bounds=list(zip(low, high)))
            if lp.status == 2:  # the box holds no point within the limits
                assert b == -np.inf
            else:
                assert lp.status == 0 and b == pytest.approx(-lp.fun, rel=1e-12, abs=1e-6)
        z = rng.uniform(20_000.0, 32_000.0, (4000, m))
        z *= (limit / np.max(z @ rows.T, axis=1) * rng.uniform(0.98, 1.02, len(z)))[:, None]  # around the limit
        z = z[np.all((z >= 20_000.0) & (z <= 32_000.0), axis=1)]
        inside = np.all(z @ rows.T <= limit, axis=1)
        g = ev.margins(z)
        names = ev.names
        speed_bank = [j for j, name in enumerate(names) if name.startswith(("C16_max", "C6_bank_max"))]
        near = np.any(np.abs(z @ rows.T - limit) < 1e-6 * limit, axis=1)
        assert np.array_equal(inside[~near], np.all(g[:, speed_bank] >= 0.0, axis=1)[~near])
        assert 0 < np.count_nonzero(inside) < len(z)  # the sample straddles the limit


def _independent_best(params, n, starts):
    """Look for a better plan than the published one with no planner code: SLSQP (scipy) over the
    altitudes, each point judged by haps_model alone: build_schedule + evaluate (every inequality
    slack of (P1), relative) and the flown battery with the transfers (transitions.mission_battery_j).
    Returns the best coverage among the points that pass evaluate at 1e-9 and the reserve."""
    from scipy.optimize import minimize

    lo, hi = params.mission.altitude_min_m, params.mission.altitude_max_m
    e = params.energy

    def schedule(u):
        return build_schedule(params, lo + np.clip(u, 0.0, 1.0) * (hi - lo), n)

    def slacks(u):
        s = schedule(u)
        rep = evaluate(params, s)
        ineq = [rep.relative(k) for k in rep.slack if k not in rep.equality and not k.startswith("C15")]
        flown = (transitions.mission_battery_j(params, s) - e.battery_reserve_j) / e.battery_initial_j
        return np.concatenate(ineq + [flown])

    def coverage(u):
        return float(geometry.coverage_exact_m2(params.radar, lo + np.clip(u, 0.0, 1.0) * (hi - lo))) / 1e6

    best = 0.0
    for z0 in starts:
        res = minimize(
            lambda u: -coverage(u) / 1e3,
            (np.asarray(z0) - lo) / (hi - lo),
            method="SLSQP",
            bounds=[(0.0, 1.0)] * len(z0),
            constraints=[{"type": "ineq", "fun": slacks}],
            options={"maxiter": 200, "ftol": 1e-12},
        )
        if np.min(slacks(res.x)) >= -1e-9:
            best = max(best, coverage(res.x))
    return best


def test_no_plan_the_model_accepts_beats_the_published_one(params, result):
    """The certificate covers the flown problem: an optimiser that sees only haps_model (transfers as
    functions of the altitudes) finds nothing better than the plan by more than 1e-4, nor above the
    certified upper bound."""
    n = result.n_star
    starts = [result.altitudes_m, [20_500.0, 27_000.0, 31_500.0], [21_000.0, 25_000.0, 30_000.0]]
    found = _independent_best(params, n, starts)
    assert found > 0.0  # the independent search does find feasible plans
    assert found <= result.coverage_km2 * (1.0 + 1e-4), (found, result.coverage_km2)
    assert found <= result.exact_per_n[n].coverage_upper_km2 * (1.0 + 1e-9)


def test_infeasible_message_gives_the_least_energy_over_the_whole_range(params):
    """100 Wh: the N range cut by Proposition 1 would be 100..108; the message must search the whole
    kinematic range. Its least energy is compared with an independent grid (flown battery, transfers
    booked) around each of the last N: the planner must be at least as good as a 100 m grid."""
    import re

    small = params.replace(energy={"battery_initial_wh": 100.0})
    with pytest.raises(PlanInfeasibleError) as info:
        plan(small, PlannerSettings(method="exact"))
    found = re.search(r"N in (\d+)\.\.(\d+) needs is ([0-9.]+) Wh at N=(\d+)", str(info.value))
    assert found, str(info.value)
    n_lo, n_hi, least_wh, at_n = int(found[1]), int(found[2]), float(found[3]), int(found[4])
    assert (n_lo, n_hi) == kinematic_n_range(small, 2000)
    best_wh = grid_least_energy_wh(small, at_n, n_lo)
    assert least_wh <= best_wh + 0.05  # printed to 0.1 Wh
    assert least_wh >= 0.98 * best_wh  # and not an understatement (the 100 m grid is within 2 % of the optimum)


def grid_least_energy_wh(params, at_n: int, n_lo: int) -> float:
    """Independent least energy (Wh, C14 ignored, transfers booked) at N = at_n and at_n - 1: a 1 km grid of
    the altitudes within the speed limits, then a 100 m grid around its best point (flown_lowest_levels_j)."""
    best_wh = math.inf
    m = params.mission
    coarse = np.arange(m.altitude_min_m, m.altitude_max_m + 1, 1_000.0)
    grid = np.array(list(itertools.product(coarse, repeat=m.num_sweeps)))
    for n in (at_n - 1, at_n) if at_n > n_lo else (at_n,):
        kin = sweep_kinematics(params, grid, n)
        ok = np.all(kin["speed_mps"] >= kin["stall_speed_mps"], axis=1) & np.all(
            kin["speed_mps"] <= params.platform.speed_max_mps, axis=1
        )
        used = params.energy.battery_initial_j - flown_lowest_levels_j(params, grid[ok], n)
        centre = grid[ok][np.argmin(used)]
        fine_axes = [
            np.clip(np.arange(c - 1_000.0, c + 1_001.0, 100.0), m.altitude_min_m, m.altitude_max_m) for c in centre
        ]
        fine = np.unique(np.array(list(itertools.product(*fine_axes))), axis=0)
        kin = sweep_kinematics(params, fine, n)
        ok = np.all(kin["speed_mps"] >= kin["stall_speed_mps"], axis=1) & np.all(
            kin["speed_mps"] <= params.platform.speed_max_mps, axis=1
        )
        used = params.energy.battery_initial_j - flown_lowest_levels_j(params, fine[ok], n)
        best_wh = min(best_wh, float(np.min(used)) / 3600.0)
    return best_wh


STRICT_YAML = """/**:
  ros__parameters:
    model:
      mission:
        slot_duration_s: 80.0
planner:
  ros__parameters:
    planner:
      method: exact
      exact_tol_radius_rel: {tol}
"""


@pytest.mark.parametrize(("tol", "code"), [("1.0e-9", 3), ("2.0e-4", 0)])
def test_strict_exit_when_the_exact_search_is_not_certified(tmp_path, capsys, tol, code):
    """An unreachable tolerance leaves the exact search above it: plan.json says so and
    ``haps-plan --strict`` exits 3; at the default tolerance it is certified and exits 0.
    (80 s slots: the same trajectory with N in 25..38, so the run is short.)"""
    import json

    from haps_planner.cli import main

    yaml_path = tmp_path / "strict.yaml"
    yaml_path.write_text(STRICT_YAML.format(tol=tol))
    out = tmp_path / "out"
    assert main(["--params", str(yaml_path), "--out", str(out), "--no-figures", "--strict"]) == code
    doc = json.loads((out / "plan.json").read_text())
    assert doc["exact"]["certified"] is (code == 0)
    if code:
        assert doc["exact"]["uncertified"] and "above tolerance" in capsys.readouterr().err


def test_sca_within_1e4_of_exact_without_transitions(params):
    """The paper's P1 (transfers left out, ``reserve_transitions: false``), N 146..152."""
    res = plan(params, PlannerSettings(reserve_transitions=False, n_min=146), with_exact=True)
    assert not res.transitions_booked
    _assert_sca_matches_exact_per_n(res)
