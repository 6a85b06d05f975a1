"""Scenario suite, planning (issue 13 point 4): every scenario of tests/data/scenario_*.yaml is planned by
Algorithm 1 at full resolution together with the exact reference over the same N range, and its plan checked
slot by slot with haps_model.evaluate (every inequality slack >= 0, every equality residual at round-off), C8
also at 1000 instants of every slot with the link equations written out; the published plan is within 1e-4 of
the certified optimum; the infeasible one is refused naming C14 with the true least energy.

The exact search here certifies a radius gap of TEST_EXACT_TOL_RADIUS (scenario_runs), so its coverage gap is
at most 1 - (1 - 2.5e-5)^2 = 5e-5: its certified upper bound UB is above the true optimum and at most 5e-5
above its own best point. "Within 1e-4 of the optimum" is then checked against UB itself (a proof, not a
comparison of two approximations): coverage(plan) >= (1 - 1e-4) UB >= (1 - 1e-4) optimum, leaving the SCA
1e-4 - 5e-5 of its own. At the mission's default tolerance (2e-4 on the radius, coverage gap <= 4e-4) the same
check could not tell a plan 1e-4 off from one at the optimum. Planning all five at full resolution with the
exact search costs about 15 s of exact search in total (the SCA about 30 s), so no reduced slot count is used.
"""

from __future__ import annotations

import numpy as np
import pytest
from haps_model import evaluate
from haps_model.transitions import transition_battery_change_j
from scenario_runs import FEASIBLE, SCENARIOS, TEST_EXACT_TOL_RADIUS, in_slot_rate_margins, plan_scenario
from test_planner_core import grid_least_energy_wh

# build_schedule applies every equation in closed form, so an equality residual is double-precision round-off
# of a few operations on values of order one after evaluate's scaling: 1e-12 leaves three orders of room.
ROUND_OFF = 1e-12


@pytest.mark.parametrize("name", FEASIBLE)
def test_plan_meets_every_constraint_in_every_slot(name):
    planned = plan_scenario(name)
    params, schedule = planned.params, planned.schedule
    assert schedule.num_sweeps == params.mission.num_sweeps
    report = evaluate(params, schedule)
    for constraint in report.slack:
        relative = report.relative(constraint)
        assert relative.size, constraint
        if constraint in report.equality:
            assert float(np.max(np.abs(relative))) <= ROUND_OFF, (name, constraint, float(np.max(np.abs(relative))))
        else:
            worst = int(np.argmin(relative))
            assert relative[worst] >= -ROUND_OFF, (name, constraint, worst + 1, float(relative[worst]))
    assert report.slack["C8"].size == schedule.num_slots


@pytest.mark.parametrize("name", FEASIBLE)
def test_plan_meets_c8_at_every_instant_of_every_slot(name):
    """D_c >= (1 + mu) D_min at 1000 instants of each slot (tolerance as in test_c8_in_slot: sampling and
    rounding, 1e-9)."""
    planned = plan_scenario(name)
    margins = in_slot_rate_margins(planned.params, planned.schedule)
    assert float(margins.min()) >= planned.params.link.rate_margin - 1e-9


@pytest.mark.parametrize("name", FEASIBLE)
def test_plan_holds_the_transitions_back(name):
    """The lowest planned level leaves the ring transfers' energy above the user's reserve (C14 as flown)."""
    planned = plan_scenario(name)
    params, schedule = planned.params, planned.schedule
    need_j = -float(np.sum(transition_battery_change_j(params, schedule)))
    assert float(np.min(schedule.energy_j)) >= params.energy.battery_reserve_j + need_j * (1 - 1e-9)


def test_strong_sun_charges_in_some_slots():
    """The strong-sun scenario is in the charging regime it stands for: some slot's surplus is positive."""
    schedule = plan_scenario("strong_sun").schedule
    surplus = schedule.p_har_w - schedule.p_mot_w - schedule.p_rad_w - schedule.p_com_w
    assert np.any(surplus > 0.0) and np.any(surplus < 0.0)
    assert np.any(np.diff(np.concatenate([[schedule.energy_initial_j], schedule.energy_j])) > 0.0)


