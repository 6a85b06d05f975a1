"""Data rate, SNR, link capacity, propulsion, harvest and battery for the default parameters,
each computed by hand here from the YAML's numbers (and USSA table densities), not from the code."""

import math

import numpy as np
import pytest
from haps_model import energy, link, radar

C = 299_792_458.0
K_B = 1.380649e-23
Z = 25_000.0
RHO_25KM = 0.039466  # USSA 1976 table value
P_25KM = 2511.02


def test_raw_data_rate_d_min(model_params):
    r_far, r_near = Z / math.cos(math.radians(32.5)), Z / math.cos(math.radians(17.5))
    expected = 16 * 100e6 * ((2 / C) * (r_far - r_near) + 1e-6) * 1000.0
    assert radar.raw_data_rate_bps(model_params.radar, Z) == pytest.approx(expected, rel=1e-12)


def test_echo_snr_eq23(model_params):
    wavelength = C / 2e9
    numerator = 10 * 1e4 * wavelength**3 * 10**-1.5 * C * 1e-6 * 1000 * math.cos(math.radians(25)) ** 2
    denominator = 256 * math.pi**3 * Z**3 * K_B * 290 * 10**0.5 * 100e6 * 10**0.3 * 30.0
    assert radar.echo_snr(model_params.radar, 10.0, Z, 30.0) == pytest.approx(numerator / denominator, rel=1e-12)
    least = radar.min_radar_power_w(model_params.radar, Z, 30.0)
    assert radar.echo_snr(model_params.radar, least, Z, 30.0) == pytest.approx(0.1, rel=1e-12)


def test_link_capacity_eq27(model_params):
    wavelength = C / 2e9
    rho0 = (wavelength / (4 * math.pi)) ** 2 * 10**0.6
    noise = 1e-3 * 10 ** ((-174 + 80 + 5) / 10)
    gamma = 2.0 * rho0 / 30_000.0**2 / noise
    assert link.capacity_bps(model_params.link, 2.0, 30_000.0) == pytest.approx(100e6 * math.log2(1 + gamma), rel=1e-12)
    rate = 35e6
    p_least = link.min_comm_power_w(model_params.link, rate, 30_000.0)
    assert link.capacity_bps(model_params.link, p_least, 30_000.0) == pytest.approx(rate, rel=1e-12)


def test_distance_to_base_station(model_params):
    moved = model_params.replace(link={"base_station_m": (20_000.0, 20_000.0, 0.0)})
    d = link.distance_to_base_station_m(moved.link, [[10_000.0, 0.0, 25_000.0]])
    assert d[0] == pytest.approx(math.sqrt(10_000.0**2 + 20_000.0**2 + 25_000.0**2))


def test_propulsion_power_eq29(model_params):
    v, bank = 30.0, math.radians(1.0)
    weight = 75.0 * 9.80665
    parasitic = 0.5 * RHO_25KM * v**3 * 35.0 * 0.012
    induced = (1 / (math.pi * 0.9 * 30.0)) * 2 * weight**2 / (RHO_25KM * 35.0 * v)
    expected = (parasitic + induced) / (math.cos(bank) ** 2 * 0.8 * 0.95)
    got = energy.propulsion_power_w(model_params.platform, model_params.atmosphere, Z, v, bank)
    assert got == pytest.approx(expected, rel=2e-3)  # USSA table density is given to 5 digits


def test_stall_speed_uses_density(model_params):
    expected = math.sqrt(2 * 75.0 * 9.80665 / (RHO_25KM * 35.0 * 1.3))
    got = energy.stall_speed_mps(model_params.platform, model_params.atmosphere, Z)
    assert got == pytest.approx(expected, rel=1e-3)


def test_harvest_eq34(model_params):
    expected = 0.30 * 1367.0 * math.exp(-(P_25KM / 101325.0) * 0.32)
    got = energy.harvest_power_w(model_params.energy, model_params.atmosphere, Z, 9.80665)
    assert got == pytest.approx(expected, rel=1e-5)


def test_battery_signs_and_efficiencies(model_params):
    e = model_params.energy
    assert energy.battery_step_j(e, -100.0, 20.0) == pytest.approx(-2000.0 / 0.95)
    assert energy.battery_step_j(e, 100.0, 20.0) == pytest.approx(2000.0 * 0.95)
    assert energy.battery_step_j(e, 0.0, 20.0) == 0.0
    # a full battery curtails a surplus instead of storing beyond capacity
    full = e.battery_capacity_j
    assert energy.battery_update_j(e, full, 100.0, 20.0) == pytest.approx(full)
    assert energy.battery_update_j(e, full - 1000.0, 100.0, 20.0) == pytest.approx(full)


def test_battery_trajectory_books_every_slot(model_params):
    e = model_params.energy
    surplus = np.array([-50.0, -50.0, 30.0])
    trajectory = energy.battery_trajectory_j(e, surplus, 20.0)
    first = e.battery_initial_j - 1000.0 / 0.95
    second = first - 1000.0 / 0.95
    third = second + 600.0 * 0.95
    np.testing.assert_allclose(trajectory, [first, second, third])
