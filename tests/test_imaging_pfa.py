"""PFA sub-aperture imaging of the 9-target lattice against docs/imaging.md theory, and against backprojection."""

from __future__ import annotations

import math

import numpy as np
import pytest
from ground_station import quality
from ground_station.backprojection import backproject, support_weights
from ground_station.config import default_scene
from ground_station.grid import ImageGrid
from ground_station.pfa import form_pfa
from ground_station.rangecomp import phase_history
from haps_model.params import SPEED_OF_LIGHT_MPS
from haps_model.scene import scene_from_parameters
from haps_model.schedule import least_powers
from haps_sim.echo import EchoSynthesizer
from haps_sim.synthetic import Circle, arc_blocks, merge_blocks

C = SPEED_OF_LIGHT_MPS
GRID = ImageGrid(512, 0.35)  # 179 m square: the lattice plus its sidelobes, kept small for speed
ALTITUDE_M, REVOLUTION_S = 21000.0, 2600.0


@pytest.fixture(scope="module")
def scene():
    return scene_from_parameters(default_scene())


@pytest.fixture(scope="module")
def circle(model_params):
    return Circle.csar(model_params, ALTITUDE_M, REVOLUTION_S)


def subaperture(model_params, scene, circle, centre_deg, noise=False, power_w=2.0, seed=0):
    syn = EchoSynthesizer(model_params.radar, scene, seed=seed)
    guard_deg = 1.0  # comfortably more than the interpolation taps need
    block = merge_blocks(
        arc_blocks(syn, circle, centre_deg - 5.0 - guard_deg, 10.0 + 2 * guard_deg, power_w, noise=noise)
    )
    ph = phase_history(
        model_params.radar, block.iq.astype(complex), block.range_start_m, block.apc_m, block.t_s, block.sample_rate_hz
    )
    return syn, block, ph


def form(model_params, ph, centre_deg, window):
    radar = model_params.radar
    band = (
        radar.carrier_frequency_hz - radar.pulse_bandwidth_hz / 2,
        radar.carrier_frequency_hz + radar.pulse_bandwidth_hz / 2,
    )
    result = form_pfa(ph, GRID, math.radians(5.0), band, window, 8, centre_azimuth_rad=math.radians(centre_deg))
    theory = quality.SubapertureTheory.from_support(
        result.support,
        float(np.mean(result.geometry.sin_theta)),
        math.radians(10.0),
        radar.pulse_bandwidth_hz,
        radar.wavelength_m,
    )
    return result, theory


