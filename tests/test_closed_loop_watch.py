"""No graph: the planner's battery watch (haps_planner.closed_loop.BatteryWatch) against simulated flights.

The simulator (haps_sim.MissionSimulator) flies the plan; every step's battery goes to the watch as the node
gives it the /battery samples. Nominal: the prediction follows the flight (the model and the simulator agree to
the transfers' quadrature) and nothing triggers. A battery below the plan triggers on the first sample; a cloud
the plan did not know triggers through the trend while the deviation is still under the level threshold.
"""

from __future__ import annotations

import pytest
from haps_model.flight_state import FlightState
from haps_planner.closed_loop import BatteryWatch, WatchSettings
from haps_sim.simulator import MissionSimulator, SimConfig
from test_sim_helpers import default_plan, with_battery

STEP_S = 10.0


def _tight_plan():
    """The test plan with a battery 1 % above what its nominal flight draws (energy binds, as in a real plan)."""
    params, schedule = default_plan(with_battery(default_plan()[0], 4000.0))
    sim = MissionSimulator(params, schedule, SimConfig(step_s=STEP_S, echo_sweeps="none"))
    sim.run()
    needed_wh = (params.energy.battery_initial_j - sim.battery_min_j) / 3600.0
    return default_plan(with_battery(params, 1.01 * needed_wh))


def _watch_flight(params, schedule, sim_params=None, **faults):
    sim = MissionSimulator(sim_params or params, schedule, SimConfig(step_s=STEP_S, echo_sweeps="none", **faults))
    watch = BatteryWatch(params, schedule, WatchSettings(deviation_wh=20.0, trend_window_s=600.0))
    worst = 0.0
    while (report := sim.step()) is not None:
        reason = watch.on_battery(report.t_end_s, report.battery_j)
        worst = max(worst, abs(watch.deviation_j(report.t_end_s, report.battery_j)))
        if reason is not None:
            return report, reason, watch, worst
    return None, None, watch, worst


def test_a_nominal_flight_follows_the_prediction_and_never_triggers():
    params, schedule = _tight_plan()
    report, reason, _, worst = _watch_flight(params, schedule)
    assert reason is None
    # the simulator's midpoint steps on the transfers against the planner's Gauss-Legendre booking: O(step^2),
    # far below the 20 Wh threshold (on a sweep the two are equal to round-off)
    assert worst < 0.5 * 3600.0


def test_a_battery_below_the_plan_triggers_on_the_first_sample():
    params, schedule = _tight_plan()
    short = with_battery(params, 0.85 * params.energy.battery_initial_wh)
    short = short.replace(energy={"battery_capacity_wh": params.energy.battery_capacity_wh})
    report, reason, watch, _ = _watch_flight(params, schedule, sim_params=short)
    assert report is not None and report.t_end_s <= params.mission.start_time_s + 2 * STEP_S
    assert "below the plan" in reason
    assert watch.deviation_j(report.t_end_s, report.battery_j) == pytest.approx(
        -0.15 * params.energy.battery_initial_j, rel=1e-6
    )


def test_a_cloud_triggers_through_the_trend_before_the_level_threshold():
    params, schedule = _tight_plan()
    sweep2 = float(BatteryWatch(params, schedule).sweep_start_s(1))
    cloud = {"harvest_factor": 0.7, "harvest_factor_start_s": sweep2 + 100.0, "harvest_factor_end_s": sweep2 + 3700.0}
    sim = MissionSimulator(params, schedule, SimConfig(step_s=STEP_S, echo_sweeps="none", **cloud))
    watch = BatteryWatch(params, schedule, WatchSettings(deviation_wh=20.0, trend_window_s=600.0))
    trigger = None
    while (report := sim.step()) is not None:
        reason = watch.on_battery(report.t_end_s, report.battery_j)
        if trigger is None and reason is not None:
            trigger = (report.t_end_s, reason, -watch.deviation_j(report.t_end_s, report.battery_j) / 3600.0)
        if trigger is not None and report.t_end_s >= trigger[0] + 700.0:
            break  # a whole window inside the cloud
    assert trigger is not None and "trend" in trigger[1], trigger
    assert sweep2 + 100.0 < trigger[0] < sweep2 + 100.0 + 600.0  # within the first window of the cloud
    assert 0.0 < trigger[2] < 20.0  # caught early: the level trigger alone would wait
    # over a window inside the cloud the trend is the lost harvest drawn from the battery: 0.3 P_Har / eta_c
    from haps_model import energy as energy_model

    z2 = float(schedule.sweep_altitudes_m[1])
    p_har = float(energy_model.harvest_power_w(params.energy, params.atmosphere, z2, params.platform.gravity_mps2))
    lost_w = 0.3 * p_har / params.energy.discharge_efficiency
    assert -watch.trend_j_per_s() == pytest.approx(lost_w, rel=1e-6)
    # what the trend says of the rest of the mission: the same loss laid on either cause, from now on
    t = trigger[0] + 700.0
    hypotheses = dict(watch.forecast_hypotheses(t))
    cloud, headwind = hypotheses["harvest"], hypotheses["propulsion"]
    assert cloud["harvest_factor"] == pytest.approx(0.7, rel=1e-6)  # the cloud's own factor, from the battery alone
    assert (cloud["harvest_factor_start_s"], cloud["harvest_factor_end_s"]) == (t, t + watch.settings.trend_horizon_s)
    assert cloud["propulsion_factor"] == 1.0
    s2 = 1  # sweep 2, where the platform is
    p_mot = float(
        energy_model.propulsion_power_w(
            params.platform,
            params.atmosphere,
            z2,
            schedule.speed_mps[s2 * schedule.slots_per_sweep],
            schedule.bank_rad[s2 * schedule.slots_per_sweep],
        )
    )
    assert headwind["propulsion_factor"] == pytest.approx(1.0 + 0.3 * p_har / p_mot, rel=1e-6)
    assert headwind["propulsion_factor_start_s"] == t and headwind["harvest_factor"] == 1.0


