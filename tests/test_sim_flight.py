"""Platform simulator, flight and energy: kinematics, energy books, plan agreement, brown-out."""

from __future__ import annotations

import math

import numpy as np
import pytest
from haps_model import energy as energy_model
from haps_model.params import ParameterError
from haps_model.transitions import (
    slot_start_times_s,
    transition_battery_change_j,
    transition_legs,
    transition_powers_w,
)
from haps_sim.attitude import body_twist, quaternion_xyzw, rotation_matrix, rpy_of_state
from haps_sim.flight import SWEEP, TRANSITION, FlightPlan
from haps_sim.simulator import MissionSimulator, SimConfig
from test_sim_helpers import assert_plan_feasible, default_plan, with_battery


@pytest.fixture(scope="module")
def flown():
    """The default plan flown once with per-step history (ROS-free, about 1 s)."""
    params, schedule = default_plan()
    assert_plan_feasible(params, schedule)
    sim = MissionSimulator(params, schedule, SimConfig(record_history=True))
    sim.run()
    return params, schedule, sim


def test_step_must_divide_the_slot_length():
    params, schedule = default_plan()
    with pytest.raises(ParameterError, match=r"slot_duration_s = 20\.0 s .*step_s = 3\.0"):
        MissionSimulator(params, schedule, SimConfig(step_s=3.0))
    with pytest.raises(ParameterError, match="step_s"):
        SimConfig(step_s=-1.0).validate()


