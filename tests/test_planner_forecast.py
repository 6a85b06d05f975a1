"""No graph: the planner's forecast of the weather and efficiency faults (``model.forecast``, issue 15 point 5).

The forecast scales P_Har (eq. 34) and P_Mot (eq. 29) of every slot and transfer of the planner's model by the
factor's mean over its time interval; ``algorithm1.plan`` with the simulator's disturbances as the forecast is the
oracle of those faults. The expected energies are written out here from haps_model's eq. (29), (34) and the
battery's discharge efficiency (or an independent quadrature), not from the code under test; the oracle plan is
checked independently by flying it through the simulator's own disturbances (``haps_sim``, which never reads the
forecast).
"""

from __future__ import annotations

import numpy as np
import pytest
from faults_helpers import SMALL
from haps_bringup.closed_loop_report import compare_with_oracle, forecast_from_disturbances, oracle_params
from haps_model import energy as energy_model
from haps_model.params import ParameterError, load_params
from haps_model.power_factors import PowerFactors
from haps_model.schedule import build_schedule, evaluate
from haps_model.transitions import (
    mission_battery_j,
    slot_start_times_s,
    transition_battery_change_j,
    transition_legs,
)
from haps_planner.algorithm1 import PlannerSettings, plan
from haps_planner.exact import solve_exact
from haps_planner.feasibility import SweepEvaluator
from haps_planner.sca import run_p5
from haps_sim.simulator import MissionSimulator, SimConfig

STEP_S = 20.0  # faults_small.yaml's simulator step
BATTERY_WH = 5800.0  # four sweeps that drain throughout, energy-bound; 1.1 x P_Mot from mid-sweep 2 still fits


@pytest.fixture(scope="module")
def params():
    base = load_params(SMALL)  # 80 s slots, start at 20 s
    return base.replace(
        mission={"num_sweeps": 4}, energy={"battery_initial_wh": BATTERY_WH, "battery_capacity_wh": BATTERY_WH}
    )


@pytest.fixture(scope="module")
def startup(params):
    return plan(params, PlannerSettings())


@pytest.fixture(scope="module")
def nominal(params, startup):
    """The start-up plan flown without a fault: the simulator's own departure from the model (20 s steps)."""
    return _fly(params, startup.schedule, {})


def _sweep_start_s(params, schedule, m):
    return float(slot_start_times_s(params, schedule)[m * schedule.slots_per_sweep])


def _fly(params, schedule, faults):
    sim = MissionSimulator(params, schedule, SimConfig(step_s=STEP_S, echo_sweeps="none", **faults))
    sim.run()
    return sim.summary()


# ---- the model ------------------------------------------------------------------------------------------


def test_a_forecast_that_misses_the_mission_changes_nothing(params, startup):
    """A factor != 1 whose interval starts after the mission's end: every factor is exactly 1, so the schedule is
    the same bit for bit, and the SCA at N* the same (it takes its forecast path: Parameters, here at N)."""
    s = startup.schedule
    end = float(slot_start_times_s(params, s)[-1]) + params.mission.slot_duration_s
    late = params.replace(forecast={"harvest_factor": 0.5, "harvest_factor_start_s": end + 1.0})
    assert late.forecast.active
    again = build_schedule(late, s.sweep_altitudes_m, s.slots_per_sweep)
    np.testing.assert_array_equal(again.columns(), s.columns())
    np.testing.assert_array_equal(mission_battery_j(late, again), mission_battery_j(params, s))
    n = startup.n_star
    z = np.maximum(startup.altitudes_m - 300.0, params.mission.altitude_min_m)  # inside: both start there
    clear, forecast = run_p5(params, n, start_m=z), run_p5(late, n, start_m=z)
    assert clear.status.startswith("converged") and forecast.status.startswith("converged")
    np.testing.assert_allclose(forecast.altitudes_m, clear.altitudes_m, rtol=0.0, atol=1e-3)  # 1 mm
    assert forecast.coverage_km2 == pytest.approx(clear.coverage_km2, rel=1e-9)


