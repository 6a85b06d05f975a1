"""Synthetic CSAR data for tests and benchmarks: an exact circle and echo blocks over chosen arcs (ROS-free)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from haps_model import geometry
from haps_model.echo_block import EchoBlock
from haps_model.params import ModelParams
from numpy.typing import NDArray

from .echo import EchoSynthesizer


@dataclass(frozen=True)
class Circle:
    """Anticlockwise circle of radius z tan(beta) at altitude z around the scene centre, phase 0 at t = 0."""

    radius_m: float
    altitude_m: float
    revolution_s: float

    @classmethod
    def csar(cls, params: ModelParams, altitude_m: float, revolution_s: float) -> Circle:
        radius = float(geometry.ring_radii_m(params.radar, np.array([altitude_m]))[0])  # C1
        return cls(radius, altitude_m, revolution_s)

    @property
    def rate_rad_s(self) -> float:
        return geometry.angular_rate_rad_s(1, self.revolution_s)  # one slot of a whole revolution

    def state(self, t_s: NDArray) -> tuple[NDArray, NDArray, NDArray]:
        """Position, velocity, acceleration at times t (each (P, 3))."""
        return geometry.circle_motion(self.radius_m, self.altitude_m, self.rate_rad_s, t_s)

    def time_of_azimuth(self, azimuth_rad: float) -> float:
        return azimuth_rad / self.rate_rad_s


def arc_blocks(
    synthesizer: EchoSynthesizer,
    circle: Circle,
    start_deg: float,
    span_deg: float,
    radar_power_w: float,
    pulses_per_block: int = 128,
    noise: bool = True,
) -> list[EchoBlock]:
    """Echo blocks of the presummed pulses whose azimuth lies in [start, start + span) degrees."""
    presum = synthesizer.presum_factor(circle.radius_m, circle.altitude_m, circle.revolution_s)
    t = synthesizer.pulse_times(
        circle.time_of_azimuth(math.radians(start_deg)), circle.time_of_azimuth(math.radians(span_deg)), presum
    )
    pos, vel, acc = circle.state(t)
    blocks = []
    for first in range(0, t.size, pulses_per_block):
        rows = slice(first, first + pulses_per_block)
        blocks.append(
            synthesizer.synthesize(
                t[rows],
                pos[rows],
                radar_power_w,
                presum,
                velocity_mps=vel[rows],
                acceleration_mps2=acc[rows],
                noise=noise,
            )
        )
    return blocks


def merge_blocks(blocks: list[EchoBlock]) -> EchoBlock:
    return EchoBlock(
        np.concatenate([b.t_s for b in blocks]),
        np.concatenate([b.apc_m for b in blocks]),
        np.concatenate([b.range_start_m for b in blocks]),
        blocks[0].sample_rate_hz,
        blocks[0].presum,
        np.concatenate([b.iq for b in blocks]),
    )
