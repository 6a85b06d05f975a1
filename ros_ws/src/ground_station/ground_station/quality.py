"""Point-target image quality against theory (ROS-free): positions, -3 dB widths, PSLR, ISLR, levels.

A sub-aperture image is measured along its own range (u, toward the platform) and cross-range (v) axes
through the interpolated peak of each known target; the theory is the docs/imaging.md table evaluated for the
actual geometry (incidence, arc) and, for the thresholds, for the processed k-space rectangle (whose range
extent is a few per cent below B because the rectangle is inscribed in the annular sector).

Thresholds depend on each target's measured peak-to-background ratio rho (background = noise + clutter,
measured in the same image): the strict docs/imaging.md tolerance (the processor's own error) plus the error the
background alone causes at the false-fail probability ``FALSE_FAIL`` per check (docs/imaging.md "Quality"):

* position: 0.1 + z c_pos / sqrt(rho) cells, c_pos = sqrt(<w^2 k^2> / <w^2>) / (sqrt(2) <w k^2> / <w>)
  (the linearised peak-finder error; for rect it is the Cramer-Rao bound 1 / (sqrt(2 rho) k_rms));
* -3 dB width: 0.05 + z c_w / sqrt(rho) (relative), c_w from the linearised half-power crossings;
* PSLR: ((sqrt(L) + sqrt(ln(M / a) / rho)) / (1 - sqrt(ln(1 / a) / rho)))^2, L the strict bound, M the
  independent background samples in the sidelobe windows of both cuts (a sidelobe phasor plus the largest
  background phasor, over the peak lowered by the background);
* ISLR: ((sqrt(I) + sqrt(g L_side / (E_main rho))) / (1 - sqrt(ln(1 / a) / rho)))^2, g the upper-a quantile
  of the background energy (chi-square over the window) relative to its mean.

A check whose relaxed threshold is no longer meaningful (``JUDGE_LIMITS``) is not judged (None) and says why;
a noise-free image (rho infinite) is held to the strict values.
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
from scipy import ndimage, stats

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
ISLR_HALF_WINDOW_CELLS = 10.0  # sidelobes measured to +-10 cells (the lattice spacing is >= 20 cells)
FALSE_FAIL = 1.0e-3  # probability that background alone fails one judged check of a correct target
JUDGE_LIMITS = {"position_cells": 0.5, "width_rel": 0.25, "pslr_db": -6.0, "islr_db": -3.0}
CHECK_NAMES = ("position", "width_range", "width_cross", "pslr", "islr", "level_spread")
SEARCH_CELLS = 1.5  # the peak is searched within +-1.5 cells of the true position
NOISE_FLAT_FRACTION = 0.45  # |u|, |v| <= this x grid extent: PFA noise flat within 0.1 dB (decimation folds beyond)
CLUTTER_GUARD_CELLS = 4.0  # range cells between the clutter disc edge and the regions measured either side
LEAKAGE_FRACTION = 0.05  # background pixels where the targets' sidelobe envelope exceeds this x background are left out
MIN_BACKGROUND_CELLS = 50.0  # independent resolution cells a background region needs to be measured
SIDELOBE_EXPLAINED = 2.0  # a floor at most this x the targets' sidelobe envelope is no background (noise-free)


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
class PsfConstants:
    """1-D properties of the window's PSF in cells of its -3 dB width (ideal, noise-free)."""

    null_cells: float  # first null (or minimum) of |h|
    main_energy: float  # integral of |h|^2 between the first nulls (peak 1, cells)
    tail_energy: float  # integral of |h|^2 beyond +-ISLR_HALF_WINDOW_CELLS
    pslr_db: float
    islr_db: float  # standard: all sidelobe energy over the main-lobe energy between the first nulls
    position_coefficient: float  # c_pos: std of the peak position = c_pos / sqrt(rho) cells
    width_coefficient: float  # c_w: relative std of the -3 dB width = c_w / sqrt(rho)
    samples_per_cell: float  # independent background samples per cell along a cut


