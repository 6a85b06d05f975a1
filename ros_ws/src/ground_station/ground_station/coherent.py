"""Coherent full-circle CSAR image, formed progressively from sub-aperture PFA images (ROS-free).

The full circle's k-space support is the annulus |k| in [k1, k2] (k = 4 pi F sin(theta) / c over the band);
its point-spread function is the annulus transform 2 [k2 J1(k2 r) - k1 J1(k1 r)] / (r (k2^2 - k1^2)), about
J0(k_c r). The annulus is tiled exactly by the annular sectors of the sub-aperture arcs, so

1. Sector PFA. Each sub-aperture's phase history is interpolated (pfa.polar_to_rectangular) onto the
   rectangle bounding its sector [phi_c - dphi/2, phi_c + dphi/2) x [k1, k2], and masked to the sector
   (guard pulses and guard frequency bins give the interpolation real data beyond the edges, so the mask
   edge is the data's edge). FFT: the baseband image on the rotated (u, v) grid.
2. Phase to the backprojection convention. A ground point x appears in the PFA image at u'(x), where the
   weighted least-squares fit ku u' + kv v' + c0 of its exact phase -(4 pi F / c)(|x - apc| - |apc|)
   over the sector puts it; there the PFA image carries exp(j (k_ref . u'(x) + c0(x))) relative to the
   backprojection of the same data (k_ref: the FFT's reference k). Sampling the rotated image at u'(x)
   (cubic splines, data oversampled >= 4x) and multiplying by exp(-j r(x)), r = k_ref . (u' - R x) + c0,
   gives Q(x), smooth in phase, with BP(x) = Q(x) exp(j c . x), c = -R^T k_ref (the sector's carrier).
   (u', c0) come from a 65 x 65 grid of fits, bilinearly interpolated (c0 error <= 5e-3 rad).
3. Coherent sum in k-space. Q is sampled on the map grid at 4x or more its bandwidth; its spectrum,
   cut to the sector (dilated by SPECTRAL_MARGIN_RAD_M), is shifted by c (whole bins by index, the
   remainder as a modulation on the map grid) into the spectrum of a fine grid of the same extent, at the
   map spacing / ``factor`` with ``factor`` the smallest integer putting the fine grid's Nyquist above
   k2 + margin (band-limited, exact interpolation). The spectra of the sub-apertures add; one inverse
   FFT gives the coherent image at any stage of the circle (progressive formation).

Error budget: the fit's residual (the PFA's wavefront-curvature term left after the linear fit) is
reported as ``phase_residual_rad`` (rms over the sector, worst map pixel); with the cubic-spline and
interpolation-kernel errors it sets the agreement with a direct backprojection (``bp_weights`` gives the
backprojection the same k-space density; ``normalised_difference_db`` compares; docs/imaging.md).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from haps_model.params import SPEED_OF_LIGHT_MPS
from numpy.typing import NDArray
from scipy import fft as sfft
from scipy import ndimage, optimize, special

from .grid import ImageGrid, KSupport, rotation
from .pfa import ApertureGeometry, _linear_weights, polar_to_rectangular, rotated_image, rotated_size
from .rangecomp import PhaseHistory

C = SPEED_OF_LIGHT_MPS
# kept around each sector's spectrum: the wavefront curvature shifts the local spectrum by about k |x| / R
# (0.3 rad/m at 181 m from the centre at 22 km)
SPECTRAL_MARGIN_RAD_M = 1.0
FIT_GRID = 65  # fits of (u', v', c0) per axis over the map grid (bilinear between them)
FIT_ANGLES, FIT_RADII = 9, 5  # polar samples of the sector for the fits


# --------------------------------------------------------------------------- theory
def annulus_psf(radius_m: NDArray, k_inner: float, k_outer: float) -> NDArray:
    """Amplitude PSF (peak 1) of a uniformly filled k-space annulus [k_inner, k_outer] (rad/m)."""
    r = np.maximum(np.abs(np.asarray(radius_m, dtype=float)), 1e-12)
    value = 2.0 * (k_outer * special.j1(k_outer * r) - k_inner * special.j1(k_inner * r))
    return value / (r * (k_outer**2 - k_inner**2))


@dataclass(frozen=True)
class CoherentTheory:
    """-3 dB width and PSLR of the full-annulus PSF for the band and incidence."""

    k_inner_rad_m: float
    k_outer_rad_m: float
    width_m: float
    pslr_db: float
    first_null_m: float

    @classmethod
    def from_band(cls, band_hz: tuple[float, float], sin_theta: float) -> CoherentTheory:
        k1, k2 = (4.0 * math.pi * f * sin_theta / C for f in band_hz)
        kc = 0.5 * (k1 + k2)
        half = optimize.brentq(lambda r: annulus_psf(r, k1, k2) ** 2 - 0.5, 0.1 / kc, 2.4 / kc)
        null = optimize.brentq(lambda r: annulus_psf(r, k1, k2), 2.0 / kc, 3.0 / kc)
        lobe = optimize.minimize_scalar(lambda r: annulus_psf(r, k1, k2), bounds=(null, 5.0 / kc), method="bounded")
        pslr = 20.0 * math.log10(abs(float(annulus_psf(lobe.x, k1, k2))))
        return cls(k1, k2, 2.0 * half, pslr, null)


# --------------------------------------------------------------------------- geometry
@dataclass(frozen=True)
class CoherentGrid:
    """Fine grid of the coherent image: the map grid's extent at spacing / factor (grid.ImageGrid convention)."""

    map_grid: ImageGrid
    factor: int

    @classmethod
    def for_band(cls, map_grid: ImageGrid, k_outer_rad_m: float) -> CoherentGrid:
        """Smallest factor whose Nyquist (pi / spacing) exceeds k_outer + the spectral margin."""
        need = (k_outer_rad_m + SPECTRAL_MARGIN_RAD_M) * map_grid.spacing_m / math.pi
        return cls(map_grid, max(1, int(math.ceil(need))))

    @property
    def fine(self) -> ImageGrid:
        return ImageGrid(self.map_grid.size_px * self.factor, self.map_grid.spacing_m / self.factor)

    @property
    def dk(self) -> float:
        return 2.0 * math.pi / self.map_grid.extent_m


