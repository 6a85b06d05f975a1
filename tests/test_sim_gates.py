"""Echo gates of the coverage tiles (issue 12): a CTSSAR sweep's link blocks carry a tile's gate exactly
during its pass, with range windows holding the tile, and the raw volume of every block stays the link
model's; the tile presum's bearing rate against finite differences."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from haps_interfaces.echo_codec import blocks_to_msg, msg_to_blocks
from haps_model import geometry
from haps_model.params import SPEED_OF_LIGHT_MPS, load_document, ros_parameters
from haps_sim.echo import EchoSynthesizer, synthesizer_from_parameters
from haps_sim.echo_stream import bearing_rate_rad_s, tile_pass_times_s, tile_presum_factor
from haps_sim.simulator import MissionSimulator, SimConfig, coverage_for_plan
from test_sim_helpers import default_plan, independent_raw_rate_bps, with_battery

AZIMUTH_DEG = 130.0
WRAP_AZIMUTH_DEG = 3.0  # a tile whose pass wraps through the sweep start (azimuth 0)
PULSES_PER_BLOCK = 64


def _off_boresight_rad(apc, aim, point):
    """Angle between apc -> aim and apc -> point, written out here."""
    a, b = aim - apc, point - apc
    return np.arccos(np.sum(a * b, -1) / (np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1)))


def _ring(schedule, sweep, t, start, duration):
    """Antenna position and boresight aim on ring ``sweep`` at times t (uniform flight from azimuth 0)."""
    x, z = schedule.x_m[sweep * schedule.slots_per_sweep], schedule.z_m[sweep * schedule.slots_per_sweep]
    phi = 2 * math.pi * (np.asarray(t) - start) / duration
    apc = np.stack([x * np.cos(phi), x * np.sin(phi), np.full(phi.shape, z)], -1)
    aim = apc * (1.0 - z * math.tan(math.radians(25.0)) / x)  # look angle beta = 25 deg (Table II)
    aim[..., 2] = 0.0
    return apc, aim


@pytest.fixture(scope="module")
def ring_two():
    """Sweep 2 of the test plan with echoes, two explicit tiles (no clutter) in the middle of ring 2's swath."""
    params, schedule = default_plan(with_battery(default_plan()[0], 3000.0))
    assert params.radar.look_angle_deg == 25.0
    inner, outer = geometry.footprint_edges_m(params.radar, schedule.sweep_altitudes_m)
    radius = 0.5 * (inner[1] + outer[1])
    a, w = math.radians(AZIMUTH_DEG), math.radians(WRAP_AZIMUTH_DEG)
    scene = dict(ros_parameters(load_document())["scene"])
    scene.update(
        tile_east_m=[radius * math.cos(a), radius * math.cos(w)],
        tile_north_m=[radius * math.sin(a), radius * math.sin(w)],
        tile_clutter_enabled=False,
    )
    coverage = coverage_for_plan(params, schedule, scene)
    assert [t.ring for t in coverage.tiles] == [1, 1]
    synthesizer = synthesizer_from_parameters(params.radar, scene, 0)
    config = SimConfig(echo_sweeps="2", pulses_per_block=PULSES_PER_BLOCK)
    sim = MissionSimulator(params, schedule, config, synthesizer, coverage)
    deliveries = []
    end = sim.flight.sweep_phase(1).end_step
    while sim.step_index < end:
        deliveries += sim.step().deliveries
    return params, schedule, sim, coverage.tiles, deliveries


def _grid(sim, schedule):
    """The link grid of sweep 2: presum of the CSAR synthesiser for the ring, as plan_sweep_blocks lays it."""
    x, z = schedule.x_m[schedule.slots_per_sweep], schedule.z_m[schedule.slots_per_sweep]
    return sim.synthesizer.presum_factor(x, z, sim.flight.sweep_duration_s)


def _only(deliveries, gate):
    """The deliveries with the records of ``gate`` alone (the other tile's records dropped)."""
    out = []
    for d in deliveries:
        blocks = [b for b in d.blocks if b.gate == gate]
        out.append(dataclasses.replace(d, blocks=blocks))
    return out