def test_a_cloud_over_sweep_2_lowers_the_planned_energy_by_exactly_the_lost_harvest(params, startup):
    s = startup.schedule
    t2 = _sweep_start_s(params, s, 1)
    t0, t1 = t2 + 101.5, t2 + 2101.5  # 2000 s inside sweep 2 (3040 s long), off the 80 s slot grid
    cloudy_params = params.replace(
        forecast={"harvest_factor": 0.7, "harvest_factor_start_s": t0, "harvest_factor_end_s": t1}
    )
    cloudy = build_schedule(cloudy_params, s.sweep_altitudes_m, s.slots_per_sweep)
    n = s.slots_per_sweep
    surplus = cloudy.p_har_w - cloudy.p_mot_w - cloudy.p_rad_w - cloudy.p_com_w
    assert np.all(surplus < 0.0) and np.all(s.energy_j < params.energy.battery_capacity_j)  # drains, never clipped
    z2 = float(s.sweep_altitudes_m[1])
    p_har = float(energy_model.harvest_power_w(params.energy, params.atmosphere, z2, params.platform.gravity_mps2))
    lost_j = 0.3 * p_har * (t1 - t0) / params.energy.discharge_efficiency  # eq. (34), drawn through eta_c
    drop = s.energy_j - cloudy.energy_j
    np.testing.assert_array_equal(drop[:n], 0.0)  # sweep 1 untouched
    assert drop[2 * n - 1] == pytest.approx(lost_j, rel=1e-9)
    np.testing.assert_allclose(drop[2 * n :], lost_j, rtol=1e-9)  # later sweeps carry the loss
    # the transfers lie outside the cloud: unchanged; the flown battery carries the same loss
    np.testing.assert_array_equal(
        transition_battery_change_j(cloudy_params, cloudy), transition_battery_change_j(params, s)
    )
    assert np.min(mission_battery_j(params, s)) - np.min(mission_battery_j(cloudy_params, cloudy)) == pytest.approx(
        lost_j, rel=1e-9
    )
    # evaluate compares with the scaled model: the cloudy schedule satisfies P_Har_eq34, the clear one does not
    assert cloudy_params.forecast.active
    assert evaluate(cloudy_params, cloudy).violation("P_Har_eq34") < 1e-12
    p_har_all = energy_model.harvest_power_w(params.energy, params.atmosphere, s.z_m, params.platform.gravity_mps2)
    expected = 0.3 * p_har / float(np.max(p_har_all))  # the row's scale is the largest unscaled P_Har
    assert evaluate(cloudy_params, s).violation("P_Har_eq34") == pytest.approx(expected, rel=1e-9)


def test_a_transfer_under_the_forecast_loses_the_integral_of_its_harvest(params, startup):
    """No harvest during exactly transfer 1: its battery change drops by the integral of eq. (34) along the
    leg (a 4001-point Simpson rule here, Gauss-Legendre in the model) through eta_c; the sweeps are untouched."""
    s = startup.schedule
    leg = transition_legs(params, s)[0]
    t_leg = _sweep_start_s(params, s, 0) + s.slots_per_sweep * params.mission.slot_duration_s
    dark = params.replace(
        forecast={
            "harvest_factor": 0.0,
            "harvest_factor_start_s": t_leg,
            "harvest_factor_end_s": t_leg + leg.duration_s,
        }
    )
    again = build_schedule(dark, s.sweep_altitudes_m, s.slots_per_sweep)
    np.testing.assert_array_equal(again.columns(), s.columns())
    t = np.linspace(0.0, leg.duration_s, 4001)
    z = leg.position_m(t)[:, 2]
    p_har = energy_model.harvest_power_w(params.energy, params.atmosphere, z, params.platform.gravity_mps2)
    h = t[1] - t[0]
    harvest_j = h / 3.0 * (p_har[0] + p_har[-1] + 4.0 * p_har[1:-1:2].sum() + 2.0 * p_har[2:-1:2].sum())
    change = transition_battery_change_j(params, s) - transition_battery_change_j(dark, again)
    assert change[0] == pytest.approx(harvest_j / params.energy.discharge_efficiency, rel=1e-9)
    np.testing.assert_array_equal(change[1:], 0.0)


@pytest.mark.parametrize(
    ("forecast", "message"),
    [
        ({"harvest_factor": -0.1}, r"model.forecast.harvest_factor"),
        ({"propulsion_factor": 11.0}, r"model.forecast.propulsion_factor.*11.0"),
        (
            {"harvest_factor": 0.5, "harvest_factor_start_s": 100.0, "harvest_factor_end_s": 50.0},
            r"model.forecast.harvest_factor_end_s=50.0",
        ),
    ],
)
def test_a_bad_forecast_is_refused_naming_the_value(params, forecast, message):
    with pytest.raises(ParameterError, match=message):
        params.replace(forecast=forecast)