def in_band_edges(freq_hz: NDArray, carrier_hz: float, bandwidth_hz: float) -> tuple[float, float]:
    """Band edges (Hz) represented by the in-band frequency bins (half a bin beyond the outermost ones)."""
    inside = freq_hz[np.abs(freq_hz - carrier_hz) <= bandwidth_hz / 2.0 + 1e-6]
    df = float(freq_hz[1] - freq_hz[0])
    return float(inside[0] - df / 2.0), float(inside[-1] + df / 2.0)


@dataclass
class SectorImage:
    """One sub-aperture's contribution: Q on the map grid (rows north to south) and its carrier."""

    index: int
    centre_azimuth_rad: float
    image: NDArray  # complex64 (n, n): backprojection-convention image x exp(-j carrier . x)
    carrier_rad_m: NDArray  # (2,) (east, north): BP(x) = image(x) exp(j carrier . x)
    samples: int  # k-space samples in the sector (its weight in the sum)
    phase_residual_rad: float  # worst map pixel: rms of the linear-fit residual over the sector

    def geometry(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "centre_azimuth_deg": math.degrees(self.centre_azimuth_rad),
            "carrier_east_rad_m": float(self.carrier_rad_m[0]),
            "carrier_north_rad_m": float(self.carrier_rad_m[1]),
            "k_samples": self.samples,
            "phase_residual_rad": self.phase_residual_rad,
        }


def _sector_support(
    geometry: ApertureGeometry, half_arc_rad: float, k_band: tuple[float, float], dk: float
) -> KSupport:
    """The rectangle bounding the sector, on the dk lattice, with one spare sample each side."""
    k1, k2 = k_band
    ku_lo, ku_hi = k1 * math.cos(half_arc_rad) - dk, k2 + dk
    kv_hi = k2 * math.sin(half_arc_rad) + dk
    nu = int(math.ceil((ku_hi - ku_lo) / dk)) + 1
    nv = 2 * int(math.ceil(kv_hi / dk)) + 1
    ku = ku_lo + np.arange(nu) * dk
    kv = (np.arange(nv) - (nv - 1) / 2.0) * dk
    return KSupport(geometry.centre_azimuth_rad, ku, kv, "rect")


def _sector_mask(support: KSupport, geometry: ApertureGeometry, half_arc_rad: float, band_hz: tuple[float, float]):
    """Cartesian samples inside the sector: angle in [-dphi/2, dphi/2), 4 pi F_lo s / c <= |k| < 4 pi F_hi s / c
    with s the incidence of the pulse at that angle."""
    angle = np.arctan2(support.kv[None, :], support.ku[:, None])
    radius = np.hypot(support.kv[None, :], support.ku[:, None])
    order = np.argsort(geometry.offset_rad)
    s = np.interp(angle, geometry.offset_rad[order], geometry.sin_theta[order])
    k1, k2 = (4.0 * math.pi * f * s / C for f in band_hz)
    return (angle >= -half_arc_rad) & (angle < half_arc_rad) & (radius >= k1) & (radius < k2)


