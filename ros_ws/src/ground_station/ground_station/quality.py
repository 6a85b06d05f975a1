"""Point-target image quality against theory (ROS-free): positions, -3 dB widths, PSLR, ISLR, levels.

A sub-aperture image is measured along its own range (u, toward the platform) and cross-range (v) axes
through the interpolated peak of each known target; the theory is the docs/imaging.md table evaluated for the
actual geometry (incidence, arc) and, for the thresholds, for the processed k-space rectangle (whose range
extent is a few per cent below B because the rectangle is inscribed in the annular sector).
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from haps_model.params import SPEED_OF_LIGHT_MPS
from numpy.typing import NDArray
from scipy import ndimage

from .grid import ImageGrid, KSupport, window_samples

C = SPEED_OF_LIGHT_MPS
TABLE = {  # docs/imaging.md, "Theory vs measured"
    "rect": {"pslr_db": -13.26, "islr_db": -9.70},
    "taylor": {"pslr_db": -35.2, "islr_db": -27.2},
}
THRESHOLDS: dict[str, Any] = {
    "peak_error_cells": 0.1,
    "width_rel": 0.05,
    "pslr_db": {"rect": -12.5, "taylor": -32.0},
    "islr_db": {"rect": -9.0},
    "level_spread_db": 0.5,
}
ISLR_HALF_WINDOW_CELLS = 10.0


@functools.lru_cache(maxsize=8)
def window_broadening(window: str, samples: int = 512) -> float:
    """-3 dB width of the window's transform relative to the rectangular (0.886) width."""
    w = window_samples(window, samples)
    spectrum = np.abs(np.fft.fft(w, 64 * samples)) ** 2
    spectrum /= spectrum[0]
    first = int(np.argmax(spectrum < 0.5))
    x0, x1 = first - 1, first  # linear interpolation of the half-power crossing
    cross = x0 + (spectrum[x0] - 0.5) / (spectrum[x0] - spectrum[x1])
    return float(2.0 * cross / 64.0 / 0.886)


@dataclass(frozen=True)
class SubapertureTheory:
    """Theoretical PSF parameters for one sub-aperture."""

    window: str
    azimuth_rad: float
    width_range_m: float  # processed rectangle: 0.886 2 pi / (Nu dk) x window factor
    width_cross_m: float
    table_width_range_m: float  # docs/imaging.md formulas with the actual theta and arc
    table_width_cross_m: float
    pslr_db: float
    islr_db: float

    @classmethod
    def from_support(
        cls, support: KSupport, sin_theta: float, arc_rad: float, bandwidth_hz: float, wavelength_m: float
    ) -> SubapertureTheory:
        factor = window_broadening(support.window)
        return cls(
            window=support.window,
            azimuth_rad=support.azimuth_rad,
            width_range_m=0.886 * 2.0 * math.pi / support.extent_u * factor,
            width_cross_m=0.886 * 2.0 * math.pi / support.extent_v * factor,
            table_width_range_m=0.886 * C / (2.0 * bandwidth_hz * sin_theta) * factor,
            table_width_cross_m=0.886 * wavelength_m / (4.0 * sin_theta * math.sin(arc_rad / 2.0)) * factor,
            pslr_db=TABLE[support.window]["pslr_db"],
            islr_db=TABLE[support.window]["islr_db"],
        )


@dataclass
class TargetQuality:
    index: int
    true_east_m: float
    true_north_m: float
    peak_east_m: float
    peak_north_m: float
    error_range_cells: float
    error_cross_cells: float
    width_range_m: float
    width_cross_m: float
    pslr_range_db: float
    pslr_cross_db: float
    islr_range_db: float
    islr_cross_db: float
    peak_db: float
    level_corrected_db: float = 0.0
    checks: dict[str, bool] = field(default_factory=dict)


