"""Air-to-ground downlink: eq. (24)-(28) of the paper (free-space LOS channel)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .params import LinkParams


def distance_to_base_station_m(link: LinkParams, positions_m: ArrayLike) -> NDArray:
    """d(n) = |(x, y, z)(n) - (x_s, y_s, z_s)|, eq. (25); positions of shape (..., 3)."""
    p = np.asarray(positions_m, dtype=float)
    return np.linalg.norm(p - np.asarray(link.base_station_m), axis=-1)


def farthest_arc_angles_rad(link: LinkParams, start_angles_rad: ArrayLike, arc_rad: float) -> NDArray:
    """The angle on each arc [phi_0, phi_0 + arc] of a circle about the scene centre farthest from the base station.

    On a circle of radius x > 0 about the origin, eq. (25) gives d^2(phi) = x^2 + r_s^2 - 2 x r_s cos(phi - phi_s)
    + (z - z_s)^2, with (r_s, phi_s) the base station's horizontal polar position. Its only maximum in phi is at
    phi_s + pi, so on an arc it is there if the arc contains that angle, otherwise at the end with the smaller
    cos(phi - phi_s). The angle depends neither on x nor on z. A base station on the vertical axis (r_s = 0) has
    every angle at the same distance: the arc's start is returned. ``arc_rad`` must lie in [0, 2 pi].
    """
    if not (0.0 <= arc_rad <= 2.0 * math.pi):
        raise ValueError(f"arc_rad = {arc_rad!r} rad is not in [0, 2 pi]")
    start = np.asarray(start_angles_rad, dtype=float)
    xs, ys = float(link.base_station_m[0]), float(link.base_station_m[1])
    if xs == 0.0 and ys == 0.0:
        return start.copy()
    phi_s = math.atan2(ys, xs)
    to_far = np.mod(phi_s + math.pi - start, 2.0 * math.pi)  # from the arc's start to the far side, in [0, 2 pi)
    end = start + arc_rad
    end_farther = np.cos(end - phi_s) < np.cos(start - phi_s)
    return np.where(to_far <= arc_rad, start + to_far, np.where(end_farther, end, start))


def slot_worst_distance_m(link: LinkParams, start_positions_m: ArrayLike, arc_rad: float) -> NDArray:
    """max d(t) over a slot: eq. (25) over the arc the slot flies, the distance C8 (eq. 28) must hold at.

    A slot starts at ``start_positions_m`` (shape (..., 3), on a circle about the scene centre at constant
    altitude, C3-C5) and flies ``arc_rad`` = omega Delta counter-clockwise; with P_Com constant over the slot,
    D_c (eq. 27) is least where d is largest, at ``farthest_arc_angles_rad``. The C8 check of a plan and the
    least P_Com use this distance, so C8 holds at every instant of the slot, not only at its start.
    """
    p = np.asarray(start_positions_m, dtype=float)
    radius = np.hypot(p[..., 0], p[..., 1])
    angle = farthest_arc_angles_rad(link, np.arctan2(p[..., 1], p[..., 0]), arc_rad)
    farthest = np.stack([radius * np.cos(angle), radius * np.sin(angle), p[..., 2]], axis=-1)
    return distance_to_base_station_m(link, farthest)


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
