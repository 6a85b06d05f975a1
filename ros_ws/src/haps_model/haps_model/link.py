"""Air-to-ground downlink: eq. (24)-(28) of the paper (free-space LOS channel)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .params import LinkParams


def distance_to_base_station_m(link: LinkParams, positions_m: ArrayLike) -> NDArray:
    """d(n) = |(x, y, z)(n) - (x_s, y_s, z_s)|, eq. (25); positions of shape (..., 3)."""
    p = np.asarray(positions_m, dtype=float)
    return np.linalg.norm(p - np.asarray(link.base_station_m), axis=-1)


def channel_gain(link: LinkParams, distance_m: ArrayLike) -> NDArray:
    """rho(n) = rho_0 / d(n)^2, eq. (24)."""
    return link.reference_gain / np.asarray(distance_m, dtype=float) ** 2


def received_snr(link: LinkParams, comm_power_w: ArrayLike, distance_m: ArrayLike) -> NDArray:
    """gamma(n) = P_Com(n) rho(n) / sigma_0^2, eq. (26)."""
    return np.asarray(comm_power_w, dtype=float) * channel_gain(link, distance_m) / link.noise_power_w


def capacity_bps(link: LinkParams, comm_power_w: ArrayLike, distance_m: ArrayLike) -> NDArray:
    """D_c(n) = B_c log2(1 + gamma(n)), eq. (27) (log base 2: docs/model.md deviation 5)."""
    return link.bandwidth_hz * np.log2(1.0 + received_snr(link, comm_power_w, distance_m))


def min_comm_power_w(link: LinkParams, rate_bps: ArrayLike, distance_m: ArrayLike) -> NDArray:
    """The least P_Com with D_c = rate: (2^(rate / B_c) - 1) sigma_0^2 d^2 / rho_0 (eq. 27 inverted).

    Used with rate = (1 + rate_margin) D_min to meet the strict inequality C8 (eq. 28).
    """
    spectral = np.asarray(rate_bps, dtype=float) / link.bandwidth_hz
    distance = np.asarray(distance_m, dtype=float)
    return np.expm1(spectral * np.log(2.0)) * link.noise_power_w * distance**2 / link.reference_gain
