"""No graph: the simulator's outage and plan-adoption hooks (haps_sim.simulator.MissionSimulator), and the fault
classes' state (haps_bringup.faults) against stand-in nodes."""

from __future__ import annotations

import numpy as np
import pytest
from haps_model.schedule import build_schedule
from haps_sim.simulator import MissionSimulator, SimConfig
from test_sim_helpers import default_plan, with_battery


def _sim():
    params = with_battery(default_plan()[0], 3000.0)
    params, schedule = default_plan(params)
    return params, schedule, MissionSimulator(params, schedule, SimConfig(step_s=10.0))


def test_outage_bounds_are_checked():
    _, schedule, sim = _sim()
    with pytest.raises(ValueError, match=rf"start_slot: must be an integer in \[1, {schedule.num_slots}\], got 0"):
        sim.set_link_outage(0, 2)
    with pytest.raises(ValueError, match="num_slots: must be an integer in \\[1, 2\\]"):
        sim.set_link_outage(schedule.num_slots - 1, 3)


def test_adoption_takes_p_com_from_the_next_slot_and_refuses_another_shape():
    params, schedule, sim = _sim()
    while sim.time_s < sim.flight.slot_start_s[5] + 10.0:  # inside slot 6
        sim.step()
    other = build_schedule(
        params,
        list(schedule.sweep_altitudes_m),
        schedule.slots_per_sweep,
        comm_power_w=np.full(schedule.num_slots, 7.0),
    )
    record = sim.adopt_plan(other)
    assert record["first_slot"] == 7 and record["geometry_difference_max_m"] == 0.0
    assert np.array_equal(sim.schedule.p_com_w[:6], schedule.p_com_w[:6])
    assert np.all(sim.schedule.p_com_w[6:] == 7.0)
    report = sim.step()
    assert report.powers.p_com_w == schedule.p_com_w[5]  # slot 6 finishes with the old power
    shorter = build_schedule(params, list(schedule.sweep_altitudes_m), schedule.slots_per_sweep - 2)
    with pytest.raises(ValueError, match="cannot be mapped onto the flown slots"):
        sim.adopt_plan(shorter)


def test_a_plan_that_keeps_the_committed_rings_is_flown_whole_from_the_next_slot():
    """Mid-sweep 2 a new plan that keeps rings 1-2 and moves ring 3: adopted whole from the next slot (P_Rad,
    P_Com, ring 3 and the transfer to it); the flown steps and slots are unchanged, and the rest of the flight is
    the new plan's own (compared with a simulator that flew the merged plan from the start)."""
    params, schedule, sim = _sim()
    n = schedule.slots_per_sweep
    target = sim.flight.slot_start_s[n + 10] + 5.0  # inside slot n + 11 (sweep 2)
    while sim.time_s < target:
        sim.step()
    assert sim.committed_sweeps() == 2
    z = schedule.sweep_altitudes_m.copy()
    z[2] -= 1500.0
    other = build_schedule(params, list(z), n, comm_power_w=np.full(schedule.num_slots, 6.0))
    record = sim.adopt_plan(other)
    assert (record["kind"], record["first_slot"], record["version"]) == ("full", n + 12, 1)
    assert np.array_equal(sim.schedule.columns()[: n + 11], schedule.columns()[: n + 11])
    assert np.array_equal(sim.schedule.columns()[n + 11 :], other.columns()[n + 11 :])
    assert sim.flight.altitudes_m[2] == z[2]
    while (report := sim.step()) is not None:
        last = report
    # the same merged plan flown from the start ends in the same state: the flight was re-derived, not patched
    reference = MissionSimulator(params, sim.schedule, SimConfig(step_s=10.0))
    reference.run()
    assert sim.finished and last.state.position_m == pytest.approx(reference.flight.state_at(
        reference.flight.end_time_s, reference.flight.phases[-1]).position_m, abs=1e-6)  # fmt: skip
    assert sim.battery_j == pytest.approx(reference.battery_j, rel=1e-12)


