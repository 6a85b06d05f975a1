"""The closed loop's link-outage trigger, ROS-free (issue 15 point 2): ``closed_loop.LinkWatch`` fed the
simulator's /downlink/state values, and the re-plan that drains the backlog (``replan_from_state(backlog_bits=)``).

The mission is tests/data/faults_small.yaml's (80 s slots, N* = 38, energy binding, base station at the scene
centre so every point of a ring is at the slot's largest distance); the outage is faults_outage.yaml's (slots
5-8). The graph run of the same scenario is tests/test_closed_loop_outage.py.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from haps_model import FlightState, load_params
from haps_model.flight_state import battery_from_state_j, model_change_to_j
from haps_model.transitions import slot_start_times_s
from haps_planner.algorithm1 import PlannerSettings, plan
from haps_planner.closed_loop import LinkWatch, WatchSettings
from haps_planner.replan import replan_from_state
from haps_sim.simulator import MissionSimulator, SimConfig
from test_sim_helpers import independent_capacity_bps, independent_noise_over_gain_w_m2, independent_raw_rate_bps

SMALL = Path(__file__).resolve().parent / "data" / "faults_small.yaml"
SETTINGS = PlannerSettings(method="exact")
OUTAGE = (5, 4)  # slots 5..8, as tests/data/faults_outage.yaml
BUFFER_BITS = SimConfig().buffer_capacity_bits  # 8e9


@pytest.fixture(scope="module")
def mission():
    p = load_params(SMALL)
    startup = plan(p, SETTINGS, with_exact=True)
    assert startup.n_star == 38 and tuple(p.link.base_station_m) == (0.0, 0.0, 0.0)
    return p, startup


def _fly(p, schedule, closed_loop: bool):
    """Fly the outage with the watch on every step's link state; closed loop: re-plan at a drain event (from the
    step's state, adopted at once as the node's held simulator does) and tell the watch the window."""
    sim = MissionSimulator(p, schedule, SimConfig(step_s=20.0))
    sim.set_link_outage(*OUTAGE)
    watch = LinkWatch()
    events, samples, replans = [], [], []
    while (report := sim.step()) is not None:
        samples.append({**report.link, "time_s": report.t_end_s})
        event = watch.on_link_state(report.t_end_s, report.link)
        if event is None:
            continue
        events.append((report.t_end_s, event))
        if closed_loop and event.kind == "drain":
            state = FlightState(report.t_end_s, sim.battery_j)
            res = replan_from_state(p, sim.schedule, state, SETTINGS, backlog_bits=watch.backlog_bits())
            sim.adopt_plan(res.schedule)
            watch.drain_planned(res.drain.end_s)
            replans.append((state, res))
    return sim, events, samples, replans


@pytest.fixture(scope="module")
def open_loop(mission):
    p, startup = mission
    return _fly(p, startup.schedule, closed_loop=False)


@pytest.fixture(scope="module")
def closed_loop(mission):
    p, startup = mission
    return _fly(p, startup.schedule, closed_loop=True)


def _distance_m(schedule, slot):
    return float(np.sqrt(schedule.x_m[slot] ** 2 + schedule.y_m[slot] ** 2 + schedule.z_m[slot] ** 2))


def _link_power_w(p, schedule, slot, extra_bps):
    """P_Com carrying (1 + margin) D_min + extra at the slot's distance: eq. (27) inverted, written out here."""
    z = schedule.z_m[slot]
    rate = (1.0 + p.link.rate_margin) * independent_raw_rate_bps(p, z) + extra_bps
    distance_sq = schedule.x_m[slot] ** 2 + schedule.y_m[slot] ** 2 + z**2
    return (2.0 ** (rate / p.link.bandwidth_hz) - 1.0) * distance_sq * independent_noise_over_gain_w_m2(p)