def test_a_ctssar_sweep_carries_the_tile_gate_during_its_pass_only(ring_two):
    params, schedule, sim, tiles, all_deliveries = ring_two
    tile = tiles[0]
    assert all_deliveries and {d.sweep for d in all_deliveries} == {1}
    assert sim.sweep_sees_centre(0) and not sim.sweep_sees_centre(1)  # ring 2 carries no CSAR gate
    assert all(d.block is None and set(d.gates) <= {1, 2} for d in all_deliveries)
    deliveries = _only(all_deliveries, tile.gate)
    start, duration, prf = float(sim.flight.sweep_start_s[1]), sim.flight.sweep_duration_s, params.radar.prf_hz
    # the pass from the beam geometry written out here, on a 0.05 s grid of the sweep
    fine = start + np.arange(0.0, duration, 0.05)
    apc, aim = _ring(schedule, 1, fine, start, duration)
    lit = _off_boresight_rad(apc, aim, tile.centre_m) <= math.radians(params.radar.beamwidth_deg) / 2
    inside = np.flatnonzero(lit)
    assert inside.size and np.all(lit[inside[0] : inside[-1] + 1])  # one contiguous pass
    first, last = fine[inside[0]], fine[inside[-1]]
    # ring_pass_intervals_s samples every 0.05 deg of ring azimuth: its edges are within that (and our grid)
    edge_s = math.radians(0.05) * duration / (2 * math.pi) + 0.05
    grid = _grid(sim, schedule) / prf
    windows = {}
    for d in deliveries:
        pulses = round(d.block_raw_bits / d.raw_bits_per_pulse)
        lo = start + d.seq * PULSES_PER_BLOCK * grid  # echo_sweeps "2": the sequence starts on sweep 2
        windows[d.seq] = (lo, lo + pulses * grid)
        if windows[d.seq][1] <= first - edge_s or lo >= last + edge_s:
            assert not d.gates, f"block {d.seq} at {windows[d.seq]} s, outside the pass, holds gates {d.gates}"
        elif lo >= first + edge_s and windows[d.seq][1] <= last - edge_s:
            assert d.gates == [tile.gate], f"block {d.seq} within the pass carries gates {d.gates}"
    carrying = [d for d in deliveries if d.gates]
    assert len(carrying) >= (last - first) / windows[0][1] - 2
    tile_blocks = [b for d in carrying for b in d.blocks]
    times = np.concatenate([b.t_s for b in tile_blocks])
    presum = tile_blocks[0].presum
    assert {b.presum for b in tile_blocks} == {presum} and presum > 1
    span = presum / prf
    assert first - edge_s <= times[0] < first + edge_s + span and last - edge_s - span < times[-1] <= last + edge_s
    np.testing.assert_allclose(np.diff(times), span, rtol=0, atol=1e-9)  # one grid over the pass, no gap
    raw_first = (times - (presum - 1) / (2 * prf) - start) * prf  # first raw pulse on the sweep's PRF grid
    np.testing.assert_allclose(raw_first, np.round(raw_first), atol=1e-6)
    for d in carrying:
        (b,) = d.blocks
        lo, hi = windows[d.seq]
        assert np.all((b.t_s >= lo) & (b.t_s < hi)) and b.gate == tile.gate
        np.testing.assert_array_equal(b.reference_m, tile.centre_m)
        apc, aim = _ring(schedule, 1, b.t_s, start, duration)
        np.testing.assert_allclose(b.apc_m, apc, atol=1e-6)  # the map frame
        np.testing.assert_allclose(b.aim_m, aim, atol=1e-6)
        # the range window holds the tile: its centre's slant range +- its radius, plus one pulse length
        slant = np.linalg.norm(b.apc_m - tile.centre_m, axis=-1)
        window_m = b.num_samples * SPEED_OF_LIGHT_MPS / (2 * b.sample_rate_hz)
        half = 0.5 * tile.scene.diameter_m
        assert np.all(b.range_start_m < slant - half)
        assert np.all(
            b.range_start_m + window_m > slant + half + SPEED_OF_LIGHT_MPS * params.radar.pulse_duration_s / 2
        )
        # and not the CSAR scene's: the map origin is far outside it (issue 12: 32.6 km against a ~30 km swath)
        assert np.all(np.linalg.norm(b.apc_m, axis=-1) > b.range_start_m + window_m + 1000.0)