def test_the_box_bounds_hold_every_point_of_the_box_under_a_forecast(params, startup):
    """The exact search prunes with ``margin_upper_bounds``: under a forecast whose edges fall inside the sweeps
    and transfers, every margin at random points of random boxes is at most the box's bound."""
    s = startup.schedule
    t2 = _sweep_start_s(params, s, 1)
    fc = params.replace(
        forecast={
            "harvest_factor": 0.6,
            "harvest_factor_start_s": t2 - 150.0,
            "harvest_factor_end_s": t2 + 4000.0,
            "propulsion_factor": 1.2,
            "propulsion_factor_start_s": t2 + 1500.0,
        }
    )
    ev = SweepEvaluator(fc, s.slots_per_sweep)
    rng = np.random.default_rng(7)
    z_lo, z_hi = params.mission.altitude_min_m, params.mission.altitude_max_m
    a, b = rng.uniform(z_lo, z_hi, (2, 300, 4))
    lo, hi = np.minimum(a, b), np.minimum(np.maximum(a, b), np.minimum(a, b) + rng.uniform(10.0, 3000.0, (300, 4)))
    bounds = ev.margin_upper_bounds(lo, hi)
    for k in range(5):
        points = lo + rng.uniform(0.0, 1.0, lo.shape) * (hi - lo)
        if k == 0:
            points = lo
        margins = ev.margins(points)
        assert np.all(margins <= bounds + 1e-12), np.max(margins - bounds)


# ---- the oracle -----------------------------------------------------------------------------------------


def _check_oracle(params, startup, nominal, faults):
    """The oracle plan (with the exact reference at its N) flown through the simulator's disturbances, against the
    nominal flight of the start-up plan (the simulator's own accuracy against the model) and the open loop."""
    known = oracle_params(params, faults)
    # the N below the start-up search's least feasible N have no feasible start, and a fault that only lowers
    # P_Har or raises P_Mot lowers every surplus, so it cannot make them feasible: the oracle's search starts
    # at that N (suite time; the N above are searched as at start-up)
    n_feasible = min(n for n, r in startup.sca_per_n.items() if r.feasible)
    assert all(r.status == "no feasible start" for n, r in startup.sca_per_n.items() if n < n_feasible)
    oracle = plan(known, PlannerSettings(n_min=n_feasible))
    flown = _fly(params, oracle.schedule, faults)  # the simulator's physics: params without the forecast
    open_loop = _fly(params, startup.schedule, faults)
    e = params.energy
    # the fault costs coverage; the oracle's certificate covers the forecast (C14_flown, every row of evaluate)
    assert oracle.coverage_km2 < startup.coverage_km2
    assert oracle.report.satisfied(1e-9) and "C14_flown" in oracle.report.slack
    # energy binds: the planned lowest level is the reserve plus the SCA's margin (1e-6 of E_Ini)
    planned_low = float(np.min(mission_battery_j(known, oracle.schedule)))
    assert e.battery_reserve_j <= planned_low <= e.battery_reserve_j + 2e-6 * e.battery_initial_j
    # flown through the simulator's disturbances: completes above the reserve, its lowest level within the
    # simulator's own departure from the model (the nominal start-up flight's, 20 s midpoint steps on the
    # transfers), doubled, of the planned one
    assert flown["completed"] and flown["brownout"] is None
    nominal_gap = nominal["battery"]["min_j"] - float(np.min(mission_battery_j(params, startup.schedule)))
    assert flown["battery"]["min_j"] >= e.battery_reserve_j
    assert abs(flown["battery"]["min_j"] - planned_low) <= 2.0 * abs(nominal_gap)
    # the start-up plan flown through the same fault (open loop) browns out
    assert not open_loop["completed"] and open_loop["brownout"] is not None
    # SCA against the exact reference at N* on the oracle: never above the certified bound (which the box bounds
    # under the forecast must keep), within 1e-4 of the best point found (the start-up plan's gap is ~1e-6 here)
    ex = solve_exact(known, oracle.n_star, start_m=oracle.altitudes_m)
    assert ex.certified
    assert oracle.coverage_km2 <= ex.coverage_upper_km2 * (1.0 + 1e-9)
    assert abs(1.0 - oracle.coverage_km2 / ex.coverage_km2) <= 1e-4
    return known, oracle, flown


def test_the_oracle_of_a_cloud_in_sweep_2_flies_through_it_to_the_reserve(params, startup, nominal):
    t2 = _sweep_start_s(params, startup.schedule, 1)
    faults = {"harvest_factor": 0.7, "harvest_factor_start_s": t2 + 60.0, "harvest_factor_end_s": t2 + 3660.0}
    known, oracle, flown = _check_oracle(params, startup, nominal, faults)
    # the simulator never reads the forecast: given the oracle's parameters it flies the same, bit for bit
    assert _fly(known, oracle.schedule, faults)["battery"] == flown["battery"]


