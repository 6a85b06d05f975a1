"""SAR data rate and echo SNR: eq. (17)-(23) of the paper."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .params import BOLTZMANN_J_PER_K, SPEED_OF_LIGHT_MPS, RadarParams, db_to_linear


def slant_range_limits_m(radar: RadarParams, altitude_m: ArrayLike) -> tuple[NDArray, NDArray]:
    """(R_near, R_far) = (z / cos alpha_2, z / cos alpha_1), eq. (18)."""
    z = np.asarray(altitude_m, dtype=float)
    return z / math.cos(radar.near_edge_angle_rad), z / math.cos(radar.far_edge_angle_rad)


def echo_window_s(radar: RadarParams, altitude_m: ArrayLike) -> NDArray:
    """Receive window per pulse, (2 / c)(R_far - R_near) + T_p (the bracket of eq. 17)."""
    near, far = slant_range_limits_m(radar, altitude_m)
    return 2.0 * (far - near) / SPEED_OF_LIGHT_MPS + radar.pulse_duration_s


def raw_data_rate_bps(radar: RadarParams, altitude_m: ArrayLike) -> NDArray:
    """D_min = b B_w [(2/c)(R_far - R_near) + T_p] PRF, eq. (17) in bit/s.

    Eq. (17) as printed counts complex samples per second; b = bits_per_complex_sample converts
    it to bits (docs/model.md deviation 5; b = 1 gives the paper's number).
    """
    return radar.bits_per_complex_sample * radar.pulse_bandwidth_hz * echo_window_s(radar, altitude_m) * radar.prf_hz


def receiver_noise_power_w(radar: RadarParams) -> float:
    """K T F_n B_w: the receiver noise power of eq. (19)/(23), per complex sample at the pulse bandwidth."""
    return (
        BOLTZMANN_J_PER_K
        * radar.receiver_temperature_k
        * db_to_linear(radar.noise_figure_db)
        * radar.pulse_bandwidth_hz
    )


def point_echo_power_w(radar: RadarParams, radar_power_w: ArrayLike, rcs_m2: ArrayLike, slant_m: ArrayLike) -> NDArray:
    """Received power of a point scatterer on boresight, the monostatic radar equation
    P_Rad G_t G_r lambda^2 sigma / ((4 pi)^3 R^4 L_s) (the point-target form of which eq. (19) is the
    distributed-target SNR); W. The simulator synthesises both its targets and its clutter cells with it."""
    gains = db_to_linear(radar.tx_gain_db + radar.rx_gain_db - radar.system_loss_db)
    slant = np.asarray(slant_m, dtype=float)
    return (
        np.asarray(radar_power_w)
        * gains
        * radar.wavelength_m**2
        * np.asarray(rcs_m2)
        / ((4.0 * math.pi) ** 3 * slant**4)
    )


def snr_coefficient(radar: RadarParams) -> float:
    """The altitude- and speed-free factor k of eq. (23): SNR = k P_Rad / (z^3 V).

    k = G_t G_r lambda^3 sigma_0 c T_p PRF cos^2(beta) / (256 pi^3 K T F_n B_w L_s). With SNR_min it
    gives the paper's 'con.' = k / SNR_min.
    """
    numerator = (
        db_to_linear(radar.tx_gain_db + radar.rx_gain_db)
        * radar.wavelength_m**3
        * db_to_linear(radar.sigma0_db)
        * SPEED_OF_LIGHT_MPS
        * radar.pulse_duration_s
        * radar.prf_hz
        * math.cos(radar.look_angle_rad) ** 2
    )
    denominator = 256.0 * math.pi**3 * receiver_noise_power_w(radar) * db_to_linear(radar.system_loss_db)
    return numerator / denominator


def echo_snr(radar: RadarParams, radar_power_w: ArrayLike, altitude_m: ArrayLike, speed_mps: ArrayLike) -> NDArray:
    """SNR(n) = k P_Rad(n) / (z(n)^3 V(n)), eq. (23) (eq. 19 with R_0 = z / sin(delta), delta = pi/2 - beta).

    P_Rad is the peak transmit power (docs/model.md deviation 6).
    """
    z = np.asarray(altitude_m, dtype=float)
    return snr_coefficient(radar) * np.asarray(radar_power_w, dtype=float) / (z**3 * np.asarray(speed_mps, dtype=float))


def image_clutter_to_noise(
    radar: RadarParams, radar_power_w: ArrayLike, altitude_m: ArrayLike, speed_mps: ArrayLike
) -> NDArray:
    """Clutter-to-noise ratio of a focused image: eq. (23) with the ground-range cell at the incidence angle.

    Eq. (23) divides by R_0^3 sin(delta), delta = pi/2 - beta (the grazing angle). The distributed-target
    radar equation it comes from (Curlander & McDonough 1991, eq. 2.8.8: SNR = P G^2 lambda^3 sigma_0 c tau
    PRF / (256 pi^3 R^3 k T F B L V sin eta)) has the ground-range cell c / (2 B sin eta) with eta the
    incidence angle, here beta on flat ground. So the image ratio is eq. (23) x sin(delta) / sin(beta) =
    eq. (23) / tan(beta) (+3.31 dB at beta = 25 deg); it does not depend on the resolution or the window.
    C12 itself keeps eq. (23) as printed (docs/model.md deviations 6, 6a).
    """
    return echo_snr(radar, radar_power_w, altitude_m, speed_mps) / math.tan(radar.look_angle_rad)


def min_radar_power_w(radar: RadarParams, altitude_m: ArrayLike, speed_mps: ArrayLike) -> NDArray:
    """The least P_Rad meeting C12, SNR >= SNR_min: P = SNR_min z^3 V / k (eq. 23 inverted)."""
    z = np.asarray(altitude_m, dtype=float)
    return radar.snr_min * z**3 * np.asarray(speed_mps, dtype=float) / snr_coefficient(radar)
