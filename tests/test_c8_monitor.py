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


# ------------------------------------------------------------------------------ C8 per sweep, streamed data

SLOT_S, SLOTS, BLOCK_S, TELEMETRY_S = 20.0, 4, 5.0, 5.0  # two sweeps of 80 s, 100 s apart; 5 s blocks


def stream(model_params, *, delay_s=None, lose=(), sweeps_with_echo=(0, 1)):
    """A monitor fed as the simulator and the link would: blocks of BLOCK_S raw windows carrying D_min x window,
    each delivered at its window's end (+ ``delay_s[seq]``), telemetry every TELEMETRY_S with the blocks generated
    so far; ``lose``: block_seq never delivered. Returns the sweep reports with the stream complete."""
    m = C8Monitor(model_params.radar, SLOT_S)
    m.set_plan_altitudes(np.full(2 * SLOTS, ALTITUDE_M))
    windows = [(0.0, SLOTS * SLOT_S), (SLOTS * SLOT_S + 100.0, 2 * SLOTS * SLOT_S + 100.0)]
    m.set_sweep_windows(windows, SLOTS)
    rate = float(radar_model.raw_data_rate_bps(model_params.radar, ALTITUDE_M))
    blocks, seq = [], 0
    for sweep, (start, end) in enumerate(windows):
        if sweep not in sweeps_with_echo:
            continue
        for t in np.arange(start, end, BLOCK_S):
            blocks.append((seq, rate * BLOCK_S, t + BLOCK_S, t + BLOCK_S + (delay_s or {}).get(seq, 0.0)))
            seq += 1
    events = [(stamp, "block", b) for b in blocks for stamp in [b[3]] if b[0] not in lose]
    end = windows[-1][1] + 2 * TELEMETRY_S
    events += [(t, "state", None) for t in np.arange(0.0, end + TELEMETRY_S / 2, TELEMETRY_S)]
    for stamp, kind, block in sorted(events, key=lambda e: (e[0], e[1] == "state")):
        if kind == "block":
            m.on_block(block[0], block[1], stamp, block[2])
        else:
            generated = sum(1 for b in blocks if b[2] <= stamp + 1e-9)
            m.on_link_state({"slot": 1.0, "capacity_bps": 2 * rate, "generated_blocks": float(generated)}, stamp)
    m.mark_complete()
    return m.sweep_reports()


def test_per_sweep_streamed_c8_holds_when_every_block_arrives_in_time(model_params):
    reports = stream(model_params)
    assert [r["streamed_c8_holds"] for r in reports] == [True, True]
    assert all(r["received_fraction"] == pytest.approx(1.0, rel=1e-12) and r["missing_blocks"] == 0 for r in reports)


def test_per_sweep_streamed_c8_fails_on_a_backlog_a_lost_block_or_a_lost_last_block(model_params):
    # 30 s late from block 3 on in sweep 1 (a backlog: D_c < D_min for 30 s, then the link catches up)
    late = stream(model_params, delay_s={k: 30.0 for k in range(3, 16)})
    assert late[0]["streamed_c8_holds"] is False and late[1]["streamed_c8_holds"] is True
    assert late[0]["max_shortfall_bits"] > late[0]["shortfall_bound_bits"]
    # one block lost mid-sweep; the last block of sweep 1 lost (seen from sweep 2's first block)
    for lost in (7, 15):
        reports = stream(model_params, lose={lost})
        assert reports[0]["missing_blocks"] == 1 and reports[0]["streamed_c8_holds"] is False, lost


def test_a_sweep_without_echoes_is_not_checked_and_not_an_error(model_params):
    reports = stream(model_params, sweeps_with_echo=(0,))
    assert reports[0]["streamed_c8_holds"] is True and reports[1]["streamed_c8_holds"] is None
    status = C8Monitor(model_params.radar, SLOT_S).sweep_status(reports[1])
    assert status.level == OK and "not checked" in status.message
