"""Presummed pulse timing of a sweep and its grouping into echo blocks (ROS-free).

Presummed pulse i of a sweep averages the raw pulses at S + i T_ps + j / PRF, j = 0..presum-1,
with T_ps = presum / PRF; its time stamp is the mean of those, S + i T_ps + (presum - 1) / (2 PRF).
Block k holds pulses [k P, (k + 1) P) and stands for the raw-data window
[S + k P T_ps, S + (k + 1) P T_ps). The last raw pulses of a sweep that do not fill a presummed
pulse are still counted as raw flow on the link, but carry no echo.

Coverage tiles (docs/imaging.md "CTSSAR rings") have their own presummed grid over each pass (raw pulses on
the sweep's PRF grid from the pass start, presum from ``tile_presum_factor``); a block carries the records
of every tile whose presummed pulse times fall in its window [start_s, end_s) (``TileGate``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray


class Synthesizer(Protocol):
    """What the streamer needs from ``haps_sim.echo.EchoSynthesizer``."""

    def presum_factor(self, ring_radius_m: float, altitude_m: float, revolution_s: float) -> int: ...

    def synthesize(
        self,
        t_s: NDArray,
        apc_m: NDArray,
        radar_power_w: float,
        presum: int,
        *,
        velocity_mps: NDArray,
        acceleration_mps2: NDArray,
        aim_m: NDArray,
    ): ...


@dataclass(frozen=True)
class TileGate:
    """The presummed pulses of one coverage tile (echo gate ``gate``) that fall in one block's window."""

    gate: int
    pulse_times_s: NDArray
    presum: int


@dataclass(frozen=True)
class BlockSpec:
    """One echo block: sequence number, sweep (0-based), raw-data window and pulse times (s) of the link grid.

    ``csar``: the block carries the CSAR gate (0) at ``pulse_times_s``; ``tiles``: the tile gates it carries.
    The raw volume is the link grid's, ``raw_bits_per_pulse`` x its pulses, whatever gates it carries."""

    seq: int
    sweep: int
    start_s: float
    end_s: float
    pulse_times_s: NDArray
    presum: int
    raw_bits_per_pulse: float
    csar: bool = True
    tiles: tuple[TileGate, ...] = ()

    @property
    def block_raw_bits(self) -> float:
        return self.raw_bits_per_pulse * self.pulse_times_s.size


def plan_sweep_blocks(
    sweep: int,
    sweep_start_s: float,
    sweep_duration_s: float,
    prf_hz: float,
    presum: int,
    pulses_per_block: int,
    raw_rate_bps: float,
    first_seq: int,
) -> list[BlockSpec]:
    """The blocks of one sweep; ``raw_rate_bps`` is D_min of the sweep (full-swath volume)."""
    if presum < 1 or int(presum) != presum:
        raise ValueError(f"presum factor must be a positive integer, got {presum!r}")
    if pulses_per_block < 1:
        raise ValueError(f"platform_sim.pulses_per_block: must be >= 1, got {pulses_per_block!r}")
    presummed_interval_s = presum / prf_hz
    count = int(math.floor(sweep_duration_s / presummed_interval_s + 1e-9))
    offset_s = (presum - 1) / (2.0 * prf_hz)
    raw_bits_per_pulse = raw_rate_bps * presummed_interval_s
    blocks = []
    for k, first in enumerate(range(0, count, pulses_per_block)):
        last = min(first + pulses_per_block, count)
        index = np.arange(first, last)
        blocks.append(
            BlockSpec(
                seq=first_seq + k,
                sweep=sweep,
                start_s=sweep_start_s + first * presummed_interval_s,
                end_s=sweep_start_s + last * presummed_interval_s,
                pulse_times_s=sweep_start_s + index * presummed_interval_s + offset_s,
                presum=int(presum),
                raw_bits_per_pulse=float(raw_bits_per_pulse),
            )
        )
    return blocks


def parse_echo_sweeps(text: str, num_sweeps: int) -> tuple[int, ...]:
    """``platform_sim.echo_sweeps``: 'all', 'none' or a comma list of 1-based sweeps -> 0-based tuple."""
    value = str(text).strip().lower()
    if value == "all":
        return tuple(range(num_sweeps))
    if value in ("none", ""):
        return ()
    sweeps = []
    for item in value.split(","):
        try:
            m = int(item)
        except ValueError:
            raise ValueError(f"platform_sim.echo_sweeps: {text!r} is not 'all', 'none' or a list like '1,3'") from None
        if not 1 <= m <= num_sweeps:
            raise ValueError(f"platform_sim.echo_sweeps: sweep {m} outside 1..{num_sweeps} (value {text!r})")
        sweeps.append(m - 1)
    return tuple(sorted(set(sweeps)))


def bearing_rate_rad_s(apc_m: NDArray, velocity_mps: NDArray, point_m: NDArray) -> NDArray:
    """Rate (rad/s) of the bearing of the antenna's horizontal position seen from ``point_m``:
    d/dt atan2(dy, dx) = (dx v_y - dy v_x) / (dx^2 + dy^2), with (dx, dy) = apc - point, per pulse (..., 3)."""
    apc, vel, point = (np.asarray(a, dtype=float) for a in (apc_m, velocity_mps, point_m))
    dx, dy = apc[..., 0] - point[..., 0], apc[..., 1] - point[..., 1]
    return (dx * vel[..., 1] - dy * vel[..., 0]) / (dx**2 + dy**2)


def tile_presum_factor(synthesizer: Synthesizer, apc_m: NDArray, velocity_mps: NDArray, centre_m: NDArray) -> int:
    """``presum_factor`` generalised to a tile seen from a pass (antenna samples ``apc_m``, ``velocity_mps``,
    (K, 3)): at the sample of the largest bearing rate seen from the tile centre, the horizontal distance and
    height above the tile and the equivalent revolution 2 pi / rate (a CSAR circle about the tile flown at that
    rate needs the same presummed pulse density there), so the grid is angularly Nyquist over the whole pass."""
    rate = np.abs(bearing_rate_rad_s(apc_m, velocity_mps, centre_m))
    k = int(np.argmax(rate))
    if not (np.isfinite(rate[k]) and rate[k] > 0.0):
        raise ValueError(
            f"tile_presum_factor: the bearing from the tile at {np.asarray(centre_m).tolist()} does not turn"
        )
    apc, centre = np.asarray(apc_m, dtype=float)[k], np.asarray(centre_m, dtype=float)
    horizontal = math.hypot(apc[0] - centre[0], apc[1] - centre[1])
    return int(synthesizer.presum_factor(horizontal, float(apc[2] - centre[2]), 2.0 * math.pi / float(rate[k])))


def tile_pass_times_s(
    pass_start_s: float, pass_end_s: float, sweep_start_s: float, prf_hz: float, presum: int
) -> NDArray:
    """Presummed pulse times of one pass: raw pulses on the sweep's grid sweep_start + j / PRF from the first one
    at or after the pass start; every presummed pulse whose raw pulses all lie within the pass."""
    first = sweep_start_s + math.ceil((pass_start_s - sweep_start_s) * prf_hz - 1e-6) / prf_hz
    interval = presum / prf_hz
    count = int(math.floor((pass_end_s - first) * prf_hz / presum + 1e-9)) if pass_end_s > first else 0
    return first + np.arange(count) * interval + (presum - 1) / (2.0 * prf_hz)
