"""C8 over the whole slot (issue 13 point 3): the worst-case distance of a slot's arc
(haps_model.link.slot_worst_distance_m), the plan's P_Com checked at 1000 instants of every slot with the link
equations written out, evaluate's C8, and the simulator's C8 check at every step with the true distance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from haps_model import build_schedule, evaluate, geometry, link, load_params, sweep_kinematics
from haps_model.schedule import slot_positions_batch
from scenario_runs import capacity_bps, in_slot_rate_margins
from test_sim_helpers import independent_noise_over_gain_w_m2, independent_raw_rate_bps

ALTITUDES_M = [20000.0, 26173.0, 32000.0]  # about the default optimum (N* = 152)
SLOTS = 152
OFF_CENTRE_M = [
    (15000.0, -8000.0, 0.0),  # inside the rings' span
    (60000.0, -30000.0, 0.0),  # far off-centre
    (20000.0, 20000.0, 0.0),  # the paper's Fig. 6 position
    (-30000.0, 5000.0, 400.0),  # another quadrant, raised antenna
    (19694.0, 0.0, 0.0),  # under ring 2, at the start of its sweep
]


def dense_max_squared_distance(bs, radius, altitude, start, arc, samples):
    """Largest d^2 over ``samples`` evenly spaced angles of the arc (ends included), the sampling spacing h."""
    angle = start + np.linspace(0.0, arc, samples)
    d2 = (radius * np.cos(angle) - bs[0]) ** 2 + (radius * np.sin(angle) - bs[1]) ** 2 + (altitude - bs[2]) ** 2
    return float(np.max(d2)), arc / (samples - 1)


def test_worst_distance_is_the_dense_maximum_of_the_arc():
    """Random base stations, rings, altitudes, arcs (short ones and ones past half a turn, some containing the
    point facing away from the base station): the closed form equals the maximum of 20001 samples of the arc.
    Theory for the tolerance: sampling never exceeds the true maximum; an interior maximum at phi_s + pi is
    missed by at most h/2 of angle, where d^2 = max - 2 x r_s (1 - cos delta) >= max - x r_s delta^2, so the
    samples fall short by at most x r_s h^2 / 4. Rounding: 1e-12 of d^2."""
    rng = np.random.default_rng(13)
    params = load_params()
    samples = 20001
    contained = 0
    for _ in range(400):
        bs = (rng.uniform(-80e3, 80e3), rng.uniform(-80e3, 80e3), rng.uniform(0.0, 2e3))
        radius, altitude = rng.uniform(1e3, 50e3), rng.uniform(20e3, 32e3)
        start, arc = rng.uniform(-math.pi, 3 * math.pi), rng.choice([2 * math.pi / 152, 0.3, 2.5, 2 * math.pi])
        moved = params.replace(link={"base_station_m": bs})
        position = [radius * math.cos(start), radius * math.sin(start), altitude]
        worst = float(link.slot_worst_distance_m(moved.link, position, float(arc))) ** 2
        sampled, h = dense_max_squared_distance(bs, radius, altitude, start, arc, samples)
        r_s = math.hypot(bs[0], bs[1])
        assert sampled <= worst * (1 + 1e-12)
        assert worst - sampled <= radius * r_s * h**2 / 4 + 1e-12 * worst
        contained += abs(math.sqrt(worst) - math.sqrt((radius + r_s) ** 2 + (altitude - bs[2]) ** 2)) < 1e-6
    assert 20 < contained < 380  # both branches (far point inside the arc, or an end) were exercised


def test_base_station_on_the_axis_keeps_the_slot_position():
    """r_s = 0: the distance is the same along the ring, the arc's start is returned and nothing changes."""
    params = load_params().replace(link={"base_station_m": (0.0, 0.0, 300.0)})
    start = np.linspace(0.0, 2 * math.pi, 7)
    assert np.array_equal(link.farthest_arc_angles_rad(params.link, start, 0.5), start)
    with pytest.raises(ValueError, match="arc_rad = 7"):
        link.farthest_arc_angles_rad(params.link, start, 7.0)


@pytest.mark.parametrize("base_station_m", OFF_CENTRE_M)
def test_plan_p_com_meets_c8_at_1000_instants_of_every_slot(base_station_m):
    """The plan's least P_Com (build_schedule, as the planner publishes it) keeps D_c >= (1 + mu) D_min at each
    of 1000 instants of every slot, from the link equations written out; the least power is spent, so the worst
    instant of each slot sits at (1 + mu) D_min. Tolerance: sampling misses an interior worst point by at most
    x r_s h^2 / 4 <= d^2 h^2 / 16 (d^2 >= 4 x r_s there), h = 2 pi / (N 999), which moves D_c / D_min by less
    than that relative d^2 change (d ln D_c / d ln d^2 <= 1): below 1e-10; plus rounding, 1e-9 in all."""
    params = load_params().replace(link={"base_station_m": base_station_m})
    schedule = build_schedule(params, ALTITUDES_M, SLOTS)
    mu = params.link.rate_margin
    margins = in_slot_rate_margins(params, schedule)
    per_slot = margins.min(axis=1)
    assert np.all(per_slot >= mu - 1e-9), (int(np.argmin(per_slot)) + 1, float(per_slot.min()))
    assert np.all(per_slot <= mu + 1e-9), (int(np.argmax(per_slot)) + 1, float(per_slot.max()))
    assert evaluate(params, schedule).satisfied(1e-9)