class SplineImage:
    """Cubic-spline evaluation of a complex map-grid image (demodulated by ``carrier`` if given)."""

    def __init__(self, image: NDArray, grid: ImageGrid, carrier: NDArray | None = None):
        self.grid = grid
        data = np.asarray(image, dtype=complex)
        if carrier is not None:
            east, north = grid.east_north()
            data = data * np.exp(-1j * (carrier[0] * east + carrier[1] * north))
        self.real = ndimage.spline_filter(data.real, order=3)
        self.imag = ndimage.spline_filter(data.imag, order=3)

    def __call__(self, east: NDArray, north: NDArray) -> NDArray:
        row, col = self.grid.to_index(east, north)
        coords = [np.ravel(row), np.ravel(col)]
        re = ndimage.map_coordinates(self.real, coords, order=3, prefilter=False, mode="constant")
        im = ndimage.map_coordinates(self.imag, coords, order=3, prefilter=False, mode="constant")
        return (re + 1j * im).reshape(np.shape(east))


def _axes(azimuth_rad: float) -> tuple[NDArray, NDArray]:
    u = np.array([math.cos(azimuth_rad), math.sin(azimuth_rad)])
    return u, np.array([-u[1], u[0]])


def find_peak(
    spline: SplineImage, start: NDArray, u_hat: NDArray, v_hat: NDArray, cell_u: float, cell_v: float
) -> NDArray:
    """Interpolated peak within +-1.5 cells of ``start`` (two refinement passes on the spline)."""
    centre = np.asarray(start, dtype=float)
    for half, count in ((1.5, 31), (0.1, 41), (0.005, 41)):
        a = np.linspace(-half, half, count)
        au, av = np.meshgrid(a * cell_u, a * cell_v, indexing="ij")
        east = centre[0] + au * u_hat[0] + av * v_hat[0]
        north = centre[1] + au * u_hat[1] + av * v_hat[1]
        k = np.unravel_index(np.argmax(np.abs(spline(east, north))), au.shape)
        centre = np.array([east[k], north[k]])
    return centre


def cut_metrics(values: NDArray, offsets_cells: NDArray, cell_m: float) -> tuple[float, float, float]:
    """(-3 dB width m, PSLR dB, ISLR dB) of a 1-D cut through the peak (offsets in cells, 0 = peak)."""
    power = np.abs(values) ** 2
    peak = int(np.argmin(np.abs(offsets_cells)))
    power = power / power[peak]
    step = float(offsets_cells[1] - offsets_cells[0]) * cell_m

    def crossing(direction: int) -> float:
        i = peak
        while 0 < i < power.size - 1 and power[i + direction] >= 0.5:
            i += direction
        j = i + direction
        return (i + direction * (power[i] - 0.5) / (power[i] - power[j])) if power[i] != power[j] else float(i)

    width = abs(crossing(1) - crossing(-1)) * step
    amplitude = np.sqrt(power)

    def null(direction: int) -> int:
        i = peak
        while 0 < i < power.size - 1 and amplitude[i + direction] <= amplitude[i]:
            i += direction
        return i

    left, right = null(-1), null(1)
    mainlobe = np.zeros(power.size, dtype=bool)
    mainlobe[left : right + 1] = True
    window = np.abs(offsets_cells) <= ISLR_HALF_WINDOW_CELLS
    side = ~mainlobe & window
    pslr = 10.0 * math.log10(max(float(np.max(power[side])) if side.any() else 1e-30, 1e-30))
    islr = 10.0 * math.log10(max(float(np.sum(power[side])), 1e-30) / float(np.sum(power[mainlobe])))
    return width, pslr, islr


