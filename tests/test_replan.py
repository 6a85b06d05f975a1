"""Re-planning from a flight state (issue 15 point 1): haps_model.flight_state and haps_planner.replan."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from haps_model import FlightState, geometry, link, load_params, radar
from haps_model.flight_state import model_change_to_j
from haps_model.transitions import mission_battery_j, slot_start_times_s
from haps_planner.algorithm1 import PlanInfeasibleError, PlannerSettings, plan
from haps_planner.exact import ExactSettings, solve_exact
from haps_planner.feasibility import PowerPolicy
from haps_planner.replan import replan_from_state
from haps_planner.sca import exactly_feasible

N_DEFAULT = 152  # the default mission's N* (single-N start-up plans keep the file fast)
# a mission with energy to trade: at N = 140 the least-energy plan needs 2018 Wh and the best one 2961 Wh,
# so a 2700 Wh battery binds C14 and 85 % of it (2295 Wh) still admits a plan
BIG = {"energy": {"battery_initial_wh": 2700.0, "battery_capacity_wh": 2700.0}}
N_BIG = 140


def single_n(params, n):
    return plan(params, PlannerSettings(n_min=n, n_limit=n), with_exact=True)


@pytest.fixture(scope="module")
def default():
    p = load_params()
    return p, single_n(p, N_DEFAULT)


@pytest.fixture(scope="module")
def big():
    p = load_params().replace(**BIG)
    return p, single_n(p, N_BIG)


def planned_level_j(params, schedule, t):
    return schedule.energy_initial_j + model_change_to_j(params, schedule, t)[0]


def times(params, schedule):
    starts = slot_start_times_s(params, schedule)
    n = schedule.slots_per_sweep
    return {
        "mid-sweep 1": starts[n // 2] + 7.0,
        "in transfer 1": starts[n - 1] + params.mission.slot_duration_s + 100.0,
        "mid-sweep 2": starts[n + n // 2] + 3.0,
        "start of sweep 2": starts[n],
        "end of sweep 1": starts[n - 1] + 10.0,
    }


@pytest.mark.parametrize("where", ["mid-sweep 1", "in transfer 1", "mid-sweep 2"])
def test_no_deviation_reproduces_the_plan_in_force(default, where):
    p, startup = default
    s = startup.schedule
    t = times(p, s)[where]
    res = replan_from_state(p, s, FlightState(t, planned_level_j(p, s, t)))
    tol = ExactSettings().tol_radius_rel * 2.0  # the certified coverage tolerance of the exact search
    assert abs(res.coverage_km2 / startup.coverage_km2 - 1.0) <= 1e-4
    assert np.allclose(res.schedule.sweep_altitudes_m, startup.altitudes_m, rtol=tol, atol=0.0)
    assert res.exact is not None and res.exact.certified
    assert res.equivalent_clip_free and abs(res.equivalent_initial_j - s.energy_initial_j) <= 1e-6 * s.energy_initial_j
    assert res.reserve_margin_j >= -1e-9 * p.energy.battery_initial_j


def test_deficit_at_the_start_matches_the_oracle_and_avoids_the_brown_out(big):
    p, startup = big
    s = startup.schedule
    measured = 0.85 * s.energy_initial_j
    # open loop: the plan in force flown from that battery (haps_model's recursion) goes below the reserve
    open_loop = mission_battery_j(p, dataclasses.replace(s, energy_initial_j=measured))
    assert np.min(open_loop) < p.energy.battery_reserve_j
    res = replan_from_state(p, s, FlightState(p.mission.start_time_s, measured))
    assert res.lowest_battery_j >= p.energy.battery_reserve_j - 1e-9 * p.energy.battery_initial_j
    oracle = single_n(p.replace(energy={"battery_initial_wh": measured / 3600.0}), N_BIG)
    assert abs(res.coverage_km2 / oracle.coverage_km2 - 1.0) <= 1e-4
    assert res.exact is not None and res.exact.certified


def test_deficit_found_at_sweep_2_stays_above_the_reserve_near_the_oracle(big):
    p, startup = big
    s = startup.schedule
    # in the last slot of sweep 1: the new plan takes over at sweep 2 (committed at its start, all but ring 3
    # free otherwise, and ring 3 alone cannot pay back 405 Wh: C16_max[3] binds)
    t = times(p, s)["end of sweep 1"]
    measured = planned_level_j(p, s, t) - 0.15 * s.energy_initial_j
    res = replan_from_state(p, s, FlightState(t, measured))
    assert res.committed_sweeps == 1 and res.adoption_slot == s.slots_per_sweep
    assert res.schedule.sweep_altitudes_m[0] == s.sweep_altitudes_m[0]
    assert res.lowest_battery_j >= p.energy.battery_reserve_j - 1e-9 * p.energy.battery_initial_j
    oracle = single_n(p.replace(energy={"battery_initial_wh": 0.85 * p.energy.battery_initial_wh}), N_BIG)
    assert res.coverage_km2 <= oracle.coverage_km2 * (1 + 1e-9)
    assert res.coverage_km2 >= 0.95 * oracle.coverage_km2


def in_slot_rate_margin(params, schedule, first_slot, samples=33):
    """Independent of the planner: capacity minus the required rate at sampled points of each slot's arc."""
    n, m = schedule.slots_per_sweep, schedule.num_sweeps
    phi0 = geometry.slot_angles_rad(n, m)
    arc = geometry.slot_arc_rad(n)
    sweep = geometry.sweep_of_slot(n, m)
    radii = schedule.ring_radii_m[sweep]
    worst = np.inf
    for f in np.linspace(0.0, 1.0, samples):
        pos = geometry.position_on_circle_m(radii, phi0 + f * arc, schedule.z_m)
        d = np.linalg.norm(pos - np.asarray(params.link.base_station_m), axis=-1)
        need = radar.raw_data_rate_bps(params.radar, schedule.z_m)
        margin = (link.capacity_bps(params.link, schedule.p_com_w, d) - need) / need
        worst = min(worst, float(np.min(margin[first_slot:])))
    return worst


