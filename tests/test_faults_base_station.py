"""Fault: the base station moves mid-mission; the planner re-plans the rest of the mission from the flown state and
the simulator flies the re-plan from the next slot on (tests/data/faults_base_station.yaml)."""

from __future__ import annotations

import numpy as np
import pytest
from faults_helpers import assert_nothing_lost, decoded, link_states, run_scenario, scenario_extra

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return run_scenario("base_station", tmp_path_factory.mktemp("faults"))


def _plans(run):
    from trajectory_msgs.msg import JointTrajectory

    return [
        np.array([p.positions for p in msg.points]) for _, msg in decoded(run.mcap, "/plan/schedule", JointTrajectory)
    ]


def test_planner_replans_and_sim_adopts_from_the_next_slot(run):
    from haps_model import load_params
    from haps_model.schedule import Schedule
    from haps_model.transitions import slot_start_times_s

    spec = scenario_extra("base_station")["mission"]["ros__parameters"]["faults"]["base_station_move"]
    old, new = _plans(run)  # two plans on /plan/schedule: the start-up one and the re-plan
    params = load_params(run.out_dir / "params.yaml")
    n = old.shape[0] // params.mission.num_sweeps
    flown = Schedule.from_columns(old, n, params.mission.num_sweeps, params.mission.slot_duration_s, 0.0)
    starts = slot_start_times_s(params, flown)
    first = int(np.argmax(starts >= spec["time_s"]))  # first slot starting at or after the move (0-based)
    adoption = run.summary["faults"]["base_station_move"]["adoption"]
    assert run.summary["faults"]["base_station_move"]["replanned"] is True
    # sim time held while the planner solved, at the first step boundary at or after the move (after a
    # transfer, which lasts its exact length / speed, the steps are no longer on a grid of whole seconds)
    import yaml
    from haps_model.params import ros_parameters
    from haps_sim.flight import FlightPlan

    step_s = float(
        ros_parameters(yaml.safe_load((run.out_dir / "params.yaml").read_text()), "platform_sim")["platform_sim"][
            "step_s"
        ]
    )
    bounds = FlightPlan(params, flown, step_s).step_bounds_s
    assert adoption["time_s"] == pytest.approx(float(bounds[np.argmax(bounds >= spec["time_s"] - 1e-9)]), abs=1e-6)
    assert adoption["first_slot"] == first + 1
    p_com = Schedule.COLUMNS.index("p_com_w")
    assert np.max(np.abs(new[first:, p_com] - old[first:, p_com])) > 0.01  # the new plan really differs
    for state in link_states(run.mcap):
        slot = int(state["slot"])
        if slot < 1:
            continue
        expected = new[slot - 1, p_com] if slot - 1 >= first else old[slot - 1, p_com]
        assert state["p_com_w"] == pytest.approx(expected, rel=1e-12), slot


def test_the_re_plan_from_the_flown_state_is_flown_whole_and_meets_c8(run):
    """The re-plan from the state at the move keeps ring 1 (committed) and the flown slots, and the simulator flies
    it whole from the next slot (platform_sim/plan: the start-up plan, then the flown slots with the re-plan's
    remainder, stamped at the adoption). From the adoption slot on the link meets C8 at the new station on every
    sample (the simulator's check at every step and the ground station's monitor, which follows
    platform_sim/plan)."""
    from haps_model.schedule import Schedule
    from trajectory_msgs.msg import JointTrajectory

    old, new = _plans(run)
    versions = list(decoded(run.mcap, "/platform_sim/plan", JointTrajectory))
    assert len(versions) == 2
    first_version, adopted = (np.array([p.positions for p in msg.points]) for _, msg in versions)
    assert np.array_equal(first_version, old)
    adoption = run.summary["faults"]["base_station_move"]["adoption"]
    assert adoption["kind"] == "full" and adoption["committed_sweeps"] == 1
    stamp = versions[1][1].header.stamp
    assert stamp.sec + stamp.nanosec * 1e-9 == pytest.approx(adoption["time_s"], abs=1e-6)
    first = adoption["first_slot"] - 1
    assert np.array_equal(adopted[:first], old[:first]) and np.array_equal(adopted[first:], new[first:])
    z = Schedule.COLUMNS.index("z_m")
    n = old.shape[0] // 3
    assert np.array_equal(new[:n, z], old[:n, z])  # ring 1 flown as planned
    # C8 at the new station holds on every slot from the adoption on; only the slot in progress at the move, flown
    # to its end with the P_Com sized for the old station (a plan changes at slot boundaries), may miss it
    link = run.summary["link"]
    in_progress = adoption["first_slot"] - 1  # 1-based, as the simulator counts its C8 slots
    assert set(link["downlink"]["c8_slots_in_violation"]) <= {in_progress}, link["downlink"]["c8_slots_in_violation"]
    assert link["c8"]["slots_in_violation"] <= 1
    assert run.summary["completed"] is True and run.summary["battery_min_ratio"] >= 0.0


def test_distances_use_the_new_position_after_the_move(run):
    from haps_interfaces.stamps import time_to_seconds
    from nav_msgs.msg import Odometry

    spec = scenario_extra("base_station")["mission"]["ros__parameters"]["faults"]["base_station_move"]
    moved_s = run.summary["faults"]["base_station_move"]["adoption"]["time_s"]  # first step boundary >= the move
    positions = {}
    for _, msg in decoded(run.mcap, "/odom", Odometry):
        p = msg.pose.pose.position
        positions[round(time_to_seconds(msg.header.stamp), 6)] = np.array([p.x, p.y, p.z])
    checked = 0
    for state in link_states(run.mcap):
        t = round(state["stamp_s"], 6)
        if t in positions and state["slot"] >= 1:
            station = np.array(spec["position_m"]) if t > moved_s + 1e-6 else np.zeros(3)
            # the telemetry's distance is the true one at the sample's instant, where /odom has the position
            assert state["distance_m"] == pytest.approx(float(np.linalg.norm(positions[t] - station)), rel=1e-9)
            checked += 1
    assert checked > 100


def test_no_recorded_message_lost(run):
    assert_nothing_lost(run.summary)