def test_the_oracle_of_a_headwind_from_mid_sweep_2_flies_through_it_to_the_reserve(params, startup, nominal):
    s = startup.schedule
    t_mid = _sweep_start_s(params, s, 1) + 0.5 * s.slots_per_sweep * params.mission.slot_duration_s
    faults = {"propulsion_factor": 1.1, "propulsion_factor_start_s": t_mid}
    _check_oracle(params, startup, nominal, faults)


def test_oracle_params_come_from_the_simulator_settings(params):
    faults = {"platform_sim.harvest_factor": 0.7, "platform_sim.harvest_factor_start_s": 100.0, "step_s": 20.0}
    forecast = forecast_from_disturbances(faults)
    assert forecast == {**PowerFactors().as_dict(), "harvest_factor": 0.7, "harvest_factor_start_s": 100.0}
    config = SimConfig(propulsion_factor=1.1, propulsion_factor_start_s=50.0)
    assert oracle_params(params, config.disturbances()).forecast == PowerFactors(
        propulsion_factor=1.1, propulsion_factor_start_s=50.0
    )
    assert params.forecast == PowerFactors()  # the planner's own model keeps no forecast
    # the oracle's forecast must be what the open-loop flight gets from the simulator's settings
    with pytest.raises(ValueError, match=r"not the open-loop flight's disturbances"):
        compare_with_oracle(params, PlannerSettings(), None, oracle_params(params, faults), None, completed=False)


def test_booking_from_a_state_inside_the_cloud_edge_adds_up_to_the_plan(params, startup):
    """``flight_state`` under a forecast: a state in the slot where the cloud starts, at the model's level there
    (``model_change_to_j``), books the rest of the mission (the part of the slot after the state with the factor
    over that part) to the plan's own levels: both parts of the slot drain, so C9 is linear across them."""
    from haps_model.flight_state import FlightState, battery_from_state_j, equivalent_initial_j, model_change_to_j

    s = startup.schedule
    n = s.slots_per_sweep
    starts = slot_start_times_s(params, s)
    edge = float(starts[n + 5]) + 37.0  # 37 s into slot 6 of sweep 2
    cloudy_params = params.replace(
        forecast={"harvest_factor": 0.7, "harvest_factor_start_s": edge, "harvest_factor_end_s": edge + 1000.0}
    )
    cloudy = build_schedule(cloudy_params, s.sweep_altitudes_m, n)
    t = edge - 12.0  # before the edge, in the same slot
    change, _ = model_change_to_j(cloudy_params, cloudy, t)
    state = FlightState(t, cloudy.energy_initial_j + change)
    # the model's level at t, written out: the planned level after slot 5 of sweep 2 (entry n + 5 of the flown
    # order: n slots, the transfer, 5 slots), then 25 s of slot 6 before the cloud, eq. (29), (34) unscaled
    j = n + 5
    p_har = float(
        energy_model.harvest_power_w(params.energy, params.atmosphere, s.z_m[j], params.platform.gravity_mps2)
    )
    p_mot = float(
        energy_model.propulsion_power_w(params.platform, params.atmosphere, s.z_m[j], s.speed_mps[j], s.bank_rad[j])
    )
    clear_w = p_har - p_mot - float(s.p_rad_w[j] + s.p_com_w[j])
    assert clear_w < 0.0
    expected = (
        mission_battery_j(cloudy_params, cloudy)[n + 5]
        + clear_w * (t - float(starts[j])) / params.energy.discharge_efficiency
    )
    assert state.battery_j == pytest.approx(expected, rel=1e-12)
    flown = battery_from_state_j(cloudy_params, cloudy, state)
    planned = mission_battery_j(cloudy_params, cloudy)
    assert flown.levels_j[-1] == pytest.approx(planned[-1], rel=1e-12)
    assert flown.lowest_j == pytest.approx(float(np.min(planned)), rel=1e-12)
    e_ini, clip_free = equivalent_initial_j(cloudy_params, cloudy, state)
    assert clip_free and e_ini == pytest.approx(cloudy.energy_initial_j, rel=1e-12)
    # without the forecast the same state books a different (higher) end: the cloud's loss is in the booking
    clear_end = battery_from_state_j(params, cloudy, state).levels_j[-1]
    assert clear_end > flown.levels_j[-1]
