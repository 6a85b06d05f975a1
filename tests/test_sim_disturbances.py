"""No graph: the weather and efficiency faults of the simulator (haps_sim.disturbances, issue 15 point 4).

Each flight is compared with the same plan flown without the fault; the expected difference is written out here
from haps_model's eq. (29) and (34) at the flown ring and the battery's discharge efficiency, so the checks do not
reuse the simulator's own arithmetic. Intervals start and end off the step grid, so the partial steps count too.
"""

from __future__ import annotations

import math

import pytest
from haps_model import energy as energy_model
from haps_model.params import ParameterError
from haps_sim.disturbances import PowerDisturbances
from haps_sim.simulator import MissionSimulator, SimConfig
from test_sim_helpers import default_plan, with_battery

STEP_S = 10.0


def _fly(params, schedule, **faults):
    sim = MissionSimulator(params, schedule, SimConfig(step_s=STEP_S, echo_sweeps="none", **faults))
    sim.run()
    return sim


@pytest.fixture(scope="module")
def plan():
    params = with_battery(default_plan()[0], 4000.0)  # drains throughout, never at the capacity or the floor
    return default_plan(params)


@pytest.fixture(scope="module")
def nominal(plan):
    return _fly(*plan)


def _sweep_window(sim, m):
    start = float(sim.flight.sweep_start_s[m])
    return start, start + sim.flight.sweep_duration_s


def test_cloud_over_sweep_2_removes_exactly_the_lost_harvest(plan, nominal):
    params, schedule = plan
    start, end = _sweep_window(nominal, 1)
    t0, t1 = start + 1003.0, start + 3003.0  # 2000 s inside sweep 2 (3040 s long), off the 10 s grid
    assert t1 < end
    cloudy = _fly(params, schedule, harvest_factor=0.7, harvest_factor_start_s=t0, harvest_factor_end_s=t1)
    z2 = float(schedule.sweep_altitudes_m[1])
    p_har = float(energy_model.harvest_power_w(params.energy, params.atmosphere, z2, params.platform.gravity_mps2))
    lost_j = 0.3 * p_har * (t1 - t0)
    books_lost = nominal.books["sweep_2"]["harvest_j"] - cloudy.books["sweep_2"]["harvest_j"]
    assert books_lost == pytest.approx(lost_j, rel=1e-9)
    for name in ("sweep_1", "sweep_3", "transition_1_2", "transition_2_3"):
        assert cloudy.books[name]["harvest_j"] == pytest.approx(nominal.books[name]["harvest_j"], rel=1e-12)
    # draining: every lost joule of harvest is drawn from the battery through the discharge efficiency
    battery_drop = nominal.battery_j - cloudy.battery_j
    assert battery_drop == pytest.approx(lost_j / params.energy.discharge_efficiency, rel=1e-9)


def test_headwind_from_mid_sweep_3_costs_the_extra_propulsion(plan, nominal):
    params, schedule = plan
    start, end = _sweep_window(nominal, 2)
    t0 = start + 777.0
    windy = _fly(params, schedule, propulsion_factor=1.15, propulsion_factor_start_s=t0)
    m = 2
    z3 = float(schedule.sweep_altitudes_m[m])
    slot = m * schedule.slots_per_sweep
    p_mot = float(
        energy_model.propulsion_power_w(
            params.platform, params.atmosphere, z3, schedule.speed_mps[slot], schedule.bank_rad[slot]
        )
    )
    extra_j = 0.15 * p_mot * (end - t0)
    assert windy.books["sweep_3"]["propulsion_j"] - nominal.books["sweep_3"]["propulsion_j"] == pytest.approx(
        extra_j, rel=1e-9
    )
    assert nominal.battery_j - windy.battery_j == pytest.approx(extra_j / params.energy.discharge_efficiency, rel=1e-9)


def test_a_cloud_the_plan_did_not_know_browns_out_a_tight_mission():
    """The open-loop failure issue 15 starts from: a plan that uses its battery to the reserve, harvest at 70 %
    for one hour of sweep 2, the platform browns out before the end (the closed loop must re-plan instead)."""
    params, schedule = default_plan(with_battery(default_plan()[0], 4000.0))
    sim = _fly(params, schedule)
    needed_wh = (params.energy.battery_initial_j - sim.battery_min_j) / 3600.0
    tight = with_battery(params, needed_wh * 1.01)  # 1 % above what the nominal flight draws
    params, schedule = default_plan(tight)
    assert _fly(params, schedule).summary()["completed"]
    start, _ = _sweep_window(sim, 1)
    cloudy = _fly(params, schedule, harvest_factor=0.7, harvest_factor_start_s=start + 60.0,
                  harvest_factor_end_s=start + 3660.0)  # fmt: skip
    summary = cloudy.summary()
    assert not summary["completed"] and summary["brownout"] is not None


@pytest.mark.parametrize(
    ("faults", "message"),
    [
        ({"harvest_factor": -0.5}, r"platform_sim.harvest_factor.*-0.5"),
        ({"propulsion_factor": math.nan}, r"platform_sim.propulsion_factor"),
        (
            {"harvest_factor": 0.5, "harvest_factor_start_s": 100.0, "harvest_factor_end_s": 50.0},
            r"platform_sim.harvest_factor_end_s=50.0",
        ),
    ],
)
def test_bad_fault_settings_are_refused_naming_the_value(faults, message):
    with pytest.raises(ParameterError, match=message):
        SimConfig(**faults).validate()


def test_a_step_straddling_the_edge_is_scaled_by_its_overlap():
    d = PowerDisturbances(harvest_factor=0.5, harvest_factor_start_s=105.0, harvest_factor_end_s=200.0)
    assert d.harvest_scale(100.0, 110.0) == pytest.approx(0.75)  # half the step inside
    assert d.harvest_scale(90.0, 100.0) == 1.0 and d.harvest_scale(200.0, 210.0) == 1.0
    assert d.harvest_scale(150.0, 160.0) == 0.5
    assert PowerDisturbances(propulsion_factor=2.0, propulsion_factor_start_s=5.0).propulsion_scale(0.0, 10.0) == 1.5
