"""Clutter, band-limited noise and SNR-aware quality (issue 11): statistics against independent computations."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from ground_station import quality
from ground_station.imaging import ImageFormer, ImagingConfig
from ground_station.rangecomp import phase_history
from haps_model import radar as radar_model
from haps_model.params import deep_merge, load_document, read_yaml, ros_parameters
from haps_model.scene import ClutterSpec, Scene, scene_from_parameters
from haps_sim.clutter import ClutterField
from haps_sim.echo import EchoSynthesizer
from haps_sim.synthetic import Circle, arc_blocks, merge_blocks
from scipy import constants, stats
from test_echo_synthesis import relative_error_db

SCENARIO = Path(__file__).parent / "data" / "weak_targets_clutter.yaml"
ALTITUDE_M, REVOLUTION_S = 20000.0, 2600.0


@pytest.fixture(scope="module")
def circle(model_params):
    return Circle.csar(model_params, ALTITUDE_M, REVOLUTION_S)


def faint_scene(clutter: ClutterSpec | None) -> Scene:
    """One negligible point target (a scene needs one) and optionally clutter."""
    return Scene(np.array([[0.3, 0.2, 0.0]]), np.array([1e-12]), 220.0, clutter)


def planned_power_w(radar, circle) -> float:
    """C12 exactly met (eq. 25 SNR = SNR_min), as the planner's least P_Rad."""
    return float(radar_model.min_radar_power_w(radar, ALTITUDE_M, circle.radius_m * circle.rate_rad_s))


def test_clutter_spectrum_interpolation_matches_the_direct_sum():
    field = ClutterField(ClutterSpec(seed=3, cell_m=0.5, diameter_m=30.0))
    rng = np.random.default_rng(1)
    azimuth = rng.uniform(0.0, 2.0 * math.pi, 40)
    k = np.linspace(33.0, 37.0, 150)  # the ground k-band of 2 GHz +- 50 MHz at 25 deg incidence
    k_east, k_north = np.outer(np.cos(azimuth), k), np.outer(np.sin(azimuth), k)
    fast, direct = field.spectrum_at(k_east, k_north), field.direct(k_east, k_north)
    # the 6-tap kernel on the 2x oversampled spectrum (module docstring: about -44 dB)
    assert relative_error_db(fast, direct) < -40.0


def test_clutter_power_is_sigma0_times_cell_area(model_params, circle):
    """Mean phase-history power of clutter alone = cells x sigma_0 d^2 x the radar equation, computed here."""
    radar = model_params.radar
    spec = ClutterSpec(seed=11, cell_m=0.5, diameter_m=120.0)
    syn = EchoSynthesizer(radar, faint_scene(spec))
    power_w = 1.5
    block = merge_blocks(arc_blocks(syn, circle, 40.0, 6.0, power_w, noise=False))
    ph = phase_history(
        radar, block.iq.astype(complex), block.range_start_m, block.apc_m, block.t_s, block.sample_rate_hz
    )
    inner = np.abs(ph.freq_hz - radar.carrier_frequency_hz) <= 0.4 * radar.pulse_bandwidth_hz  # off the band edges
    measured = float(np.mean(np.abs(ph.data[:, inner]) ** 2))
    lattice = (np.arange(240) - 119.5) * spec.cell_m
    cells = int(np.count_nonzero(np.hypot(*np.meshgrid(lattice, lattice)) <= spec.diameter_m / 2.0))
    slant = float(np.mean(np.linalg.norm(block.apc_m, axis=-1)))
    gains = 10.0 ** ((radar.tx_gain_db + radar.rx_gain_db - radar.system_loss_db) / 10.0)
    sigma = 10.0 ** (radar.sigma0_db / 10.0) * spec.cell_m**2
    per_cell = power_w * gains * radar.wavelength_m**2 * sigma / ((4.0 * math.pi) ** 3 * slant**4)
    expected = cells * per_cell
    # independent k-space samples: the covered k-area over (2 pi / D)^2; 4 sigma of their mean
    k_area = (4.0 * math.pi * 0.8 * radar.pulse_bandwidth_hz * 0.42 / constants.c) * (35.0 * math.radians(6.0))
    independent = k_area / (2.0 * math.pi / spec.diameter_m) ** 2
    assert measured / expected == pytest.approx(1.0, abs=4.0 / math.sqrt(independent) + 4.0 / math.sqrt(cells))