def test_after_a_re_plan_the_watch_holds_off_and_predicts_from_the_new_reference():
    params, schedule = _tight_plan()
    watch = BatteryWatch(params, schedule, WatchSettings(min_interval_s=300.0))
    t = params.mission.start_time_s + 1000.0
    low = watch.predicted_j(t) - 30 * 3600.0
    assert watch.on_battery(t, low) is not None
    watch.set_reference(params, schedule, FlightState(t, low))
    assert watch.deviation_j(t, low) == pytest.approx(0.0, abs=1e-6)
    assert watch.on_battery(t + 100.0, watch.predicted_j(t + 100.0) - 30 * 3600.0) is None  # held off
    assert watch.on_battery(t + 400.0, watch.predicted_j(t + 400.0) - 30 * 3600.0) is not None


def test_bad_watch_settings_are_refused_naming_the_value():
    with pytest.raises(ValueError, match=r"planner.replan_deviation_wh=-1"):
        WatchSettings(deviation_wh=-1.0)
    with pytest.raises(ValueError, match=r"planner.replan_trend_horizon_s=0"):
        WatchSettings(trend_horizon_s=0.0)


def test_replan_under_causes_flies_the_more_cautious_cause_that_can_be_flown():
    """closed_loop.replan_under_causes against replan_from_state run under each forecast by hand."""
    import numpy as np
    from haps_model import load_params
    from haps_model.flight_state import model_change_to_j
    from haps_model.power_factors import PowerFactors
    from haps_model.transitions import slot_start_times_s
    from haps_planner.algorithm1 import PlannerSettings, plan
    from haps_planner.closed_loop import cause_cost_j, replan_under_causes
    from haps_planner.replan import replan_from_state

    params = load_params().replace(energy={"battery_initial_wh": 2700.0, "battery_capacity_wh": 2700.0})
    settings = PlannerSettings(n_min=140, n_limit=140)  # energy to trade at this N (tests/test_replan.py)
    s = plan(params, settings).schedule
    t = float(slot_start_times_s(params, s)[70]) + 7.0  # mid-sweep 1
    state = FlightState(t, s.energy_initial_j + model_change_to_j(params, s, t)[0])
    clear = PowerFactors().as_dict()
    hypotheses = [
        ("harvest", dict(clear, harvest_factor=0.8, harvest_factor_start_s=t, harvest_factor_end_s=t + 3600.0)),
        ("propulsion", dict(clear, propulsion_factor=1.02, propulsion_factor_start_s=t)),
    ]
    each = [replan_from_state(params.replace(forecast=f), s, state, settings).coverage_km2 for _, f in hypotheses]
    chosen = replan_under_causes(params, s, state, settings, hypotheses)
    # the cause that costs the plan in force more battery is solved first and flown; its plan keeps the less
    # coverage of the two (the order stands in for solving both)
    costs = [cause_cost_j(params, s, state, f) for _, f in hypotheses]
    first = int(np.argmax(costs))
    assert min(costs) > 0.0 and chosen.cause == hypotheses[first][0] and chosen.refused == []
    assert chosen.result.coverage_km2 == each[first] == min(each) and chosen.forecast == hypotheses[first][1]
    # a cause no plan survives is refused with its reason; with no other, the forecast in force is used
    impossible = ("propulsion", dict(clear, propulsion_factor=3.0, propulsion_factor_start_s=t))
    fallback = replan_under_causes(params, s, state, settings, [impossible])
    assert fallback.cause.startswith("none") and fallback.forecast is None
    assert [c for c, _ in fallback.refused] == ["propulsion"] and "C14" in fallback.refused[0][1]
    nominal = replan_from_state(params, s, state, settings)
    assert fallback.result.coverage_km2 == nominal.coverage_km2
