"""Downlink queue: FIFO delivery instants, the capacity bound, buffer overflow and drops."""

from __future__ import annotations

import math

import numpy as np
import pytest
from haps_sim.downlink import DownlinkQueue
from haps_sim.simulator import MissionSimulator, SimConfig
from test_sim_helpers import FakeSynthesizer, default_plan, independent_capacity_bps, independent_raw_rate_bps


def test_with_spare_capacity_each_block_is_delivered_when_it_is_complete():
    queue = DownlinkQueue(1.0e6)
    for seq in range(5):
        queue.schedule_block(seq, 0.3 + 0.7 * seq, 0.3 + 0.7 * (seq + 1))
    delivered = []
    for k in range(5):
        delivered += queue.advance(float(k + 1), 1000.0, 1500.0).delivered
    assert [b.seq for b in delivered] == [0, 1, 2, 3, 4]
    for block in delivered:
        assert block.delivered_s == pytest.approx(block.end_s, abs=1e-12)
        assert block.volume_bits == pytest.approx(1000.0 * 0.7, rel=1e-12)
    assert queue.backlog_bits == pytest.approx(0.0, abs=1e-9)


def test_backlog_drains_fifo_at_the_capacity():
    # Two blocks of 1000 bits each arrive in [0, 1) and [1, 2) at 1000 bit/s; the link carries 400 bit/s.
    queue = DownlinkQueue(1.0e6)
    queue.schedule_block(0, 0.0, 1.0)
    queue.schedule_block(1, 1.0, 2.0)
    events = queue.advance(2.0, 1000.0, 400.0)
    events.delivered += queue.advance(10.0, 0.0, 400.0).delivered
    times = [b.delivered_s for b in events.delivered]
    assert [b.seq for b in events.delivered] == [0, 1]
    assert times == pytest.approx([1000.0 / 400.0, 2000.0 / 400.0], rel=1e-12)


def test_fluid_overflow_starts_exactly_when_the_buffer_is_full():
    buffer, inflow, capacity = 5.0e4, 3000.0, 1000.0
    full_at = buffer / (inflow - capacity)  # 25 s
    queue = DownlinkQueue(buffer)
    queue.advance(full_at - 1e-6, inflow, capacity)
    assert queue.dropped_bits == 0.0
    queue.advance(full_at + 2.0, inflow, capacity)
    assert queue.dropped_bits == pytest.approx((inflow - capacity) * 2.0, rel=1e-6)
    assert queue.backlog_bits == pytest.approx(buffer, rel=1e-12)


def test_first_block_drop_is_at_buffer_over_deficit_and_leaves_a_sequence_gap():
    buffer, inflow, capacity = 1.0e4, 1000.0, 600.0
    queue = DownlinkQueue(buffer)
    for seq in range(40):
        queue.schedule_block(seq, 3.0 * seq, 3.0 * (seq + 1))
    delivered, dropped = [], []
    for k in range(120):  # steps of 1 s, block windows of 3 s
        events = queue.advance(float(k + 1), inflow, capacity)
        delivered += events.delivered
        dropped += events.dropped
    predicted = buffer / (inflow - capacity)  # 25 s, inside block 8 = [24, 27)
    assert dropped[0].dropped_s == pytest.approx(predicted, rel=1e-12)
    assert dropped[0].seq == math.floor(predicted / 3.0)
    seqs = [b.seq for b in delivered]
    assert seqs == sorted(seqs) and dropped[0].seq not in seqs
    assert all(b.seq not in seqs for b in dropped)
    assert queue.dropped_blocks == len(dropped) and queue.generated_blocks == 40
    assert all(b.delivered_s >= b.end_s for b in delivered)


def test_in_no_window_does_the_link_carry_more_than_the_capacity_integral():
    rng = np.random.default_rng(7)
    queue = DownlinkQueue(2.0e4, record_history=True)
    t, seq = 0.0, 0
    for _ in range(60):
        length = rng.uniform(0.5, 4.0)
        start = t + rng.uniform(0.0, 1.0)
        queue.schedule_block(seq, start, start + length)
        t, seq = start + length, seq + 1
    delivered = []
    for k in range(int(t) + 20):
        delivered += queue.advance(float(k + 1), rng.uniform(0.0, 3000.0), rng.uniform(0.0, 2500.0)).delivered
    hist_t, hist_d = np.array(queue.history).T
    edges = np.array([(a, b) for a, b, _ in queue.capacity_history])
    rates = np.array([c for _, _, c in queue.capacity_history])
    cumulative = np.concatenate([[0.0], np.cumsum(rates * (edges[:, 1] - edges[:, 0]))])

    def capacity_integral(t_s):
        return np.interp(t_s, np.concatenate([[edges[0, 0]], edges[:, 1]]), cumulative)

    def delivered_at(t_s):
        return np.interp(t_s, hist_t, hist_d)

    t1 = rng.uniform(0.0, hist_t[-1], 2000)
    t2 = t1 + rng.uniform(0.0, 30.0, 2000)
    slack = capacity_integral(t2) - capacity_integral(t1) - (delivered_at(t2) - delivered_at(t1))
    assert np.min(slack) >= -1e-6 * hist_d[-1]
    # Block level: blocks recorded and delivered inside a window never exceed that window's capacity.
    for a, b in zip(t1[:300], t2[:300]):
        volume = sum(blk.volume_bits for blk in delivered if blk.start_s >= a and blk.delivered_s <= b)
        assert volume <= capacity_integral(b) - capacity_integral(a) + 1e-6 * hist_d[-1]
    assert len(delivered) > 10 and queue.dropped_blocks > 0  # the case is busy enough to mean something


def test_capacity_forced_below_d_min_fills_the_buffer_and_drops_when_predicted():
    params, least = default_plan()
    p_com = 0.5 * least.p_com_w  # half the C8 minimum: D_c < D_min on every slot
    _, schedule = default_plan(params, comm_power_w=p_com)
    buffer = 2.0e9
    sim = MissionSimulator(params, schedule, SimConfig(buffer_capacity_bits=buffer, echo_sweeps="1"), FakeSynthesizer())
    report = sim.step()
    while not report.drops:
        report = sim.step()
    # Independent prediction: base station at the ring centre, so distance, D_c and D_min are constant.
    x, z = schedule.x_m[0], schedule.z_m[0]
    d_c = independent_capacity_bps(params, float(p_com[0]), math.hypot(x, z))
    d_min = independent_raw_rate_bps(params, float(z))
    assert d_c < d_min
    predicted = params.mission.start_time_s + buffer / (d_min - d_c)
    ((seq, dropped_s),) = report.drops
    assert dropped_s == pytest.approx(predicted, rel=1e-9)
    assert sim.queue.backlog_bits <= buffer * (1 + 1e-12)
    assert report.link["capacity_bps"] == pytest.approx(d_c, rel=1e-9)
    assert report.link["required_bps"] == pytest.approx(d_min, rel=1e-9)
    assert report.link["dropped_blocks"] == 1.0
    # the dropped block is the one being recorded at that instant
    presummed_s = FakeSynthesizer().presum / params.radar.prf_hz
    assert seq == math.floor((predicted - params.mission.start_time_s) / (64 * presummed_s))
