"""Closed loop through the graph (issue 15 point 2): a link outage longer than the buffer can hold
(tests/data/faults_closed_loop_outage.yaml over faults_small.yaml, in-process, one run).

Capacity 0 on slots 5-8 of the CSAR sweep fills the 8e9-bit buffer and drops blocks on board (nothing can prevent
that). The planner's link watch reports the overflow; when the link is back with the full buffer as backlog it
re-plans from the state with a drain of it over the rest of sweep 1: P_Com carries D_min plus backlog / drain
time. Checked from the recording: the drain's P_Com is the link equation's (written out here), the backlog is
gone by the end of the drain window, no block is dropped after the outage, C8 holds afterwards, the mission
completes above the reserve and nothing recorded is lost. The open-loop run of the same outage is
tests/test_faults_outage.py.
"""

from __future__ import annotations

import numpy as np
import pytest
from faults_helpers import assert_nothing_lost, c8_statuses, decoded, link_states, run_scenario, scenario_extra
from test_sim_helpers import independent_noise_over_gain_w_m2, independent_raw_rate_bps

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return run_scenario("closed_loop_outage", tmp_path_factory.mktemp("closed_loop_outage"))


@pytest.fixture(scope="module")
def outage_slots():
    spec = scenario_extra("closed_loop_outage")["mission"]["ros__parameters"]["faults"]["downlink_outage"]
    return set(range(spec["start_slot"], spec["start_slot"] + spec["num_slots"]))


def _statuses(mcap):
    from diagnostic_msgs.msg import DiagnosticArray

    out = []
    for _, m in decoded(mcap, "/plan/status", DiagnosticArray):
        status = m.status[0]
        level = status.level[0] if isinstance(status.level, bytes) else int(status.level)
        out.append({"level": level, "message": status.message, **{kv.key: kv.value for kv in status.values}})
    return out


def _drain_status(run):
    drains = [s for s in _statuses(run.mcap) if "drain_window_s" in s]
    assert len(drains) == 1, drains  # one outage, one drain re-plan
    return drains[0]


def _params(run):
    from haps_model import load_params

    return load_params(run.out_dir / "params.yaml")


def test_the_overflow_is_reported_and_the_link_back_triggers_a_certified_drain(run, outage_slots):
    statuses = _statuses(run.mcap)
    overflow = [s for s in statuses if s.get("link_event") == "overflow"]
    assert len(overflow) == 1 and overflow[0]["level"] == 1, overflow  # WARN, once for the one outage
    # the buffer full (8e9 bits, platform_sim.buffer_capacity_bits default), or a block dropped on board (which
    # purges its part, leaving the buffer within one block of full)
    held, size = float(overflow[0]["buffer_bits"]), float(overflow[0]["buffer_capacity_bits"])
    assert size == 8.0e9 and (held >= size * (1 - 1e-9) or int(overflow[0]["dropped_blocks_in_outage"]) > 0)
    drain = _drain_status(run)
    params = _params(run)
    threshold = 1.0e9  # planner.replan_backlog_bits default
    assert "backlog" in drain["reason"] and float(drain["backlog_bits"]) > threshold
    assert drain["certified"] == "true" and float(drain["reserve_margin_wh"]) >= -1e-6
    assert float(drain["drain_residual_bits"]) == 0.0 and drain["drain_capped_slots"] == "0"
    # the state is the first telemetry with the link back; the window starts at the first slot after the sim time
    # the simulator held at for the re-plan (at or after the adoption slot) and runs to the end of sweep 1
    outage_end_s = params.mission.start_time_s + max(outage_slots) * params.mission.slot_duration_s
    assert outage_end_s <= float(drain["state_time_s"]) <= outage_end_s + params.mission.slot_duration_s
    first, last = int(drain["drain_first_slot"]), int(drain["drain_last_slot"])
    schedule = _flown_plans(run.mcap)[-1]
    n = schedule.shape[0] // params.mission.num_sweeps
    assert int(drain["adoption_slot"]) <= first < last == n  # 1-based: to the end of sweep 1
    start_s, end_s = (float(v) for v in drain["drain_window_s"].split(","))
    assert end_s - start_s == pytest.approx((last - first + 1) * params.mission.slot_duration_s, rel=1e-12)
    assert float(drain["drain_extra_rate_bps"]) == pytest.approx(
        float(drain["backlog_bits"]) / (end_s - start_s), rel=1e-12
    )


def _flown_plans(mcap):
    from trajectory_msgs.msg import JointTrajectory

    return [np.array([p.positions for p in m.points]) for _, m in decoded(mcap, "/platform_sim/plan", JointTrajectory)]


