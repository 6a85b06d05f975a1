"""Closed loop through the graph (issue 15): the simulator's battery 15 % below the plan
(tests/data/faults_closed_loop_battery.yaml over faults_small.yaml, in-process, planner as a flow consumer).

The planner's battery watch sees the deficit on the first /battery sample, re-plans the rest of the mission from
that state (ring 1 committed), the simulator flies the re-plan whole from the next slot it reaches, and the mission
completes above the reserve. The report compares it with an oracle plan that knew the battery from the start (the
same solver and settings) and with the start-up plan flown open loop (which browns out).
"""

from __future__ import annotations

import numpy as np
import pytest
from faults_helpers import assert_nothing_lost, decoded, run_scenario, scenario_extra

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return run_scenario("closed_loop_battery", tmp_path_factory.mktemp("closed_loop"))


def test_closed_loop_completes_above_the_reserve_where_open_loop_browns_out(run):
    report = run.summary["faults"]["sim_battery_wh"]
    assert run.summary["completed"] is True and run.summary["brownout"] is None
    assert report["battery_min_j"] >= 0.0  # the reserve of this mission
    coverage = report["coverage"]
    assert coverage["open_loop"]["completed"] is False and "brown-out" in coverage["open_loop"]["brownout"]
    closed, oracle = coverage["closed_loop"]["coverage_km2"], coverage["oracle"]["coverage_km2"]
    assert closed >= 0.95 * oracle  # the bound
    # ... and not above the oracle's certified optimum (the exact search's coverage tolerance, 4e-4)
    assert closed <= oracle * (1.0 + 4e-4)


def test_every_plan_version_and_the_reason_are_recorded(run):
    from diagnostic_msgs.msg import DiagnosticArray
    from trajectory_msgs.msg import JointTrajectory

    plans = [m for _, m in decoded(run.mcap, "/plan/schedule", JointTrajectory)]
    flown = [m for _, m in decoded(run.mcap, "/platform_sim/plan", JointTrajectory)]
    # every version recorded; the simulator flies each one that reaches it before its last slot
    assert len(plans) >= 2 and 2 <= len(flown) <= len(plans), (len(plans), len(flown))
    statuses = [
        {kv.key: kv.value for kv in m.status[0].values} for _, m in decoded(run.mcap, "/plan/status", DiagnosticArray)
    ]
    versions = [int(s["plan_version"]) for s in statuses if "state_time_s" in s or s.get("reason") == "start-up"]
    assert versions == list(range(1, len(plans) + 1)), statuses
    replan = next(s for s in statuses if s.get("plan_version") == "2" and "state_time_s" in s)
    expected_wh = scenario_extra("closed_loop_battery")["mission"]["ros__parameters"]["faults"]["sim_battery_wh"]
    assert "below the plan" in replan["reason"], replan
    assert float(replan["state_battery_wh"]) == pytest.approx(expected_wh, abs=0.01)
    assert float(replan["reserve_margin_wh"]) >= 0.0 and replan["certified"] == "true"
    # the flown plan keeps ring 1 and the slots flown before the adoption
    first = np.array([p.positions for p in flown[0].points])
    last = np.array([p.positions for p in flown[-1].points])
    n = first.shape[0] // 3
    assert np.array_equal(last[:n, 2], first[:n, 2]) and not np.array_equal(last[n:, 2], first[n:, 2])


def test_no_recorded_message_lost(run):
    assert_nothing_lost(run.summary)


# --------------------------------------------------------------------------- weather: a cloud in sweep 2


@pytest.fixture(scope="module")
def weather(tmp_path_factory):
    return run_scenario("closed_loop_weather", tmp_path_factory.mktemp("closed_loop_weather"))


def _statuses(mcap):
    from diagnostic_msgs.msg import DiagnosticArray

    return [{kv.key: kv.value for kv in m.status[0].values} for _, m in decoded(mcap, "/plan/status", DiagnosticArray)]


def _assert_absorbed_near_the_oracle(run, scenario: str, factor: str) -> None:
    """The power-disturbance report of a closed-loop run: the simulator flew the scenario's fault; the mission
    completed above the reserve (0 here); the start-up plan flown open loop browns out; the closed loop's coverage
    is within 5 % of the oracle's and not above its certified optimum (the exact search's tolerance, 4e-4)."""
    report = run.summary["faults"]["power_disturbances"]
    fault = scenario_extra(scenario)["platform_sim"]["ros__parameters"]["platform_sim"]
    assert report["disturbances"][factor] == fault[factor]
    assert run.summary["completed"] is True and run.summary["brownout"] is None
    assert report["battery_min_j"] >= 0.0
    coverage = report["coverage"]
    assert coverage["open_loop"]["completed"] is False and "brown-out" in coverage["open_loop"]["brownout"]
    closed, oracle = coverage["closed_loop"]["coverage_km2"], coverage["oracle"]["coverage_km2"]
    assert 0.95 * oracle <= closed <= oracle * (1.0 + 4e-4)


def test_a_cloud_in_sweep_2_is_absorbed_closed_loop_within_5_percent_of_the_oracle(weather):
    """Harvest at 70 % for one hour from sweep 2 (faults_closed_loop_weather.yaml): the start-up plan flown open
    loop browns out; closed loop completes above the reserve, within 5 % of an oracle that knew the cloud."""
    _assert_absorbed_near_the_oracle(weather, "closed_loop_weather", "harvest_factor")


