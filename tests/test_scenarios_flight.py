"""Scenario suite, flight (issue 13 point 4): no constraint violated in flight.

* Every feasible scenario's plan (the one test_scenarios_plan.py checks) flown by the simulator core
  (haps_sim.MissionSimulator, 2 s steps) with the ground station's C8 monitor fed every step: zero C8
  violations in the simulator's check and in the monitor, D_c recomputed at every step end from the true
  position, battery never below the reserve.
* The headline: the off-default scenario (tests/data/offdefault_mission.yaml: base station at (15 km, -8 km),
  five targets) with the strong sun of tests/data/scenario_strong_sun.yaml over it (eta A 0.40 m^2, 1500 Wh
  in a 2400 Wh battery: the whole CSAR sweep charges the battery, and energy binds the plan) on the reduced
  slot count through the whole graph in-process (haps_bringup.mission.run_mission): zero C8 violations in the
  simulator's telemetry and in the ground station's monitor, every recorded /downlink/state sample checked
  against the recorded /odom position, the recorded battery rising through the charging slots and never
  below the reserve.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import domain_id
from mission_runs import NO_TILES, REDUCED_PARAMS
from scenario_runs import DATA, FEASIBLE, capacity_bps, fly, plan_scenario
from test_sim_helpers import independent_raw_rate_bps

OFF_DEFAULT = DATA / "offdefault_mission.yaml"
STRONG_SUN = DATA / "scenario_strong_sun.yaml"
TELEMETRY_PERIOD_S = 10.0  # every simulator step of the reduced mission: C8 at the simulator's own rate
FLIGHT_STEP_S = 2.0  # the core flights of every scenario at full resolution


@pytest.mark.parametrize("name", FEASIBLE)
def test_scenario_flies_without_violating_c8_or_the_reserve(name):
    planned = plan_scenario(name)
    params, schedule = planned.params, planned.schedule
    # 2 s steps: 10 C8 checks per slot (test_c8_in_slot.py checks 1000 instants per slot of every plan) and the
    # transfers' midpoint rule within O(step^2) of the planner's quadrature (0.6 mWh), inside the plans' C14 margin
    flight = fly(params, schedule, step_s=FLIGHT_STEP_S)
    assert flight.sim["completed"] and flight.sim["brownout"] is None
    link = flight.sim["link"]
    steps_per_slot = round(params.mission.slot_duration_s / FLIGHT_STEP_S)
    assert link["c8_samples"] == flight.samples == schedule.num_slots * steps_per_slot
    assert link["c8_violations"] == 0 and link["c8_slots_in_violation"] == []
    assert flight.monitor["violations"] == 0 and flight.monitor["slots_in_violation"] == []
    assert flight.monitor["telemetry_samples"] > flight.samples  # transitions and the lead-in too
    mu = params.link.rate_margin
    assert flight.worst_independent_margin >= mu - 1e-9  # the plan's margin, at every flown instant
    assert link["min_margin_fraction"] >= mu - 1e-9
    assert flight.battery_min_j >= params.energy.battery_reserve_j


# ------------------------------------------------------------------------------------------- headline, graph


@pytest.fixture(scope="module")
def off_default_run(tmp_path_factory):
    """The reduced mission's resolution with the off-default scenario and the strong sun over it, telemetry
    every step, without the coherent image (half the imaging work; nothing here looks at images), flown
    in-process once (about 30 s)."""
    from haps_bringup.mission import MissionOptions, run_mission
    from haps_model.jsonio import read_json
    from haps_model.params import deep_merge, normalise_node_keys, read_yaml

    folder = tmp_path_factory.mktemp("offdefault_flight")
    merged = deep_merge(normalise_node_keys(read_yaml(REDUCED_PARAMS)), normalise_node_keys(read_yaml(OFF_DEFAULT)))
    merged = deep_merge(merged, normalise_node_keys(read_yaml(STRONG_SUN)))
    merged = deep_merge(merged, normalise_node_keys(read_yaml(NO_TILES)))  # CTSSAR: graph c of the multiprocess test
    telemetry = {"platform_sim": {"ros__parameters": {"platform_sim": {"telemetry_period_s": TELEMETRY_PERIOD_S}}}}
    merged = deep_merge(merged, normalise_node_keys(telemetry))
    no_coherent = {"ground_station": {"ros__parameters": {"ground_station": {"coherent_image": False}}}}
    merged = deep_merge(merged, normalise_node_keys(no_coherent))
    params_path = folder / "offdefault_reduced.yaml"
    params_path.write_text(yaml.safe_dump(merged, sort_keys=False))
    out_dir = folder / "run"
    run_mission(
        MissionOptions(
            params_path=params_path,
            out_dir=out_dir,
            progress=False,
            domain_id=domain_id(),
            timeout_s=300.0,
            plan_extras=False,
        )
    )
    return out_dir, read_json(out_dir / "summary.json")


@pytest.fixture(scope="module")
def recorded(off_default_run):
    """(params, schedule, {topic: [(stamp s, msg)]}) of the recording."""
    from haps_bringup.recorder_node import message_class
    from haps_interfaces.mcap_reader import McapBagReader
    from haps_interfaces.plan_codec import msg_to_schedule
    from haps_model.params import load_params
    from rclpy.serialization import deserialize_message

    out_dir, _ = off_default_run
    params = load_params(out_dir / "params.yaml")
    messages: dict[str, list] = {}
    for m in McapBagReader(out_dir / "mission.mcap").messages():
        msg = deserialize_message(m.data, message_class(m.type_name))
        stamp = getattr(getattr(msg, "header", None), "stamp", None)
        messages.setdefault(m.topic, []).append((None if stamp is None else stamp.sec + stamp.nanosec * 1e-9, msg))
    ((_, plan_msg),) = messages["/plan/schedule"]
    m = params.mission
    schedule = msg_to_schedule(plan_msg, m.num_sweeps, m.slot_duration_s, params.energy.battery_initial_j)
    return params, schedule, messages


@pytest.mark.ros
def test_off_default_flight_has_no_c8_violation_anywhere(off_default_run, recorded):
    """Simulator and ground station: zero C8 violations, every telemetry sample seen by the monitor, the plan's
    margin kept (before the worst-case distance this flight showed 222 violations in 484 samples)."""
    _, summary = off_default_run
    params, schedule, messages = recorded
    assert summary["completed"] is True and summary["brownout"] is None
    link = summary["link"]
    samples = len(messages["/downlink/state"])
    assert link["c8_violations"] == 0 and link["c8"]["slots_in_violation"] == 0  # (counted as a list length)
    assert link["c8"]["telemetry_samples"] == samples
    assert link["downlink"]["c8_violations"] == 0 and link["downlink"]["c8_slots_in_violation"] == []
    assert link["downlink"]["c8_samples"] == schedule.num_slots * round(params.mission.slot_duration_s / 10.0)
    mu = params.link.rate_margin
    assert link["c8"]["min_margin_fraction"] >= mu - 1e-9
    assert link["downlink"]["min_margin_fraction"] >= mu - 1e-9
    assert link["dropped_blocks"] == 0 and link["c8"]["missing_blocks"] == 0


@pytest.mark.ros
def test_every_recorded_link_sample_meets_c8_at_the_recorded_position(recorded):
    """Each /downlink/state sample of a sweep, against the /odom position of the same stamp and the plan's P_Com
    of that slot: D_c recomputed here equals the telemetry's, and is >= (1 + mu) D_min. The same positions with
    P_Com sized for the slot starts (the old rule) would miss C8, so the samples test what they should."""
    params, schedule, messages = recorded
    odom = {round(t, 6): msg.pose.pose.position for t, msg in messages["/odom"]}
    bs = np.asarray(params.link.base_station_m)
    mu = params.link.rate_margin
    start_distance = np.linalg.norm(np.stack([schedule.x_m, schedule.y_m, schedule.z_m], axis=-1) - bs, axis=-1)
    checked, old_rule_misses = 0, 0
    for t, msg in messages["/downlink/state"]:
        values = dict(zip(msg.name, msg.position, strict=True))
        slot = round(values["slot"])
        if slot < 1:
            continue
        p = odom[round(t, 6)]
        distance = float(np.linalg.norm(np.array([p.x, p.y, p.z]) - bs))
        p_com = float(schedule.p_com_w[slot - 1])
        capacity = float(capacity_bps(params, p_com, distance))
        required = independent_raw_rate_bps(params, float(schedule.z_m[slot - 1]))
        assert values["p_com_w"] == p_com and values["distance_m"] == pytest.approx(distance, rel=1e-9)
        assert values["capacity_bps"] == pytest.approx(capacity, rel=1e-9)
        assert capacity >= (1 + mu) * required * (1 - 1e-9), (t, slot)
        # the least P_Com is proportional to d^2 at a fixed rate: sized for the slot's start instead of its
        # farthest point, it would be the plan's power times (d_start / d_farthest)^2
        p_old = p_com * (start_distance[slot - 1] / _farthest_distance(params, schedule, slot - 1)) ** 2
        old_rule_misses += float(capacity_bps(params, p_old, distance)) < required
        checked += 1
    assert checked == schedule.num_slots * round(params.mission.slot_duration_s / TELEMETRY_PERIOD_S)
    assert old_rule_misses > 0


def _farthest_distance(params, schedule, index: int) -> float:
    from haps_model import link

    position = [schedule.x_m[index], schedule.y_m[index], schedule.z_m[index]]
    return float(link.slot_worst_distance_m(params.link, position, 2 * np.pi / schedule.slots_per_sweep))


@pytest.mark.ros
def test_off_default_battery_never_below_the_reserve(off_default_run, recorded):
    """Every recorded /battery sample (percentage of the capacity, float32) and the flown minimum stay at or
    above the reserve."""
    out_dir, summary = off_default_run
    params, _, messages = recorded
    e = params.energy
    levels = np.array([msg.percentage for _, msg in messages["/battery"]], dtype=float) * e.battery_capacity_j
    assert levels.size > 0 and float(levels.min()) >= e.battery_reserve_j - 2.0**-24 * e.battery_capacity_j
    assert summary["battery_min_ratio"] * e.battery_capacity_j >= e.battery_reserve_j
    assert Path(out_dir / "mission.mcap").exists()


@pytest.mark.ros
def test_off_default_flight_charges_where_the_plan_charges(recorded):
    """The strong sun makes slots with P_Har > P_Mot + P_Rad + P_Com: the plan books them (C9 with eta_b) and the
    recorded battery rises through them in flight, then the plan spends the energy down to the reserve
    (energy binds: the least planned level, transfers included, is within 0.1 % of the capacity of the reserve)."""
    params, schedule, messages = recorded
    e = params.energy
    surplus = schedule.p_har_w - schedule.p_mot_w - schedule.p_rad_w - schedule.p_com_w
    charging = np.flatnonzero(surplus > 0.0)
    assert charging.size > 0
    from haps_model.transitions import mission_battery_j, slot_start_times_s

    assert float(np.min(mission_battery_j(params, schedule))) - e.battery_reserve_j <= 1e-3 * e.battery_capacity_j

    starts = slot_start_times_s(params, schedule)
    first, last = int(charging[0]), int(charging[-1])
    t0, t1 = float(starts[first]), float(starts[last]) + params.mission.slot_duration_s
    levels = [(t, msg.percentage * e.battery_capacity_j) for t, msg in messages["/battery"] if t0 <= t <= t1]
    assert len(levels) >= 2
    rise = levels[-1][1] - levels[0][1]
    booked = float(np.sum(energy_model_step(params, surplus[first : last + 1])))
    # the recorded percentage is float32: 2^-24 of the capacity per sample, two samples
    assert levels[0][0] == pytest.approx(t0) and levels[-1][0] == pytest.approx(t1)
    assert rise > 0.0 and rise == pytest.approx(booked, rel=1e-9, abs=2 * 2.0**-24 * e.battery_capacity_j)


def energy_model_step(params, surplus_w):
    """C9 on charge, written out here: eta_b P_Re Delta per slot (no slot of these reaches the capacity)."""
    return params.energy.charge_efficiency * np.asarray(surplus_w) * params.mission.slot_duration_s