def _phase_fits(
    ph: PhaseHistory,
    geometry: ApertureGeometry,
    half_arc_rad: float,
    band_hz: tuple[float, float],
    east: NDArray,
    north: NDArray,
) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """(u', v', c0, rms residual) of each ground point: area-weighted least-squares fit of its exact phase
    -(4 pi F / c) dR over polar samples of the sector (in the sub-aperture frame)."""
    order = np.argsort(geometry.offset_rad)
    offsets = geometry.offset_rad[order]
    angles = np.linspace(-half_arc_rad, half_arc_rad, FIT_ANGLES)
    apc = np.stack([np.interp(angles, offsets, ph.apc_m[order, i]) for i in range(3)], axis=-1)
    s = np.interp(angles, offsets, geometry.sin_theta[order])
    fraction = np.linspace(0.0, 1.0, FIT_RADII)
    freqs = band_hz[0] + fraction * (band_hz[1] - band_hz[0])  # (R,)
    k = 4.0 * math.pi * freqs[None, :] * s[:, None] / C  # (A, R)
    ku, kv = (k * np.cos(angles)[:, None]).ravel(), (k * np.sin(angles)[:, None]).ravel()
    weight = np.sqrt(k.ravel())  # sqrt of the polar area element k
    design = np.stack([ku, kv, np.ones_like(ku)], axis=-1) * weight[:, None]
    t = np.stack([np.ravel(east), np.ravel(north), np.zeros(np.size(east))], axis=-1)
    dr = np.linalg.norm(t[:, None, :] - apc[None], axis=-1) - np.linalg.norm(apc, axis=-1)[None]  # (X, A)
    phase = -(4.0 * math.pi / C) * dr[:, :, None] * freqs[None, None, :]  # (X, A, R)
    phase = phase.reshape(phase.shape[0], -1) * weight[None, :]
    solution, *_ = np.linalg.lstsq(design, phase.T, rcond=None)  # (3, X)
    residual = (phase - (design @ solution).T) / weight[None, :]
    rms = np.sqrt(np.sum(residual**2 * weight[None, :] ** 2, axis=1) / np.sum(weight**2))
    shape = np.shape(east)
    return solution[0].reshape(shape), solution[1].reshape(shape), solution[2].reshape(shape), rms.reshape(shape)


def _sample_rotated(image_uv: NDArray, rows: NDArray, cols: NDArray) -> NDArray:
    """Cubic-spline samples of a complex image at fractional (row, col) (float32 splines, as pfa)."""
    out = np.empty(rows.shape, dtype=np.complex64)
    for part, target in ((image_uv.real, "real"), (image_uv.imag, "imag")):
        coefficients = ndimage.spline_filter(part.astype(np.float32), order=3, output=np.float32)
        values = ndimage.map_coordinates(
            coefficients, [rows, cols], order=3, prefilter=False, output=np.float32, mode="constant", cval=0.0
        )
        if target == "real":
            out.real = values
        else:
            out.imag = values
    return out