def test_off_centre_scenarios_vary_p_com_within_a_sweep():
    """The base-station scenarios are off-centre where it matters: the distance, hence P_Com, changes along a
    ring (with the base station on the axis it is constant per sweep)."""
    for name in ("bs_near", "bs_far"):
        schedule = plan_scenario(name).schedule
        n = schedule.slots_per_sweep
        ring = schedule.p_com_w[:n]
        assert float(ring.max() / ring.min()) > 1.5, name
    default = plan_scenario("default").schedule
    n = default.slots_per_sweep
    assert np.ptp(default.p_com_w[:n]) <= 1e-12 * default.p_com_w[0]


PLAN_TOL = 1e-4  # issue 13: the published plan within 1e-4 of the certified optimum


@pytest.mark.parametrize("name", FEASIBLE)
def test_plan_is_within_1e4_of_the_certified_optimum(name):
    """The exact reference certified at every N of the range (status "certified" or "infeasible", gap within
    the suite's tolerance); the published plan's coverage >= (1 - 1e-4) x the largest certified upper bound
    over all N (see the module docstring), and not above it."""
    result = plan_scenario(name).result
    assert result.exact_per_n and set(result.exact_per_n) == set(result.sca_per_n)
    assert not result.uncertified_exact, result.uncertified_exact
    feasible = {n: r for n, r in result.exact_per_n.items() if r.feasible}
    assert result.n_star in feasible
    for n, exact in feasible.items():
        assert exact.gap_rel <= 1.0 - (1.0 - TEST_EXACT_TOL_RADIUS) ** 2 + 1e-12, (n, exact.gap_rel)
    upper = max(r.coverage_upper_km2 for r in feasible.values())
    assert result.coverage_km2 >= (1.0 - PLAN_TOL) * upper, (name, result.coverage_km2, upper)
    assert result.coverage_km2 <= upper * (1.0 + 1e-12)


@pytest.mark.parametrize("name", FEASIBLE)
def test_sca_within_1e4_of_exact_at_every_n(name):
    """At every N of the range: the SCA converged, within 1e-4 of the exact point and not above that N's
    certified upper bound; where the exact search proves N infeasible the SCA has no plan either."""
    result = plan_scenario(name).result
    assert not result.unconverged_sca, result.unconverged_sca
    for n, exact in result.exact_per_n.items():
        sca = result.sca_per_n[n]
        if not exact.feasible:
            assert not sca.feasible, n
            continue
        assert sca.feasible and 1.0 - sca.coverage_km2 / exact.coverage_km2 <= PLAN_TOL, (n, sca.coverage_km2)
        assert sca.coverage_km2 <= exact.coverage_upper_km2 * (1.0 + 1e-12), n


def test_infeasible_scenario_is_refused_with_the_true_least_energy():
    """Refused naming C14, over the whole kinematic N range, with a least energy no worse than an independent
    grid's (printed to 0.1 Wh) and not below 98 % of it (the 100 m grid is that close to the optimum), and far
    above the usable 100 Wh."""
    import re

    from haps_model.params import load_params
    from haps_planner.algorithm1 import PlanInfeasibleError, plan
    from haps_planner.feasibility import kinematic_n_range

    params = load_params(SCENARIOS["infeasible"])
    with pytest.raises(PlanInfeasibleError, match=r"C14: battery_initial_wh=100 too small") as info:
        plan(params)
    found = re.search(r"N in (\d+)\.\.(\d+) needs is ([0-9.]+) Wh at N=(\d+)", str(info.value))
    assert found, str(info.value)
    n_lo, n_hi, least_wh, at_n = int(found[1]), int(found[2]), float(found[3]), int(found[4])
    assert (n_lo, n_hi) == kinematic_n_range(params, 2000)
    best_wh = grid_least_energy_wh(params, at_n, n_lo)
    assert least_wh <= best_wh + 0.05
    assert least_wh >= 0.98 * best_wh > 10 * params.energy.battery_initial_wh