def expected_levels(scene, ph):
    apc = ph.apc_m[ph.num_pulses // 2]
    r = np.linalg.norm(scene.positions_m - apc, axis=-1)
    return -40.0 * np.log10(r / r.mean())


def describe(targets):
    return "\n".join(
        f"T{t.index}: {t.checks} err {t.error_range_cells:.3f}/{t.error_cross_cells:.3f} "
        f"w {t.width_range_m:.3f}/{t.width_cross_m:.3f} pslr {t.pslr_range_db:.2f}/{t.pslr_cross_db:.2f} "
        f"islr {t.islr_range_db:.2f}/{t.islr_cross_db:.2f} lvl {t.level_corrected_db:.2f}"
        for t in targets
    )


def test_phase_history_convention_against_direct_sum(model_params, scene, circle):
    """S(F, p) = sum A exp(-j 4 pi F dR / c) x (sampled-chirp factor), checked target by target to -60 dB."""
    radar = model_params.radar
    syn = EchoSynthesizer(radar, scene)
    t = np.linspace(500.0, 520.0, 4)
    pos, vel, acc = circle.state(t)
    block = syn.synthesize(t, pos, 2.0, 1, velocity_mps=vel, acceleration_mps2=acc, noise=False)
    ph = phase_history(
        radar, block.iq.astype(complex), block.range_start_m, block.apc_m, block.t_s, block.sample_rate_hz
    )
    fs, kr, tp = block.sample_rate_hz, radar.pulse_bandwidth_hz / radar.pulse_duration_s, radar.pulse_duration_s
    f = ph.freq_hz - radar.carrier_frequency_hz
    m = np.arange(-int(tp * fs), int(tp * fs) + 1)
    reference = np.exp(1j * math.pi * kr * (m / fs) ** 2) * (np.abs(m / fs) <= tp / 2)
    reference_dtft = np.exp(-2j * math.pi * np.outer(f, m / fs)) @ reference
    direct = np.zeros_like(ph.data)
    ideal = np.zeros_like(ph.data)
    for p in range(t.size):
        tn = 2 * block.range_start_m[p] / C + np.arange(block.num_samples) / fs
        r0 = np.linalg.norm(pos[p])
        for i in range(scene.num_targets):
            r, amplitude = syn.target_amplitude(pos[p : p + 1], np.zeros(3), i, 2.0)
            tau = 2 * r[0] / C
            u = tn - tau
            chirp = np.exp(1j * math.pi * kr * u**2) * (np.abs(u) <= tp / 2)
            sampling_factor = (np.exp(-2j * math.pi * np.outer(f, u)) @ chirp) / reference_dtft  # -> 1 if ideal
            phase = np.exp(-4j * math.pi * ph.freq_hz * (r[0] - r0) / C)
            direct[p] += amplitude[0] * phase * sampling_factor
            ideal[p] += amplitude[0] * phase
    error = np.sum(np.abs(ph.data - direct) ** 2) / np.sum(np.abs(direct) ** 2)
    assert 10 * math.log10(error) < -60.0
    # the sampled hard-edged chirp departs from the ideal continuous phase history (docs/imaging.md)
    ideal_error = np.sum(np.abs(ph.data - ideal) ** 2) / np.sum(np.abs(ideal) ** 2)
    assert 10 * math.log10(ideal_error) < -15.0


@pytest.mark.parametrize("centre_deg, window", [(35.0, "rect"), (125.0, "taylor")])
def test_pfa_lattice_meets_theory(model_params, scene, circle, centre_deg, window):
    _, _, ph = subaperture(model_params, scene, circle, centre_deg)
    result, theory = form(model_params, ph, centre_deg, window)
    targets = quality.measure_targets(
        result.image, GRID, scene.positions_m, theory, expected_level_db=expected_levels(scene, ph)
    )
    assert quality.all_pass(targets), describe(targets)
    # the processed rectangle's cross-range cell is the docs/imaging.md formula within 3 % (k_lo vs k_c, tan vs sin);
    # its range cell is 5-8 % coarser than 0.886 c / (2 B sin theta): the inscribed rectangle's cost
    assert abs(theory.width_cross_m / theory.table_width_cross_m - 1.0) < 0.03
    assert 1.04 < theory.width_range_m / theory.table_width_range_m < 1.09


def test_pfa_noisy_lattice_at_planned_power(model_params, scene, circle):
    """Thermal noise at the planned (least C12) P_Rad: the rect thresholds still hold."""
    power = float(least_powers(model_params, [ALTITUDE_M] * model_params.mission.num_sweeps, 130)["p_rad_w"][0])
    _, _, ph = subaperture(model_params, scene, circle, 215.0, noise=True, power_w=power, seed=5)
    result, theory = form(model_params, ph, 215.0, "rect")
    targets = quality.measure_targets(
        result.image, GRID, scene.positions_m, theory, expected_level_db=expected_levels(scene, ph)
    )
    assert quality.all_pass(targets), describe(targets)


def test_pfa_and_backprojection_agree(model_params, scene, circle):
    _, _, ph = subaperture(model_params, scene, circle, 305.0)
    result, theory = form(model_params, ph, 305.0, "rect")
    east, north = GRID.east_north()
    rows, cols = GRID.to_index(scene.positions_m[:, 0], scene.positions_m[:, 1])
    mask = np.zeros(east.shape, dtype=bool)
    for r, c in zip(np.round(rows).astype(int), np.round(cols).astype(int)):
        mask[r - 20 : r + 21, c - 20 : c + 21] = True  # backproject only around the targets (speed)
    bp = np.zeros(east.shape, dtype=complex)
    bp[mask] = backproject(ph, east[mask], north[mask], support_weights(ph, result.geometry, result.support))
    spline_pfa = quality.SplineImage(result.image, GRID)
    spline_bp = quality.SplineImage(bp, GRID, result.support.carrier_map())
    u_hat = np.array([math.cos(theory.azimuth_rad), math.sin(theory.azimuth_rad)])
    v_hat = np.array([-u_hat[1], u_hat[0]])
    for target in scene.positions_m[:, :2]:
        peaks = [
            quality.find_peak(s, target, u_hat, v_hat, theory.width_range_m, theory.width_cross_m)
            for s in (spline_pfa, spline_bp)
        ]
        delta = peaks[1] - peaks[0]
        assert abs(delta @ u_hat) < 0.1 * theory.width_range_m and abs(delta @ v_hat) < 0.1 * theory.width_cross_m
        levels = [20 * math.log10(abs(s(p[:1], p[1:])[0])) for s, p in zip((spline_pfa, spline_bp), peaks)]
        assert abs(levels[0] - levels[1]) < 0.5
        # and both sit on the true position
        assert abs((peaks[1] - target) @ u_hat) < 0.1 * theory.width_range_m
        assert abs((peaks[1] - target) @ v_hat) < 0.1 * theory.width_cross_m


def test_quality_check_rejects_mirrored_and_shifted_images(model_params, scene, circle):
    _, _, ph = subaperture(model_params, scene, circle, 35.0)
    result, theory = form(model_params, ph, 35.0, "rect")
    levels = expected_levels(scene, ph)
    good = quality.measure_targets(result.image, GRID, scene.positions_m, theory, expected_level_db=levels)
    assert quality.all_pass(good), describe(good)
    for name, image in [
        ("east-west mirror", result.image[:, ::-1]),
        ("north-south mirror", result.image[::-1, :]),
        ("rotated 180 deg", result.image[::-1, ::-1]),
        ("shifted 1 px east", np.roll(result.image, 1, axis=1)),
        ("shifted 1 px north", np.roll(result.image, -1, axis=0)),
    ]:
        bad = quality.measure_targets(image, GRID, scene.positions_m, theory, expected_level_db=levels)
        assert not quality.all_pass(bad), name
        assert not all(t.checks["position"] for t in bad), name


def test_theory_table_values(model_params):
    """docs/imaging.md table at the nominal geometry (theta = 25 deg, 10 deg arc) and the window factors."""
    radar = model_params.radar
    s = math.sin(math.radians(25.0))
    assert 0.886 * C / (2 * radar.pulse_bandwidth_hz * s) == pytest.approx(3.14, abs=0.01)
    assert 0.886 * radar.wavelength_m / (4 * s * math.sin(math.radians(5.0))) == pytest.approx(0.90, abs=0.01)
    assert quality.window_broadening("rect") == pytest.approx(1.0, abs=2e-3)
    # Taylor nbar 4, -35 dB main lobe: independent value from an oversampled DFT of scipy's window
    from scipy.signal import windows

    w = windows.taylor(400, nbar=4, sll=35.0)
    power = np.abs(np.fft.fft(w, 400 * 256)) ** 2
    power /= power[0]
    half_bins = np.argmax(power < 0.5) / 256.0
    assert quality.window_broadening("taylor") == pytest.approx(2 * half_bins / 0.886, rel=5e-3)
