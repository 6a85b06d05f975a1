"""ROS-free: the simulator's outage and plan-adoption hooks (haps_sim.simulator.MissionSimulator)."""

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
