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


def test_a_cloud_in_sweep_2_is_absorbed_closed_loop_within_5_percent_of_the_oracle(weather):
    """Harvest at 70 % for one hour from sweep 2 (faults_closed_loop_weather.yaml): the start-up plan flown open
    loop browns out; closed loop completes above the reserve, within 5 % of an oracle that knew the cloud."""
    report = weather.summary["faults"]["power_disturbances"]
    cloud = scenario_extra("closed_loop_weather")["platform_sim"]["ros__parameters"]["platform_sim"]
    assert report["disturbances"]["harvest_factor"] == cloud["harvest_factor"]
    assert weather.summary["completed"] is True and weather.summary["brownout"] is None
    assert report["battery_min_j"] >= 0.0  # the reserve of this mission
    coverage = report["coverage"]
    assert coverage["open_loop"]["completed"] is False and "brown-out" in coverage["open_loop"]["brownout"]
    closed, oracle = coverage["closed_loop"]["coverage_km2"], coverage["oracle"]["coverage_km2"]
    assert closed >= 0.95 * oracle
    assert closed <= oracle * (1.0 + 4e-4)  # not above the oracle's certified optimum (exact search tolerance)


def test_the_cloud_is_measured_and_booked_ahead_in_the_recorded_re_plans(weather):
    from trajectory_msgs.msg import JointTrajectory

    replans = [s for s in _statuses(weather.mcap) if "state_time_s" in s]
    assert replans, "no re-plan from a state recorded"
    cloud = scenario_extra("closed_loop_weather")["platform_sim"]["ros__parameters"]["platform_sim"]
    start, end = cloud["harvest_factor_start_s"], cloud["harvest_factor_end_s"]
    # every re-plan comes after the cloud began (nothing to see before it) and is certified
    assert all(float(s["state_time_s"]) > start for s in replans), replans
    assert all(s["certified"] == "true" and float(s["reserve_margin_wh"]) >= -1e-6 for s in replans), replans
    # while the cloud lasts, some re-plan sets energy aside for the part of it still to come
    held = [float(s["holdback_wh"]) for s in replans if float(s["state_time_s"]) < end]
    assert max(held) > 0.0, held
    # the simulator flew re-plans that keep the flown rings: ring 1 and the ring in progress (2) stay
    flown = [
        np.array([p.positions for p in m.points])
        for _, m in decoded(weather.mcap, "/platform_sim/plan", JointTrajectory)
    ]
    assert len(flown) >= 2
    n = flown[0].shape[0] // 4
    for later in flown[1:]:
        assert np.array_equal(later[: 2 * n, 2], flown[0][: 2 * n, 2])
    assert not np.array_equal(flown[-1][2 * n :, 2], flown[0][2 * n :, 2])  # rings 3 and 4 came down


def test_weather_run_loses_no_recorded_message(weather):
    assert_nothing_lost(weather.summary)
