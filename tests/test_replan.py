"""Re-planning from a flight state (issue 15 point 1): haps_model.flight_state and haps_planner.replan."""

from __future__ import annotations

import dataclasses
import itertools
import re

import numpy as np
import pytest
from haps_model import FlightState, geometry, link, load_params, radar
from haps_model.flight_state import battery_from_state_j, locate, model_change_to_j
from haps_model.schedule import build_schedule, evaluate, least_powers
from haps_model.transitions import mission_battery_j, slot_start_times_s, transition_legs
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


MOVED_STATION = {"link": {"base_station_m": [30000.0, 20000.0, 0.0]}}


def moved_station_schedule(params, plan_in_force, adoption_slot, altitudes_m):
    """Independent of replan: the plan's altitudes with the least P_Com at the moved station from the
    adoption slot on and the plan in force's powers before it."""
    n = plan_in_force.slots_per_sweep
    p_com = least_powers(params, altitudes_m, n)["p_com_w"].copy()
    p_com[:adoption_slot] = plan_in_force.p_com_w[:adoption_slot]
    return build_schedule(params, altitudes_m, n, comm_power_w=p_com)


# mid-sweep 1 with the plan's battery: rings 2 and 3 free, the re-plan gives up coverage to pay the move;
# mid-sweep 2 only ring 3 is free and it is at C16_max (speed_max): 5 Wh above the plan pays the ~1.5 Wh
@pytest.mark.parametrize(("where", "above_plan_wh"), [("mid-sweep 1", 0.0), ("mid-sweep 2", 5.0)])
def test_base_station_move_keeps_c8_from_the_adoption_slot(big, where, above_plan_wh):
    p, startup = big  # the BIG mission: C14 binds, the plan in force ends 0.003 Wh above the reserve
    s = startup.schedule
    moved = p.replace(**MOVED_STATION)
    t = times(p, s)[where]
    res = replan_from_state(moved, s, FlightState(t, planned_level_j(p, s, t) + above_plan_wh * 3600.0))
    new = res.schedule
    a = res.adoption_slot
    assert in_slot_rate_margin(moved, new, a) >= -1e-9
    # the plan in force would not meet C8 at the new station on the remaining slots
    assert in_slot_rate_margin(moved, s, a) < 0.0
    # the flown geometry and powers are unchanged
    for name in ("x_m", "y_m", "z_m", "p_com_w", "p_rad_w"):
        assert np.array_equal(getattr(new, name)[:a], getattr(s, name)[:a]), name
    k = res.committed_sweeps
    assert np.array_equal(new.sweep_altitudes_m[:k], s.sweep_altitudes_m[:k])
    assert res.reserve_margin_j >= -1e-9 * p.energy.battery_initial_j
    assert res.exact is not None and res.exact.certified
    # the plan in force is optimal for a looser problem (the old station): the re-plan cannot cover more
    assert res.coverage_km2 <= startup.coverage_km2 * (1.0 + 2.0 * ExactSettings().tol_radius_rel)


def test_base_station_move_without_energy_to_pay_it_raises_naming_the_missing_energy(big):
    """Mid-sweep 2 with the plan's battery: the plan in force ends at the reserve (C14 binds), ring 3,
    the only free one, is at C16_max (the speed limit) and a lower ring 3 costs more energy, so no plan
    of the rest of the mission pays the farther station's extra P_Com: the re-plan must refuse."""
    p, startup = big
    s = startup.schedule
    moved = p.replace(**MOVED_STATION)
    t = times(p, s)["mid-sweep 2"]
    state = FlightState(t, planned_level_j(p, s, t))
    a = locate(p, s, t).adoption_slot
    # independent figure: the plan in force's altitudes with the moved station's least P_Com, booked from the state
    z = s.sweep_altitudes_m
    assert evaluate(moved, moved_station_schedule(moved, s, a, z)).slack["C16_max"].min() >= 0.0
    higher = z + np.array([0.0, 0.0, 100.0])  # ring 3 cannot go up: C16_max
    assert evaluate(moved, moved_station_schedule(moved, s, a, higher)).slack["C16_max"].min() < 0.0
    short_wh = -battery_from_state_j(moved, moved_station_schedule(moved, s, a, z), state).lowest_j / 3600.0
    # bracket from the move's extra P_Com alone: at most 1/eta_d per J drawn (slots and the transfer after
    # sweep 2 at its last slot's power), at least eta_c per J of charge lost, less the plan's own margin
    e, n = p.energy, s.slots_per_sweep
    extra_w = least_powers(moved, z, n)["p_com_w"] - least_powers(p, z, n)["p_com_w"]
    slots_wh = float(np.sum(extra_w[a:])) * p.mission.slot_duration_s / 3600.0
    leg_wh = float(extra_w[2 * n - 1]) * transition_legs(p, s)[1].duration_s / 3600.0
    margin_wh = battery_from_state_j(p, moved_station_schedule(p, s, a, z), state).lowest_j / 3600.0
    assert slots_wh > 1.0 and 0.0 <= margin_wh < 0.01
    assert slots_wh * e.charge_efficiency - margin_wh <= short_wh <= (slots_wh + leg_wh) / e.discharge_efficiency
    with pytest.raises(PlanInfeasibleError, match=r"C14: the remaining mission .* Wh below the reserve") as err:
        replan_from_state(moved, s, state)
    said = float(re.search(r"([0-9.]+) Wh below the reserve", str(err.value)).group(1))
    assert abs(said - short_wh) <= 0.05 + 1e-9  # the message rounds to 0.1 Wh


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