def test_the_watch_reports_the_overflow_once_and_triggers_when_the_link_is_back(mission, open_loop):
    p, startup = mission
    _, events, samples, _ = open_loop
    starts = slot_start_times_s(p, startup.schedule)
    outage_start_s = float(starts[OUTAGE[0] - 1])
    outage_end_s = float(starts[OUTAGE[0] + OUTAGE[1] - 1])
    d_min = independent_raw_rate_bps(p, startup.altitudes_m[0])
    full_s = outage_start_s + BUFFER_BITS / d_min  # nothing carried: the buffer fills at D_min
    overflow = [(t, e) for t, e in events if e.kind == "overflow"]
    assert len(overflow) == 1
    t_overflow = overflow[0][0]
    assert full_s <= t_overflow < full_s + 20.0  # the first sample (20 s steps) with the buffer full
    assert float(overflow[0][1].values["buffer_bits"]) == pytest.approx(BUFFER_BITS, rel=1e-9)
    drains = [(t, e) for t, e in events if e.kind == "drain"]
    # the first link-up sample after the outage, with the full buffer less what one step carried above D_min
    assert drains[0][0] == pytest.approx(outage_end_s + 20.0)
    assert float(drains[0][1].values["backlog_bits"]) > 0.99 * BUFFER_BITS
    # open loop nothing drains it (C8's margin only): the trigger repeats every min_interval_s while it lasts
    gaps = np.diff([t for t, _ in drains])
    assert np.all(gaps >= WatchSettings().min_interval_s)
    # no event before the outage, and no drain while it lasts
    assert min(t for t, _ in events) >= outage_start_s
    assert all(t > outage_end_s for t, _ in drains)
    assert max(s["buffer_bits"] for s in samples if s["time_s"] <= outage_start_s) == 0.0


def test_a_nominal_flight_never_triggers(mission):
    p, startup = mission
    sim = MissionSimulator(p, startup.schedule, SimConfig(step_s=20.0))
    watch = LinkWatch()
    while (report := sim.step()) is not None:
        assert watch.on_link_state(report.t_end_s, report.link) is None
        assert watch.backlog_bits() == 0.0


def test_the_watch_holds_while_a_drain_is_planned_and_triggers_again_if_it_is_left(mission):
    watch = LinkWatch(WatchSettings(backlog_bits=1e9, min_interval_s=100.0))
    up = {"capacity_bps": 3e7, "required_bps": 2e7, "buffer_capacity_bits": 8e9, "dropped_blocks": 0.0}
    assert watch.on_link_state(10.0, {**up, "buffer_bits": 2e9}).kind == "drain"
    assert watch.on_link_state(20.0, {**up, "buffer_bits": 2e9}) is None  # quiet for min_interval_s
    watch.drain_planned(500.0)
    assert watch.on_link_state(400.0, {**up, "buffer_bits": 1.5e9}) is None  # the drain is under way
    assert watch.on_link_state(520.0, {**up, "buffer_bits": 1.2e9}).kind == "drain"  # left above the threshold
    assert watch.on_link_state(700.0, {**up, "buffer_bits": 0.9e9}) is None  # below it
    assert watch.backlog_bits() == 0.9e9
    assert watch.on_link_state(710.0, {**up, "capacity_bps": 0.0, "buffer_bits": 0.95e9}) is None
    assert watch.backlog_bits() == 0.0  # no link: nothing to drain


def test_bad_backlog_threshold_is_refused_naming_the_parameter():
    with pytest.raises(ValueError, match=r"planner\.replan_backlog_bits=-1"):
        WatchSettings(backlog_bits=-1.0)


def _state_after_outage(p, schedule):
    """The state at the first telemetry sample after the outage (no battery deviation)."""
    starts = slot_start_times_s(p, schedule)
    t = float(starts[OUTAGE[0] + OUTAGE[1] - 1]) + 20.0
    return FlightState(t, schedule.energy_initial_j + model_change_to_j(p, schedule, t)[0])


