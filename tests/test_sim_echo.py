"""Echo path: pulse timing, antenna positions, blocks encoded and delivered in order, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from haps_interfaces.echo_codec import block_to_msg, msg_to_block
from haps_model.params import load_document, ros_parameters
from haps_sim.echo import synthesizer_from_parameters
from haps_sim.echo_stream import parse_echo_sweeps
from haps_sim.simulator import MissionSimulator, SimConfig
from test_sim_helpers import FakeSynthesizer, default_plan, independent_raw_rate_bps

PULSES_PER_BLOCK = 64


def _fly_sweep_one(synthesizer, config=None):
    params, schedule = default_plan()
    sim = MissionSimulator(params, schedule, config or SimConfig(pulses_per_block=PULSES_PER_BLOCK), synthesizer)
    deliveries = []
    sweep_1_end = sim.flight.sweep_phase(0).end_step
    while sim.step_index < sweep_1_end:
        deliveries += sim.step().deliveries
    return params, schedule, sim, deliveries


def test_blocks_carry_exact_times_positions_and_volumes_and_survive_the_codec():
    fake = FakeSynthesizer(presum=400)
    params, schedule, sim, deliveries = _fly_sweep_one(fake)
    n, delta, prf = schedule.slots_per_sweep, params.mission.slot_duration_s, params.radar.prf_hz
    start = params.mission.start_time_s
    interval = fake.presum / prf
    pulses = math.floor(n * delta / interval)
    assert len(deliveries) == math.ceil(pulses / PULSES_PER_BLOCK)
    assert [d.seq for d in deliveries] == list(range(len(deliveries)))
    stamps = [d.t_s for d in deliveries]
    assert stamps == sorted(stamps)
    omega, x, z = 2 * math.pi / (n * delta), schedule.x_m[0], schedule.z_m[0]
    raw_bits = independent_raw_rate_bps(params, z) * fake.presum / prf
    all_times = []
    for d in deliveries:
        k0 = d.seq * PULSES_PER_BLOCK
        expected_t = start + (k0 + np.arange(d.block.t_s.size)) * interval + (fake.presum - 1) / (2 * prf)
        np.testing.assert_allclose(d.block.t_s, expected_t, rtol=0, atol=1e-9)
        phi = omega * (expected_t - start)
        circle = np.stack([x * np.cos(phi), x * np.sin(phi), np.full_like(phi, z)], -1)
        np.testing.assert_allclose(d.block.apc_m, circle, atol=1e-6)
        # spare capacity: the link streams, so a block arrives when its last raw pulse is recorded
        assert d.t_s == pytest.approx(start + (k0 + d.block.t_s.size) * interval, abs=1e-9)
        assert d.raw_bits_per_pulse == pytest.approx(raw_bits, rel=1e-9)
        msg = block_to_msg(d.block, d.seq, d.raw_bits_per_pulse, Time(sec=int(d.t_s), nanosec=0))
        block, seq, bits = msg_to_block(msg)
        assert seq == d.seq and bits == d.raw_bits_per_pulse
        np.testing.assert_array_equal(block.iq, d.block.iq)
        np.testing.assert_array_equal(block.apc_m, d.block.apc_m)
        all_times.append(block.t_s)
    assert np.concatenate(all_times).size == pulses
    # the synthesiser was given the exact motion and the planned radar power of sweep 1
    call = fake.calls[0]
    np.testing.assert_allclose(np.linalg.norm(call["velocity_mps"], axis=-1), omega * x, rtol=1e-12)
    assert call["radar_power_w"] == schedule.p_rad_w[0]
    np.testing.assert_allclose(call["aim_m"], 0.0, atol=1e-6)  # ring 1 looks at the scene centre (C1)
    link = sim.summary()["link"]
    assert link["generated_blocks"] == link["delivered_blocks"] == len(deliveries) and link["dropped_blocks"] == 0


def test_echoes_on_every_sweep_continue_the_sequence():
    params, schedule = default_plan()
    assert parse_echo_sweeps("all", 3) == (0, 1, 2) and parse_echo_sweeps("1,3", 3) == (0, 2)
    with pytest.raises(ValueError, match="sweep 4"):
        parse_echo_sweeps("4", 3)
    fake = FakeSynthesizer(presum=4000)
    sim = MissionSimulator(params, schedule, SimConfig(echo_sweeps="all", pulses_per_block=16), fake)
    sweeps = [d.sweep for r in sim.run() for d in r.deliveries]
    assert set(sweeps) >= {0, 1}  # the default plan browns out in sweep 3 (transitions cost energy)
    assert sweeps == sorted(sweeps)


def test_echo_stream_is_deterministic_for_a_seed():
    params, _ = default_plan()
    scene = ros_parameters(load_document())["scene"]

    def first_blocks(seed):
        synthesizer = synthesizer_from_parameters(params.radar, scene, seed)
        p, schedule = default_plan()
        sim = MissionSimulator(p, schedule, SimConfig(pulses_per_block=16, seed=seed), synthesizer)
        got = []
        while len(got) < 2:
            got += sim.step().deliveries
        return got

    a, b, c = first_blocks(3), first_blocks(3), first_blocks(4)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.block.iq, y.block.iq)
        assert x.t_s == y.t_s
    assert not np.array_equal(a[0].block.iq, c[0].block.iq)