@functools.lru_cache(maxsize=8)
def psf_constants(window: str, samples: int = 4096) -> PsfConstants:
    """Ideal PSF h(x) = sum w_m exp(j k_m x) / sum w and noise autocorrelation r(x) = sum w^2 exp(j k_m x) /
    sum w^2, with the k extent scaled so that the -3 dB width is one cell; constants of the docstring.
    Both by one zero-padded FFT (x step about 1/57 cell, period 4,600 cells: no aliasing within +-200)."""
    w = window_samples(window, samples)
    extent = 0.886 * 2.0 * math.pi * window_broadening(window)  # rad per cell
    k = (np.arange(samples) - (samples - 1) / 2.0) * extent / samples
    nfft = 1 << 18
    step = 2.0 * math.pi * samples / (nfft * extent)  # x spacing in cells
    count = int(200.0 / step)
    shift = np.exp(-1j * math.pi * (samples - 1) * np.arange(nfft) / nfft)  # centre the k samples on 0

    def transform(weights: NDArray) -> NDArray:
        values = np.real(np.fft.ifft(weights, nfft) * nfft * shift) / weights.sum()
        return np.concatenate([values[-count:], values[: count + 1]])

    h, r = transform(w), transform(w**2)
    x = np.arange(-count, count + 1) * step
    power = h**2
    dx = step
    centre = count
    right = centre
    while np.abs(h[right + 1]) <= np.abs(h[right]):
        right += 1
    null = float(x[right])
    main = float(np.sum(power[np.abs(x) <= null]) * dx)
    far = np.abs(x) > 190.0
    remainder = 2.0 * float(np.mean(power[far])) * float(x[-1])  # |h|^2 ~ c / x^2 beyond 200 cells: c / 200 per side
    total = float(np.sum(power) * dx) + remainder
    tail = float(np.sum(power[np.abs(x) > ISLR_HALF_WINDOW_CELLS]) * dx) + remainder
    pslr = 10.0 * math.log10(float(np.max(power[np.abs(x) > null])))
    islr = 10.0 * math.log10((total - main) / main)
    k_cells = k  # rad per cell
    c_pos = math.sqrt(np.sum(w**2 * k_cells**2) / np.sum(w**2)) / (math.sqrt(2.0) * np.sum(w * k_cells**2) / w.sum())
    half = float(np.interp(0.5, power[centre:right][::-1], x[centre:right][::-1]))  # +x of the half-power point
    slope = abs(float(np.interp(half, x, np.gradient(power, dx))))

    def corr(offset: float) -> float:
        return float(np.interp(offset, x, r))

    # width error = (dp(+x_h) + dp(-x_h)) / slope, dp(x) = 2 h Re eta(x) - 2 h^2 Re eta(0), Var(Re eta) = r / (2 rho)
    hh = math.sqrt(0.5)
    a, b = 2.0 * hh, -2.0 * 0.5
    variance = 0.5 * (2 * a * a + b * b * 4 + 2 * a * a * corr(2 * half) + 2 * 2 * a * (2 * b) * corr(half))
    c_w = math.sqrt(max(variance, 0.0)) / slope / (2.0 * half)
    return PsfConstants(
        null_cells=null,
        main_energy=main,
        tail_energy=tail,
        pslr_db=pslr,
        islr_db=islr,
        position_coefficient=float(c_pos),
        width_coefficient=float(c_w),
        samples_per_cell=extent / (2.0 * math.pi),
    )