def measure_targets(
    image: NDArray,
    grid: ImageGrid,
    targets_en: NDArray,
    theory: SubapertureTheory,
    carrier: NDArray | None = None,
    expected_level_db: NDArray | None = None,
) -> list[TargetQuality]:
    """Quality of every known target of a sub-aperture image (map grid, complex)."""
    spline = SplineImage(image, grid, carrier)
    u_hat, v_hat = _axes(theory.azimuth_rad)
    cu, cv = theory.width_range_m, theory.width_cross_m
    offsets = np.arange(-12.0, 12.0 + 1e-9, 1.0 / 32.0)
    results = []
    for i, target in enumerate(np.asarray(targets_en, dtype=float)[:, :2]):
        peak = find_peak(spline, target, u_hat, v_hat, cu, cv)
        error = peak - target
        cut_u = spline(peak[0] + offsets * cu * u_hat[0], peak[1] + offsets * cu * u_hat[1])
        cut_v = spline(peak[0] + offsets * cv * v_hat[0], peak[1] + offsets * cv * v_hat[1])
        wu, pu, iu = cut_metrics(cut_u, offsets, cu)
        wv, pv, iv = cut_metrics(cut_v, offsets, cv)
        level = 20.0 * math.log10(max(float(np.abs(spline(peak[0:1], peak[1:2]))[0]), 1e-300))
        results.append(
            TargetQuality(
                index=i,
                true_east_m=float(target[0]),
                true_north_m=float(target[1]),
                peak_east_m=float(peak[0]),
                peak_north_m=float(peak[1]),
                error_range_cells=float(error @ u_hat) / cu,
                error_cross_cells=float(error @ v_hat) / cv,
                width_range_m=wu,
                width_cross_m=wv,
                pslr_range_db=pu,
                pslr_cross_db=pv,
                islr_range_db=iu,
                islr_cross_db=iv,
                peak_db=level,
                level_corrected_db=level - (0.0 if expected_level_db is None else float(expected_level_db[i])),
            )
        )
    apply_checks(results, theory)
    return results


def apply_checks(results: list[TargetQuality], theory: SubapertureTheory) -> None:
    """Fill ``checks`` of every target with the docs/imaging.md thresholds."""
    levels = np.array([r.level_corrected_db for r in results])
    spread_ok = bool(levels.max() - levels.min() <= THRESHOLDS["level_spread_db"]) if levels.size else True
    pslr_max = THRESHOLDS["pslr_db"][theory.window]
    islr_max = THRESHOLDS["islr_db"].get(theory.window)
    for r in results:
        r.checks = {
            "position": abs(r.error_range_cells) <= THRESHOLDS["peak_error_cells"]
            and abs(r.error_cross_cells) <= THRESHOLDS["peak_error_cells"],
            "width_range": bool(abs(r.width_range_m / theory.width_range_m - 1.0) <= THRESHOLDS["width_rel"]),
            "width_cross": bool(abs(r.width_cross_m / theory.width_cross_m - 1.0) <= THRESHOLDS["width_rel"]),
            "pslr": max(r.pslr_range_db, r.pslr_cross_db) <= pslr_max,
            "islr": True if islr_max is None else max(r.islr_range_db, r.islr_cross_db) <= islr_max,
            "level_spread": spread_ok,
        }


def all_pass(results: list[TargetQuality]) -> bool:
    return bool(results) and all(all(r.checks.values()) for r in results)


def summary(results: list[TargetQuality], theory: SubapertureTheory | None = None) -> dict:
    """JSON-ready dict: per-target metrics, theory, pass/fail."""
    levels = [r.level_corrected_db for r in results]
    out = {
        "targets": [asdict(r) for r in results],
        "pass": all_pass(results),
        "level_spread_db": (max(levels) - min(levels)) if levels else None,
    }
    if theory is not None:
        out["theory"] = asdict(theory)
    return out


# ------------------------------------------------------------------ combined (non-coherent) image
def theoretical_combined_psf(supports: list[KSupport], east: NDArray, north: NDArray) -> NDArray:
    """Mean over sub-apertures of |h_j|^2, h_j the exact PSF of support j (window included), peak 1."""
    total = np.zeros(np.shape(east))
    for s in supports:
        u_hat, v_hat = _axes(s.azimuth_rad)
        u = east * u_hat[0] + north * u_hat[1]
        v = east * v_hat[0] + north * v_hat[1]
        wu, wv = s.weights()
        hu = np.exp(-1j * np.multiply.outer(u, s.ku - s.ku.mean())) @ wu / wu.sum()
        hv = np.exp(-1j * np.multiply.outer(v, s.kv - s.kv.mean())) @ wv / wv.sum()
        total += np.abs(hu * hv) ** 2
    return total / len(supports)


