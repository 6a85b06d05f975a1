"""C8 monitor: margins against D_min of eq. (17), levels, backlog trend, gaps, run summary."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ground_station.c8_monitor import ERROR, OK, WARN, C8Monitor
from haps_model import radar as radar_model

ALTITUDE_M = 21000.0


@pytest.fixture
def monitor(model_params):
    m = C8Monitor(model_params.radar, model_params.mission.slot_duration_s, warn_fraction=0.1, backlog_growth_slots=3)
    m.set_plan_altitudes(np.full(30, ALTITUDE_M))
    return m


@pytest.fixture
def required(model_params):
    # eq. (17) written out: b B_w [(2/c)(R_far - R_near) + T_p] PRF, independent of the monitor's call
    r = model_params.radar
    near = ALTITUDE_M / math.cos(math.radians(r.look_angle_deg - r.beamwidth_deg / 2))
    far = ALTITUDE_M / math.cos(math.radians(r.look_angle_deg + r.beamwidth_deg / 2))
    value = (
        r.bits_per_complex_sample
        * r.pulse_bandwidth_hz
        * (2 * (far - near) / 299792458.0 + r.pulse_duration_s)
        * r.prf_hz
    )
    assert value == pytest.approx(float(radar_model.raw_data_rate_bps(r, ALTITUDE_M)), rel=1e-12)
    return value


def state(slot, capacity, backlog=0.0, dropped=0.0):
    return {
        "slot": float(slot),
        "capacity_bps": capacity,
        "required_bps": 0.0,
        "distance_m": 3e4,
        "p_com_w": 1.0,
        "buffer_bits": backlog,
        "delivered_bits": 0.0,
        "dropped_blocks": dropped,
        "generated_blocks": 0.0,
    }


def test_levels_from_margin(monitor, required):
    assert monitor.on_link_state(state(1, 1.5 * required), 10.0).level == OK
    status = monitor.on_link_state(state(2, 1.05 * required), 30.0)
    assert status.level == WARN and float(status.values["margin_fraction"]) == pytest.approx(0.05, rel=1e-6)
    assert monitor.on_link_state(state(3, 1.2 * required), 50.0).level == OK


def test_forced_violation_flagged_within_one_slot(monitor, required):
    for slot in range(1, 5):
        assert monitor.on_link_state(state(slot, 1.3 * required), 20.0 * slot).level == OK
    status = monitor.on_link_state(state(5, 0.9 * required), 100.0)  # first sample of the violating slot
    assert status.level == ERROR and "C8 violated" in status.message and status.slot == 5
    assert float(status.values["margin_bps"]) == pytest.approx(-0.1 * required, rel=1e-9)
    assert monitor.on_link_state(state(6, 1.3 * required), 120.0).level == OK
    summary = monitor.summary()
    assert summary["violations"] == 1 and summary["slots_in_violation"] == [5]
    assert summary["min_margin_bps"] == pytest.approx(-0.1 * required, rel=1e-9)


def test_telemetry_required_rate_used_without_plan(model_params):
    m = C8Monitor(model_params.radar, 20.0)
    values = state(1, 2.0e7)
    values["required_bps"] = 3.0e7
    status = m.on_link_state(values, 1.0)
    assert status.level == ERROR and status.values["required_source"] == "telemetry"


def test_backlog_growth_warns(monitor, required):
    levels = [monitor.on_link_state(state(k, 1.5 * required, backlog=1e6 * k), 20.0 * k).level for k in range(1, 6)]
    assert levels == [OK, OK, OK, WARN, WARN]
    assert monitor.on_link_state(state(6, 1.5 * required, backlog=0.0), 120.0).level == OK


def test_gaps_and_drops_are_errors(monitor, required):
    monitor.on_link_state(state(1, 1.5 * required), 10.0)
    for seq in (0, 1, 2, 5, 6):  # blocks 3 and 4 never arrive
        monitor.on_block(seq, 1e6, 11.0)
    status = monitor.on_link_state(state(2, 1.5 * required), 30.0)
    assert status.level == ERROR and "2 block(s) missing" in status.message
    assert monitor.on_link_state(state(3, 1.5 * required), 50.0).level == OK
    assert monitor.on_link_state(state(4, 1.5 * required, dropped=3.0), 70.0).level == ERROR
    monitor.on_block(4, 1e6, 71.0)  # late duplicate / out of order
    assert monitor.on_link_state(state(5, 1.5 * required, dropped=3.0), 90.0).level == WARN
    summary = monitor.summary()
    assert summary["missing_blocks"] == 2 and summary["gap_events"] == 1 and summary["out_of_order_blocks"] == 1
    assert summary["dropped_blocks_on_board"] == 3 and summary["blocks_received"] == 6


def test_delivered_rate_from_block_volume(monitor, required, model_params):
    monitor.on_link_state(state(1, 1.5 * required), 10.0)
    for seq in range(4):
        monitor.on_block(seq, 2.5e8, 12.0)
    status = monitor.on_link_state(state(1, 1.5 * required), 29.0)
    assert float(status.values["delivered_rate_bps"]) == pytest.approx(4 * 2.5e8 / model_params.mission.slot_duration_s)


def test_link_state_decoder_rejects_bad_input():
    """The station decodes /downlink/state with haps_interfaces.link_codec (the simulator's encoder's twin)."""
    from haps_interfaces.link_codec import LINK_STATE_NAMES, msg_to_link_state
    from sensor_msgs.msg import JointState

    with pytest.raises(ValueError, match="missing .*capacity_bps"):
        msg_to_link_state(JointState(name=["slot"], position=[1.0]))
    values = [1.0] * len(LINK_STATE_NAMES)
    values[LINK_STATE_NAMES.index("capacity_bps")] = float("nan")
    with pytest.raises(ValueError, match="capacity_bps = nan is not finite"):
        msg_to_link_state(JointState(name=list(LINK_STATE_NAMES), position=values))
    # a recording from before buffer_capacity_bits was published still decodes (the size unknown)
    old = [n for n in LINK_STATE_NAMES if n != "buffer_capacity_bits"]
    decoded = msg_to_link_state(JointState(name=old, position=[1.0] * len(old)))
    assert list(decoded) == list(LINK_STATE_NAMES) and math.isnan(decoded["buffer_capacity_bits"])
    with pytest.raises(ValueError, match="warn_fraction"):
        C8Monitor(None, 20.0, warn_fraction=-1.0)
