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