def measure_combined(magnitude: NDArray, grid: ImageGrid, targets_en: NDArray, supports: list[KSupport]) -> dict:
    """Peak position and -3 dB widths (east, north) of a non-coherent image next to its theoretical PSF."""
    offsets = np.linspace(-4.0, 4.0, 801)
    east_axis = np.array([1.0, 0.0])
    theory_e = theoretical_combined_psf(supports, offsets, np.zeros_like(offsets))
    theory_n = theoretical_combined_psf(supports, np.zeros_like(offsets), offsets)
    width_e = _half_power_width(theory_e, offsets)
    width_n = _half_power_width(theory_n, offsets)
    spline = SplineImage(np.asarray(magnitude, dtype=float) ** 2, grid)
    rows = []
    for i, target in enumerate(np.asarray(targets_en, dtype=float)[:, :2]):
        peak = find_peak(spline, target, east_axis, np.array([0.0, 1.0]), width_e, width_n)
        cut_e = np.real(spline(peak[0] + offsets, np.full_like(offsets, peak[1])))
        cut_n = np.real(spline(np.full_like(offsets, peak[0]), peak[1] + offsets))
        rows.append(
            {
                "index": i,
                "error_east_m": float(peak[0] - target[0]),
                "error_north_m": float(peak[1] - target[1]),
                "width_east_m": _half_power_width(cut_e, offsets),
                "width_north_m": _half_power_width(cut_n, offsets),
                "peak_db": 10.0 * math.log10(max(float(np.real(spline(peak[:1], peak[1:]))[0]), 1e-300)),
            }
        )
    return {"theory_width_east_m": width_e, "theory_width_north_m": width_n, "targets": rows}


def _half_power_width(power: NDArray, offsets: NDArray) -> float:
    power = power / power[np.argmin(np.abs(offsets))]
    above = np.flatnonzero(power >= 0.5)
    if above.size == 0:
        return float("nan")
    lo, hi = above[0], above[-1]
    left = (
        offsets[lo - 1] + (0.5 - power[lo - 1]) / (power[lo] - power[lo - 1]) * (offsets[lo] - offsets[lo - 1])
        if lo > 0
        else offsets[0]
    )
    right = (
        offsets[hi] + (power[hi] - 0.5) / (power[hi] - power[hi + 1]) * (offsets[hi + 1] - offsets[hi])
        if hi < power.size - 1
        else offsets[-1]
    )
    return float(right - left)


# ------------------------------------------------------------------ outputs
def write_png(
    path: str | Path,
    magnitude: NDArray,
    grid: ImageGrid,
    targets_en: NDArray,
    title: str,
    dynamic_range_db: float = 50.0,
) -> None:
    """Image in dB (north up, east right) with target markers and labels (matplotlib Agg)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    db = 20.0 * np.log10(np.maximum(np.abs(magnitude), 1e-300))
    top = float(np.max(db))
    half = grid.extent_m / 2.0
    fig, ax = plt.subplots(figsize=(7, 6), dpi=110)
    shown = ax.imshow(
        db, cmap="gray", vmin=top - dynamic_range_db, vmax=top, extent=(-half, half, -half, half), origin="upper"
    )
    for i, (e, n) in enumerate(np.asarray(targets_en)[:, :2]):
        ax.plot(e, n, marker="o", mfc="none", mec="tab:red", ms=10)
        ax.annotate(f"T{i}", (e, n), xytext=(6, 6), textcoords="offset points", color="tab:red", fontsize=8)
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_title(title)
    fig.colorbar(shown, ax=ax, label="dB")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
