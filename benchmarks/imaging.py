"""PFA against backprojection on identical data and the same 1024 x 1024 map grid, side by side in one run.

Writes benchmarks/results/imaging.json: wall times (pfa_s, bp_s, speedup = bp_s / pfa_s), pixels per second,
peak traced memory of each, the quality metrics of both images against the docs/imaging.md thresholds, and the
wall time to synthesise the echoes of a whole CSAR sweep.

    python benchmarks/imaging.py [--size 1024] [--spacing 0.25] [--skip-sweep]
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
import tracemalloc
from pathlib import Path

import numpy as np
from ground_station import quality
from ground_station.backprojection import backproject, support_weights
from ground_station.config import default_scene
from ground_station.grid import ImageGrid
from ground_station.pfa import form_pfa
from ground_station.rangecomp import phase_history
from haps_model import load_params
from haps_model.jsonio import write_json
from haps_model.scene import scene_from_parameters
from haps_model.schedule import least_powers
from haps_sim.echo import EchoSynthesizer
from haps_sim.synthetic import Circle, arc_blocks, merge_blocks

ALTITUDE_M, SLOTS, CENTRE_DEG, ARC_DEG = 20000.0, 130, 35.0, 10.0


def timed(function, *args, **kwargs):
    start = time.perf_counter()
    value = function(*args, **kwargs)
    return value, time.perf_counter() - start


def traced_peak_mb(function, *args, **kwargs) -> float:
    """Peak traced allocation of one call (separate from the timed runs: tracing slows allocation)."""
    tracemalloc.start()
    function(*args, **kwargs)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 2**20


def metrics(targets):
    return {
        "pass": quality.all_pass(targets),
        "targets": [
            {
                k: getattr(t, k)
                for k in (
                    "index",
                    "error_range_cells",
                    "error_cross_cells",
                    "width_range_m",
                    "width_cross_m",
                    "pslr_range_db",
                    "pslr_cross_db",
                    "islr_range_db",
                    "islr_cross_db",
                    "peak_db",
                    "level_corrected_db",
                    "checks",
                )
            }
            for t in targets
        ],
        "level_spread_db": float(np.ptp([t.level_corrected_db for t in targets])),
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--spacing", type=float, default=0.25)
    parser.add_argument("--skip-sweep", action="store_true", help="skip the full-sweep echo synthesis timing")
    args = parser.parse_args()
    params = load_params()
    radar = params.radar
    scene = scene_from_parameters(default_scene())
    revolution = SLOTS * params.mission.slot_duration_s
    circle = Circle.csar(params, ALTITUDE_M, revolution)
    power = float(least_powers(params, [ALTITUDE_M] * params.mission.num_sweeps, SLOTS)["p_rad_w"][0])
    syn = EchoSynthesizer(radar, scene, seed=11)
    presum = syn.presum_factor(circle.radius_m, circle.altitude_m, revolution)

    blocks = arc_blocks(syn, circle, CENTRE_DEG - ARC_DEG / 2 - 1.0, ARC_DEG + 2.0, power, noise=True)
    block = merge_blocks(blocks)
    ph, rc_s = timed(
        phase_history,
        radar,
        block.iq.astype(complex),
        block.range_start_m,
        block.apc_m,
        block.t_s,
        block.sample_rate_hz,
    )
    grid = ImageGrid(args.size, args.spacing)
    band = (
        radar.carrier_frequency_hz - radar.pulse_bandwidth_hz / 2,
        radar.carrier_frequency_hz + radar.pulse_bandwidth_hz / 2,
    )
    pfa_args = (ph, grid, math.radians(ARC_DEG / 2), band, "rect", 8)
    pfa_kwargs = {"centre_azimuth_rad": math.radians(CENTRE_DEG)}
    form_pfa(*pfa_args, **pfa_kwargs)  # warm-up at full size (imports, FFT plans, page faults)
    pfa_runs = [timed(form_pfa, *pfa_args, **pfa_kwargs) for _ in range(3)]
    pfa = pfa_runs[-1][0]
    pfa_s = float(np.median([run[1] for run in pfa_runs]))
    weights = support_weights(ph, pfa.geometry, pfa.support)
    east, north = grid.east_north()
    bp, bp_s = timed(backproject, ph, east, north, weights)
    pfa_mem = traced_peak_mb(form_pfa, *pfa_args, **pfa_kwargs)
    strip = slice(0, 128)  # memory is bounded by the chunks: a strip shows the working set
    bp_strip_mem = traced_peak_mb(backproject, ph, east[strip], north[strip], weights)
    bp_mem = bp_strip_mem + (east.size * (16 + 24)) / 2**20  # + full-grid output and pixel coordinates

    theory = quality.SubapertureTheory.from_support(
        pfa.support,
        float(np.mean(pfa.geometry.sin_theta)),
        math.radians(ARC_DEG),
        radar.pulse_bandwidth_hz,
        radar.wavelength_m,
    )
    apc = ph.apc_m[ph.num_pulses // 2]
    slant = np.linalg.norm(scene.positions_m - apc, axis=-1)
    expected = -40.0 * np.log10(slant / slant.mean())
    q_pfa = quality.measure_targets(pfa.image, grid, scene.positions_m, theory, expected_level_db=expected)
    q_bp = quality.measure_targets(bp, grid, scene.positions_m, theory, pfa.support.carrier_map(), expected)
    agreement = {
        "max_peak_offset_range_cells": max(
            abs(
                (b.peak_east_m - a.peak_east_m) * math.cos(theory.azimuth_rad)
                + (b.peak_north_m - a.peak_north_m) * math.sin(theory.azimuth_rad)
            )
            / theory.width_range_m
            for a, b in zip(q_pfa, q_bp)
        ),
        "max_peak_offset_cross_cells": max(
            abs(
                -(b.peak_east_m - a.peak_east_m) * math.sin(theory.azimuth_rad)
                + (b.peak_north_m - a.peak_north_m) * math.cos(theory.azimuth_rad)
            )
            / theory.width_cross_m
            for a, b in zip(q_pfa, q_bp)
        ),
        "max_level_difference_db": max(abs(a.peak_db - b.peak_db) for a, b in zip(q_pfa, q_bp)),
    }
    pixels = grid.size_px**2
    result = {
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "geometry": {
            "altitude_m": ALTITUDE_M,
            "ring_radius_m": circle.radius_m,
            "revolution_s": revolution,
            "subaperture_centre_deg": CENTRE_DEG,
            "arc_deg": ARC_DEG,
            "radar_power_w": power,
            "presum": presum,
            "pulses": int(ph.num_pulses),
            "frequency_bins": int(ph.freq_hz.size),
            "noise": True,
        },
        "grid": {"size_px": grid.size_px, "pixel_spacing_m": grid.spacing_m},
        "range_compression_s": rc_s,
        "pfa_s": pfa_s,
        "pfa_runs_s": [run[1] for run in pfa_runs],
        "bp_s": bp_s,
        "speedup": bp_s / pfa_s,
        "pfa_pixels_per_s": pixels / pfa_s,
        "bp_pixels_per_s": pixels / bp_s,
        "bp_pixel_pulses_per_s": pixels * ph.num_pulses / bp_s,
        "pfa_peak_traced_mb": pfa_mem,
        "bp_peak_traced_mb": bp_mem,
        "bp_strip_peak_traced_mb": bp_strip_mem,
        "timing_note": "pfa_s: median of 3 runs after a full-size warm-up; bp_s: one run; no tracing while timed",
        "theory": theory.__dict__,
        "quality_pfa": metrics(q_pfa),
        "quality_bp": metrics(q_bp),
        "pfa_vs_bp": agreement,
    }
    if not args.skip_sweep:
        t = syn.pulse_times(0.0, revolution, presum)
        pos, vel, acc = circle.state(t)
        start = time.perf_counter()
        for first in range(0, t.size, 64):
            rows = slice(first, first + 64)
            syn.synthesize(t[rows], pos[rows], power, presum, velocity_mps=vel[rows], acceleration_mps2=acc[rows])
        result["echo_sweep_s"] = time.perf_counter() - start
        result["echo_sweep_pulses"] = int(t.size)
    out = Path(__file__).resolve().parent / "results" / "imaging.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out, result, indent=2)
    print(json.dumps({k: result[k] for k in ("pfa_s", "bp_s", "speedup", "echo_sweep_s") if k in result}, indent=2))
    print(
        "PFA pass:", result["quality_pfa"]["pass"], " BP pass:", result["quality_bp"]["pass"], " agreement:", agreement
    )


if __name__ == "__main__":
    main()
