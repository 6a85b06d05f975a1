"""Scenario suite, planning (issue 13 point 4): every scenario of tests/data/scenario_*.yaml is planned by
Algorithm 1 at full resolution and its plan checked slot by slot with haps_model.evaluate (every inequality
slack >= 0, every equality residual at round-off), C8 also at 1000 instants of every slot with the link
equations written out; the infeasible one is refused with the binding constraint named."""

from __future__ import annotations

import numpy as np
import pytest
from haps_model import evaluate
from haps_model.transitions import transition_battery_change_j
from scenario_runs import FEASIBLE, SCENARIOS, in_slot_rate_margins, plan_scenario

# build_schedule applies every equation in closed form, so an equality residual is double-precision round-off
# of a few operations on values of order one after evaluate's scaling: 1e-12 leaves three orders of room.
ROUND_OFF = 1e-12


@pytest.mark.parametrize("name", FEASIBLE)
def test_plan_meets_every_constraint_in_every_slot(name):
    planned = plan_scenario(name)
    params, schedule = planned.params, planned.schedule
    assert schedule.num_sweeps == params.mission.num_sweeps
    report = evaluate(params, schedule)
    for constraint in report.slack:
        relative = report.relative(constraint)
        assert relative.size, constraint
        if constraint in report.equality:
            assert float(np.max(np.abs(relative))) <= ROUND_OFF, (name, constraint, float(np.max(np.abs(relative))))
        else:
            worst = int(np.argmin(relative))
            assert relative[worst] >= -ROUND_OFF, (name, constraint, worst + 1, float(relative[worst]))
    assert report.slack["C8"].size == schedule.num_slots


@pytest.mark.parametrize("name", FEASIBLE)
def test_plan_meets_c8_at_every_instant_of_every_slot(name):
    """D_c >= (1 + mu) D_min at 1000 instants of each slot (tolerance as in test_c8_in_slot: sampling and
    rounding, 1e-9)."""
    planned = plan_scenario(name)
    margins = in_slot_rate_margins(planned.params, planned.schedule)
    assert float(margins.min()) >= planned.params.link.rate_margin - 1e-9


@pytest.mark.parametrize("name", FEASIBLE)
def test_plan_holds_the_transitions_back(name):
    """The lowest planned level leaves the ring transfers' energy above the user's reserve (C14 as flown)."""
    planned = plan_scenario(name)
    params, schedule = planned.params, planned.schedule
    need_j = -float(np.sum(transition_battery_change_j(params, schedule)))
    assert float(np.min(schedule.energy_j)) >= params.energy.battery_reserve_j + need_j * (1 - 1e-9)


def test_strong_sun_charges_in_some_slots():
    """The strong-sun scenario is in the charging regime it stands for: some slot's surplus is positive."""
    schedule = plan_scenario("strong_sun").schedule
    surplus = schedule.p_har_w - schedule.p_mot_w - schedule.p_rad_w - schedule.p_com_w
    assert np.any(surplus > 0.0) and np.any(surplus < 0.0)
    assert np.any(np.diff(np.concatenate([[schedule.energy_initial_j], schedule.energy_j])) > 0.0)


def test_off_centre_scenarios_vary_p_com_within_a_sweep():
    """The base-station scenarios are off-centre where it matters: the distance, hence P_Com, changes along a
    ring (with the base station on the axis it is constant per sweep)."""
    for name in ("bs_near", "bs_far"):
        schedule = plan_scenario(name).schedule
        n = schedule.slots_per_sweep
        ring = schedule.p_com_w[:n]
        assert float(ring.max() / ring.min()) > 1.5, name
    default = plan_scenario("default").schedule
    n = default.slots_per_sweep
    assert np.ptp(default.p_com_w[:n]) <= 1e-12 * default.p_com_w[0]


def test_infeasible_scenario_is_refused_naming_c14():
    from haps_model.params import load_params
    from haps_planner.algorithm1 import PlanInfeasibleError, plan

    params = load_params(SCENARIOS["infeasible"])
    with pytest.raises(PlanInfeasibleError, match=r"C14: battery_initial_wh=100 too small") as info:
        plan(params)
    assert "Wh" in str(info.value)
