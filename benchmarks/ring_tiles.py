"""Benchmark: CTSSAR ring-tile formation per tile, beside a CSAR sub-aperture formed in the same run (a ratio,
since these machines are noisy). Writes the ``ring_tiles`` section of benchmarks/results/imaging.json (the
rest of that file is benchmarks/imaging.py's).

Each tile of the default layout (one azimuth per ring position) is flown as the simulator flies it: its pass on
the default rings, its bearing-rate presum steered to its centre (haps_sim.echo), synthesised in its own frame
with noise and clutter, handed to ground_station.ring_tiles.RingTileFormer as the ground station gets it, and
formed; the CSAR reference is one 10 deg sub-aperture of the 9-target scene through ImageFormer's PFA.

    python benchmarks/ring_tiles.py  ->  benchmarks/results/imaging.json ["ring_tiles"]
"""

from __future__ import annotations

import dataclasses
import json
import math
import platform
import time
from pathlib import Path

import numpy as np
from ground_station.config import config_from_parameters, default_node_parameters, default_scene
from ground_station.grid import ImageGrid
from ground_station.pfa import form_pfa
from ground_station.rangecomp import phase_history
from ground_station.ring_tiles import RingTileFormer
from haps_model import coverage, geometry
from haps_model.jsonio import read_json, write_json
from haps_model.params import load_params
from haps_model.scene import scene_from_parameters
from haps_model.schedule import least_powers
from haps_sim.echo import EchoSynthesizer
from haps_sim.echo_stream import tile_pass_times_s, tile_presum_factor
from haps_sim.synthetic import Circle, arc_blocks, merge_blocks

RESULTS = Path(__file__).resolve().parent / "results" / "imaging.json"
ALTITUDES_M = np.array([20000.0, 26187.6, 32000.0])  # the default plan's rings (N* = 152)
SLOTS = 152
CHUNK = 256


def tile_blocks(radar, tile, x_m: float, z_m: float, revolution_s: float, power_w: float) -> tuple[list, float, int]:
    """The tile's gate over its pass as the simulator streams it: (blocks, synthesis s, presum)."""
    syn = EchoSynthesizer(radar, tile.scene, seed=5 + tile.gate, steer_presum=True)
    omega = 2.0 * math.pi / revolution_s
    (a, b), *_ = coverage.ring_pass_intervals_s(radar, x_m, z_m, 0.0, revolution_s, tile.centre_m)
    samples = np.linspace(a, b, 65)
    apc, vel, _ = geometry.circle_motion(x_m, z_m, omega, samples)
    presum = tile_presum_factor(syn, apc, vel, tile.centre_m)
    times = tile_pass_times_s(a, b, 0.0, radar.prf_hz, presum)
    blocks, start = [], time.perf_counter()
    for first in range(0, times.size, CHUNK):
        t = times[first : first + CHUNK]
        pos, vel, acc = geometry.circle_motion(x_m, z_m, omega, t)
        aim = coverage.boresight_aim_m(radar, pos)
        local = syn.synthesize(
            t, pos - tile.centre_m, power_w, presum, velocity_mps=vel, acceleration_mps2=acc, aim_m=aim - tile.centre_m
        )
        blocks.append(dataclasses.replace(local, apc_m=pos, gate=tile.gate, reference_m=tile.centre_m, aim_m=aim))
    return blocks, time.perf_counter() - start, presum


def csar_subaperture_s(params, power_w: float, revolution_s: float) -> float:
    """One 10 deg CSAR sub-aperture at the default map grid (1024 x 0.25 m): range compression + PFA."""
    radar = params.radar
    scene = scene_from_parameters(default_scene())
    circle = Circle.csar(params, float(ALTITUDES_M[0]), revolution_s)
    syn = EchoSynthesizer(radar, scene, seed=11)
    block = merge_blocks(arc_blocks(syn, circle, 44.0, 12.0, power_w, noise=True))
    band = (
        radar.carrier_frequency_hz - radar.pulse_bandwidth_hz / 2,
        radar.carrier_frequency_hz + radar.pulse_bandwidth_hz / 2,
    )
    grid = ImageGrid(1024, 0.25)

    def form() -> None:
        ph = phase_history(
            radar, block.iq.astype(complex), block.range_start_m, block.apc_m, block.t_s, block.sample_rate_hz
        )
        form_pfa(ph, grid, math.radians(5.0), band, "rect", 8, centre_azimuth_rad=math.radians(50.0))

    form()  # warm-up
    runs = []
    for _ in range(3):
        start = time.perf_counter()
        form()
        runs.append(time.perf_counter() - start)
    return float(np.median(runs))


def main() -> None:
    params = load_params()
    radar = params.radar
    revolution = SLOTS * params.mission.slot_duration_s
    powers = np.asarray(least_powers(params, list(ALTITUDES_M), SLOTS)["p_rad_w"], dtype=float)  # per slot
    config = config_from_parameters(default_node_parameters()).ring_tiles  # the station's, from its parameters
    layout = coverage.coverage_scene_from_parameters(default_scene(), radar, ALTITUDES_M)
    radii = geometry.ring_radii_m(radar, ALTITUDES_M)
    rows, seen = [], set()
    csar_s = csar_subaperture_s(params, float(powers[0]), revolution)
    for tile in layout.tiles:
        if (tile.ring, tile.position) in seen:
            continue
        seen.add((tile.ring, tile.position))
        blocks, synth_s, presum = tile_blocks(
            radar,
            tile,
            float(radii[tile.ring]),
            float(ALTITUDES_M[tile.ring]),
            revolution,
            float(powers[tile.ring * SLOTS]),
        )
        former = RingTileFormer(radar, default_scene(), config)
        start = time.perf_counter()
        for block in blocks:
            former.ingest(block)
        result = former.form(tile.gate)
        wall = time.perf_counter() - start
        summary = result.summary()
        rows.append(
            {
                "tile": f"ring {tile.ring + 1} {tile.position}",
                "gate": tile.gate,
                "presum": presum,
                "pulses_received": int(sum(b.num_pulses for b in blocks)),
                "synthesis_s": synth_s,
                "formation_s": wall,
                "formation_over_csar_subaperture": wall / csar_s,
                "passed": result.passed,
                "arc_deg": (summary.get("arc") or {}).get("bearing_extent_deg"),
                "theory_m": {k: (summary.get("theory") or {}).get(k) for k in ("width_range_m", "width_cross_m")},
            }
        )
        print(json.dumps(rows[-1]))
    document = read_json(RESULTS) if RESULTS.exists() else {}
    document["ring_tiles"] = {
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "geometry": {
            "altitudes_m": ALTITUDES_M.tolist(),
            "revolution_s": revolution,
            "radar_power_w": powers[::SLOTS].tolist(),
        },
        "csar_subaperture_s": csar_s,
        "formation_s_per_tile": {
            "mean": float(np.mean([r["formation_s"] for r in rows])),
            "max": max(r["formation_s"] for r in rows),
        },
        "tiles": rows,
        "note": "formation_s: ingest of every block of the pass + RingTileFormer.form (arc, compensation, ground "
        "presum, PFA, isolation, quality); csar_subaperture_s: range compression + PFA of one 10 deg CSAR "
        "sub-aperture at 1024 x 0.25 m, median of 3 in the same run",
    }
    write_json(RESULTS, document, indent=2)


if __name__ == "__main__":
    main()
