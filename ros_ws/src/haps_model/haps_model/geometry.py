"""Trajectory geometry and coverage: eq. (1)-(16) and constraints C1-C7 of the paper.

Conventions (docs/model.md deviation 3): a fixed slot length Delta and one N for all M rings, so
every revolution lasts N Delta and omega = 2 pi / (N Delta); the ring speed is V_m = omega x_m and
the bank angle follows from C6, zeta_m = atan(V_m^2 / (g x_m)). Slots are numbered 1..MN; slot n
belongs to sweep m = ceil(n / N) and sits at angle phi(n) = 2 pi ((n - 1) mod N) / N.

Every function accepts batches: altitudes of shape (..., M) give results of shape (..., M).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .params import RadarParams


def swath_half_width_m(radar: RadarParams, altitude_m: ArrayLike) -> NDArray:
    """r = z (tan alpha_1 - tan alpha_2) / 2: half the ground width of the beam, eq. (7)."""
    z = np.asarray(altitude_m, dtype=float)
    return 0.5 * z * (math.tan(radar.far_edge_angle_rad) - math.tan(radar.near_edge_angle_rad))


def ring_radii_m(radar: RadarParams, sweep_altitudes_m: ArrayLike) -> NDArray:
    """Ring radii x_m from C1 (x_1 = z_1 tan beta) and the recursion C2.

    C2: x_m = x_{m-1} + 2 r_m + zdot_m with zdot_m = (z_m - z_{m-1}) tan alpha_2, which is exactly
    the condition that the inner beam edge of ring m meets the outer edge of ring m-1.
    """
    z = np.asarray(sweep_altitudes_m, dtype=float)
    tan_near = math.tan(radar.near_edge_angle_rad)
    radii = np.empty_like(z)
    radii[..., 0] = z[..., 0] * math.tan(radar.look_angle_rad)
    for m in range(1, z.shape[-1]):
        zdot = (z[..., m] - z[..., m - 1]) * tan_near
        radii[..., m] = radii[..., m - 1] + 2.0 * swath_half_width_m(radar, z[..., m]) + zdot
    return radii


def footprint_edges_m(radar: RadarParams, sweep_altitudes_m: ArrayLike) -> tuple[NDArray, NDArray]:
    """Ground radii of the inner and outer beam edge of each ring (docs/model.md deviation 4).

    Ring m illuminates [x_m - z_m tan alpha_1, x_m - z_m tan alpha_2]; for ring 1 the inner edge is
    negative, i.e. the beam crosses the centre and the whole disc is seen.
    """
    z = np.asarray(sweep_altitudes_m, dtype=float)
    x = ring_radii_m(radar, z)
    return x - z * math.tan(radar.far_edge_angle_rad), x - z * math.tan(radar.near_edge_angle_rad)


def outer_radius_coefficients(radar: RadarParams, num_sweeps: int) -> NDArray:
    """c such that the covered outer radius x_M - z_M tan alpha_2 equals c . z (it is linear in z)."""
    tan_far, tan_near = math.tan(radar.far_edge_angle_rad), math.tan(radar.near_edge_angle_rad)
    coeffs = np.full(num_sweeps, tan_far - tan_near)
    coeffs[0] = math.tan(radar.look_angle_rad) - tan_near
    return coeffs


def coverage_exact_m2(radar: RadarParams, sweep_altitudes_m: ArrayLike) -> NDArray:
    """Unique covered area pi (x_M - z_M tan alpha_2)^2 (docs/model.md deviation 4).

    C2 makes consecutive footprints touch, so the union is the disc out to the last outer edge.
    """
    _, outer = footprint_edges_m(radar, sweep_altitudes_m)
    return math.pi * outer[..., -1] ** 2


def coverage_paper_m2(radar: RadarParams, sweep_altitudes_m: ArrayLike, slots_per_sweep: int) -> NDArray:
    """The paper's area sum, eq. (13)-(16), reported beside the exact area.

    S_1 = omega Delta r^2 per CSAR slot (n = 2..N), S_2 = 2 (r^2 + r r~) omega Delta per CTSSAR slot
    not in A, with r~ of ring m = r_1 + 2 (r_2 + ... + r_{m-1}): the inner edge of ring m where ring m-1 ends,
    as S_2 (an annulus from r~ to r~ + 2 r) and r~_2 = r_1 require. Eq. (15) as printed gives r_{m-1} + 2 (r_{m-2}
    + ... + r_1), which swaps the first and the previous ring's weights (docs/model.md deviation 4a).
    omega Delta = 2 pi / N. The sum double counts the centre disc and carries an (N - 1)/N artefact; it is
    reported, not the optimised objective.
    """
    z = np.asarray(sweep_altitudes_m, dtype=float)
    r = swath_half_width_m(radar, z)
    step = 2.0 * math.pi / slots_per_sweep
    n_slots = slots_per_sweep - 1  # slots 2..N of each sweep (slot 1 of a sweep is in A)
    area = n_slots * step * r[..., 0] ** 2
    for m in range(1, z.shape[-1]):
        r_tilde = r[..., 0] + 2.0 * np.sum(r[..., 1:m], axis=-1)
        area = area + n_slots * step * 2.0 * (r[..., m] ** 2 + r[..., m] * r_tilde)
    return area


def angular_rate_rad_s(slots_per_sweep: int, slot_duration_s: float) -> float:
    """omega = 2 pi / (N Delta), eq. (6) with one revolution per sweep."""
    return 2.0 * math.pi / (slots_per_sweep * slot_duration_s)


def slot_arc_rad(slots_per_sweep: int) -> float:
    """omega Delta = 2 pi / N: the angle flown in one slot, from phi(n) to phi(n + 1) (eq. 4-6)."""
    return 2.0 * math.pi / slots_per_sweep


def slot_angles_rad(slots_per_sweep: int, num_sweeps: int) -> NDArray:
    """phi(n) = 2 pi ((n - 1) mod N) / N for n = 1..MN: eq. (4)-(6) with start = end point."""
    n = np.arange(num_sweeps * slots_per_sweep)
    return 2.0 * math.pi * (n % slots_per_sweep) / slots_per_sweep


def position_on_circle_m(radius_m: ArrayLike, angle_rad: ArrayLike, altitude_m: ArrayLike) -> NDArray:
    """(x cos phi, x sin phi, z), C3-C5 (eq. 10-12): the point at angle phi on the ring of radius x at
    altitude z (arguments broadcast; result shape (..., 3)). The one place a ring position is computed: slot
    positions, the simulator's flight, the synthetic circles and the ground station's pulse grid use it."""
    x, phi, z = np.broadcast_arrays(
        np.asarray(radius_m, dtype=float), np.asarray(angle_rad, dtype=float), np.asarray(altitude_m, dtype=float)
    )
    return np.stack([x * np.cos(phi), x * np.sin(phi), z], axis=-1)


def circle_motion(
    radius_m: float, altitude_m: float, angular_rate_rad_s: float, t_s: ArrayLike, start_s: float = 0.0
) -> tuple[NDArray, NDArray, NDArray]:
    """Position, velocity and acceleration (each (..., 3)) of uniform flight on a ring at times t:
    phi = omega (t - t_start), eq. (6) in continuous time, with the position of C3-C5 (eq. 10-12); velocity
    omega e_z x p (speed V = omega x) and acceleration -omega^2 (x, y, 0) (the centripetal term of C6)."""
    w = angular_rate_rad_s
    phi = w * (np.asarray(t_s, dtype=float) - start_s)
    pos = position_on_circle_m(radius_m, phi, altitude_m)
    zero = np.zeros(phi.shape)
    velocity = np.stack([-w * pos[..., 1], w * pos[..., 0], zero], axis=-1)
    acceleration = np.stack([-w * w * pos[..., 0], -w * w * pos[..., 1], zero], axis=-1)
    return pos, velocity, acceleration


def ring_speed_mps(ring_radius_m: ArrayLike, slots_per_sweep: int, slot_duration_s: float) -> NDArray:
    """V_m = omega x_m: the speed that closes ring m in one sweep of N slots."""
    return angular_rate_rad_s(slots_per_sweep, slot_duration_s) * np.asarray(ring_radius_m, dtype=float)


def bank_angle_rad(speed_mps: ArrayLike, ring_radius_m: ArrayLike, gravity_mps2: float) -> NDArray:
    """zeta = atan(V^2 / (g x)), C6 solved for the bank angle of a coordinated turn."""
    v = np.asarray(speed_mps, dtype=float)
    return np.arctan(v**2 / (gravity_mps2 * np.asarray(ring_radius_m, dtype=float)))


def coordinated_turn_speed_mps(ring_radius_m: ArrayLike, bank_rad: ArrayLike, gravity_mps2: float) -> NDArray:
    """V = sqrt(x g tan zeta), C6 (eq. 20)."""
    return np.sqrt(np.asarray(ring_radius_m, dtype=float) * gravity_mps2 * np.tan(bank_rad))


def sweep_of_slot(slots_per_sweep: int, num_sweeps: int) -> NDArray:
    """Zero-based sweep index m - 1 = ceil(n / N) - 1 for each slot n = 1..MN."""
    return np.arange(num_sweeps * slots_per_sweep) // slots_per_sweep