@dataclass(frozen=True)
class Thresholds:
    """Tolerances for one target at peak-to-background ratio ``rho`` (linear; inf = noise-free)."""

    rho: float
    position_cells: float
    width_rel: float
    pslr_db: float | None  # None: not meaningful at this rho
    islr_db: float | None
    level_db: float  # +- perturbation of the peak level by the background

    @classmethod
    def at(cls, rho: float, window: str) -> Thresholds:
        psf = psf_constants(window)
        z = float(stats.norm.isf(FALSE_FAIL / 2.0))
        inv = 0.0 if not math.isfinite(rho) else 1.0 / max(rho, 1e-30)
        position = THRESHOLDS["peak_error_cells"] + z * psf.position_coefficient * math.sqrt(inv)
        width = THRESHOLDS["width_rel"] + z * psf.width_coefficient * math.sqrt(inv)
        peak_drop = 1.0 - math.sqrt(math.log(1.0 / FALSE_FAIL) * inv)
        side_cells = 2.0 * (ISLR_HALF_WINDOW_CELLS - psf.null_cells)  # per cut
        samples = 2.0 * side_cells * psf.samples_per_cell  # both cuts
        pslr = islr = None
        if peak_drop > 0.0:
            strict = 10.0 ** (THRESHOLDS["pslr_db"][window] / 10.0)
            bound = ((math.sqrt(strict) + math.sqrt(math.log(samples / FALSE_FAIL) * inv)) / peak_drop) ** 2
            pslr = 10.0 * math.log10(bound)
            if window in THRESHOLDS["islr_db"]:
                dof = 2.0 * side_cells * psf.samples_per_cell  # one cut, complex samples
                quantile = float(stats.chi2.isf(FALSE_FAIL, 2.0 * dof) / (2.0 * dof))
                strict_i = 10.0 ** (THRESHOLDS["islr_db"][window] / 10.0)
                excess = quantile * side_cells * inv / psf.main_energy
                islr = 10.0 * math.log10(((math.sqrt(strict_i) + math.sqrt(excess)) / peak_drop) ** 2)
        level = 20.0 * math.log10(1.0 + z * math.sqrt(inv / 2.0))
        return cls(rho, position, width, pslr, islr, level)

    def as_dict(self) -> dict[str, Any]:
        return {
            "peak_to_background_db": 10.0 * math.log10(self.rho) if self.rho > 0 else None,
            "position_cells": self.position_cells,
            "width_rel": self.width_rel,
            "pslr_db": self.pslr_db,
            "islr_db": self.islr_db,
            "level_db": self.level_db,
        }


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
    checks: dict[str, bool | None] = field(default_factory=dict)  # None: not judged (see ``reasons``)
    background_db: float | None = None  # noise + clutter power at the target (dB, image units), None: unknown
    peak_to_background_db: float | None = None  # rho of the thresholds; None: noise-free or unmeasured
    thresholds: dict[str, Any] = field(default_factory=dict)
    reasons: list[str] = field(default_factory=list)  # why a check was not judged

    @property
    def status(self) -> str:
        """'pass' (every check judged and met), 'fail' (a judged check failed), 'not judged' (some not judged)."""
        if any(v is False for v in self.checks.values()):
            return "fail"
        return "pass" if self.checks and all(v is True for v in self.checks.values()) else "not judged"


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


def cut_metrics(
    values: NDArray, offsets_cells: NDArray, cell_m: float, window: str = "rect"
) -> tuple[float, float, float]:
    """(-3 dB width m, PSLR dB, ISLR dB) of a 1-D cut through the peak (offsets in cells, 0 = peak).

    PSLR: highest sidelobe outside the first nulls within +-ISLR_HALF_WINDOW_CELLS. ISLR: standard definition,
    main lobe between the first nulls, all sidelobe energy: the energy measured to +-ISLR_HALF_WINDOW_CELLS
    plus the ideal PSF's energy beyond (``psf_constants(window).tail_energy``), so the ideal rect value is
    -9.68 dB (theory -9.70); the +-10 cell window alone would give -10.22 dB.
    """
    power = np.abs(values) ** 2
    peak = int(np.argmin(np.abs(offsets_cells)))
    if not (np.isfinite(power[peak]) and power[peak] > 0.0):
        raise ValueError("no signal at the target's peak (zero or non-finite image value)")
    power = power / power[peak]
    step_cells = float(offsets_cells[1] - offsets_cells[0])
    step = step_cells * cell_m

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
    window_mask = np.abs(offsets_cells) <= ISLR_HALF_WINDOW_CELLS
    side = ~mainlobe & window_mask
    pslr = 10.0 * math.log10(max(float(np.max(power[side])) if side.any() else 1e-30, 1e-30))
    side_energy = float(np.sum(power[side])) * step_cells + psf_constants(window).tail_energy
    islr = 10.0 * math.log10(max(side_energy, 1e-30) / (float(np.sum(power[mainlobe])) * step_cells))
    return width, pslr, islr


