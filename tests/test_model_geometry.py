"""Ring geometry (C1, C2), coverage (eq. 13-16 and the exact union), kinematics (C6, C7)."""

import math

import numpy as np
import pytest
from haps_model import geometry

ALTITUDES = np.array([23_000.0, 26_500.0, 24_000.0])  # a non-monotone profile exercises zdot


def test_first_ring_radius_c1(model_params):
    radii = geometry.ring_radii_m(model_params.radar, ALTITUDES)
    assert radii[0] == pytest.approx(23_000.0 * math.tan(math.radians(25.0)), rel=1e-12)


def test_consecutive_rings_touch_c2(model_params):
    """The inner beam edge of ring m lies exactly on the outer edge of ring m-1."""
    radar = model_params.radar
    radii = geometry.ring_radii_m(radar, ALTITUDES)
    inner = radii - ALTITUDES * math.tan(math.radians(25.0 + 7.5))
    outer = radii - ALTITUDES * math.tan(math.radians(25.0 - 7.5))
    np.testing.assert_allclose(inner[1:], outer[:-1], rtol=1e-12)


def test_radius_recursion_by_hand(model_params):
    t1, t2 = math.tan(math.radians(32.5)), math.tan(math.radians(17.5))
    z1, z2, z3 = ALTITUDES
    x1 = z1 * math.tan(math.radians(25.0))
    x2 = x1 + z2 * (t1 - t2) + (z2 - z1) * t2
    x3 = x2 + z3 * (t1 - t2) + (z3 - z2) * t2
    np.testing.assert_allclose(geometry.ring_radii_m(model_params.radar, ALTITUDES), [x1, x2, x3], rtol=1e-12)


def test_batch_shapes(model_params):
    batch = np.stack([ALTITUDES, ALTITUDES + 100.0])
    radii = geometry.ring_radii_m(model_params.radar, batch)
    assert radii.shape == (2, 3)
    np.testing.assert_allclose(radii[0], geometry.ring_radii_m(model_params.radar, ALTITUDES))


def test_exact_coverage_is_the_union_of_annuli(model_params):
    """Rasterise the union of the footprints on a radial grid and compare with pi R_out^2."""
    inner, outer = geometry.footprint_edges_m(model_params.radar, ALTITUDES)
    radius = np.linspace(0.0, outer.max() * 1.1, 400_001)
    covered = np.zeros_like(radius, dtype=bool)
    for lo, hi in zip(inner, outer):
        covered |= (radius >= lo) & (radius <= hi)
    dr = radius[1] - radius[0]
    area = np.sum(2.0 * math.pi * radius[covered] * dr)
    assert geometry.coverage_exact_m2(model_params.radar, ALTITUDES) == pytest.approx(area, rel=1e-4)


def test_outer_radius_is_linear(model_params):
    coeffs = geometry.outer_radius_coefficients(model_params.radar, 3)
    _, outer = geometry.footprint_edges_m(model_params.radar, ALTITUDES)
    assert coeffs @ ALTITUDES == pytest.approx(outer[-1], rel=1e-12)


def test_paper_coverage_single_ring_by_hand(model_params):
    """M = 1: S = (N - 1) omega Delta r^2 with omega Delta = 2 pi / N (eq. 13, 16)."""
    z = np.array([21_000.0])
    r = 0.5 * 21_000.0 * (math.tan(math.radians(32.5)) - math.tan(math.radians(17.5)))
    assert geometry.coverage_paper_m2(model_params.radar, z, 100) == pytest.approx(99 * 2 * math.pi / 100 * r**2)


def test_paper_coverage_two_rings_by_hand(model_params):
    z = np.array([21_000.0, 22_000.0])
    half = 0.5 * (math.tan(math.radians(32.5)) - math.tan(math.radians(17.5)))
    r1, r2 = half * z
    step = 2 * math.pi / 50
    expected = 49 * step * r1**2 + 49 * step * 2 * (r2**2 + r2 * r1)
    assert geometry.coverage_paper_m2(model_params.radar, z, 50) == pytest.approx(expected, rel=1e-12)