def test_the_drain_p_com_is_the_link_equation_at_raw_rate_plus_backlog_over_drain_time(run):
    from haps_model.schedule import Schedule

    drain = _drain_status(run)
    params = _params(run)
    flown = _flown_plans(run.mcap)
    assert len(flown) == 2  # the start-up plan and the drain re-plan, adopted whole
    col = {name: i for i, name in enumerate(Schedule.COLUMNS)}
    first, last = int(drain["drain_first_slot"]) - 1, int(drain["drain_last_slot"]) - 1
    before, after = flown[0], flown[1]
    extra = float(drain["drain_extra_rate_bps"])
    # base station at the scene centre (faults_small.yaml): every point of a ring is at the same distance
    assert tuple(params.link.base_station_m) == (0.0, 0.0, 0.0)

    def link_equation_w(row, extra_bps):
        z = row[col["z_m"]]
        rate = (1.0 + params.link.rate_margin) * independent_raw_rate_bps(params, z) + extra_bps
        distance_sq = row[col["x_m"]] ** 2 + row[col["y_m"]] ** 2 + z**2
        return (2.0 ** (rate / params.link.bandwidth_hz) - 1.0) * distance_sq * independent_noise_over_gain_w_m2(params)

    expected = np.array([link_equation_w(row, extra) for row in after[first : last + 1]])
    np.testing.assert_allclose(after[first : last + 1, col["p_com_w"]], expected, rtol=1e-9)
    assert np.all(expected < params.link.power_max_w)  # C11 holds without a cap
    # the slots before the window keep the start-up plan's P_Com (the simulator adopted the re-plan at or before
    # the window's first slot: its drain was flown whole); sweeps 2 and 3 are back to the raw rate (+ margin)
    np.testing.assert_allclose(after[:first, col["p_com_w"]], before[:first, col["p_com_w"]], rtol=1e-12)
    rest = np.array([link_equation_w(row, 0.0) for row in after[last + 1 :]])
    np.testing.assert_allclose(after[last + 1 :, col["p_com_w"]], rest, rtol=1e-9)
    # the extra energy: the drain's P_Com above the raw-rate one over the window, and over the transfer after
    # sweep 1 (it flies the last slot's P_Com, haps_model.transitions)
    from haps_model.transitions import slot_start_times_s

    schedule = Schedule.from_columns(after, after.shape[0] // 3, 3, params.mission.slot_duration_s, 0.0)
    starts = slot_start_times_s(params, schedule)
    transfer_s = starts[last + 1] - starts[last] - params.mission.slot_duration_s
    extra_w = expected - np.array([link_equation_w(row, 0.0) for row in after[first : last + 1]])
    extra_j = float(np.sum(extra_w)) * params.mission.slot_duration_s + float(extra_w[-1]) * transfer_s
    assert float(drain["drain_extra_energy_wh"]) == pytest.approx(extra_j / 3600.0, rel=1e-5)  # printed to 6 digits


def test_the_backlog_drains_by_the_end_of_the_window_and_nothing_is_dropped_after_the_outage(run, outage_slots):
    drain = _drain_status(run)
    _, end_s = (float(v) for v in drain["drain_window_s"].split(","))
    states = link_states(run.mcap)
    last_outage = max(i for i, s in enumerate(states) if int(s["slot"]) in outage_slots)
    after = states[last_outage + 1 :]
    # no block dropped after the outage (the buffer only empties)
    dropped = states[last_outage]["dropped_blocks"]
    assert dropped > 0 and all(s["dropped_blocks"] == dropped for s in after)
    buffer = np.array([s["buffer_bits"] for s in after])
    stamps = np.array([s["stamp_s"] for s in after])
    assert np.all(np.diff(buffer) <= 1e-6)  # never grows after the outage
    # empty by the end of the drain window (the telemetry's last sample in it or at its end) and from then on
    assert np.all(buffer[stamps >= end_s - 1e-6] == 0.0), buffer[stamps >= end_s - 1e-6][:5]
    # ... and not long before it: the link carries at least the backlog over the window, at most its margin more
    params = _params(run)
    d_min = independent_raw_rate_bps(params, run.summary["altitudes_m"][0])
    start_s = float(drain["drain_window_s"].split(",")[0])
    extra = float(drain["drain_extra_rate_bps"])
    earliest_s = start_s + float(drain["backlog_bits"]) / (extra + params.link.rate_margin * d_min) * 0.99
    assert np.all(buffer[stamps < earliest_s - params.mission.slot_duration_s] > 0.0)
    # C8 holds on every sweep sample after the outage, and the station agrees
    assert all(s["capacity_bps"] > s["required_bps"] for s in after if s["required_bps"] > 0)
    violated = {s["slot"] for s in c8_statuses(run.mcap) if "C8 violated" in s["message"]}
    assert violated == outage_slots


def test_the_mission_completes_above_the_reserve_with_every_block_delivered(run):
    assert run.summary["completed"] is True and run.summary["brownout"] is None
    link = run.summary["link"]["downlink"] if "downlink" in run.summary["link"] else run.summary["link"]
    fault = run.summary["faults"]["downlink_outage"]
    assert fault["dropped_blocks_on_board"] > 0
    spans = fault["missing_block_spans_at_station"]
    assert sum(b - a + 1 for a, b in spans) == fault["dropped_blocks_on_board"]  # only the outage's drops
    assert link.get("undelivered_blocks", 0) == 0
    assert run.summary["battery_min_ratio"] >= 0.0  # the reserve of this mission (0 Wh)
    assert float(_drain_status(run)["predicted_lowest_battery_wh"]) >= 0.0


def test_no_recorded_message_lost(run):
    assert_nothing_lost(run.summary)