def test_a_pass_through_the_sweep_start_gives_both_of_its_intervals(ring_two):
    params, schedule, sim, tiles, deliveries = ring_two
    tile = tiles[1]
    start, duration, prf = float(sim.flight.sweep_start_s[1]), sim.flight.sweep_duration_s, params.radar.prf_hz
    carrying = [d.seq for d in deliveries if tile.gate in d.gates]
    seqs = [d.seq for d in deliveries]
    assert carrying[0] == seqs[0] and carrying[-1] == seqs[-1]  # at the start and at the end of the sweep
    gap = np.flatnonzero(np.diff(carrying) > 1)
    assert gap.size == 1  # two runs of blocks, none in between
    blocks = [b for d in deliveries for b in d.blocks if b.gate == tile.gate]
    times = np.concatenate([b.t_s for b in blocks])
    presum = blocks[0].presum
    assert {b.presum for b in blocks} == {presum}  # one presum per tile and sweep
    steps = np.diff(times)
    assert np.sum(steps > 1.5 * presum / prf) == 1  # one jump, from the start interval to the end one
    # the tile is lit on both sides of azimuth 0: at the sweep's first and last instants (written out here)
    apc, aim = _ring(schedule, 1, np.array([start, start + duration]), start, duration)
    assert np.all(_off_boresight_rad(apc, aim, tile.centre_m) <= math.radians(params.radar.beamwidth_deg) / 2)
    assert times[0] - start < 2 * presum / prf and start + duration - times[-1] < 2 * presum / prf


def test_block_raw_volume_is_the_link_models_and_survives_the_codec(ring_two):
    params, schedule, sim, tiles, deliveries = ring_two
    z, prf = schedule.z_m[schedule.slots_per_sweep], params.radar.prf_hz
    grid_presum = _grid(sim, schedule)
    rate = independent_raw_rate_bps(params, z)
    pulses = math.floor(sim.flight.sweep_duration_s * prf / grid_presum + 1e-9)
    assert len(deliveries) == math.ceil(pulses / PULSES_PER_BLOCK)
    total = 0.0
    for d in deliveries:
        count = min(PULSES_PER_BLOCK, pulses - d.seq * PULSES_PER_BLOCK)
        assert d.raw_bits_per_pulse == pytest.approx(rate * grid_presum / prf, rel=1e-9)
        assert d.block_raw_bits == pytest.approx(rate * count * grid_presum / prf, rel=1e-9)  # the window's D_min
        blocks, seq, bits = msg_to_blocks(blocks_to_msg(d.blocks, d.seq, d.block_raw_bits, Time(sec=int(d.t_s))))
        assert seq == d.seq and bits == pytest.approx(d.block_raw_bits, rel=1e-12)
        assert [b.gate for b in blocks] == d.gates
        for got, sent in zip(blocks, d.blocks):
            np.testing.assert_array_equal(got.iq, sent.iq)
            np.testing.assert_array_equal(got.aim_m, sent.aim_m)
        total += bits
    assert total == pytest.approx(rate * pulses * grid_presum / prf, rel=1e-9)


