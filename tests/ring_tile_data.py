"""Echo blocks of one ring tile's pass, as the simulator streams them (tests of ground_station.ring_tiles)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from ground_station.ring_tiles import RingTileConfig, TileArc, select_arc
from haps_model import coverage, geometry
from haps_model import radar as radar_model
from haps_model.echo_block import EchoBlock
from haps_model.params import RadarParams
from haps_sim.echo import EchoSynthesizer

REVOLUTION_S = 3040.0  # the default plan's N* = 152 slots of 20 s
DEFAULT_Z = np.array([20000.0, 26180.0, 32000.0])


@dataclasses.dataclass(frozen=True)
class TilePass:
    tile: coverage.Tile
    blocks: list[EchoBlock]
    arc: TileArc  # selected from the geometry before any synthesis
    presum: int
    power_w: float
    pass_s: tuple[float, float]
    synthesized_pulses: int


def tile_pass(
    radar: RadarParams,
    tile: coverage.Tile,
    ring: int,
    altitudes_m: np.ndarray = DEFAULT_Z,
    config: RingTileConfig | None = None,
    seed: int = 0,
    margin_pulses: int = 8,
    pulses_per_block: int = 64,
    revolution_s: float = REVOLUTION_S,
    presum: int | None = None,
    steered: bool = False,
) -> TilePass:
    """The pass of ``tile`` on ring ``ring`` (0-based) flown uniformly from azimuth 0: its pulse grid (presum
    ``doppler_presum`` unless given), the
    arc the former will select, and echoes synthesised in the tile frame for that arc, its guards and
    ``margin_pulses`` more each side only; blocks carry map-frame positions, gate and reference as the
    simulator's. ``steered``: as the simulator streams tiles, the presum steered to the tile centre
    (haps_sim.echo ``steer_presum``) at the simulator's bearing-rate presum (``tile_presum_factor``) unless given."""
    config = config or RingTileConfig()
    x, z = float(geometry.ring_radii_m(radar, altitudes_m)[ring]), float(altitudes_m[ring])
    omega = 2.0 * math.pi / revolution_s
    centre = tile.centre_m
    ((t0, t1),) = coverage.ring_pass_intervals_s(radar, x, z, 0.0, revolution_s, centre)
    syn = EchoSynthesizer(radar, tile.scene, seed, steer_presum=steered)
    if presum is None and steered:
        from haps_sim.echo_stream import tile_presum_factor

        samples = np.linspace(t0, t1, 65)
        sample_apc, sample_velocity, _ = geometry.circle_motion(x, z, omega, samples)
        presum = tile_presum_factor(syn, sample_apc, sample_velocity, centre)
    elif presum is None:
        presum = doppler_presum(radar, syn, x, z, omega, centre, (t0, t1), config)
    t = syn.pulse_times(t0, t1 - t0, presum)
    apc, velocity, acceleration = geometry.circle_motion(x, z, omega, t)
    aim = coverage.boresight_aim_m(radar, apc)
    arc = select_arc(radar, apc - centre, aim - centre, config, t, presum, diameter_m=tile.scene.diameter_m)
    lo = max(arc.guard_first - margin_pulses, 0)
    hi = min(arc.guard_last + margin_pulses, t.size - 1) + 1
    power = float(radar_model.min_radar_power_w(radar, z, omega * x))
    blocks = []
    for first in range(lo, hi, pulses_per_block):
        rows = slice(first, min(first + pulses_per_block, hi))
        echo = syn.synthesize(
            t[rows],
            apc[rows] - centre,
            power,
            presum,
            velocity_mps=velocity[rows],
            acceleration_mps2=acceleration[rows],
            aim_m=aim[rows] - centre,
        )
        blocks.append(
            dataclasses.replace(echo, apc_m=apc[rows], gate=tile.gate, reference_m=centre.copy(), aim_m=aim[rows])
        )
    return TilePass(tile, blocks, arc, presum, power, (t0, t1), hi - lo)


def doppler_presum(
    radar: RadarParams,
    syn: EchoSynthesizer,
    x: float,
    z: float,
    omega: float,
    centre: np.ndarray,
    pass_s: tuple[float, float],
    config: RingTileConfig,
) -> int:
    """Presum keeping the boxcar's loss at the synthesizer's margin over the arc and its guards: the largest
    Doppler there, |2 R' / lambda_min| of the tile centre (a tile is seen squinted: away from the pulse nearest
    boresight its centre is not at zero Doppler) plus the tile's own half band D sin(theta) |bearing rate| /
    lambda_min, times ``syn.presum_margin`` x 2 must fit in PRF / presum (CSAR: f_max T = 1 / 8)."""
    fine = np.arange(pass_s[0], pass_s[1], 0.02)
    apc = geometry.circle_motion(x, z, omega, fine)[0]
    rel = apc - centre
    arc = select_arc(radar, rel, coverage.boresight_aim_m(radar, apc) - centre, config, fine, 1)
    rows = slice(max(arc.guard_first - 2 * config.guard_pulses, 0), arc.guard_last + 2 * config.guard_pulses)
    # (the ground presum's longer guards reach about 5 s further at the arc's Doppler: within the margin)
    wavelength_min = 2.99792458e8 / (radar.carrier_frequency_hz + radar.pulse_bandwidth_hz / 2.0)
    slant = np.linalg.norm(rel, axis=-1)
    bearing_rate = np.gradient(np.unwrap(np.arctan2(rel[:, 1], rel[:, 0])), fine)
    sin_theta = np.hypot(rel[:, 0], rel[:, 1]) / slant
    doppler = np.abs(2.0 * np.gradient(slant, fine) / wavelength_min)
    band = syn.scene.diameter_m * sin_theta * np.abs(bearing_rate) / wavelength_min
    f_max = float(np.max((doppler + band)[rows]))
    return max(1, int(math.floor(radar.prf_hz / (2.0 * syn.presum_margin * f_max))))


def bearing_rate_presum(
    radar: RadarParams,
    tile: coverage.Tile,
    ring: int,
    altitudes_m: np.ndarray = DEFAULT_Z,
    revolution_s: float = REVOLUTION_S,
) -> int:
    """The CSAR rule applied to a tile: EchoSynthesizer.presum_factor for the tile's diameter with the largest
    bearing rate seen from the tile over its pass (2 pi / rate as the revolution), blind to the squint Doppler."""
    x, z = float(geometry.ring_radii_m(radar, altitudes_m)[ring]), float(altitudes_m[ring])
    omega = 2.0 * math.pi / revolution_s
    ((t0, t1),) = coverage.ring_pass_intervals_s(radar, x, z, 0.0, revolution_s, tile.centre_m)
    fine = np.linspace(t0, t1, 4001)
    rel = geometry.circle_motion(x, z, omega, fine)[0] - tile.centre_m
    rate = float(np.max(np.abs(np.gradient(np.unwrap(np.arctan2(rel[:, 1], rel[:, 0])), fine))))
    horizontal = float(np.max(np.hypot(rel[:, 0], rel[:, 1])))
    return EchoSynthesizer(radar, tile.scene).presum_factor(horizontal, z, 2.0 * math.pi / rate)