def _ring_powers_w(plan, ring: int) -> tuple[float, float]:
    """(P_Mot, P_Har) of eq. (29)/(34) at a recorded plan's ring (0-based), from haps_model alone."""
    from haps_model import energy as energy_model
    from haps_model import load_params
    from haps_model.schedule import Schedule

    p = load_params()  # the scenarios change no platform, atmosphere or energy-model constant these depend on
    row = plan[ring * (plan.shape[0] // 4)]
    col = {name: row[i] for i, name in enumerate(Schedule.COLUMNS)}
    p_mot = energy_model.propulsion_power_w(p.platform, p.atmosphere, col["z_m"], col["speed_mps"], col["bank_rad"])
    p_har = energy_model.harvest_power_w(p.energy, p.atmosphere, col["z_m"], p.platform.gravity_mps2)
    return float(p_mot), float(p_har)


def _flown_plans(mcap):
    from trajectory_msgs.msg import JointTrajectory

    return [np.array([p.positions for p in m.points]) for _, m in decoded(mcap, "/platform_sim/plan", JointTrajectory)]


def test_the_cloud_is_inferred_from_the_battery_and_the_flown_rings_kept(weather):
    replans = [s for s in _statuses(weather.mcap) if "state_time_s" in s]
    assert replans, "no re-plan from a state recorded"
    cloud = scenario_extra("closed_loop_weather")["platform_sim"]["ros__parameters"]["platform_sim"]
    start, end = cloud["harvest_factor_start_s"], cloud["harvest_factor_end_s"]
    # every re-plan comes after the cloud began (nothing to see before it) and is certified
    assert all(float(s["state_time_s"]) > start for s in replans), replans
    assert all(s["certified"] == "true" and float(s["reserve_margin_wh"]) >= -1e-6 for s in replans), replans
    # the plan flown after the last re-plan in the cloud: the forecast it inferred explains the cloud's loss,
    # 0.3 P_Har at ring 2 (on top of what an earlier re-plan inferred); /battery's float32 percentages (about 1 J a
    # sample against tens of kJ of deficit over the trend window) bound the fit far inside 1e-3
    flown = _flown_plans(weather.mcap)
    p_mot, p_har = _ring_powers_w(flown[0], 1)
    inferred = [s for s in replans if start < float(s["state_time_s"]) < end and s["forecast_cause"] == "harvest"]
    assert inferred, replans
    last = inferred[-1]
    f_har, f_mot = float(last["forecast_harvest_factor"]), float(last["forecast_propulsion_factor"])
    assert (1.0 - f_har) * p_har + (f_mot - 1.0) * p_mot == pytest.approx(0.3 * p_har, rel=1e-3)
    # the simulator flew re-plans that keep the flown rings: ring 1 and the ring in progress (2) stay
    assert len(flown) >= 2
    n = flown[0].shape[0] // 4
    for later in flown[1:]:
        assert np.array_equal(later[: 2 * n, 2], flown[0][: 2 * n, 2])
    assert not np.array_equal(flown[-1][2 * n :, 2], flown[0][2 * n :, 2])  # rings 3 and 4 came down


def test_weather_run_loses_no_recorded_message(weather):
    assert_nothing_lost(weather.summary)


# --------------------------------------------------------------------------- efficiency: a headwind from sweep 2


@pytest.fixture(scope="module")
def headwind(tmp_path_factory):
    return run_scenario("closed_loop_efficiency", tmp_path_factory.mktemp("closed_loop_efficiency"))


def test_a_headwind_from_sweep_2_is_absorbed_closed_loop_within_5_percent_of_the_oracle(headwind):
    """Propulsion 3 % above the model from mid-sweep 2 to the end (faults_closed_loop_efficiency.yaml): open loop
    browns out; closed loop infers the propulsion factor from the battery, re-plans rings 3-4 under it and
    completes above the reserve, within 5 % of an oracle that knew the headwind."""
    _assert_absorbed_near_the_oracle(headwind, "closed_loop_efficiency", "propulsion_factor")


def test_the_headwind_is_inferred_as_the_fault_s_factor(headwind):
    fault = scenario_extra("closed_loop_efficiency")["platform_sim"]["ros__parameters"]["platform_sim"]
    replans = [s for s in _statuses(headwind.mcap) if "state_time_s" in s]
    assert replans and all(float(s["state_time_s"]) > fault["propulsion_factor_start_s"] for s in replans)
    assert all(s["certified"] == "true" for s in replans), replans
    chosen = [s for s in replans if s["forecast_cause"] == "propulsion"]
    assert chosen, replans
    # a window that straddles the onset reads a part of the headwind (a later one reads the rest on top of what the
    # prediction holds); the last one, wholly inside it, lands on the fault's own factor. The
    # bound: /battery carries float32 percentages (2^-24 of 5200 Wh, about 1.1 J a sample, against about 40 kJ of
    # deficit over a window), far inside 1e-4 on the factor (0.3 % of the 0.03 increment)
    factors = [float(s["forecast_propulsion_factor"]) for s in chosen]
    assert factors == sorted(factors) and factors[0] > 1.0, factors
    assert abs(factors[-1] - fault["propulsion_factor"]) <= 1e-4, factors


def test_headwind_run_loses_no_recorded_message(headwind):
    assert_nothing_lost(headwind.summary)