def test_tile_echo_holds_its_targets_at_the_radar_equation_power(ring_two):
    """Synthesised in the tile frame, the gate holds the three targets' echoes at the power of the radar
    equation and the two-way pattern (written out here) seen from the map-frame antenna and aim: the mean power
    per sample is noise k T F_n B_w / presum plus, per target, P_r x (T_p f_s samples of chirp) / Ns. The
    presum's boxcar loss (< 0.25 dB at the tile edge, docs/imaging.md) and the chirp's edge sample bound it to
    within 8 %; a beam aimed wrong (aim not in the tile frame) gives noise only."""
    params, schedule, sim, tiles, all_deliveries = ring_two
    tile, r = tiles[0], params.radar
    deliveries = [d for d in _only(all_deliveries, tile.gate) if d.blocks]
    (b,) = deliveries[len(deliveries) // 2].blocks
    start, delta = float(sim.flight.sweep_start_s[1]), params.mission.slot_duration_s
    slot = schedule.slots_per_sweep + int((b.t_s.mean() - start) // delta)
    gains = 10 ** ((r.tx_gain_db + r.rx_gain_db - r.system_loss_db) / 10)
    wavelength = SPEED_OF_LIGHT_MPS / r.carrier_frequency_hz
    signal = 0.0
    for x, rcs in zip(tile.targets_map_m, tile.scene.rcs_m2):
        slant = np.linalg.norm(b.apc_m - x, axis=-1)
        pattern = np.sinc(0.886 * _off_boresight_rad(b.apc_m, b.aim_m, x) / math.radians(r.beamwidth_deg)) ** 2
        power = schedule.p_rad_w[slot] * gains * wavelength**2 * rcs / ((4 * math.pi) ** 3 * slant**4) * pattern**2
        signal += float(np.mean(power)) * r.pulse_duration_s * b.sample_rate_hz / b.num_samples
    k_boltzmann = 1.380649e-23
    noise = k_boltzmann * r.receiver_temperature_k * 10 ** (r.noise_figure_db / 10) * r.pulse_bandwidth_hz / b.presum
    measured = float(np.mean(np.abs(b.iq) ** 2))
    assert signal > 0.8 * noise  # the check below is about the targets as much as the noise
    assert measured == pytest.approx(noise + signal, rel=0.08)


def test_bearing_rate_matches_finite_differences():
    omega, radius, altitude = 2 * math.pi / 3040.0, 19000.0, 25000.0
    t = np.linspace(0.0, 3040.0, 20001)
    apc, velocity, _ = geometry.circle_motion(radius, altitude, omega, t)
    centre = np.array([-4000.0, 6500.0, 0.0])
    bearing = np.unwrap(np.arctan2(apc[:, 1] - centre[1], apc[:, 0] - centre[0]))
    numeric = np.gradient(bearing, t)
    rate = bearing_rate_rad_s(apc, velocity, centre)
    # central differences over h = 0.152 s: error h^2 / 6 times the third derivative, ~1e-8 of the rate
    np.testing.assert_allclose(rate[1:-1], numeric[1:-1], rtol=1e-6, atol=0)
    assert rate.max() > omega and rate.min() > 0  # a point inside the ring: the bearing turns one way, faster nearby


def test_tile_presum_reduces_to_the_csar_presum_at_the_ring_centre():
    params, _ = default_plan()
    synthesizer = synthesizer_from_parameters(params.radar, ros_parameters(load_document())["scene"], 0)
    radius, altitude, revolution = 9000.0, 20000.0, 3040.0
    t = np.linspace(0.0, revolution / 4, 65)
    apc, velocity, _ = geometry.circle_motion(radius, altitude, 2 * math.pi / revolution, t)
    csar = synthesizer.presum_factor(radius, altitude, revolution)
    # seen from the centre the bearing turns at omega: the equivalent circle is the ring itself
    assert tile_presum_factor(synthesizer, apc, velocity, np.zeros(3)) == csar
    # off centre the bearing turns faster near the platform: fewer raw pulses per presummed pulse
    near = 3000.0 * np.array([math.cos(0.3), math.sin(0.3), 0.0])
    assert tile_presum_factor(synthesizer, apc, velocity, near) < csar
    longer = EchoSynthesizer(params.radar, synthesizer.scene, num_samples=synthesizer.n_samples() + 8)
    assert longer.n_samples() == synthesizer.n_samples() + 8
    np.testing.assert_array_equal(longer.range_gate_m(apc), synthesizer.range_gate_m(apc))  # same gate start
    with pytest.raises(ValueError, match="echo.num_samples: 8 is shorter"):
        EchoSynthesizer(params.radar, synthesizer.scene, num_samples=8)


def test_pass_pulses_lie_on_the_sweep_prf_grid():
    times = tile_pass_times_s(100.0004, 101.0, 10.0, 1000.0, 7)
    raw_first = times - 3.0 / 1000.0  # presummed pulse time = mean of its 7 raw pulses
    assert raw_first[0] == pytest.approx(100.001, abs=1e-12)  # the first raw pulse at or after the start
    np.testing.assert_allclose(np.diff(times), 0.007, atol=1e-12)
    assert raw_first[-1] + 0.007 <= 101.0 + 1e-12 < raw_first[-1] + 0.014  # every raw pulse within the pass


def test_a_tile_wider_than_the_csar_window_is_refused_naming_the_parameter():
    params, schedule = default_plan()
    scene = dict(ros_parameters(load_document())["scene"])
    scene.update(tile_diameter_m=400.0, tile_clutter_enabled=False)  # the CSAR scene: 220 m
    coverage = coverage_for_plan(params, schedule, scene)
    synthesizer = synthesizer_from_parameters(params.radar, scene, 0)
    with pytest.raises(ValueError, match=r"scene.tile_diameter_m: a tile of 400.0 m needs \d+ fast-time samples"):
        MissionSimulator(params, schedule, SimConfig(), synthesizer, coverage)


def test_steered_presum_matches_every_raw_pulse_and_keeps_a_squinted_tile():
    """A tile seen squinted (ring 3, 40 s before its beam-centre crossing: the centre's range rate is about
    1 m/s): the steered fast presum agrees with every raw pulse steered and averaged to -60 dB, and keeps the
    tile centre's echo at full strength where a plain mean of the same raw pulses loses most of it."""
    from haps_model import coverage
    from haps_model.params import load_params

    radar = load_params().radar
    z = np.array([20000.0, 26180.0, 32000.0])
    revolution = 3040.0
    tile = coverage.coverage_scene_from_parameters(load_document()["/**"]["ros__parameters"]["scene"], radar, z).tiles[
        -4
    ]
    x = float(geometry.ring_radii_m(radar, z)[tile.ring])
    ((a, b),) = coverage.ring_pass_intervals_s(radar, x, float(z[tile.ring]), 0.0, revolution, tile.centre_m)
    presum = 180
    t = 0.5 * (a + b) - 40.0 + np.arange(3) * presum / radar.prf_hz
    apc, vel, acc = geometry.circle_motion(x, float(z[tile.ring]), 2 * math.pi / revolution, t)
    local = apc - tile.centre_m
    aim = coverage.boresight_aim_m(radar, apc) - tile.centre_m
    rate = np.sum(local * vel, axis=-1) / np.linalg.norm(local, axis=-1)
    assert np.all(np.abs(rate) > 0.5)  # squinted: a plain boxcar of 180 pulses nulls 2 R' / lambda ~ 13 Hz
    kwargs = dict(velocity_mps=vel, acceleration_mps2=acc, aim_m=aim, noise=False)
    point_tile = dataclasses.replace(tile.scene, clutter=None)
    single = EchoSynthesizer(radar, point_tile).synthesize(t, local, 2.0, 1, **kwargs)  # no averaging
    blocks = {}
    for steer in (True, False):
        syn = EchoSynthesizer(radar, point_tile, steer_presum=steer)
        fast = syn.synthesize(t, local, 2.0, presum, **kwargs)
        exact = syn.synthesize(t, local, 2.0, presum, exact_presum=True, **kwargs)
        # against the echo's own level (a plain mean nulls most of it: relative to that the error would grow);
        # -60 dB: the fast path's sub-groups keep the neglected quadratic range phase below 1e-3 rad
        error = np.linalg.norm(fast.iq - exact.iq) / np.linalg.norm(single.iq)
        assert 20 * math.log10(error) < -60.0, (steer, error)
        blocks[steer] = fast
    energy = {k: float(np.sum(np.abs(v.iq) ** 2)) for k, v in blocks.items()}
    reference = float(np.sum(np.abs(single.iq) ** 2))
    assert energy[True] / reference > 0.9  # the tile's own band is within the steered presum's passband
    assert energy[False] / reference < 0.5