@pytest.mark.parametrize("base_station_m", OFF_CENTRE_M)
def test_power_for_the_slot_start_only_misses_c8_in_the_slot(base_station_m):
    """The rule this replaces: P_Com for the slot's start distance (computed here from eq. 27 inverted) misses
    C8 at some instant of some slot, and evaluate (C8 at the slot's farthest point) says so."""
    params = load_params().replace(link={"base_station_m": base_station_m})
    z = np.asarray(ALTITUDES_M)
    kin = sweep_kinematics(params, z, SLOTS)
    m = geometry.sweep_of_slot(SLOTS, z.size)
    start_distance = np.linalg.norm(slot_positions_batch(params, z, SLOTS) - np.asarray(base_station_m), axis=-1)
    rate = (1 + params.link.rate_margin) * kin["data_rate_bps"][m]
    p_start = (
        (2 ** (rate / params.link.bandwidth_hz) - 1) * start_distance**2 * independent_noise_over_gain_w_m2(params)
    )
    assert float(capacity_bps(params, p_start[0], start_distance[0])) == pytest.approx(rate[0], rel=1e-12)
    schedule = build_schedule(params, z, SLOTS, comm_power_w=p_start)
    assert float(in_slot_rate_margins(params, schedule).min()) < 0.0
    assert "C8" in evaluate(params, schedule).violated(1e-9)


def reduced_params(base_station_m):
    """80 s slots (N 25..38) and 10 s steps as tests/data/reduced_mission.yaml, for quick flights."""
    return load_params().replace(
        link={"base_station_m": base_station_m},
        mission={"slot_duration_s": 80.0, "start_time_s": 40.0},
        energy={"battery_initial_wh": 3000.0, "battery_capacity_wh": 3000.0},
    )


def test_simulator_checks_c8_at_every_step_with_the_true_distance():
    """Every step's /downlink/state values give D_c and the distance at the step's end instant (the telemetry
    stamp), recomputed here from the state's position; the plan's P_Com meets C8 at each of those instants and
    the ground station's monitor, fed every step, agrees. A plan sized for the slot starts does not: both count
    violations."""
    from ground_station.c8_monitor import C8Monitor
    from haps_sim.simulator import MissionSimulator, SimConfig

    params = reduced_params((15000.0, -8000.0, 0.0))
    bs = np.asarray(params.link.base_station_m)
    least = build_schedule(params, ALTITUDES_M, 38)
    start_distance = np.linalg.norm(np.stack([least.x_m, least.y_m, least.z_m], axis=-1) - bs, axis=-1)
    kin = sweep_kinematics(params, np.asarray(ALTITUDES_M), 38)
    rate = (1 + params.link.rate_margin) * kin["data_rate_bps"][geometry.sweep_of_slot(38, 3)]
    p_start = (
        (2 ** (rate / params.link.bandwidth_hz) - 1) * start_distance**2 * independent_noise_over_gain_w_m2(params)
    )
    outcomes = {}
    for name, schedule in (("worst", least), ("start", build_schedule(params, ALTITUDES_M, 38, comm_power_w=p_start))):
        sim = MissionSimulator(params, schedule, SimConfig(step_s=10.0, echo_sweeps="none"))
        monitor = C8Monitor(params.radar, params.mission.slot_duration_s)
        monitor.set_plan_altitudes(schedule.z_m)
        sweep_steps = 0
        while (report := sim.step()) is not None:
            monitor.on_link_state(report.link, report.t_end_s)
            distance = float(np.linalg.norm(report.state.position_m - bs))
            assert report.state.t_s == report.t_end_s
            assert report.link["distance_m"] == pytest.approx(distance, rel=1e-12)
            expected = float(capacity_bps(params, report.powers.p_com_w, distance))
            assert report.link["capacity_bps"] == pytest.approx(expected, rel=1e-9, abs=1e-9)
            if report.powers.slot >= 0:
                sweep_steps += 1
                required = independent_raw_rate_bps(params, float(schedule.z_m[report.powers.slot]))
                assert report.link["required_bps"] == pytest.approx(required, rel=1e-9)
        summary = sim.summary()["link"]
        assert summary["c8_samples"] == sweep_steps == 3 * 38 * 8  # 8 steps of 10 s per 80 s slot
        outcomes[name] = (summary["c8_violations"], monitor.violations, summary["min_margin_fraction"])
    assert outcomes["worst"][:2] == (0, 0) and outcomes["worst"][2] >= params.link.rate_margin - 1e-9
    assert outcomes["start"][0] > 0 and outcomes["start"][1] > 0 and outcomes["start"][2] < 0.0