def test_noise_is_band_limited_at_ktfb_over_presum(model_params, circle):
    radar = model_params.radar
    syn = EchoSynthesizer(radar, faint_scene(None), seed=4)
    block = merge_blocks(arc_blocks(syn, circle, 10.0, 3.0, 0.0, noise=True))  # radar power 0: noise only
    spectrum = np.fft.fft(block.iq.astype(complex), axis=1) / block.num_samples
    freqs = np.fft.fftfreq(block.num_samples, 1.0 / block.sample_rate_hz)
    in_band = np.abs(freqs) <= radar.pulse_bandwidth_hz / 2.0
    measured = float(np.mean(np.sum(np.abs(spectrum[:, in_band]) ** 2, axis=1)))  # Parseval: power per sample
    bins = int(np.count_nonzero(in_band))
    density = constants.k * radar.receiver_temperature_k * 10.0 ** (radar.noise_figure_db / 10.0)  # k T F (W/Hz)
    expected = density * bins * block.sample_rate_hz / block.num_samples / block.presum  # kTF x (band of the bins)
    assert bins * block.sample_rate_hz / block.num_samples == pytest.approx(radar.pulse_bandwidth_hz, rel=0.01)
    assert measured / expected == pytest.approx(1.0, abs=5.0 / math.sqrt(block.num_pulses * bins))
    outside = float(np.mean(np.sum(np.abs(spectrum[:, ~in_band]) ** 2, axis=1)))
    assert outside < 1e-10 * measured  # complex64 rounding only (2^-24 per sample)


def test_noise_free_thresholds_are_strict_and_weak_ones_follow_the_formula():
    strict = quality.Thresholds.at(math.inf, "rect")
    assert strict.position_cells == quality.THRESHOLDS["peak_error_cells"]
    assert strict.width_rel == quality.THRESHOLDS["width_rel"]
    assert strict.pslr_db == pytest.approx(quality.THRESHOLDS["pslr_db"]["rect"], abs=1e-9)
    assert strict.islr_db == pytest.approx(quality.THRESHOLDS["islr_db"]["rect"], abs=1e-9)
    rho = 10.0 ** (30.0 / 10.0)
    weak = quality.Thresholds.at(rho, "rect")
    z = stats.norm.isf(quality.FALSE_FAIL / 2.0)
    crb_cells = math.sqrt(6.0) / (0.886 * 2.0 * math.pi) / math.sqrt(rho)  # rect CRB: 1 / (sqrt(2 rho) K / sqrt 12)
    assert weak.position_cells == pytest.approx(0.1 + z * crb_cells, rel=1e-3)
    samples = 2.0 * 2.0 * (quality.ISLR_HALF_WINDOW_CELLS - 1.0 / 0.886) * 0.886  # both cuts, outside the nulls
    drop = 1.0 - math.sqrt(math.log(1.0 / quality.FALSE_FAIL) / rho)
    pslr = ((10.0 ** (-12.5 / 20.0) + math.sqrt(math.log(samples / quality.FALSE_FAIL) / rho)) / drop) ** 2
    assert weak.pslr_db == pytest.approx(10.0 * math.log10(pslr), abs=0.01)
    assert quality.Thresholds.at(10.0**2.0, "rect").pslr_db > quality.JUDGE_LIMITS["pslr_db"]  # 20 dB: not judged


def test_linearised_position_and_width_errors_match_monte_carlo():
    """c_pos and c_w of psf_constants against simulated 1-D rect PSFs in band-limited noise at 25 dB."""
    rng = np.random.default_rng(9)
    rho, trials, samples, pad = 10.0**2.5, 3000, 64, 64
    constants_rect = quality.psf_constants("rect")
    cell = 0.886 * samples * pad / samples  # -3 dB width in output samples of the zero-padded FFT (= 0.886 pad)
    positions, widths = [], []
    noise = (rng.standard_normal((trials, samples)) + 1j * rng.standard_normal((trials, samples))) / math.sqrt(2.0)
    data = 1.0 + noise * math.sqrt(samples / rho)  # image peak 1, image noise power 1 / rho
    image = np.fft.fftshift(np.fft.fft(data, samples * pad, axis=1), axes=1) / samples
    power = np.abs(image) ** 2
    centre = samples * pad // 2
    for row in power:
        i = centre - 2 * pad + int(np.argmax(row[centre - 2 * pad : centre + 2 * pad]))
        a, b, c = row[i - 1], row[i], row[i + 1]
        positions.append(i + 0.5 * (a - c) / (a - 2.0 * b + c) - centre)
        half = 0.5 * b
        left = i
        while row[left] >= half:
            left -= 1
        right = i
        while row[right] >= half:
            right += 1
        widths.append(
            right
            - left
            - 1
            + (row[left + 1] - half) / (row[left + 1] - row[left])
            + (row[right - 1] - half) / (row[right - 1] - row[right])
        )
    position_std = float(np.std(positions)) / cell
    width_std = float(np.std(widths)) / cell
    assert position_std * math.sqrt(rho) == pytest.approx(constants_rect.position_coefficient, rel=0.1)
    assert width_std * math.sqrt(rho) == pytest.approx(constants_rect.width_coefficient, rel=0.15)


def test_standard_islr_of_the_ideal_rect_psf_is_minus_9_7_db():
    psf = quality.psf_constants("rect")
    assert psf.islr_db == pytest.approx(-9.70, abs=0.03) and psf.pslr_db == pytest.approx(-13.26, abs=0.01)
    offsets = np.arange(-12.0, 12.0 + 1e-9, 1.0 / 32.0)
    _, pslr, islr = quality.cut_metrics(np.sinc(0.886 * offsets), offsets, 1.0, "rect")
    assert islr == pytest.approx(-9.70, abs=0.05) and pslr == pytest.approx(-13.26, abs=0.02)