def test_circles_counter_clockwise_from_plus_x_and_transitions_join_the_rings():
    params, schedule = default_plan()
    flight = FlightPlan(params, schedule, 1.0)
    n, delta = schedule.slots_per_sweep, params.mission.slot_duration_s
    omega = 2 * math.pi / (n * delta)
    starts = slot_start_times_s(params, schedule)[::n]
    for phase in flight.phases:
        if phase.kind == SWEEP:
            m = phase.index
            x, z = schedule.x_m[m * n], schedule.z_m[m * n]
            for t in (starts[m], starts[m] + delta, starts[m] + 0.37 * n * delta):
                state = flight.state_at(t, phase)
                phi = omega * (t - starts[m])
                np.testing.assert_allclose(state.position_m, [x * math.cos(phi), x * math.sin(phi), z], atol=1e-6)
                assert state.speed_mps == pytest.approx(omega * x, rel=1e-12)
                assert np.linalg.norm(state.velocity_mps) == pytest.approx(omega * x, rel=1e-12)
                # counter-clockwise: angular momentum along +z
                assert state.position_m[0] * state.velocity_mps[1] - state.position_m[1] * state.velocity_mps[0] > 0
            # plan slot positions are the circle at the slot start times
            for slot in (m * n, m * n + n // 3):
                state = flight.state_at(starts[m] + (slot - m * n) * delta, phase)
                np.testing.assert_allclose(state.position_m, [schedule.x_m[slot], schedule.y_m[slot], z], atol=1e-6)
        elif phase.kind == TRANSITION:
            m = phase.index
            t0, t1 = flight.step_bounds_s[phase.first_step], flight.step_bounds_s[phase.end_step]
            assert t1 - t0 == pytest.approx(transition_legs(params, schedule)[m].duration_s)
            before = flight.state_at(t0, flight.sweep_phase(m))
            after = flight.state_at(t1, flight.sweep_phase(m + 1))
            np.testing.assert_allclose(flight.state_at(t0, phase).position_m, before.position_m, atol=1e-6)
            np.testing.assert_allclose(flight.state_at(t1, phase).position_m, after.position_m, atol=1e-6)
            length = math.dist(before.position_m, after.position_m)
            assert flight.state_at(0.5 * (t0 + t1), phase).speed_mps == pytest.approx(length / (t1 - t0))


def test_attitude_and_body_twist():
    params, schedule = default_plan()
    flight = FlightPlan(params, schedule, 1.0)
    for phase, t in (
        (flight.sweep_phase(1), flight.sweep_start_s[1] + 333.0),
        (flight.phases[3], flight.phases[3].first_step + 17.0),
    ):
        state = flight.state_at(t, phase)
        roll, pitch, yaw = rpy_of_state(state)
        x, y, z, w = quaternion_xyzw(roll, pitch, yaw)
        # the quaternion's rotation matrix equals the ZYX one
        q_matrix = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        np.testing.assert_allclose(q_matrix, rotation_matrix(roll, pitch, yaw), atol=1e-12)
        linear, angular = body_twist(state)
        np.testing.assert_allclose(linear, [state.speed_mps, 0.0, 0.0], atol=1e-9)  # flying along body x
        assert np.linalg.norm(angular) == pytest.approx(abs(state.turn_rate_rad_s), abs=1e-15)
    circling = flight.state_at(flight.sweep_start_s[0] + 5.0, flight.sweep_phase(0))
    assert rpy_of_state(circling)[0] < 0  # left turn: left wing down (negative roll about x forward)


def test_energy_books_close(flown):
    params, _, sim = flown
    h = {k: np.asarray(v, dtype=float) for k, v in sim.history.items()}
    dt = h["t1_s"] - h["t0_s"]
    surplus = h["p_har_w"] - h["p_mot_w"] - h["p_climb_w"] - h["p_rad_w"] - h["p_com_w"]
    eta_b, eta_c = params.energy.charge_efficiency, params.energy.discharge_efficiency
    booked = np.where(surplus > 0, eta_b * surplus * dt, surplus * dt / eta_c)
    lead_in = dt * 0  # the lead-in books nothing: every power is zero there
    change = sim.battery_j - params.energy.battery_initial_j
    expected = float(np.sum(booked + lead_in) - np.sum(h["curtailed_j"]))
    assert change == pytest.approx(expected, rel=1e-9)
    books = sim.summary()["energy"]
    assert sum(b["battery_change_j"] for b in books.values()) == pytest.approx(change, rel=1e-9)
    assert sum(b["harvest_j"] for b in books.values()) == pytest.approx(float(np.sum(h["p_har_w"] * dt)), rel=1e-9)
    assert sum(b["propulsion_j"] for b in books.values()) == pytest.approx(float(np.sum(h["p_mot_w"] * dt)), rel=1e-9)
    assert np.all(h["battery_j"] >= 0.0)


def test_energy_books_close_with_a_full_battery_curtailing_harvest():
    params, schedule = default_plan()
    sunny = params.replace(energy={"solar_efficiency_area_m2": 8.0})  # harvest far above the draw
    _, schedule = default_plan(sunny)
    sim = MissionSimulator(sunny, schedule, SimConfig(record_history=True))
    sim.run()
    h = {k: np.asarray(v, dtype=float) for k, v in sim.history.items()}
    capacity = sunny.energy.battery_capacity_j
    assert np.max(h["battery_j"]) <= capacity and np.sum(h["curtailed_j"]) > 0
    dt = h["t1_s"] - h["t0_s"]
    surplus = h["p_har_w"] - h["p_mot_w"] - h["p_climb_w"] - h["p_rad_w"] - h["p_com_w"]
    booked = np.where(
        surplus > 0, sunny.energy.charge_efficiency * surplus * dt, surplus * dt / sunny.energy.discharge_efficiency
    )
    assert sim.battery_j - sunny.energy.battery_initial_j == pytest.approx(
        float(np.sum(booked) - np.sum(h["curtailed_j"])), rel=1e-9, abs=1e-9 * capacity
    )


def test_flown_battery_agrees_with_the_plan_up_to_the_transitions(flown):
    """Sweeps: eq. (29) at the flown state (V = omega x, bank from C6) is the plan's P_Mot, so the
    flown and planned slot energies agree to rounding; the battery is linear while it discharges on
    every step (asserted), so flown E(n) = plan E(n) + sum of the transitions' battery changes
    before slot n, to 1e-9 E_Ini."""
    params, schedule, sim = flown
    h = {k: np.asarray(v, dtype=float) for k, v in sim.history.items()}
    flying = h["slot"] >= -0.5
    sweep_steps = h["slot"] >= 0
    assert np.all(h["p_har_w"][flying | (h["p_mot_w"] > 0)] - h["p_mot_w"][flying | (h["p_mot_w"] > 0)] < 0)
    slots = h["slot"][sweep_steps].astype(int)
    np.testing.assert_allclose(h["p_mot_w"][sweep_steps], schedule.p_mot_w[slots], rtol=1e-9)
    np.testing.assert_allclose(h["p_har_w"][sweep_steps], schedule.p_har_w[slots], rtol=1e-9)
    n = schedule.slots_per_sweep
    slot_ends = slot_start_times_s(params, schedule) + params.mission.slot_duration_s
    books = sim.summary()["energy"]
    end_index = {t: i for i, t in enumerate(np.round(h["t1_s"], 6))}
    checked = 0
    for slot, t_end in enumerate(slot_ends):
        i = end_index.get(round(float(t_end), 6))
        if i is None:  # after a brown-out
            break
        transitions = sum(books[f"transition_{k}_{k + 1}"]["battery_change_j"] for k in range(1, slot // n + 1))
        assert h["battery_j"][i] == pytest.approx(
            schedule.energy_j[slot] + transitions, abs=1e-9 * params.energy.battery_initial_j
        )
        checked += 1
    assert checked >= 2 * n  # at least the first two sweeps


def test_brown_out_is_cut_at_the_exact_instant_and_ends_the_run():
    params, schedule = default_plan(with_battery(default_plan()[0], 40.0))
    params = with_battery(params, 40.0)
    sim = MissionSimulator(params, schedule, SimConfig(record_history=True))
    reports = sim.run()
    # Sweep 1 with the base station at the ring centre: constant distance, so constant P_Com, and
    # constant P_Mot, P_Rad, P_Har: the battery falls linearly at draw / eta_c.
    assert params.link.base_station_m == (0.0, 0.0, 0.0)
    draw = schedule.p_mot_w[0] + schedule.p_rad_w[0] + schedule.p_com_w[0] - schedule.p_har_w[0]
    e = params.energy
    predicted = params.mission.start_time_s + e.battery_initial_j * e.discharge_efficiency / draw
    assert sim.brownout is not None and "brown-out" in sim.brownout["message"]
    assert sim.brownout["time_s"] == pytest.approx(predicted, rel=1e-12)
    assert reports[-1].t_end_s == pytest.approx(predicted, rel=1e-12)
    assert reports[-1].brownout == sim.brownout["message"]
    assert sim.battery_j == 0.0 and min(sim.history["battery_j"]) >= 0.0
    assert sim.finished and sim.step() is None
    assert sim.summary()["completed"] is False


def test_transition_speed_is_checked_against_the_limits():
    params, schedule = default_plan()
    sim = MissionSimulator(params, schedule)
    for check in sim.transition_checks():
        assert check["ok"] == (check["stall_speed_mps"] <= check["speed_mps"] <= check["speed_max_mps"])
        assert check["climb_shaft_energy_j"] > 0


def test_climb_power_is_booked_only_when_asked():
    params, schedule = default_plan()
    params = with_battery(params, 5000.0)  # the climb of 5 km alone takes more than the default battery
    plain = MissionSimulator(params, schedule, SimConfig(echo_sweeps="none"))
    climbing = MissionSimulator(params, schedule, SimConfig(transition_climb_power=True))
    for sim in (plain, climbing):
        transition = next(p for p in sim.flight.phases if p.kind == TRANSITION)
        while sim.step_index < transition.end_step:
            assert sim.step() is not None
    climb = climbing.books["transition_1_2"]["climb_j"]
    dz = schedule.z_m[schedule.slots_per_sweep] - schedule.z_m[0]
    expected = params.platform.mass_kg * params.platform.gravity_mps2 * dz / params.platform.propulsive_efficiency
    assert climb == pytest.approx(expected, rel=1e-9)
    assert plain.books["transition_1_2"]["climb_j"] == 0.0


def test_a_plan_off_its_circles_is_rejected():
    params, schedule = default_plan()
    x = schedule.x_m.copy()
    x[5] += 50.0
    bad = type(schedule)(**{**schedule.__dict__, "x_m": x})
    with pytest.raises(ValueError, match="C3"):
        MissionSimulator(params, bad)


def test_transition_books_match_the_model_estimate(flown):
    """The planner books haps_model.transitions' quadrature of each leg; the simulator flies the same
    leg with the midpoint rule on its 1 s steps (last one shorter). They agree within the midpoint
    rule's error bound sum h_i^3 / 24 max|f''| <= D h^2 / 24 max|f''|, f the C9 rate along the leg."""
    params, schedule, sim = flown
    books = sim.summary()["energy"]
    estimate = transition_battery_change_j(params, schedule)
    flown_changes = [books[f"transition_{k}_{k + 1}"]["battery_change_j"] for k in range(1, len(estimate) + 1)]
    for leg, flown_j, model_j in zip(transition_legs(params, schedule), flown_changes, estimate, strict=True):
        t = np.linspace(0.0, leg.duration_s, 2001)
        powers = transition_powers_w(params, schedule, leg, t)
        rate = energy_model.battery_step_j(
            params.energy, powers["p_har_w"] - powers["p_mot_w"] - powers["p_com_w"], 1.0
        )
        second = np.max(np.abs(np.diff(rate, 2))) / (t[1] - t[0]) ** 2
        bound = leg.duration_s * 1.0**2 / 24.0 * second
        assert abs(flown_j - model_j) <= bound + 1e-9 * abs(model_j), (flown_j, model_j, bound)


def test_transition_speed_within_limits(flown):
    """max(V_m, V_m+1) is within [stall, V_max] at both ends (C16 of both rings)."""
    params, schedule, sim = flown
    for check in sim.transition_checks():
        assert check["ok"], check


def test_phase_name_follows_the_steps_and_stays_on_the_last_phase():
    """The public phase (the mission runner's progress line) is the phase of the step flown next."""
    params, schedule = default_plan()
    sim = MissionSimulator(params, schedule, SimConfig(echo_sweeps="none"))
    flight = sim.flight
    seen = [sim.phase_name]
    while sim.step() is not None:
        if seen[-1] != sim.phase_name:
            seen.append(sim.phase_name)
    assert seen == [p.name for p in flight.phases]  # each phase once, in order; after the last it stays there
    assert sim.phase_name == flight.phases[-1].name
    start, end = sim.slot_window_s(2, 3)
    assert start == flight.slot_start_s[1] and end == flight.slot_start_s[2] + params.mission.slot_duration_s