def test_paper_coverage_three_rings_follows_the_annulus_recursion(model_params):
    """docs/model.md deviation 4a: ring m's annulus starts where ring m-1's ends, r~_m = r~_{m-1} + 2 r_{m-1} from
    r~_2 = r_1; the formula as printed (r~_3 = r_2 + 2 r_1) gives less, by the r_2 - r_1 shortfall of r~_3."""
    z = np.array([20_000.0, 26_189.0, 32_000.0])
    half = 0.5 * (math.tan(math.radians(32.5)) - math.tan(math.radians(17.5)))
    r = half * z
    n = 152
    step = 2 * math.pi / n
    inner = [None, r[0], r[0] + 2 * r[1]]  # the recursion
    corrected = (n - 1) * step * (r[0] ** 2 + sum(2 * (r[m] ** 2 + r[m] * inner[m]) for m in (1, 2)))
    printed = (n - 1) * step * (r[0] ** 2 + 2 * (r[1] ** 2 + r[1] * r[0]) + 2 * (r[2] ** 2 + r[2] * (r[1] + 2 * r[0])))
    assert geometry.coverage_paper_m2(model_params.radar, z, n) == pytest.approx(corrected, rel=1e-12)
    assert corrected - printed == pytest.approx((n - 1) * step * 2 * r[2] * (r[1] - r[0]), rel=1e-9)
    assert corrected / 1e6 == pytest.approx(1534.79, abs=0.01) and printed / 1e6 == pytest.approx(1470.80, abs=0.01)


def test_slot_angles_close_each_revolution():
    phi = geometry.slot_angles_rad(8, 2)
    np.testing.assert_allclose(phi[:8], np.arange(8) * math.pi / 4)
    np.testing.assert_allclose(phi[8:], phi[:8])


def test_speed_bank_consistent_with_c6(model_params):
    radius, n_slots, delta, g = 12_000.0, 140, 20.0, 9.80665
    speed = geometry.ring_speed_mps(radius, n_slots, delta)
    assert speed == pytest.approx(2 * math.pi * radius / (n_slots * delta))
    bank = geometry.bank_angle_rad(speed, radius, g)
    assert geometry.coordinated_turn_speed_mps(radius, bank, g) == pytest.approx(speed, rel=1e-12)


def test_circle_motion_is_the_slot_grid_in_continuous_time():
    """geometry.circle_motion at t = (n - 1) Delta is C3-C5 at phi(n) of eq. (4)-(6); its velocity and
    acceleration are the time derivatives of its position (central differences, error O(h^2 omega^3 x))."""
    n_slots, slot_s, radius, z = 12, 20.0, 30_000.0, 21_000.0
    omega = geometry.angular_rate_rad_s(n_slots, slot_s)
    t = np.arange(n_slots) * slot_s + 100.0
    pos, vel, acc = geometry.circle_motion(radius, z, omega, t, start_s=100.0)
    expected = geometry.position_on_circle_m(radius, geometry.slot_angles_rad(n_slots, 1), z)
    np.testing.assert_allclose(pos, expected, rtol=0, atol=1e-9 * radius)
    assert np.allclose(np.linalg.norm(vel, axis=-1), omega * radius, rtol=1e-12)
    h = 1e-2
    before, _, _ = geometry.circle_motion(radius, z, omega, t - h, start_s=100.0)
    after, _, _ = geometry.circle_motion(radius, z, omega, t + h, start_s=100.0)
    bound = h**2 * omega**3 * radius  # third derivative bound of the truncation error
    np.testing.assert_allclose((after - before) / (2 * h), vel, rtol=0, atol=bound + 1e-6)
    np.testing.assert_allclose((after - 2 * pos + before) / h**2, acc, rtol=0, atol=bound / h + 1e-3)