@dataclass(frozen=True)
class Background:
    """Mean background power of one image (image units |I|^2): noise outside the clutter disc, noise + clutter
    inside it; None with a reason when a region has too few target-free resolution cells."""

    noise_w: float | None
    clutter_plus_noise_w: float | None
    noise_cells: float
    clutter_cells: float
    reason: str | None = None
    floor_w: float | None = None  # median / ln 2 of the least target-lit pixels: an upper bound on the background

    def at(self, east_m: float, north_m: float, clutter_radius_m: float) -> float | None:
        """Background at a point: the region's mean, else the floor (an upper bound: thresholds err loose)."""
        inside = clutter_radius_m > 0.0 and math.hypot(east_m, north_m) <= clutter_radius_m
        value = self.clutter_plus_noise_w if inside else self.noise_w
        return self.floor_w if value is None else value

    @property
    def clutter_to_noise(self) -> float | None:
        if self.noise_w is None or self.clutter_plus_noise_w is None or self.noise_w <= 0.0:
            return None
        return (self.clutter_plus_noise_w - self.noise_w) / self.noise_w

    def as_dict(self) -> dict[str, Any]:
        cnr = self.clutter_to_noise
        return {
            "noise_db": _db(self.noise_w),
            "clutter_plus_noise_db": _db(self.clutter_plus_noise_w),
            "clutter_to_noise_db": _db(cnr) if cnr is not None and cnr > 0 else None,
            "noise_cells": self.noise_cells,
            "clutter_cells": self.clutter_cells,
            "floor_db": _db(self.floor_w),
            "reason": self.reason,
        }


def _db(value: float | None) -> float | None:
    return None if value is None or not value > 0.0 else 10.0 * math.log10(value)


def estimate_background(
    image: NDArray,
    grid: ImageGrid,
    theory: SubapertureTheory,
    peaks_en: NDArray,
    peak_powers: NDArray,
    clutter_radius_m: float = 0.0,
    decimate: int = 2,
    clutter_guard_cells: float = CLUTTER_GUARD_CELLS,
) -> Background:
    """Mean |I|^2 over target-free pixels: outside the clutter disc (+ guard) = noise, inside it (- guard) =
    noise + clutter; both within the flat-noise part of the grid (|u|, |v| <= NOISE_FLAT_FRACTION x extent).

    Target-free: the separable sidelobe envelope of every target, P_t min(1, e(du)) min(1, e(dv)) with
    e(x) = 1 / (pi 0.886 x)^2, is below LEAKAGE_FRACTION x a first, robust background estimate (median / ln 2,
    exact for exponential |I|^2). Every ``decimate``-th pixel in both axes (pixels are 4x finer than a cell).
    """
    east, north = grid.east_north()
    east, north = east[::decimate, ::decimate], north[::decimate, ::decimate]
    power = np.abs(np.asarray(image)[::decimate, ::decimate]) ** 2
    u_hat, v_hat = _axes(theory.azimuth_rad)
    u = east * u_hat[0] + north * u_hat[1]
    v = east * v_hat[0] + north * v_hat[1]
    limit = NOISE_FLAT_FRACTION * grid.extent_m
    flat = (np.abs(u) <= limit) & (np.abs(v) <= limit)
    cell_area = theory.width_range_m * theory.width_cross_m / (0.886**2)  # one independent sample
    pixel_area = (grid.spacing_m * decimate) ** 2
    leakage = np.zeros(power.shape)
    for (pe, pn), peak in zip(np.asarray(peaks_en, dtype=float), np.asarray(peak_powers, dtype=float)):
        du = ((east - pe) * u_hat[0] + (north - pn) * u_hat[1]) / theory.width_range_m
        dv = ((east - pe) * v_hat[0] + (north - pn) * v_hat[1]) / theory.width_cross_m
        leakage += peak * np.minimum(1.0, _envelope(du)) * np.minimum(1.0, _envelope(dv))
    if not flat.any():
        return Background(None, None, 0.0, 0.0, f"no pixel within |u|, |v| <= {limit:.1f} m")
    # floor from the tenth of the flat pixels least lit by the targets: the noise there, or (noise-free) an
    # upper bound set by the far sidelobes and the processor's own errors
    quiet = flat & (leakage <= np.quantile(leakage[flat], 0.1))
    rough = float(np.median(power[quiet])) / math.log(2.0)
    lit = float(np.median(leakage[quiet]))  # the sidelobe envelope there (an upper envelope: twice the mean)
    if rough <= SIDELOBE_EXPLAINED * lit:
        return Background(
            0.0,
            0.0 if clutter_radius_m > 0.0 else None,
            0.0,
            0.0,
            f"no background above the targets' own sidelobes (floor {_db(rough):.1f} dB <= "
            f"{SIDELOBE_EXPLAINED:g} x their envelope {_db(lit):.1f} dB): noise-free, strict thresholds",
            0.0,
        )
    free = flat & (leakage <= LEAKAGE_FRACTION * rough)
    radius = np.hypot(east, north)
    guard = clutter_guard_cells * theory.width_range_m
    if clutter_radius_m > 0.0:
        noise_mask = free & (radius > clutter_radius_m + guard)
        clutter_mask = free & (radius < clutter_radius_m - guard)
    else:
        noise_mask, clutter_mask = free, np.zeros_like(free)
    noise_cells = float(np.count_nonzero(noise_mask)) * pixel_area / cell_area
    clutter_cells = float(np.count_nonzero(clutter_mask)) * pixel_area / cell_area
    reasons = []
    noise = float(np.mean(power[noise_mask])) if noise_cells >= MIN_BACKGROUND_CELLS else None
    if noise is None:
        reasons.append(
            f"noise region: {noise_cells:.0f} target-free cells outside the clutter disc (+{guard:.1f} m) within "
            f"|u|, |v| <= {limit:.1f} m, fewer than {MIN_BACKGROUND_CELLS:.0f}"
        )
    clutter = None
    if clutter_radius_m > 0.0:
        clutter = float(np.mean(power[clutter_mask])) if clutter_cells >= MIN_BACKGROUND_CELLS else None
        if clutter is None:
            reasons.append(
                f"clutter region: {clutter_cells:.0f} target-free cells, fewer than {MIN_BACKGROUND_CELLS:.0f}"
            )
    if reasons:
        reasons.append(f"using the floor {10.0 * math.log10(rough):.1f} dB (an upper bound) instead")
    return Background(noise, clutter, noise_cells, clutter_cells, "; ".join(reasons) or None, rough)


