"""Raw echo synthesis (haps_sim.echo): direct point-target sum, presum fast path, noise, determinism, the
lattice (the scene's own rules: test_model_scene.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ground_station.config import default_scene
from haps_model.params import BOLTZMANN_J_PER_K, SPEED_OF_LIGHT_MPS, ParameterError, db_to_linear
from haps_model.scene import scene_from_parameters
from haps_sim.echo import EchoSynthesizer
from haps_sim.synthetic import Circle

C = SPEED_OF_LIGHT_MPS


@pytest.fixture(scope="module")
def scene():
    return scene_from_parameters(default_scene())


@pytest.fixture(scope="module")
def circle(model_params):
    return Circle.csar(model_params, 21000.0, 2600.0)


def relative_error_db(a, b) -> float:
    return 10.0 * math.log10(np.sum(np.abs(a - b) ** 2) / np.sum(np.abs(b) ** 2))


def direct_sum(radar, scene, apc, range_start, fs, ns, power):
    """Independent model: loop over targets of the chirp formula at the exact two-way delay."""
    kr = radar.pulse_bandwidth_hz / radar.pulse_duration_s
    out = np.zeros((apc.shape[0], ns), dtype=complex)
    alpha = math.radians(radar.beamwidth_deg)
    for p in range(apc.shape[0]):
        t = 2.0 * range_start[p] / C + np.arange(ns) / fs
        boresight = -apc[p] / np.linalg.norm(apc[p])
        for pos, rcs in zip(scene.positions_m, scene.rcs_m2):
            los = pos - apc[p]
            r = np.linalg.norm(los)
            off = math.acos(np.clip(los @ boresight / r, -1, 1))
            pattern = np.sinc(0.886 * off / alpha) ** 2  # one-way power pattern; two-way amplitude
            received_w = (
                power
                * db_to_linear(radar.tx_gain_db)
                * db_to_linear(radar.rx_gain_db)
                * radar.wavelength_m**2
                * rcs
                / ((4 * math.pi) ** 3 * r**4 * db_to_linear(radar.system_loss_db))
            )
            delay = 2.0 * r / C
            u = t - delay
            chirp = np.where(np.abs(u) <= radar.pulse_duration_s / 2, np.exp(1j * math.pi * kr * u**2), 0)
            out[p] += (
                math.sqrt(received_w) * pattern * chirp * np.exp(-2j * math.pi * radar.carrier_frequency_hz * delay)
            )
    return out


def test_echo_matches_direct_point_target_sum(model_params, scene, circle):
    syn = EchoSynthesizer(model_params.radar, scene, seed=1)
    t = np.linspace(100.0, 101.0, 5)
    pos, vel, acc = circle.state(t)
    block = syn.synthesize(t, pos, 3.0, 1, velocity_mps=vel, acceleration_mps2=acc, noise=False)
    reference = direct_sum(
        model_params.radar, scene, pos, block.range_start_m, block.sample_rate_hz, block.num_samples, 3.0
    )
    assert relative_error_db(block.iq, reference) < -60.0


def test_fast_presum_matches_every_raw_pulse(model_params, scene, circle):
    syn = EchoSynthesizer(model_params.radar, scene)
    presum = syn.presum_factor(circle.radius_m, circle.altitude_m, circle.revolution_s)
    t = syn.pulse_times(300.0, 4 * presum / model_params.radar.prf_hz, presum)
    pos, vel, acc = circle.state(t)
    fast = syn.synthesize(t, pos, 2.0, presum, velocity_mps=vel, acceleration_mps2=acc, noise=False)
    exact = syn.synthesize(t, pos, 2.0, presum, velocity_mps=vel, acceleration_mps2=acc, noise=False, exact_presum=True)
    assert presum > 20
    assert relative_error_db(fast.iq, exact.iq) < -60.0
    # finite-difference motion (what the simulator gets without velocities) stays within -60 dB too
    estimated = syn.synthesize(t, pos, 2.0, presum, noise=False)
    assert relative_error_db(estimated.iq, exact.iq) < -60.0


def test_straight_flight_presum_uses_subgroups(model_params, scene):
    """A straight pass (large range curvature) still matches the raw-pulse average."""
    syn = EchoSynthesizer(model_params.radar, scene)
    presum = 200
    t = 50.0 + np.arange(3) * presum / model_params.radar.prf_hz
    vel = np.tile([0.0, 60.0, 0.0], (3, 1))
    pos = np.array([9000.0, -3000.0, 20000.0]) + t[:, None] * vel
    assert syn.presum_subgroups(pos, vel, np.zeros_like(pos), presum) > 1
    fast = syn.synthesize(t, pos, 2.0, presum, velocity_mps=vel, acceleration_mps2=np.zeros_like(pos), noise=False)
    exact = syn.synthesize(
        t, pos, 2.0, presum, velocity_mps=vel, acceleration_mps2=np.zeros_like(pos), noise=False, exact_presum=True
    )
    assert relative_error_db(fast.iq, exact.iq) < -60.0


def test_noise_power_is_ktfb_over_presum(model_params, scene, circle):
    radar = model_params.radar
    syn = EchoSynthesizer(radar, scene, seed=3)
    presum = 16
    t = 10.0 + np.arange(400) * presum / radar.prf_hz
    pos, vel, acc = circle.state(t)
    block = syn.synthesize(t, pos, 0.0, presum, velocity_mps=vel, acceleration_mps2=acc)
    samples = block.iq.astype(complex).ravel()
    expected = (
        BOLTZMANN_J_PER_K
        * radar.receiver_temperature_k
        * db_to_linear(radar.noise_figure_db)
        * radar.pulse_bandwidth_hz
        / presum
    )
    # |n|^2 of circular Gaussian noise is exponential: the mean of N has relative std 1 / sqrt(N)
    tolerance = 5.0 / math.sqrt(samples.size)
    assert abs(np.mean(np.abs(samples) ** 2) / expected - 1.0) < tolerance
    assert abs(np.mean(samples)) < 5.0 * math.sqrt(expected / samples.size)
    assert abs(np.mean(samples.real**2) - np.mean(samples.imag**2)) < 5.0 * expected / math.sqrt(samples.size)


def test_noise_exact_presum_averages_raw_noise(model_params, scene, circle):
    radar = model_params.radar
    syn = EchoSynthesizer(radar, scene, seed=4)
    presum = 8
    t = 10.0 + np.arange(60) * presum / radar.prf_hz
    pos, vel, acc = circle.state(t)
    block = syn.synthesize(t, pos, 0.0, presum, velocity_mps=vel, acceleration_mps2=acc, exact_presum=True)
    power = np.mean(np.abs(block.iq.astype(complex)) ** 2)
    assert abs(power / (syn.noise_power_w / presum) - 1.0) < 5.0 / math.sqrt(block.iq.size)


def test_determinism_for_a_seed(model_params, scene, circle):
    t = 200.0 + np.arange(20) * 0.05
    pos, vel, acc = circle.state(t)
    a = EchoSynthesizer(model_params.radar, scene, seed=7).synthesize(t, pos, 1.0, 50, velocity_mps=vel)
    b = EchoSynthesizer(model_params.radar, scene, seed=7).synthesize(t, pos, 1.0, 50, velocity_mps=vel)
    c = EchoSynthesizer(model_params.radar, scene, seed=8).synthesize(t, pos, 1.0, 50, velocity_mps=vel)
    assert np.array_equal(a.iq, b.iq)
    assert not np.array_equal(a.iq, c.iq)


def test_presum_factor_and_window(model_params, scene, circle):
    radar = model_params.radar
    syn = EchoSynthesizer(radar, scene, presum_margin=4.0)
    sin_theta = circle.radius_m / math.hypot(circle.radius_m, circle.altitude_m)
    lam_min = C / (radar.carrier_frequency_hz + radar.pulse_bandwidth_hz / 2)
    needed = 4.0 * 4 * math.pi * scene.diameter_m * sin_theta / lam_min
    expected = math.floor(radar.prf_hz * circle.revolution_s / needed)
    assert syn.presum_factor(circle.radius_m, circle.altitude_m, circle.revolution_s) == expected
    assert syn.sample_rate_hz >= 1.2 * radar.pulse_bandwidth_hz
    # the gate covers every target's full echo (delay +- T_p / 2) around the circle
    t = np.linspace(0.0, circle.revolution_s, 73)
    pos, _, _ = circle.state(t)
    start = syn.range_gate_m(pos)
    end = start + syn.n_samples() * C / (2.0 * syn.sample_rate_hz)
    ranges = np.linalg.norm(scene.positions_m[None] - pos[:, None], axis=-1)
    half_pulse_m = C * radar.pulse_duration_s / 4.0
    assert np.all(ranges - half_pulse_m > start[:, None]) and np.all(ranges + half_pulse_m < end[:, None])
    assert np.allclose(start / syn.range_bin_m, np.round(start / syn.range_bin_m))
    with pytest.raises(ValueError, match="revolution_s"):
        syn.presum_factor(circle.radius_m, circle.altitude_m, -1.0)


def test_lattice_meets_sar_notes(model_params, scene, circle):
    """Spacing >= 20 resolution cells (10 deg PFA sub-aperture, both axes) and distinct sub-cell offsets."""
    radar = model_params.radar
    sin_theta = circle.radius_m / math.hypot(circle.radius_m, circle.altitude_m)
    # inscribed-rectangle range extent (MODEL of docs/imaging.md): k from k_lo to sqrt(k_hi^2 - kv1^2)
    k_lo = 4 * math.pi * (radar.carrier_frequency_hz - radar.pulse_bandwidth_hz / 2) * sin_theta / C
    k_hi = 4 * math.pi * (radar.carrier_frequency_hz + radar.pulse_bandwidth_hz / 2) * sin_theta / C
    kv1 = k_lo * math.tan(math.radians(5.0))
    cell_range = 0.886 * 2 * math.pi / (math.sqrt(k_hi**2 - kv1**2) - k_lo)
    cell_cross = 0.886 * 2 * math.pi / (2 * kv1)
    grid = scene.positions_m[:, :2].reshape(3, 3, 2)
    east_spacing = np.diff(grid[:, :, 0], axis=1)
    north_spacing = np.diff(grid[:, :, 1], axis=0)
    assert np.min(east_spacing) >= 20 * cell_range and np.min(north_spacing) >= 20 * cell_range
    assert cell_cross < cell_range
    offsets = scene.positions_m[:, :2] - np.round(scene.positions_m[:, :2] / 70.0) * 70.0
    assert len({tuple(np.round(o, 3)) for o in offsets}) == 9
    # mirroring east-west or north-south moves some target by > 0.1 range cell
    for axis in (0, 1):
        mirrored = scene.positions_m[:, :2].copy()
        mirrored[:, axis] *= -1
        distance = np.min(np.linalg.norm(mirrored[:, None] - scene.positions_m[None, :, :2], axis=-1), axis=1)
        assert np.max(distance) > 0.1 * cell_range
    assert np.max(np.hypot(*scene.positions_m[:, :2].T)) < scene.diameter_m / 2


def test_synthesize_rejects_bad_input(model_params, scene):
    syn = EchoSynthesizer(model_params.radar, scene)
    with pytest.raises(ValueError, match="apc_m"):
        syn.synthesize([1.0, 2.0], np.zeros((3, 3)), 1.0, 1)
    with pytest.raises(ValueError, match="velocity_mps"):
        syn.synthesize([1.0], np.array([[9000.0, 0.0, 20000.0]]), 1.0, 4)
    with pytest.raises(ValueError, match="presum"):
        syn.synthesize([1.0], np.array([[9000.0, 0.0, 20000.0]]), 1.0, 0, velocity_mps=np.zeros(3))
    with pytest.raises(ParameterError, match="oversampling"):
        EchoSynthesizer(model_params.radar, scene, oversampling=1.0)
