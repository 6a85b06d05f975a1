"""Body attitude and body-frame velocities of a flight state (REP-103: base_link is x forward, y left, z up)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .flight import FlightState


def rpy_of_state(state: FlightState) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in rad: a counter-clockwise turn banks left wing down (roll < 0 in FLU),
    a climb is nose up (pitch < 0 in FLU), yaw is the heading."""
    return -state.bank_rad, -state.flight_path_rad, state.heading_rad


def rotation_matrix(roll: float, pitch: float, yaw: float) -> NDArray:
    """Body-to-map rotation R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def quaternion_xyzw(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """Unit quaternion (x, y, z, w) of the same rotation."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def body_twist(state: FlightState) -> tuple[NDArray, NDArray]:
    """(linear, angular) velocity expressed in base_link, as nav_msgs/Odometry's twist wants."""
    rotation = rotation_matrix(*rpy_of_state(state))
    linear = rotation.T @ state.velocity_mps
    angular = rotation.T @ np.array([0.0, 0.0, state.turn_rate_rad_s])
    return linear, angular