def _envelope(cells: NDArray) -> NDArray:
    return 1.0 / np.maximum((math.pi * 0.886 * cells) ** 2, 1e-12)


def measure_targets(
    image: NDArray,
    grid: ImageGrid,
    targets_en: NDArray,
    theory: SubapertureTheory,
    carrier: NDArray | None = None,
    expected_level_db: NDArray | None = None,
    clutter_radius_m: float = 0.0,
    clutter_guard_cells: float = CLUTTER_GUARD_CELLS,
) -> list[TargetQuality]:
    """Quality of every known target of a sub-aperture image (map grid, complex), judged at its SNR."""
    return measure_subaperture(
        image, grid, targets_en, theory, carrier, expected_level_db, clutter_radius_m, clutter_guard_cells
    )[0]


def measure_subaperture(
    image: NDArray,
    grid: ImageGrid,
    targets_en: NDArray,
    theory: SubapertureTheory,
    carrier: NDArray | None = None,
    expected_level_db: NDArray | None = None,
    clutter_radius_m: float = 0.0,
    clutter_guard_cells: float = CLUTTER_GUARD_CELLS,
) -> tuple[list[TargetQuality], Background]:
    """Targets measured, the image's background estimated, every check judged at the target's SNR.
    ``clutter_guard_cells``: range cells between the clutter disc's edge and the regions measured (a small
    clutter disc, such as a ring tile's, needs a narrower guard to leave any clutter region)."""
    targets = np.asarray(targets_en, dtype=float)[:, :2]
    check_on_grid(grid, targets)
    spline = SplineImage(image, grid, carrier)
    u_hat, v_hat = _axes(theory.azimuth_rad)
    cu, cv = theory.width_range_m, theory.width_cross_m
    offsets = np.arange(-12.0, 12.0 + 1e-9, 1.0 / 32.0)
    results = []
    for i, target in enumerate(targets):
        peak = find_peak(spline, target, u_hat, v_hat, cu, cv)
        error = peak - target
        cut_u = spline(peak[0] + offsets * cu * u_hat[0], peak[1] + offsets * cu * u_hat[1])
        cut_v = spline(peak[0] + offsets * cv * v_hat[0], peak[1] + offsets * cv * v_hat[1])
        magnitude = float(np.abs(spline(peak[0:1], peak[1:2]))[0])
        reasons: list[str] = []
        try:
            wu, pu, iu = cut_metrics(cut_u, offsets, cu, theory.window)
            wv, pv, iv = cut_metrics(cut_v, offsets, cv, theory.window)
        except ValueError as exc:
            wu = pu = iu = wv = pv = iv = float("nan")
            reasons.append(f"not measurable: {exc}")
        level = 20.0 * math.log10(max(magnitude, 1e-300))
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
                reasons=reasons,
            )
        )
    peaks = np.array([[r.peak_east_m, r.peak_north_m] for r in results])
    background = estimate_background(
        image,
        grid,
        theory,
        peaks,
        np.array([10.0 ** (r.peak_db / 10.0) for r in results]),
        clutter_radius_m,
        clutter_guard_cells=clutter_guard_cells,
    )
    for r in results:
        level_w = background.at(r.true_east_m, r.true_north_m, clutter_radius_m)
        r.background_db = _db(level_w)
    apply_checks(results, theory, background)
    return results, background