def test_a_plan_that_moves_a_committed_ring_gives_only_its_p_com():
    """In the transfer to ring 2 both rings 1 and 2 are committed: a plan with another ring 2 is not flown
    whole (its P_Com only, as the node warns)."""
    params, schedule, sim = _sim()
    n = schedule.slots_per_sweep
    while sim.flight.phase_of_step(sim.step_index).kind != "transition":
        sim.step()
    sim.step()
    assert sim.committed_sweeps() == 2
    z = schedule.sweep_altitudes_m.copy()
    z[1] += 800.0
    other = build_schedule(params, list(z), n)
    record = sim.adopt_plan(other)
    assert record["kind"] == "p_com_only" and record["committed_ring_change_max_m"] == pytest.approx(800.0)
    assert np.array_equal(sim.schedule.z_m, schedule.z_m)
    assert np.array_equal(sim.schedule.p_com_w[n:], other.p_com_w[n:])


def test_each_active_fault_is_one_class_in_summary_order():
    from haps_bringup.faults import build_faults, parse_faults

    plan = parse_faults(
        {
            "downlink_outage": {"start_slot": 5, "num_slots": 4},
            "base_station_move": {"time_s": 7000.0},
            "sim_battery_wh": 1200.0,
            "ground_station_restart": {"stop_time_s": 1000.0, "restart_time_s": 1600.0},
            "recorder_kill_time_s": 5000.0,
            "bad_echo": {"time_s": 600.0, "malformed": 2},
        }
    )
    faults = build_faults(plan)
    assert sorted(f.name for f in faults) == sorted(plan.active)
    assert [f.report_key for f in faults] == [
        "downlink_outage",
        "base_station_move",
        "sim_battery_wh",
        "ground_station_restart",
        "recorder_kill",
        "bad_echo",
    ]
    assert not any(f.holding for f in faults)  # nothing has happened yet
    assert build_faults(parse_faults({})) == []


class _Result:
    def __init__(self, reason: str = "") -> None:
        self.successful, self.reason = not reason, reason


class _Node:
    """Stands in for the planner and the simulator node: the public members the base-station fault uses."""

    def __init__(self, refuse: str = "") -> None:
        self.plans_received = self.solves_completed = 0
        self.last_status = None
        self.refuse = refuse
        self.set: list = []

    def set_parameters(self, parameters):
        self.set += [(p.name, p.value) for p in parameters]
        return [_Result(self.refuse)]

    def is_solving(self) -> bool:
        return False

    def last_plan_adoption(self):
        return {"slot": 7}


class _Mission:
    def __init__(self, sim: _Node, planner: _Node) -> None:
        self.sim, self.nodes = sim, {"planner": planner}


def test_base_station_move_holds_sim_time_from_the_move_until_the_new_plan_is_in():
    from haps_bringup.faults import BaseStationMove, BaseStationMoveFault

    sim, planner = _Node(), _Node()
    mission = _Mission(sim, planner)
    fault = BaseStationMoveFault(BaseStationMove(time_s=100.0, position_m=(1.0, 2.0, 0.0)))
    fault.on_turn(mission, 99.0)
    assert fault.started_s is None and not fault.holding and not sim.set
    fault.on_turn(mission, 100.0)
    assert fault.started_s == 100.0 and fault.holding
    assert sim.set == planner.set == [("model.link.base_station_m", [1.0, 2.0, 0.0])]
    fault.on_turn(mission, 100.0)  # the planner is still solving: no new plan yet
    assert fault.holding
    sim.plans_received = 1
    fault.on_turn(mission, 100.0)
    assert fault.finished and not fault.holding
    assert fault.report(mission, None) == {
        "time_s": 100.0,
        "position_m": [1.0, 2.0, 0.0],
        "replanned": True,
        "adoption": {"slot": 7},
    }


def test_a_refused_base_station_move_is_reported_and_holds_nothing():
    from haps_bringup.faults import BaseStationMove, BaseStationMoveFault

    mission = _Mission(_Node(refuse="outside the map"), _Node())
    fault = BaseStationMoveFault(BaseStationMove(time_s=100.0))
    fault.on_turn(mission, 150.0)
    assert fault.finished and not fault.holding
    assert fault.report(mission, None)["error"] == "outside the map"