def form_sector_image(
    ph: PhaseHistory,
    grid: ImageGrid,
    index: int,
    centre_azimuth_rad: float,
    half_arc_rad: float,
    band_hz: tuple[float, float],
    taps: int = 8,
) -> SectorImage:
    """Q of one sub-aperture on the map grid (module docstring, steps 1-2)."""
    geometry = ApertureGeometry.from_apc(ph.apc_m, centre_azimuth_rad)
    size = rotated_size(grid)
    dk = 2.0 * math.pi / (size * grid.spacing_m)
    s_mean = float(np.mean(geometry.sin_theta))
    k_band = (4.0 * math.pi * band_hz[0] * s_mean / C, 4.0 * math.pi * band_hz[1] * s_mean / C)
    support = _sector_support(geometry, half_arc_rad, k_band, dk)
    mask = _sector_mask(support, geometry, half_arc_rad, band_hz)
    samples = int(np.count_nonzero(mask))
    if samples < 16:
        raise ValueError(f"sub-aperture {index}: sector holds {samples} k-samples (arc or grid too small)")
    kdata = polar_to_rectangular(ph, geometry, support, taps) * mask
    # rotated_image normalises by the rectangle's sample count; renormalise to the sector's
    image_uv = rotated_image(kdata, support, size) * (support.ku.size * support.kv.size / samples)
    # fits on a coarse grid, bilinear to every map pixel (as pfa.resample_to_map, with c0 too)
    axis = np.linspace(grid.axis_m[0], grid.axis_m[-1], FIT_GRID)
    ce, cn = np.meshgrid(axis, axis[::-1], indexing="xy")
    u_c, v_c, c0_c, rms_c = _phase_fits(ph, geometry, half_arc_rad, band_hz, ce, cn)
    to_uv = rotation(centre_azimuth_rad)
    du_c = u_c - (to_uv[0, 0] * ce + to_uv[0, 1] * cn)
    dv_c = v_c - (to_uv[1, 0] * ce + to_uv[1, 1] * cn)
    ku_ref, kv_ref = float(support.ku[(support.ku.size - 1) // 2]), float(support.kv[(support.kv.size - 1) // 2])
    r_c = ku_ref * du_c + kv_ref * dv_c + c0_c  # residual phase (rad), smooth over the scene
    weights = _linear_weights((grid.axis_m - axis[0]) / (axis[1] - axis[0]), FIT_GRID)
    east, north = grid.east_north()

    def fine(values: NDArray) -> NDArray:
        return weights[::-1] @ values[::-1] @ weights.T

    u = to_uv[0, 0] * east + to_uv[0, 1] * north + fine(du_c)
    v = to_uv[1, 0] * east + to_uv[1, 1] * north + fine(dv_c)
    centre = size // 2
    sampled = _sample_rotated(image_uv, u / grid.spacing_m + centre, v / grid.spacing_m + centre)
    q = sampled * np.exp(-1j * fine(r_c)).astype(np.complex64)
    carrier = -(to_uv.T @ np.array([ku_ref, kv_ref]))
    return SectorImage(index, centre_azimuth_rad, q, carrier, samples, float(rms_c.max()))


# --------------------------------------------------------------------------- accumulation
@dataclass
class CoherentAccumulator:
    """Sum of the sub-apertures' spectra on the fine grid; ``image()`` at any stage (module docstring, step 3)."""

    grid: CoherentGrid
    band_hz: tuple[float, float]
    half_arc_rad: float
    sin_theta: float
    spectrum: NDArray = field(init=False)
    samples: int = 0
    indices: list[int] = field(default_factory=list)
    phase_residual_rad: float = 0.0

    def __post_init__(self) -> None:
        fine = self.grid.fine
        n_fine = fine.size_px
        # stored times the fine grid's centring ramp exp(j k x_0) (one inverse FFT gives the image)
        self.spectrum = np.zeros((n_fine, n_fine), dtype=np.complex64)
        m = np.rint(sfft.fftfreq(n_fine) * n_fine).astype(np.int64)
        self._fine_ramp = np.exp(1j * m * self.grid.dk * fine.axis_m[0]).astype(np.complex64)

    def add(self, sector: SectorImage) -> None:
        """Add one sub-aperture's Q coherently (its spectrum at its carrier)."""
        n = self.grid.map_grid.size_px
        if sector.image.shape != (n, n):
            raise ValueError(f"sector image shape {sector.image.shape} is not the map grid's ({n}, {n})")
        dk = self.grid.dk
        whole = np.round(sector.carrier_rad_m / dk)
        rest = sector.carrier_rad_m - whole * dk
        axis = self.grid.map_grid.axis_m  # ascending; image rows are north to south: flip to ascending north
        q = sector.image[::-1] * np.exp(1j * rest[1] * axis)[:, None] * np.exp(1j * rest[0] * axis)[None, :]
        spectrum = sfft.fft2(q.astype(np.complex64), workers=-1)
        m = np.rint(sfft.fftfreq(n) * n).astype(np.int64)  # signed bin numbers
        # only the block of bins that can hold the (dilated) sector
        my_all, mx_all = m + int(whole[1]), m + int(whole[0])
        lo, hi = self._sector_box(sector.centre_azimuth_rad)
        ry = np.flatnonzero((my_all * dk >= lo[1]) & (my_all * dk <= hi[1]))
        rx = np.flatnonzero((mx_all * dk >= lo[0]) & (mx_all * dk <= hi[0]))
        my, mx = my_all[ry][:, None], mx_all[rx][None, :]
        keep = self._keep_mask(mx * dk, my * dk, sector.centre_azimuth_rad)
        rows, cols = np.nonzero(keep)
        # referenced to the map grid's centre (x_0 = axis[0]): exp(-j k x_0) per axis
        ramp = np.exp(-1j * m * dk * axis[0]).astype(np.complex64)
        values = spectrum[ry[rows], rx[cols]] * ramp[ry[rows]] * ramp[rx[cols]] * np.float32(sector.samples)
        n_fine = self.grid.fine.size_px
        fy, fx = my[rows, 0] % n_fine, mx[0, cols] % n_fine
        self.spectrum[fy, fx] += values * self._fine_ramp[fy] * self._fine_ramp[fx]
        self.samples += sector.samples
        self.indices.append(sector.index)
        self.phase_residual_rad = max(self.phase_residual_rad, sector.phase_residual_rad)

    def _sector_box(self, centre_azimuth_rad: float) -> tuple[NDArray, NDArray]:
        """(kx, ky) bounds of the dilated sector's spectral region (its outline sampled every 0.25 deg)."""
        k1, k2 = (4.0 * math.pi * f * self.sin_theta / C for f in self.band_hz)
        spread = self.half_arc_rad + SPECTRAL_MARGIN_RAD_M / k1
        angles = centre_azimuth_rad + math.pi + np.linspace(-spread, spread, int(math.degrees(2 * spread) * 4) + 2)
        radii = np.array([k1 - SPECTRAL_MARGIN_RAD_M, k2 + SPECTRAL_MARGIN_RAD_M])
        points = radii[:, None, None] * np.stack([np.cos(angles), np.sin(angles)])[None]
        dk = self.grid.dk
        return points.min(axis=(0, 2)) - dk, points.max(axis=(0, 2)) + dk

    def _keep_mask(self, kx: NDArray, ky: NDArray, centre_azimuth_rad: float) -> NDArray:
        """The sector's spectral region (-k of the look directions), dilated by the spectral margin."""
        k1, k2 = (4.0 * math.pi * f * self.sin_theta / C for f in self.band_hz)
        margin = SPECTRAL_MARGIN_RAD_M
        radius = np.hypot(kx, ky)
        angle = np.angle(np.exp(1j * (np.arctan2(-ky, -kx) - centre_azimuth_rad)))
        return (radius >= k1 - margin) & (radius <= k2 + margin) & (np.abs(angle) <= self.half_arc_rad + margin / k1)

    def image(self) -> NDArray:
        """Coherent complex image on the fine grid (rows north to south), normalised like one PFA image."""
        fine = self.grid.fine
        n_fine, n = fine.size_px, self.grid.map_grid.size_px
        if self.samples == 0:
            return np.zeros((n_fine, n_fine), dtype=np.complex64)
        out = sfft.ifft2(self.spectrum, workers=-1)
        out *= np.float32(n_fine**2 / (n**2 * self.samples))
        return out[::-1]


def display_magnitude(image: NDArray, factor: int) -> NDArray:
    """|image| max-pooled over factor x factor blocks: the map grid, every peak kept (float32)."""
    n = image.shape[0] // factor
    magnitude = np.abs(image).astype(np.float32, copy=False).reshape(n * factor, n, factor)
    columns = magnitude[:, :, 0].copy()  # pairwise maxima of strided views: 6x faster than max(axis=(1, 3))
    for j in range(1, factor):
        np.maximum(columns, magnitude[:, :, j], out=columns)
    rows = columns.reshape(n, factor, n)
    pooled = rows[:, 0].copy()
    for i in range(1, factor):
        np.maximum(pooled, rows[:, i], out=pooled)
    return pooled


# --------------------------------------------------------------------------- measurement
def interpolate(image: NDArray, grid: ImageGrid, east_m: NDArray, north_m: NDArray, chip_px: int = 128) -> NDArray:
    """Band-limited values of a fine-grid image at the points of a small patch (east (E,), north (N,)),
    from the DFT of the ``chip_px`` x ``chip_px`` pixels around the patch centre; (N, E) array."""
    east_m, north_m = np.asarray(east_m, float), np.asarray(north_m, float)
    row_c, col_c = grid.to_index(np.mean(east_m), np.mean(north_m))
    r0, c0 = int(round(float(row_c))) - chip_px // 2, int(round(float(col_c))) - chip_px // 2
    if r0 < 0 or c0 < 0 or r0 + chip_px > grid.size_px or c0 + chip_px > grid.size_px:
        raise ValueError(
            f"patch at ({np.mean(east_m):.2f}, {np.mean(north_m):.2f}) m is within "
            f"{chip_px // 2} px of the coherent grid's edge"
        )
    chip = image[r0 : r0 + chip_px, c0 : c0 + chip_px][::-1]  # ascending north
    axis = grid.axis_m
    east0, north0 = axis[c0], axis[grid.size_px - 1 - (r0 + chip_px - 1)]
    spectrum = np.fft.fft2(chip)
    kappa = 2.0 * math.pi * np.fft.fftfreq(chip_px, grid.spacing_m)
    ex = np.exp(1j * np.outer(kappa, east_m - east0)) / chip_px  # (K, E)
    ey = np.exp(1j * np.outer(north_m - north0, kappa)) / chip_px  # (N, K)
    return ey @ spectrum @ ex


@dataclass(frozen=True)
class CoherentTarget:
    index: int
    error_m: float
    width_east_m: float
    width_north_m: float
    pslr_db: float
    peak_db: float
    equivalent_diameter_m: float  # 2 sqrt(area above -3 dB / pi)
    checks: dict[str, bool]

    def as_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


CUT_HALF_M, CUT_STEP_M = 0.3, 0.001  # 1-D cuts through the peak
AREA_HALF_CELLS = 3.0  # -3 dB area measured within +-3 widths of the refined peak


def _cut_width_and_pslr(profile_db: NDArray, step_m: float) -> tuple[float, float]:
    """-3 dB width (linear interpolation of the crossings) and highest sidelobe beyond the first nulls."""
    peak = int(np.argmax(profile_db))
    below = profile_db < -3.0103
    if not (below[:peak].any() and below[peak:].any()):  # main lobe wider than the cut (partial circle)
        return float("nan"), float("nan")
    left = peak - int(np.argmax(below[peak::-1]))
    right = peak + int(np.argmax(below[peak:]))

    def cross(i: int, j: int) -> float:  # position between samples i (below) and j (above)
        return i + (profile_db[i] + 3.0103) / (profile_db[i] - profile_db[j]) * (j - i)

    width = (cross(right, right - 1) - cross(left, left + 1)) * step_m
    rise = np.diff(profile_db)
    null_r = right + int(np.argmax(rise[right:] > 0.0))
    null_l = left - int(np.argmax(rise[:left][::-1] < 0.0))
    side = np.concatenate([profile_db[: null_l + 1], profile_db[null_r:]])
    return float(width), float(side.max()) if side.size else float("nan")


def _vertex(values: NDArray, i: int, axis: NDArray) -> float:
    """Offset of the parabola's vertex through the log-magnitudes at i - 1, i, i + 1 (0 at an edge)."""
    if i == 0 or i == values.size - 1:
        return 0.0
    a, b, c = np.log(values[i - 1 : i + 2])
    curvature = a - 2.0 * b + c
    return 0.0 if curvature >= 0.0 else float(0.5 * (a - c) / curvature * (axis[1] - axis[0]))


def measure_target(
    image: NDArray, grid: ImageGrid, truth_m: NDArray, theory: CoherentTheory, index: int = 0
) -> CoherentTarget:
    """Peak (0.2 mm grid, then a parabola through the log-magnitudes), -3 dB widths along east and north,
    PSLR (highest of the two cuts), -3 dB area; checks against the annulus theory: width within 10 %, PSLR
    within 1 dB, peak within 0.1 width."""
    e0, n0 = float(truth_m[0]), float(truth_m[1])
    step = theory.width_m / 16.0
    coarse = np.arange(-2.0, 2.0 + 1e-9, step / theory.width_m) * theory.width_m
    values = np.abs(interpolate(image, grid, e0 + coarse, n0 + coarse))
    r, c = np.unravel_index(int(np.argmax(values)), values.shape)
    pe, pn = e0 + coarse[c], n0 + coarse[r]
    zoom = np.linspace(-step, step, 41)
    values = np.abs(interpolate(image, grid, pe + zoom, pn + zoom))
    r, c = np.unravel_index(int(np.argmax(values)), values.shape)
    peak = float(values[r, c])
    pe, pn = pe + zoom[c] + _vertex(values[r, :], int(c), zoom), pn + zoom[r] + _vertex(values[:, c], int(r), zoom)
    cut = np.arange(-CUT_HALF_M, CUT_HALF_M + 1e-12, CUT_STEP_M)
    east_cut = np.abs(interpolate(image, grid, pe + cut, np.array([pn])))[0]
    north_cut = np.abs(interpolate(image, grid, np.array([pe]), pn + cut))[:, 0]
    to_db = lambda a: 20.0 * np.log10(np.maximum(a, 1e-30) / peak)  # noqa: E731
    width_e, pslr_e = _cut_width_and_pslr(to_db(east_cut), CUT_STEP_M)
    width_n, pslr_n = _cut_width_and_pslr(to_db(north_cut), CUT_STEP_M)
    diameter = equivalent_diameter(image, grid, (pe, pn), AREA_HALF_CELLS * theory.width_m, theory.width_m / 40.0)
    error = math.hypot(pe - e0, pn - n0)
    pslr = float(np.nanmax([pslr_e, pslr_n])) if np.isfinite([pslr_e, pslr_n]).any() else float("nan")
    checks = {
        "position": error <= 0.1 * theory.width_m,
        "width": abs(width_e / theory.width_m - 1.0) <= 0.1 and abs(width_n / theory.width_m - 1.0) <= 0.1,
        "pslr": abs(pslr - theory.pslr_db) <= 1.0,
    }
    return CoherentTarget(index, error, width_e, width_n, pslr, 20.0 * math.log10(max(peak, 1e-30)), diameter, checks)


def equivalent_diameter(
    image: NDArray, grid: ImageGrid, peak_m: tuple[float, float], half_m: float, step_m: float
) -> float:
    """2 sqrt(A / pi), A the area within +-half_m of the peak where |I|^2 is at least half the peak's."""
    axis = np.arange(-half_m, half_m + 1e-12, step_m)
    patch = np.abs(interpolate(image, grid, peak_m[0] + axis, peak_m[1] + axis)) ** 2
    area = np.count_nonzero(patch >= 0.5 * patch.max()) * step_m**2
    return 2.0 * math.sqrt(area / math.pi)


def normalised_difference_db(image: NDArray, reference: NDArray) -> float:
    """10 log10(sum |image - reference|^2 / sum |reference|^2): no gain or phase fitted."""
    return float(10.0 * np.log10(np.sum(np.abs(image - reference) ** 2) / np.sum(np.abs(reference) ** 2)))


def bp_weights(ph: PhaseHistory, carrier_hz: float, bandwidth_hz: float) -> NDArray:
    """Backprojection weights of the full annulus: the in-band bins, times k / k_mid (polar area element),
    so the reference samples k-space with the PFA's uniform density."""
    inside = np.abs(ph.freq_hz - carrier_hz) <= bandwidth_hz / 2.0 + 1e-6
    sin_theta = np.hypot(ph.apc_m[:, 0], ph.apc_m[:, 1]) / np.linalg.norm(ph.apc_m, axis=-1)
    k = ph.freq_hz[None, :] * sin_theta[:, None]
    return np.where(inside[None, :], k / np.mean(k[:, inside]), 0.0)


# --------------------------------------------------------------------------- streaming
class CoherentFormer:
    """The coherent image of a circle, sub-aperture by sub-aperture (the hook of imaging.ImageFormer).

    ``submit`` hands over a sub-aperture's phase history; it is formed and added at once, or, with
    ``deferred`` set, by ``process`` (a second thread, so the stream's acknowledgement need not wait for
    it). ``report`` (and, unless deferred, ``image`` and ``display``) first adds whatever is pending; one lock
    serialises them."""

    def __init__(self, grid: ImageGrid, arc_rad: float, carrier_hz: float, bandwidth_hz: float, taps: int = 8):
        self.map_grid = grid
        self.half_arc_rad = arc_rad / 2.0
        self.carrier_hz, self.bandwidth_hz, self.taps = carrier_hz, bandwidth_hz, taps
        self.accumulator: CoherentAccumulator | None = None
        self.theory: CoherentTheory | None = None
        self._image: NDArray | None = None
        self.deferred = False
        self.errors: list[str] = []
        self._pending: list[tuple[int, PhaseHistory, float]] = []
        self._lock = threading.RLock()

    def submit(self, index: int, ph: PhaseHistory, centre_azimuth_rad: float) -> SectorImage | None:
        """Add sub-aperture ``index`` now (returns its sector image) or, if deferred, at ``process``."""
        with self._lock:
            self._pending.append((index, ph, centre_azimuth_rad))
            if self.deferred:
                return None
            done = self.process()
            return done[-1] if done else None

    def process(self) -> list[SectorImage]:
        """Form and add the pending sub-apertures, in the order submitted (one that fails is in ``errors``)."""
        with self._lock:
            done = []
            while self._pending:
                sector = self.process_next()
                if sector is not None:
                    done.append(sector)
            return done

    def process_next(self) -> SectorImage | None:
        """Form and add the oldest pending sub-aperture; None if none is pending or it failed (``errors``
        says why: the sub-aperture's own image and quality are not affected)."""
        with self._lock:
            if not self._pending:
                return None
            index, ph, centre = self._pending.pop(0)
            try:
                return self.add(index, ph, centre)
            except (ValueError, np.linalg.LinAlgError) as exc:
                self.errors.append(f"sub-aperture {index}: {exc}")
                return None

    @property
    def grid(self) -> CoherentGrid | None:
        return None if self.accumulator is None else self.accumulator.grid

    @property
    def count(self) -> int:
        return 0 if self.accumulator is None else len(self.accumulator.indices)

    @property
    def pending(self) -> int:
        """Sub-apertures submitted and not yet added."""
        with self._lock:
            return len(self._pending)

    def add(self, index: int, ph: PhaseHistory, centre_azimuth_rad: float) -> SectorImage:
        """Form sub-aperture ``index``'s sector image from its (regularised) phase history and add it."""
        if self.accumulator is None:
            band = in_band_edges(ph.freq_hz, self.carrier_hz, self.bandwidth_hz)
            sin_theta = float(np.mean(np.hypot(ph.apc_m[:, 0], ph.apc_m[:, 1]) / np.linalg.norm(ph.apc_m, axis=-1)))
            self.theory = CoherentTheory.from_band(band, sin_theta)
            grid = CoherentGrid.for_band(self.map_grid, self.theory.k_outer_rad_m)
            self.accumulator = CoherentAccumulator(grid, band, self.half_arc_rad, sin_theta)
        acc = self.accumulator
        sector = form_sector_image(
            ph, self.map_grid, index, centre_azimuth_rad, self.half_arc_rad, acc.band_hz, self.taps
        )
        acc.add(sector)
        self._image = None
        return sector

    def image(self) -> NDArray | None:
        """The coherent complex image so far on the fine grid (None before the first sub-aperture)."""
        with self._lock:
            if not self.deferred:  # deferred: the coherent thread adds them one by one (one image each)
                self.process()
            if self.accumulator is None:
                return None
            if self._image is None:
                self._image = self.accumulator.image()
            return self._image

    def display(self) -> NDArray | None:
        """|image| on the map grid (max over each map pixel's fine pixels), for a viewer."""
        with self._lock:
            image, grid = self.image(), self.grid
            return None if image is None or grid is None else display_magnitude(image, grid.factor)

    def measure(self, positions_m: NDArray) -> list[dict[str, Any]]:
        """Each target against the full-annulus theory; a target too near the grid edge says so."""
        image, grid, theory = self.image(), self.grid, self.theory
        if image is None or grid is None or theory is None:
            return []
        out: list[dict[str, Any]] = []
        for i, position in enumerate(np.asarray(positions_m)):
            try:
                out.append(measure_target(image, grid.fine, position, theory, i).as_dict())
            except ValueError as exc:
                out.append({"index": i, "checks": {"measurable": False}, "reason": str(exc)})
        return out

    def report(self, positions_m: NDArray) -> dict[str, Any] | None:
        with self._lock:
            self.process()
            return self._report(positions_m)

    def _report(self, positions_m: NDArray) -> dict[str, Any] | None:
        acc, theory = self.accumulator, self.theory
        if acc is None or theory is None:
            return None
        targets = self.measure(positions_m) if acc.indices else []
        full = len(acc.indices) * 2.0 * self.half_arc_rad >= 2.0 * math.pi - 1e-6
        return {
            "subapertures": sorted(acc.indices),
            "full_circle": full,
            "grid": self.geometry(),
            "theory": {
                "width_m": theory.width_m,
                "pslr_db": theory.pslr_db,
                "first_null_m": theory.first_null_m,
                "k_inner_rad_m": theory.k_inner_rad_m,
                "k_outer_rad_m": theory.k_outer_rad_m,
                "source": "uniform k-space annulus, 2 [k2 J1(k2 r) - k1 J1(k1 r)] / (r (k2^2 - k1^2))",
            },
            "thresholds": {"width_rel": 0.1, "pslr_db": 1.0, "position_widths": 0.1},
            "phase_residual_rad": acc.phase_residual_rad,
            "errors": list(self.errors),
            "targets": targets,
            "targets_passing": sum(1 for t in targets if all(t["checks"].values())),
            "pass": bool(targets) and full and all(all(t["checks"].values()) for t in targets),
        }

    def geometry(self) -> dict[str, Any]:
        grid = self.grid
        assert grid is not None and self.accumulator is not None, "no sub-aperture added yet"
        fine = grid.fine
        return {
            "size_px": fine.size_px,
            "pixel_spacing_m": fine.spacing_m,
            "factor": grid.factor,
            "map_size_px": self.map_grid.size_px,
            "map_pixel_spacing_m": self.map_grid.spacing_m,
            "band_hz": list(self.accumulator.band_hz),
            "sin_theta": self.accumulator.sin_theta,
            "convention": "rows north to south (row 0 = north edge), columns west to east, centred on the map "
            "origin: east = (col - (n - 1) / 2) d, north = ((n - 1) / 2 - row) d",
            "normalisation": "a point target's peak equals its mean phase-history amplitude (sqrt(W))",
        }


CHIP_HALF_M, CHIP_STEP_M = 0.25, 0.004  # chips of the PNG: +-0.25 m at 4 mm


def write_chips_png(path: str, former: CoherentFormer, positions_m: NDArray) -> None:
    """Each target's neighbourhood of the coherent image (dB, 4 mm, 40 dB range) with the -3 dB contour."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    image, grid = former.image(), former.grid
    if image is None or grid is None:
        raise ValueError("coherent chips: no sub-aperture added yet")
    positions = np.asarray(positions_m)
    cols = int(math.ceil(math.sqrt(len(positions))))
    rows = int(math.ceil(len(positions) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 3 * rows), dpi=100, squeeze=False)
    axis = np.arange(-CHIP_HALF_M, CHIP_HALF_M + 1e-12, CHIP_STEP_M)
    for ax, (i, position) in zip(axes.ravel(), enumerate(positions)):
        try:
            chip = np.abs(interpolate(image, grid.fine, position[0] + axis, position[1] + axis[::-1]))
        except ValueError:
            ax.set_title(f"T{i}: outside the grid", fontsize=8)
            continue
        db = 20.0 * np.log10(np.maximum(chip, 1e-300) / chip.max())
        extent = (-CHIP_HALF_M, CHIP_HALF_M, -CHIP_HALF_M, CHIP_HALF_M)
        ax.imshow(db, cmap="gray", vmin=-40.0, vmax=0.0, extent=extent, origin="upper")
        ax.contour(axis, axis[::-1], db, levels=[-3.0103], colors="tab:red", linewidths=0.6)
        ax.set_title(f"T{i} ({position[0]:.1f}, {position[1]:.1f}) m", fontsize=8)
        ax.tick_params(labelsize=6)
    for ax in axes.ravel()[len(positions) :]:
        ax.axis("off")
    fig.suptitle("coherent CSAR image around each target (offset from truth, m; red: -3 dB)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