def check_on_grid(grid: ImageGrid, targets_en: NDArray, margin_cells: float = 0.0, cell_m: float = 0.0) -> None:
    """ValueError naming the target and the grid when a target (plus a margin) lies outside the map grid."""
    half = grid.axis_m[-1] - margin_cells * cell_m
    for i, (east, north) in enumerate(np.asarray(targets_en, dtype=float)[:, :2]):
        if not (abs(east) <= half and abs(north) <= half):
            raise ValueError(
                f"target {i} at ({east:.2f}, {north:.2f}) m lies outside the map grid "
                f"(ground_station.image_size_px {grid.size_px} x pixel_spacing_m {grid.spacing_m} = "
                f"{grid.extent_m:.1f} m square, |east|, |north| <= {half:.2f} m)"
            )


def _rho(r: TargetQuality, background: Background) -> tuple[float, str | None]:
    """Peak-to-background ratio (linear) of a target, inf when noise-free, and why it is unknown."""
    level_db = r.background_db
    if level_db is None:
        if background.noise_w == 0.0 or background.floor_w == 0.0:
            return math.inf, None  # an exactly zero background: noise-free
        return math.nan, f"background unknown ({background.reason})"
    excess = 10.0 ** (r.peak_db / 10.0) / 10.0 ** (level_db / 10.0) - 1.0  # E|A + n|^2 = |A|^2 + B
    return max(excess, 0.0), None


def apply_checks(results: list[TargetQuality], theory: SubapertureTheory, background: Background | None = None) -> None:
    """Fill ``checks`` of every target: docs/imaging.md tolerances widened by the background at the target's SNR."""
    background = background or Background(0.0, None, math.inf, 0.0)
    psf = psf_constants(theory.window)
    detection = math.log((2.0 * SEARCH_CELLS * psf.samples_per_cell) ** 2 / FALSE_FAIL)  # rho a peak needs
    limits: dict[int, Thresholds] = {}
    for r in results:
        rho, unknown = _rho(r, background)
        judge = math.isfinite(rho) or rho == math.inf
        r.peak_to_background_db = 10.0 * math.log10(rho) if math.isfinite(rho) and rho > 0 else None
        if r.reasons:  # not measurable at all
            r.checks = dict.fromkeys(CHECK_NAMES)
            continue
        if not judge:
            r.reasons.append(f"not judged: {unknown}")
            r.checks = dict.fromkeys(CHECK_NAMES)
            continue
        if rho < detection:
            r.reasons.append(
                f"not judged: peak-to-background {10 * math.log10(max(rho, 1e-30)):.1f} dB below the "
                f"{10 * math.log10(detection):.1f} dB a peak needs to be found at false-fail {FALSE_FAIL:g}"
            )
            r.checks = dict.fromkeys(CHECK_NAMES)
            continue
        t = Thresholds.at(rho, theory.window)
        limits[r.index] = t
        r.thresholds = t.as_dict()
        r.checks = _target_checks(r, theory, t, f"at {10 * math.log10(rho):.1f} dB peak-to-background")
    _check_levels(results, limits)