def test_a_target_off_the_map_grid_is_refused_naming_target_and_grid(model_params):
    scene = Scene(np.array([[0.0, 0.0, 0.0], [140.0, 20.0, 0.0]]), np.array([1e4, 1e4]), 300.0)
    with pytest.raises(ValueError, match=r"target 1 at \(140.00, 20.00\) m lies outside the map grid .*1024 x .*0.25"):
        ImageFormer(model_params.radar, scene, ImagingConfig())


def test_weak_targets_over_clutter_are_judged_by_their_snr(model_params, circle):
    document = deep_merge(load_document(), read_yaml(SCENARIO))
    scene = scene_from_parameters(ros_parameters(document)["scene"])
    assert scene.clutter is not None and float(scene.rcs_m2.min()) == 100.0
    radar = model_params.radar
    power_w = planned_power_w(radar, circle)
    former = ImageFormer(radar, scene, ImagingConfig())
    former.set_radar_plan(power_w, ALTITUDE_M, circle.radius_m * circle.rate_rad_s)
    syn = EchoSynthesizer(radar, scene, seed=2)
    for block in arc_blocks(syn, circle, 0.0, 21.0, power_w, pulses_per_block=256):
        former.ingest(block)
    former.flush()
    report = former.report()
    assert report["subapertures_formed"] == 2
    clutter = report["clutter"]
    assert clutter["subapertures_measured"] == 2
    assert abs(clutter["measured_minus_predicted_db"]) <= 1.5, clutter  # eq. (25) / tan(beta)
    assert clutter["prediction"]["eq25_snr_db"] == pytest.approx(radar.snr_min_db, abs=1e-6)
    # the stated prediction (docs/model.md deviation 6a): eq. (23) as printed over tan(beta), +3.31 dB at 25 deg
    tan_beta_db = 10.0 * math.log10(math.tan(radar.look_angle_rad))
    assert clutter["prediction"]["predicted_db"] == pytest.approx(clutter["prediction"]["eq25_snr_db"] - tan_beta_db)
    for sub in report["subapertures"]:
        assert sub["targets_failing"] == [] and sub["pass"], sub
        for target in sub["targets"]:
            rho_db = target["peak_to_background_db"]
            limits = quality.Thresholds.at(10.0 ** (rho_db / 10.0), "rect")
            supported = (
                limits.pslr_db <= quality.JUDGE_LIMITS["pslr_db"] and limits.islr_db <= quality.JUDGE_LIMITS["islr_db"]
            )
            assert (target["status"] == "pass") == supported, target
            if not supported:
                assert target["reasons"] and all("not judged" in reason for reason in target["reasons"]), target
        strong = [t for t in sub["targets"] if t["index"] in (0, 5)]  # 1e3 m^2, inside and outside the clutter
        assert all(t["status"] == "pass" for t in strong)
        weakest = next(t for t in sub["targets"] if t["index"] == 3)  # 1e2 m^2 in clutter: position and widths only
        assert weakest["status"] == "not judged" and weakest["checks"]["position"] is True


def test_the_mission_refuses_a_scene_the_map_grid_does_not_hold(tmp_path):
    from haps_bringup.mission import validate_parameters
    from haps_model.params import ParameterError

    path = tmp_path / "off_grid.yaml"
    path.write_text(
        "/**:\n  ros__parameters:\n    scene:\n      target_east_m: [0.0, 140.0]\n      target_north_m: [0.0, 20.0]\n"
        "      target_rcs_m2: [1.0e+4, 1.0e+4]\n      scene_diameter_m: 300.0\n"
    )
    with pytest.raises(ParameterError, match=r"target 1 at \(140.00, 20.00\) m lies outside the map grid"):
        validate_parameters(path)


def test_a_noise_free_lattice_is_held_to_the_strict_values(model_params, circle):
    from ground_station.config import default_scene

    scene = scene_from_parameters(default_scene())
    former = ImageFormer(model_params.radar, scene, ImagingConfig(image_size_px=512, pixel_spacing_m=0.35))
    syn = EchoSynthesizer(model_params.radar, scene)
    results = []
    for block in arc_blocks(syn, circle, 0.0, 11.0, 2.0, pulses_per_block=256, noise=False):
        results += former.ingest(block)
    assert len(results) == 1 and results[0].background is not None
    assert results[0].background.noise_w == 0.0, results[0].background  # the floor is the targets' sidelobes
    for target in results[0].targets:
        assert target.status == "pass" and target.peak_to_background_db is None, target
        assert target.thresholds["pslr_db"] == quality.THRESHOLDS["pslr_db"]["rect"]
        assert target.thresholds["position_cells"] == quality.THRESHOLDS["peak_error_cells"]