def test_the_drain_p_com_is_the_link_equation_and_its_energy_is_booked(mission):
    p, startup = mission
    s = startup.schedule
    state = _state_after_outage(p, s)
    backlog = 7.9e9
    plain = replan_from_state(p, s, state, SETTINGS)
    res = replan_from_state(p, s, state, SETTINGS, backlog_bits=backlog)
    d, n, dt = res.drain, s.slots_per_sweep, p.mission.slot_duration_s
    assert plain.drain is None and d is not None
    assert d.first_slot == res.adoption_slot and d.last_slot == n - 1  # to the end of sweep 1
    assert d.window_s == pytest.approx((n - res.adoption_slot) * dt) and d.end_s == pytest.approx(
        float(slot_start_times_s(p, s)[n - 1]) + dt
    )
    assert d.extra_rate_bps == pytest.approx(backlog / d.window_s, rel=1e-12)
    new = res.schedule
    window = range(d.first_slot, d.last_slot + 1)
    expected = [_link_power_w(p, new, j, d.extra_rate_bps) for j in window]
    np.testing.assert_allclose(new.p_com_w[d.first_slot : d.last_slot + 1], expected, rtol=1e-9)
    # elsewhere the raw rate (and margin) only; before the adoption slot the plan in force
    np.testing.assert_allclose(
        new.p_com_w[n:], [_link_power_w(p, new, j, 0.0) for j in range(n, s.num_slots)], rtol=1e-9
    )
    np.testing.assert_array_equal(new.p_com_w[: res.adoption_slot], s.p_com_w[: res.adoption_slot])
    # the link carries at least the backlog over the window, on top of D_min: nothing is left
    assert d.residual_bits == 0.0 and d.capped_slots == ()
    carried = sum(
        independent_capacity_bps(p, new.p_com_w[j], _distance_m(new, j)) - independent_raw_rate_bps(p, new.z_m[j])
        for j in window
    )
    assert carried * dt >= backlog

    # battery: the booking from the state to the end of sweep 1 includes the extra draw (C9 written out: a
    # discharging slot draws |P_Re| dt / eta_c, a charging one stores eta_b P_Re dt), so the level there is lower
    # by exactly that; the free rings get what is left, so the coverage cannot rise
    def level_at_end_of_sweep_1(result):
        flown = battery_from_state_j(p, result.schedule, state)
        return float(flown.levels_j[np.flatnonzero(flown.slot == n - 1)[0]])

    e = p.energy

    def step_j(surplus):
        return np.where(surplus > 0, e.charge_efficiency * surplus * dt, surplus * dt / e.discharge_efficiency)

    def surplus(sched):
        return (sched.p_har_w - sched.p_mot_w - sched.p_rad_w - sched.p_com_w)[d.first_slot : d.last_slot + 1]

    extra_draw_j = float(np.sum(step_j(surplus(plain.schedule)) - step_j(surplus(new))))
    assert extra_draw_j > 0.0
    assert level_at_end_of_sweep_1(plain) - level_at_end_of_sweep_1(res) == pytest.approx(extra_draw_j, rel=1e-9)
    comm_j = float(np.sum(new.p_com_w[window] - plain.schedule.p_com_w[window]) * dt)
    assert d.extra_energy_j >= comm_j > 0.0  # the window's, plus the transfer's at the last slot's P_Com
    assert res.coverage_km2 <= plain.coverage_km2
    assert res.exact is not None and res.exact.certified and res.reserve_margin_j >= -1e-9 * e.battery_initial_j