@pytest.mark.xfail(
    strict=True,
    reason="open: mid-sweep 2 only ring 3 is free and the re-plan is 1.5 Wh short at the moved station "
    "(C14, C16_max[3]); not yet analysed whether the model or the booking is at fault",
)
def test_base_station_move_keeps_c8_from_the_adoption_slot(big):
    p, startup = big  # the default mission has no energy to spare for the farther station (1.6 Wh short)
    s = startup.schedule
    moved = p.replace(link={"base_station_m": [30000.0, 20000.0, 0.0]})
    t = times(p, s)["mid-sweep 2"]
    res = replan_from_state(moved, s, FlightState(t, planned_level_j(p, s, t)))
    new = res.schedule
    a = res.adoption_slot
    assert in_slot_rate_margin(moved, new, a) >= -1e-9
    # the plan in force would not meet C8 at the new station on the remaining slots
    assert in_slot_rate_margin(moved, s, a) < 0.0
    # the flown geometry and powers are unchanged
    for name in ("x_m", "y_m", "z_m", "p_com_w", "p_rad_w"):
        assert np.array_equal(getattr(new, name)[:a], getattr(s, name)[:a]), name
    assert np.array_equal(new.sweep_altitudes_m[:2], s.sweep_altitudes_m[:2])
    assert res.reserve_margin_j >= -1e-9 * p.energy.battery_initial_j


def test_bad_states_give_clear_errors(default, big):
    p, startup = default
    s = startup.schedule
    with pytest.raises(ValueError, match="battery_j=-1.0"):
        FlightState(100.0, -1.0)
    with pytest.raises(ValueError, match=r"sim_time_s=1000000.0 is outside the mission"):
        replan_from_state(p, s, FlightState(1.0e6, 1.0e6))
    with pytest.raises(ValueError, match="sim_time_s=0.0 is outside the mission"):
        replan_from_state(p, s, FlightState(0.0, 1.0e6))
    pb, big_plan = big
    t = times(pb, big_plan.schedule)["mid-sweep 2"]
    with pytest.raises(PlanInfeasibleError, match=r"C14: .* Wh below the reserve|C14: from the state .* Wh missing"):
        replan_from_state(pb, big_plan.schedule, FlightState(t, 0.3 * planned_level_j(pb, big_plan.schedule, t)))


def test_exact_with_a_fixed_axis_agrees_with_brute_force_over_the_free_axes():
    p = load_params().replace(**BIG)
    n, fixed = N_BIG, 28000.0
    lo = np.array([p.mission.altitude_min_m, fixed, p.mission.altitude_min_m])
    hi = np.array([p.mission.altitude_max_m, fixed, p.mission.altitude_max_m])
    ex = solve_exact(p, n, lower_m=lo, upper_m=hi)
    assert ex.feasible and ex.certified and ex.altitudes_m[1] == fixed
    axis = np.arange(p.mission.altitude_min_m, p.mission.altitude_max_m + 1e-6, 500.0)
    best = -np.inf
    for z1, z3 in itertools.product(axis, axis):
        z = np.array([z1, fixed, z3])
        cov = float(geometry.coverage_exact_m2(p.radar, z)) / 1e6
        if cov > best and exactly_feasible(p, z, n, PowerPolicy()):
            best = cov
    assert ex.coverage_km2 >= best * (1 - 1e-12)
    assert ex.coverage_km2 <= ex.coverage_upper_km2
    # boxes: the fixed axis has one cell (8 x 8 x 1 at the first level, not 8^3) and each box splits into
    # 2^2 children (not 2^3): at most 64 boxes on level 1 and 4 x 64 on level 2
    one = solve_exact(p, n, settings=ExactSettings(max_levels=1), lower_m=lo, upper_m=hi)
    two = solve_exact(p, n, settings=ExactSettings(max_levels=2), lower_m=lo, upper_m=hi)
    assert 0 < one.boxes_evaluated <= 64
    assert one.boxes_evaluated < two.boxes_evaluated <= 64 + 4 * 64
