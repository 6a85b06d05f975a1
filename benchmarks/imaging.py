"""PFA against backprojection on identical data and the same 1024 x 1024 map grid, side by side in one run.

Writes benchmarks/results/imaging.json: wall times (pfa_s, bp_s, speedup = bp_s / pfa_s), pixels per second,
peak traced memory of each, the quality metrics of both images against the docs/imaging.md thresholds, and the
wall time to synthesise the echoes of a whole CSAR sweep. The ``coherent`` section: the whole-scene
coherent full-circle image (``coherent_s``: 36 sector PFA images, their k-space sum and the inverse FFT on
the fine grid), backprojection chips at 4 mm around the centre and a corner target of the same data
(``bp_chip_s``), both rates per pixel-pulse and their ratio (``coherent_vs_bp_pixel_rate``), the measured
J0 width and PSLR of every target and the normalised difference energy against the chips.

    python benchmarks/imaging.py [--size 1024] [--spacing 0.25] [--skip-sweep] [--skip-coherent]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
import tracemalloc
from pathlib import Path

import numpy as np
from ground_station import coherent, quality
from ground_station.backprojection import backproject, support_weights
from ground_station.config import default_scene
from ground_station.grid import ImageGrid
from ground_station.pfa import form_pfa
from ground_station.rangecomp import PhaseHistory, phase_history
from haps_model import load_params
from haps_model.jsonio import write_json
from haps_model.scene import scene_from_parameters
from haps_model.schedule import least_powers
from haps_sim.echo import EchoSynthesizer
from haps_sim.synthetic import Circle, arc_blocks, merge_blocks

ALTITUDE_M, SLOTS, CENTRE_DEG, ARC_DEG = 20000.0, 130, 35.0, 10.0
GUARD_PULSES, CHIP_PX, CHIP_SPACING_M = 32, 64, 0.004
CENTRE_TARGET, CORNER_TARGET = 4, 0  # indices in the default lattice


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


def coherent_benchmark(radar, scene, syn, circle, power, presum, grid) -> dict:
    """The whole-scene coherent image of a full circle against backprojection chips (module docstring)."""
    arc = math.radians(ARC_DEG)
    step = circle.rate_rad_s * presum / radar.prf_hz
    margin_deg = math.degrees(2 * GUARD_PULSES * step)  # guards for the first and last sub-aperture
    blocks = arc_blocks(syn, circle, -margin_deg, 360.0 + 2 * margin_deg, power, 512, noise=True)
    block = merge_blocks(blocks)
    del blocks
    ph = phase_history(radar, block.iq, block.range_start_m, block.apc_m, block.t_s, block.sample_rate_hz)
    del block
    azimuth = np.unwrap(np.arctan2(ph.apc_m[:, 1], ph.apc_m[:, 0]))
    band = coherent.in_band_edges(ph.freq_hz, radar.carrier_frequency_hz, radar.pulse_bandwidth_hz)
    sin_theta = float(np.mean(np.hypot(ph.apc_m[:, 0], ph.apc_m[:, 1]) / np.linalg.norm(ph.apc_m, axis=-1)))
    theory = coherent.CoherentTheory.from_band(band, sin_theta)
    cgrid = coherent.CoherentGrid.for_band(grid, theory.k_outer_rad_m)
    start, start_cpu = time.perf_counter(), time.process_time()
    accumulator = coherent.CoherentAccumulator(cgrid, band, arc / 2.0, sin_theta)
    sector_s = []
    for j in range(int(round(360.0 / ARC_DEG))):
        rows = (azimuth >= j * arc - GUARD_PULSES * step) & (azimuth <= (j + 1) * arc + GUARD_PULSES * step)
        part = PhaseHistory(ph.freq_hz, ph.data[rows], ph.apc_m[rows], ph.t_s[rows])
        t0 = time.perf_counter()
        accumulator.add(coherent.form_sector_image(part, grid, j, (j + 0.5) * arc, arc / 2.0, band))
        sector_s.append(time.perf_counter() - t0)
    image, ifft_s = timed(accumulator.image)
    coherent_s, coherent_cpu_s = time.perf_counter() - start, time.process_time() - start_cpu
    display_s = timed(coherent.display_magnitude, image, cgrid.factor)[1] + ifft_s
    circle_rows = (azimuth >= 0.0) & (azimuth < 2.0 * math.pi)
    full = PhaseHistory(ph.freq_hz, ph.data[circle_rows], ph.apc_m[circle_rows], ph.t_s[circle_rows])
    del ph
    weights = coherent.bp_weights(full, radar.carrier_frequency_hz, radar.pulse_bandwidth_hz)
    targets = [coherent.measure_target(image, cgrid.fine, p, theory, i) for i, p in enumerate(scene.positions_m)]
    chips, chip_times, chip_cpu = {}, [], []
    axis = (np.arange(CHIP_PX) - (CHIP_PX - 1) / 2.0) * CHIP_SPACING_M
    for name, index in (("centre", CENTRE_TARGET), ("corner", CORNER_TARGET)):
        east, north = scene.positions_m[index, :2]
        e, n = np.meshgrid(east + axis, north + axis[::-1])
        cpu0 = time.process_time()
        reference, bp_s = timed(backproject, full, e, n, weights)
        chip_cpu.append(time.process_time() - cpu0)
        chip_times.append(bp_s)
        ours = coherent.interpolate(image, cgrid.fine, east + axis, north + axis[::-1])
        chips[name] = {
            "target": index,
            "bp_s": bp_s,
            "normalised_difference_db": coherent.normalised_difference_db(ours, reference),
            "peak_ratio_db": float(20.0 * np.log10(np.abs(ours).max() / np.abs(reference).max())),
        }
    pulses = int(full.num_pulses)
    coherent_rate = cgrid.fine.size_px**2 * pulses / coherent_s
    bp_rate = CHIP_PX**2 * pulses / float(np.mean(chip_times))
    cpu_ratio = (cgrid.fine.size_px**2 / coherent_cpu_s) / (CHIP_PX**2 / float(np.mean(chip_cpu)))
    widths = [w for t in targets for w in (t.width_east_m, t.width_north_m)]
    return {
        "pulses": pulses,
        "fine_grid": {"size_px": cgrid.fine.size_px, "pixel_spacing_m": cgrid.fine.spacing_m, "factor": cgrid.factor},
        "theory": theory.__dict__,
        "coherent_s": coherent_s,
        "sector_s_median": float(np.median(sector_s)),
        "final_ifft_s": ifft_s,
        "display_update_s": display_s,
        "bp_chip_s": float(np.mean(chip_times)),
        "bp_chip": {"size_px": CHIP_PX, "pixel_spacing_m": CHIP_SPACING_M},
        "coherent_pixel_pulses_per_s": coherent_rate,
        "bp_pixel_pulses_per_s": bp_rate,
        "coherent_vs_bp_pixel_rate": coherent_rate / bp_rate,
        "coherent_cpu_s": coherent_cpu_s,
        "bp_chip_cpu_s": float(np.mean(chip_cpu)),
        "coherent_vs_bp_pixel_rate_cpu": cpu_ratio,
        "load_average_1min": os.getloadavg()[0],
        "timing_note": "wall times on a shared 2-core machine; the *_cpu_s (process CPU, all threads) are less "
        "sensitive to other load",
        "phase_residual_rad": accumulator.phase_residual_rad,
        "j0_width_m": {"min": min(widths), "max": max(widths)},
        "pslr_db": {"min": min(t.pslr_db for t in targets), "max": max(t.pslr_db for t in targets)},
        "max_position_error_m": max(t.error_m for t in targets),
        "targets": [t.as_dict() for t in targets],
        "all_pass": all(all(t.checks.values()) for t in targets),
        "vs_bp": chips,
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--spacing", type=float, default=0.25)
    parser.add_argument("--skip-sweep", action="store_true", help="skip the full-sweep echo synthesis timing")
    parser.add_argument("--skip-coherent", action="store_true", help="skip the coherent full-circle image")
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
    if not args.skip_coherent:
        result["coherent"] = coherent_benchmark(radar, scene, syn, circle, power, presum, grid)
        for key in ("coherent_s", "bp_chip_s", "coherent_vs_bp_pixel_rate"):
            result[key] = result["coherent"][key]
        result["coherent_j0_width_m"] = result["coherent"]["j0_width_m"]
        result["coherent_pslr_db"] = result["coherent"]["pslr_db"]
        print(json.dumps({k: v for k, v in result["coherent"].items() if k not in ("targets", "theory")}, indent=2))
    out = Path(__file__).resolve().parent / "results" / "imaging.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    write_json(out, result, indent=2)
    print(json.dumps({k: result[k] for k in ("pfa_s", "bp_s", "speedup", "echo_sweep_s") if k in result}, indent=2))
    print(
        "PFA pass:", result["quality_pfa"]["pass"], " BP pass:", result["quality_bp"]["pass"], " agreement:", agreement
    )


if __name__ == "__main__":
    main()