def test_a_backlog_beyond_p_com_max_is_capped_and_the_residual_reported(mission):
    p, startup = mission
    s = startup.schedule
    state = _state_after_outage(p, s)
    backlog = 1.0e12  # more than P_Com^max can carry over the rest of sweep 1
    res = replan_from_state(p, s, state, SETTINGS, backlog_bits=backlog)
    d, dt = res.drain, p.mission.slot_duration_s
    window = list(range(d.first_slot, d.last_slot + 1))
    assert list(d.capped_slots) == window
    np.testing.assert_array_equal(res.schedule.p_com_w[window], p.link.power_max_w)  # C11
    new = res.schedule
    carried = sum(
        independent_capacity_bps(p, p.link.power_max_w, _distance_m(new, j)) - independent_raw_rate_bps(p, new.z_m[j])
        for j in window
    )
    assert d.residual_bits == pytest.approx(backlog - carried * dt, rel=1e-9)
    assert "leaves" in res.status and res.exact is not None and res.exact.certified


def test_the_window_starts_after_the_simulator_hold_and_is_empty_in_a_free_sweep(mission):
    p, startup = mission
    s = startup.schedule
    starts = slot_start_times_s(p, s)
    n, dt = s.slots_per_sweep, p.mission.slot_duration_s
    state = _state_after_outage(p, s)
    res = replan_from_state(p, s, state, SETTINGS, backlog_bits=5e9, drain_after_s=float(starts[11]))
    assert res.drain.first_slot == 12  # the first slot that starts after the hold (0-based)
    assert res.drain.extra_rate_bps == pytest.approx(5e9 / ((n - 12) * dt), rel=1e-12)
    np.testing.assert_allclose(
        res.schedule.p_com_w[res.adoption_slot : 12], s.p_com_w[res.adoption_slot : 12], rtol=1e-12
    )
    # in the last slot of sweep 1 the adoption slot is sweep 2's first, a free ring: nothing drained
    late = float(starts[n - 1]) + 10.0
    last = replan_from_state(
        p, s, FlightState(late, s.energy_initial_j + model_change_to_j(p, s, late)[0]), SETTINGS, backlog_bits=5e9
    )
    assert last.drain.num_slots == 0 and last.drain.residual_bits == 5e9 and last.drain.extra_energy_j == 0.0


def test_bad_backlog_is_refused_naming_the_value(mission):
    p, startup = mission
    state = _state_after_outage(p, startup.schedule)
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="backlog_bits="):
            replan_from_state(p, startup.schedule, state, SETTINGS, backlog_bits=bad)


def test_closed_loop_drains_the_backlog_by_the_end_of_the_window(mission, open_loop, closed_loop):
    """The simulator flown through the outage with the watch and the drain re-plan (adopted at the trigger):
    the backlog is gone by the window's end, no block (no flow) is lost after the outage, C8 holds after it."""
    p, startup = mission
    open_sim, _, open_samples, _ = open_loop
    sim, events, samples, replans = closed_loop
    assert len(replans) == 1 and [e.kind for _, e in events] == ["overflow", "drain"]
    state, res = replans[0]
    after = [x for x in samples if x["time_s"] >= res.drain.end_s - 1e-6]
    assert after and all(x["buffer_bits"] == 0.0 for x in after)
    # the drain is sized, not over-sized: still a backlog a slot before the window's end
    assert any(x["buffer_bits"] > 0.0 for x in samples if x["time_s"] > res.drain.end_s - 2 * 80.0 - 1e-6)
    # what the outage dropped is all that is dropped (open loop the same); C8 fails on the outage slots only
    assert sim.queue.dropped_bits == pytest.approx(open_sim.queue.dropped_bits, rel=1e-12)
    assert sim.c8_slots_in_violation == set(range(OUTAGE[0], OUTAGE[0] + OUTAGE[1]))
    summary = sim.summary()
    assert summary["completed"] and summary["battery"]["min_j"] >= p.energy.battery_reserve_j
    # open loop the backlog is still there at the end of sweep 1
    open_end = [x for x in open_samples if abs(x["time_s"] - res.drain.end_s) < 1e-6]
    assert open_end and open_end[0]["buffer_bits"] > 0.9 * BUFFER_BITS
