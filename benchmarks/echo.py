"""Echo synthesis benchmark -> benchmarks/results/echo.json (ROS-free, one process, one core).

The same 10 deg CSAR arc at 20 km (the default presum, blocks of 64 pulses as the simulator sends them)
synthesised, in one run and interleaved (median of 3): point targets only; plus band-limited noise; plus
clutter (the default clutter parameters, enabled). Ratios to the point-target-only time are what matter
(the machine is shared); ``sweep_s`` extrapolates each to the whole sweep of about 32,000 pulses.

Run: ``. scripts/bootstrap.sh && OMP_NUM_THREADS=1 python benchmarks/echo.py``
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np
from haps_model import load_params
from haps_model.jsonio import write_json
from haps_model.params import load_document, ros_parameters
from haps_model.scene import ClutterSpec, scene_from_parameters
from haps_sim.echo import EchoSynthesizer
from haps_sim.synthetic import Circle, arc_blocks

RESULTS = Path(__file__).resolve().parent / "results" / "echo.json"
ALTITUDE_M, REVOLUTION_S, ARC_DEG, POWER_W = 20000.0, 2600.0, 10.0, 1.38


def main() -> None:
    params = load_params()
    section = dict(ros_parameters(load_document())["scene"])
    points = scene_from_parameters(section)
    clutter = dataclasses.replace(
        points,
        clutter=ClutterSpec(int(section["clutter_seed"]), section["clutter_cell_m"], section["clutter_diameter_m"]),
    )
    circle = Circle.csar(params, ALTITUDE_M, REVOLUTION_S)
    cases = {
        "points": (EchoSynthesizer(params.radar, points), False),
        "points_noise": (EchoSynthesizer(params.radar, points), True),
        "points_noise_clutter": (EchoSynthesizer(params.radar, clutter), True),
    }
    times: dict[str, list[float]] = {name: [] for name in cases}
    pulses = 0
    for _ in range(3):
        for name, (syn, noise) in cases.items():
            start = time.perf_counter()
            blocks = arc_blocks(syn, circle, 30.0, ARC_DEG, POWER_W, pulses_per_block=64, noise=noise)
            times[name].append(time.perf_counter() - start)
            pulses = sum(b.num_pulses for b in blocks)
    median = {name: float(np.median(values)) for name, values in times.items()}
    noise = _noise_filter_cost(cases["points_noise"][0], pulses)
    per_sweep = 360.0 / ARC_DEG
    result = {
        "arc_deg": ARC_DEG,
        "pulses": pulses,
        "clutter_cells": cases["points_noise_clutter"][0].clutter_field.num_cells,  # type: ignore[union-attr]
        "median_s": median,
        "runs_s": times,
        "sweep_s": {name: value * per_sweep for name, value in median.items()},
        "ratio_to_points": {name: value / median["points"] for name, value in median.items()},
        "clutter_s_per_pulse": (median["points_noise_clutter"] - median["points_noise"]) / pulses,
        "noise": noise,
        "direct_clutter_sum_s_per_64_pulses": _direct_sum_cost(cases["points_noise_clutter"][0], circle),
    }
    write_json(RESULTS, result, indent=2)
    print(
        f"{pulses} pulses: points {median['points']:.2f} s, +noise {median['points_noise']:.2f} s, "
        f"+clutter {median['points_noise_clutter']:.2f} s "
        f"(sweep {result['sweep_s']['points_noise_clutter']:.1f} s); noise filter x{noise['filtered_to_white']:.2f}"
    )


def _noise_filter_cost(syn: EchoSynthesizer, pulses: int) -> dict[str, float]:
    """Band-limited noise (draw + FFT filter) against the white draw alone, same shape, median of 5."""
    shape = (pulses, syn.n_samples())
    t = np.array([0.0])
    white, filtered = [], []
    for _ in range(5):
        start = time.perf_counter()
        rng = np.random.default_rng(0)
        _ = rng.standard_normal(shape) + 1j * rng.standard_normal(shape)
        white.append(time.perf_counter() - start)
        start = time.perf_counter()
        syn.receiver_noise(t, shape, 1.0)
        filtered.append(time.perf_counter() - start)
    w, f = float(np.median(white)), float(np.median(filtered))
    return {"white_s": w, "filtered_s": f, "filtered_to_white": f / w}


def _direct_sum_cost(syn: EchoSynthesizer, circle: Circle) -> float:
    """What the per-scatterer alternative costs: exact range and carrier phase of every cell for 64 pulses
    (the least any direct synthesis must do, before placing the chirps), median of 3."""
    field = syn.clutter_field
    assert field is not None
    apc = circle.state(np.linspace(0.0, 5.0, 64))[0]
    cells = np.concatenate([field.positions_m, np.zeros((field.num_cells, 1))], axis=1)
    values = []
    for _ in range(3):
        start = time.perf_counter()
        slant = np.linalg.norm(apc[:, None, :] - cells[None, :, :], axis=-1)
        _ = np.exp(-4j * math.pi * slant / syn.radar.wavelength_m)
        values.append(time.perf_counter() - start)
    return float(np.median(values))


if __name__ == "__main__":
    main()