def _target_checks(r: TargetQuality, theory: SubapertureTheory, t: Thresholds, snr_text: str) -> dict[str, bool | None]:
    """Each check judged against ``t``, or None with its reason appended to ``r.reasons``."""
    rel_u, rel_v = r.width_range_m / theory.width_range_m - 1.0, r.width_cross_m / theory.width_cross_m - 1.0
    width_why = f"tolerance {100 * t.width_rel:.0f} % {snr_text} exceeds {100 * JUDGE_LIMITS['width_rel']:.0f} %"
    checks = {
        "position": _judged(
            r,
            "position",
            t.position_cells <= JUDGE_LIMITS["position_cells"],
            f"tolerance {t.position_cells:.2f} cells {snr_text} exceeds {JUDGE_LIMITS['position_cells']}",
            max(abs(r.error_range_cells), abs(r.error_cross_cells)) <= t.position_cells,
        ),
        "width_range": _judged(
            r, "width_range", t.width_rel <= JUDGE_LIMITS["width_rel"], width_why, abs(rel_u) <= t.width_rel
        ),
        "width_cross": _judged(
            r, "width_cross", t.width_rel <= JUDGE_LIMITS["width_rel"], width_why, abs(rel_v) <= t.width_rel
        ),
        "pslr": _judged(
            r,
            "pslr",
            t.pslr_db is not None and t.pslr_db <= JUDGE_LIMITS["pslr_db"],
            f"background alone reaches {_fmt_db(t.pslr_db)} dB of the peak {snr_text} "
            f"(limit {JUDGE_LIMITS['pslr_db']} dB)",
            t.pslr_db is not None and max(r.pslr_range_db, r.pslr_cross_db) <= t.pslr_db,
        ),
        "islr": True,  # no ISLR bound for a window docs/imaging.md gives none for (rect only)
    }
    if theory.window in THRESHOLDS["islr_db"]:
        checks["islr"] = _judged(
            r,
            "islr",
            t.islr_db is not None and t.islr_db <= JUDGE_LIMITS["islr_db"],
            f"background alone gives {_fmt_db(t.islr_db)} dB ISLR {snr_text} (limit {JUDGE_LIMITS['islr_db']} dB)",
            t.islr_db is not None and max(r.islr_range_db, r.islr_cross_db) <= t.islr_db,
        )
    return checks


def _judged(r: TargetQuality, name: str, meaningful: bool, why_not: str, passed: bool) -> bool | None:
    if not meaningful:
        r.reasons.append(f"{name} not judged: {why_not}")
        return None
    return bool(passed)


def _fmt_db(value: float | None) -> str:
    return "+inf" if value is None else f"{value:.1f}"


def _check_levels(results: list[TargetQuality], limits: dict[int, Thresholds]) -> None:
    """Corrected levels within THRESHOLDS['level_spread_db'] of each other, each widened by its own background
    perturbation: max(L_i - d_i) - min(L_j + d_j) <= 0.5 dB over the targets judged."""
    judged = [r for r in results if r.index in limits]
    if not judged:
        return
    high = max(r.level_corrected_db - limits[r.index].level_db for r in judged)
    low = min(r.level_corrected_db + limits[r.index].level_db for r in judged)
    ok = bool(high - low <= THRESHOLDS["level_spread_db"])
    for r in judged:
        r.checks["level_spread"] = ok


def all_pass(results: list[TargetQuality]) -> bool:
    """No judged check failed, and at least one target was judged on every check."""
    judged = [r for r in results if r.status == "pass"]
    return bool(judged) and not any(r.status == "fail" for r in results)


def summary(results: list[TargetQuality], theory: SubapertureTheory | None = None) -> dict:
    """JSON-ready dict: per-target metrics, theory, pass/fail."""
    levels = [r.level_corrected_db for r in results]
    out = {
        "targets": [dict(asdict(r), status=r.status) for r in results],
        "pass": all_pass(results),
        "targets_passing": [r.index for r in results if r.status == "pass"],
        "targets_failing": [r.index for r in results if r.status == "fail"],
        "targets_not_judged": [r.index for r in results if r.status == "not judged"],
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
