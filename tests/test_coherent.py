"""Coherent full-circle CSAR image (ground_station.coherent) on synthetic echoes of a whole circle.

The theory is derived here, independently of the module: a full circle at incidence theta over the band
[f_c - B/2, f_c + B/2] fills the k-space annulus k in [4 pi f_lo sin(theta) / c, 4 pi f_hi sin(theta) / c]
(sin(theta) = sin(beta) on the C1 circle), and the image of a point target is the 2-D Fourier transform of
the annulus' indicator, which for a circularly symmetric support is the Hankel transform
h(r) = 2 pi int_k1^k2 J0(k r) k dk (integrated numerically below). The acceptance bounds are those of the
issue (width within 10 %, PSLR within 1 dB, peak within 0.1 width; -30 dB against backprojection).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from ground_station import coherent
from ground_station.backprojection import backproject
from ground_station.imaging import ImageFormer, ImagingConfig
from ground_station.products import read_complex, write_complex
from ground_station.rangecomp import phase_history
from haps_model.scene import Scene
from haps_sim.echo import EchoSynthesizer
from haps_sim.synthetic import Circle, arc_blocks, merge_blocks
from scipy import integrate, optimize, special

C = 299792458.0
TARGETS = np.array([[0.13, -0.09, 0.0], [11.3, -10.1, 0.0]])  # centre and a corner of the 48 m grid (off the diagonal)
CHECKPOINTS = (1, 4, 9, 18, 36)


def hankel_psf(r: float, k1: float, k2: float) -> float:
    """|PSF| of the uniform annulus, normalised to 1 at r = 0 (numerical Hankel transform)."""
    value = integrate.quad(lambda k: special.j0(k * r) * k, k1, k2, limit=200)[0]
    return abs(value / (0.5 * (k2**2 - k1**2)))


@pytest.fixture(scope="module")
def independent_theory(model_params):
    radar = model_params.radar
    s = math.sin(math.radians(model_params.radar.look_angle_deg))
    f_lo = radar.carrier_frequency_hz - radar.pulse_bandwidth_hz / 2.0
    f_hi = radar.carrier_frequency_hz + radar.pulse_bandwidth_hz / 2.0
    k1, k2 = 4.0 * math.pi * f_lo * s / C, 4.0 * math.pi * f_hi * s / C
    kc = 0.5 * (k1 + k2)
    half = optimize.brentq(lambda r: hankel_psf(r, k1, k2) ** 2 - 0.5, 0.5 / kc, 2.0 / kc)
    null = optimize.minimize_scalar(lambda r: hankel_psf(r, k1, k2), bounds=(2.0 / kc, 3.0 / kc), method="bounded").x
    lobe = optimize.minimize_scalar(lambda r: -hankel_psf(r, k1, k2), bounds=(null, 5.0 / kc), method="bounded").x
    return {"width_m": 2.0 * half, "pslr_db": 20.0 * math.log10(hankel_psf(lobe, k1, k2))}


@pytest.fixture(scope="module")
def circle_run(model_params):
    """A whole circle (noise-free, 40 m scene: about 6,000 presummed pulses) through the streaming former."""
    scene = Scene(TARGETS, np.array([1e4, 1e4]), 40.0)
    circle = Circle.csar(model_params, 20000.0, 2600.0)
    blocks = arc_blocks(EchoSynthesizer(model_params.radar, scene), circle, 0.0, 360.0, 1.4, 256, noise=False)
    former = ImageFormer(model_params.radar, scene, ImagingConfig(image_size_px=192, pixel_spacing_m=0.25))
    diameters = {}
    for block in blocks + [None]:
        results = former.ingest(block) if block is not None else former.flush()
        for _ in results:
            assert former.coherent is not None
            if former.coherent.count in CHECKPOINTS:
                grid = former.coherent.grid
                image = former.coherent.image()
                peak = TARGETS[0, :2]
                diameters[former.coherent.count] = coherent.equivalent_diameter(image, grid.fine, peak, 2.5, 0.02)
    block = merge_blocks(blocks)
    ph = phase_history(
        model_params.radar, block.iq.astype(complex), block.range_start_m, block.apc_m, block.t_s, block.sample_rate_hz
    )
    return former, diameters, ph


def test_point_targets_have_the_annulus_psf(circle_run, independent_theory):
    former, _, _ = circle_run
    report = former.report()["coherent"]
    assert report["full_circle"] and report["subapertures"] == list(range(36))
    width, pslr = independent_theory["width_m"], independent_theory["pslr_db"]
    assert report["theory"]["width_m"] == pytest.approx(width, rel=0.01)  # the module's closed form
    for target in report["targets"]:
        assert target["width_east_m"] == pytest.approx(width, rel=0.1)
        assert target["width_north_m"] == pytest.approx(width, rel=0.1)
        assert abs(target["pslr_db"] - pslr) <= 1.0
        assert target["error_m"] <= 0.1 * width
    assert report["pass"]


def test_coherent_image_agrees_with_backprojection_chips(circle_run, model_params):
    former, _, ph = circle_run
    radar = model_params.radar
    weights = coherent.bp_weights(ph, radar.carrier_frequency_hz, radar.pulse_bandwidth_hz)
    image, grid = former.coherent.image(), former.coherent.grid.fine
    axis = (np.arange(40) - 19.5) * 0.004
    for east, north, _ in TARGETS:
        e, n = np.meshgrid(east + axis, north + axis[::-1])
        reference = backproject(ph, e, n, weights)
        ours = coherent.interpolate(image, grid, east + axis, north + axis[::-1])
        difference = coherent.normalised_difference_db(ours, reference)
        print(f"coherent vs BP at ({east:.1f}, {north:.1f}): {difference:.1f} dB")
        assert difference <= -30.0


def test_resolution_sharpens_as_subapertures_add(circle_run, independent_theory):
    _, diameters, _ = circle_run
    values = [diameters[c] for c in CHECKPOINTS]
    print("equivalent -3 dB diameters (m) after", CHECKPOINTS, "sub-apertures:", [round(v, 4) for v in values])
    assert all(b < a for a, b in zip(values, values[1:])), values
    assert values[-1] == pytest.approx(independent_theory["width_m"], rel=0.1)


def test_complex_product_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    image = (rng.normal(size=(16, 24)) + 1j * rng.normal(size=(16, 24))).astype(np.complex64)
    npy, sidecar = write_complex(tmp_path / "x.npy", image, {"pixel_spacing_m": 0.5, "convention": "rows north"})
    array, geometry = read_complex(npy)
    assert np.array_equal(array, image) and geometry["pixel_spacing_m"] == 0.5 and geometry["shape"] == [16, 24]
    with pytest.raises(ValueError, match="must end in .npy"):
        write_complex(tmp_path / "x.bin", image, {})
    np.save(tmp_path / "x.npy", image[:8])
    with pytest.raises(ValueError, match="disagrees with its sidecar"):
        read_complex(npy)


def test_a_sector_that_cannot_be_formed_leaves_the_subaperture_alone(model_params, monkeypatch):
    scene = Scene(TARGETS, np.array([1e4, 1e4]), 40.0)
    circle = Circle.csar(model_params, 20000.0, 2600.0)
    blocks = arc_blocks(EchoSynthesizer(model_params.radar, scene), circle, 0.0, 21.0, 1.4, 256, noise=False)

    def refuse(*args, **kwargs):
        raise ValueError("sector refused by the test")

    monkeypatch.setattr(coherent, "form_sector_image", refuse)
    former = ImageFormer(model_params.radar, scene, ImagingConfig(image_size_px=96, pixel_spacing_m=0.5))
    results = [r for b in blocks for r in former.ingest(b)] + former.flush()
    assert [r.index for r in results] == [0, 1] and all(r.sector is None for r in results)
    report = former.report()
    assert report["subapertures_formed"] == 2 and report["subapertures_passing"] == 2
    coherent_report = report["coherent"]
    assert coherent_report["subapertures"] == [] and coherent_report["targets"] == [] and not coherent_report["pass"]
    assert coherent_report["errors"] == [
        "sub-aperture 0: sector refused by the test",
        "sub-aperture 1: sector refused by the test",
    ]
