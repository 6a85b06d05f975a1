"""Polar format algorithm for one sub-aperture, onto the map grid (ROS-free).

1. Polar samples: pulse p looks from the scene centre along r_p = apc_p / |apc_p|; its ground projection has
   length s_p = sin(theta_p) and azimuth phi_p. Sample (F, p) sits at k = 4 pi F s_p / c along phi_p,
   i.e. ku = k cos(phi_p - phi_c), kv = k sin(phi_p - phi_c) in the sub-aperture frame.
2. Inscribed rectangle: ku in [k_lo, sqrt(k_hi^2 - kv1^2)], |kv| <= kv1 = k_lo tan(dphi / 2), sampled at
   dk = 2 pi / L (L: rotated image extent). Guard bins and pulses beyond it feed the interpolation taps.
3. Two separable stages of Kaiser-windowed sinc interpolation (``taps`` >= 8): along frequency bins per
   pulse to the ku rows (keystone), then along the pulse index per row to the kv columns.
4. Optional Taylor window (nbar 4, -35 dB), zero-padded 2-D FFT: a baseband complex image on a rotated
   (u, v) grid of spacing = the map spacing.
5. Distortion correction and resampling: a ground point t appears in the PFA image where the exact phase
   -(4 pi F / c)(|t - apc| - |apc|) has its least-squares linear fit ku u' + kv v' over the support; this
   map t -> (u', v') is computed on a coarse grid, interpolated, and the image is sampled there by cubic
   splines, so every map pixel shows the true ground position (row/col convention of grid.ImageGrid).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from haps_model.params import SPEED_OF_LIGHT_MPS
from numpy.typing import NDArray
from scipy import fft as sfft
from scipy import ndimage, special

from .grid import ImageGrid, KSupport, rotation
from .rangecomp import PhaseHistory

C = SPEED_OF_LIGHT_MPS


@dataclass(frozen=True)
class ApertureGeometry:
    """Per-pulse look geometry relative to the scene centre."""

    azimuth_rad: NDArray  # (P,) unwrapped phi_p
    sin_theta: NDArray  # (P,) s_p
    centre_azimuth_rad: float

    @classmethod
    def from_apc(cls, apc_m: NDArray, centre_azimuth_rad: float | None = None) -> ApertureGeometry:
        unit = apc_m / np.linalg.norm(apc_m, axis=-1, keepdims=True)
        phi = np.unwrap(np.arctan2(unit[:, 1], unit[:, 0]))
        if centre_azimuth_rad is None:
            centre_azimuth_rad = 0.5 * float(phi.min() + phi.max())
        else:  # bring phi next to the requested centre
            phi = phi - 2.0 * math.pi * np.round((np.mean(phi) - centre_azimuth_rad) / (2.0 * math.pi))
        return cls(phi, np.hypot(unit[:, 0], unit[:, 1]), float(centre_azimuth_rad))

    @property
    def offset_rad(self) -> NDArray:
        return self.azimuth_rad - self.centre_azimuth_rad


def kaiser_sinc(offset: NDArray, taps: float, beta: float = 6.0) -> NDArray:
    """Interpolation kernel sinc(x) w(x), Kaiser window over |x| < taps / 2."""
    half = taps / 2.0
    arg = np.clip(1.0 - (offset / half) ** 2, 0.0, None)
    return np.sinc(offset) * special.i0(beta * np.sqrt(arg)) / special.i0(beta)


def interpolate_rows(values: NDArray, position: NDArray, taps: int, scale: float = 1.0) -> NDArray:
    """values (R, M) sampled at integer positions; returns values at fractional ``position`` (R, Q).

    ``scale`` > 1 (output spacing in input samples) widens the kernel to sinc(x / s) / s with s = 0.85 scale
    and 2 x taps x s support: a low-pass just above the output Nyquist (flat over the image), so content
    (noise) the output grid cannot hold is filtered out instead of aliased. Taps reaching outside [0, M) read
    zeros; positions outside [0, M - 1] give 0. The kernel is read from a finely sampled table.
    """
    rows, count = values.shape
    if scale > 1.0:
        scale, taps = max(1.0, 0.85 * float(scale)), 2 * taps
    else:
        scale = 1.0
    half = int(math.ceil(taps * scale / 2.0))
    width = 2.0 * half / scale  # kernel support in kernel units
    table_x = np.linspace(-width / 2.0, width / 2.0, 64 * int(math.ceil(width)) + 1)
    table = kaiser_sinc(table_x, width) / scale
    pad = half + 1
    padded = np.zeros((rows, count + 2 * pad), dtype=values.dtype)
    padded[:, pad : pad + count] = values
    base = np.clip(np.floor(position).astype(np.int64), -pad, count + pad - 2 * half - 1)
    offsets = np.arange(-half + 1, half + 1)
    weight = np.interp((position[..., None] - (base[..., None] + offsets)) / scale, table_x, table, left=0.0, right=0.0)
    row_start = (np.arange(rows) * padded.shape[1] + pad).reshape((rows,) + (1,) * (position.ndim - 1))
    gathered = padded.ravel()[(base + row_start)[..., None] + offsets]
    out = np.einsum("...k,...k->...", gathered, weight)
    inside = (position >= 0.0) & (position <= count - 1)
    return np.where(inside, out, 0.0)


def inscribed_support(
    ph: PhaseHistory,
    geometry: ApertureGeometry,
    nominal_half_arc_rad: float,
    band_hz: tuple[float, float],
    dk: float,
    window: str,
) -> KSupport:
    """The rectangle inscribed in the annular sector of the nominal band and arc, sampled at dk."""
    s_min, s_max = float(geometry.sin_theta.min()), float(geometry.sin_theta.max())
    k_lo = 4.0 * math.pi * band_hz[0] * s_max / C
    k_hi = 4.0 * math.pi * band_hz[1] * s_min / C
    kv1 = k_lo * math.tan(nominal_half_arc_rad)
    ku1 = math.sqrt(k_hi**2 - kv1**2)
    nu = int(math.floor((ku1 - k_lo) / dk)) + 1
    nv = 2 * int(math.floor(kv1 / dk)) + 1
    if nu < 4 or nv < 4:
        raise ValueError(f"sub-aperture support {nu} x {nv} k-samples is too small (arc or grid too small)")
    ku = 0.5 * (k_lo + ku1) + (np.arange(nu) - (nu - 1) / 2.0) * dk
    kv = (np.arange(nv) - (nv - 1) / 2.0) * dk
    return KSupport(geometry.centre_azimuth_rad, ku, kv, window)


def polar_to_rectangular(ph: PhaseHistory, geometry: ApertureGeometry, support: KSupport, taps: int) -> NDArray:
    """Two-stage separable interpolation of S(F, p) onto the (ku, kv) rectangle, shape (Nu, Nv)."""
    offset = geometry.offset_rad
    order = np.argsort(offset)
    if not (np.all(order == np.arange(offset.size)) or np.all(order == np.arange(offset.size)[::-1])):
        raise ValueError("pulse azimuths are not monotonic within the sub-aperture")
    data, offset, sin_theta = ph.data[order], offset[order], geometry.sin_theta[order]
    df = float(ph.freq_hz[1] - ph.freq_hz[0])
    # stage 2 positions first: only the pulses its kernel reaches go through stage 1
    angle = np.arctan2(support.kv[None, :], support.ku[:, None])  # (Nu, Nv)
    position = np.interp(angle, offset, np.arange(offset.size), left=-1.0, right=offset.size + 1.0)
    scale2 = float(np.median(np.diff(position, axis=1)))
    reach = int(math.ceil(taps * max(1.0, scale2))) + 2
    first = max(0, int(math.floor(position.min())) - reach)
    last = min(offset.size, int(math.ceil(position.max())) + reach + 1)
    data, offset, sin_theta, position = data[first:last], offset[first:last], sin_theta[first:last], position - first
    # stage 1: per pulse, F such that ku = 4 pi F s_p cos(dphi_p) / c
    freq = support.ku[None, :] * C / (4.0 * math.pi * sin_theta[:, None] * np.cos(offset)[:, None])
    scale1 = float(np.median(np.diff(freq, axis=1))) / df if support.ku.size > 1 else 1.0
    stage1 = interpolate_rows(data, (freq - ph.freq_hz[0]) / df, taps, scale1)  # (P, Nu)
    # stage 2: per ku row, along the pulse index to the kv columns
    return interpolate_rows(stage1.T, position, taps, scale2)


def rotated_image(kdata: NDArray, support: KSupport, size_px: int) -> NDArray:
    """Windowed, zero-padded 2-D FFT: baseband image on the (u, v) grid, index [a, b] = (u, v) / d + N // 2."""
    wu, wv = support.weights()
    padded = np.zeros((size_px, size_px), dtype=complex)
    nu, nv = kdata.shape
    iu, iv = size_px // 2 - (nu - 1) // 2, size_px // 2 - (nv - 1) // 2
    padded[iu : iu + nu, iv : iv + nv] = kdata * wu[:, None] * wv[None, :]
    # normalised by the window sum: a target's peak equals its mean phase-history amplitude
    return sfft.fftshift(sfft.fft2(sfft.ifftshift(padded), workers=-1)) / (wu.sum() * wv.sum())


def distortion_map(
    ph: PhaseHistory, geometry: ApertureGeometry, support: KSupport, east: NDArray, north: NDArray, samples: int = 5
) -> tuple[NDArray, NDArray]:
    """PFA image position (u', v') of ground points (east, north): least-squares linear-phase fit."""
    pulses = np.unique(np.linspace(0, ph.num_pulses - 1, samples).round().astype(int))
    band = (support.ku[0], support.ku[-1])
    fk = []
    for p in pulses:
        k_radial = np.linspace(band[0], band[-1], samples) / math.cos(geometry.offset_rad[p])
        fk.append((p, k_radial * C / (4.0 * math.pi * geometry.sin_theta[p])))
    rows_ku, rows_kv, rows_phase = [], [], []
    t = np.stack([np.ravel(east), np.ravel(north), np.zeros(np.size(east))], axis=-1)
    for p, freqs in fk:
        apc = ph.apc_m[p]
        dr = np.linalg.norm(t - apc, axis=-1) - np.linalg.norm(apc)
        k = 4.0 * math.pi * freqs * geometry.sin_theta[p] / C
        rows_ku.append(k * math.cos(geometry.offset_rad[p]))
        rows_kv.append(k * math.sin(geometry.offset_rad[p]))
        rows_phase.append(-(4.0 * math.pi * freqs[None, :] / C) * dr[:, None])
    design = np.stack([np.concatenate(rows_ku), np.concatenate(rows_kv), np.ones(sum(map(len, rows_ku)))], axis=-1)
    phase = np.concatenate(rows_phase, axis=1)  # (npix, samples)
    solution = phase @ np.linalg.pinv(design).T
    return solution[:, 0].reshape(np.shape(east)), solution[:, 1].reshape(np.shape(east))


def resample_to_map(
    image_uv: NDArray,
    rot_spacing_m: float,
    ph: PhaseHistory,
    geometry: ApertureGeometry,
    support: KSupport,
    grid: ImageGrid,
    coarse: int = 17,
) -> NDArray:
    """Sample the rotated PFA image at the distortion-corrected position of every map pixel (cubic)."""
    axis = np.linspace(grid.axis_m[0], grid.axis_m[-1], coarse)
    ce, cn = np.meshgrid(axis, axis[::-1], indexing="xy")
    to_uv = rotation(support.azimuth_rad)
    u_c, v_c = distortion_map(ph, geometry, support, ce, cn)
    # interpolate only the small, smooth departure from the rotation (spline edges then do no harm)
    du_c = u_c - (to_uv[0, 0] * ce + to_uv[0, 1] * cn)
    dv_c = v_c - (to_uv[1, 0] * ce + to_uv[1, 1] * cn)
    east, north = grid.east_north()
    # bilinear, separable: coarse rows follow the map rows (north down), coarse columns the map columns
    weights = _linear_weights((grid.axis_m - axis[0]) / (axis[1] - axis[0]), coarse)
    u = to_uv[0, 0] * east + to_uv[0, 1] * north + weights[::-1] @ du_c[::-1] @ weights.T
    v = to_uv[1, 0] * east + to_uv[1, 1] * north + weights[::-1] @ dv_c[::-1] @ weights.T
    centre = image_uv.shape[0] // 2
    coords = [u / rot_spacing_m + centre, v / rot_spacing_m + centre]
    out = np.empty(u.shape, dtype=complex)
    for part, target in ((image_uv.real, "real"), (image_uv.imag, "imag")):
        # float32 splines: half the memory traffic, rounding far below the image's dynamic range
        coefficients = ndimage.spline_filter(part.astype(np.float32), order=3, output=np.float32)
        values = ndimage.map_coordinates(
            coefficients, coords, order=3, prefilter=False, output=np.float32, mode="constant", cval=0.0
        )
        if target == "real":
            out.real = values
        else:
            out.imag = values
    return out


def _linear_weights(position: NDArray, count: int) -> NDArray:
    """Matrix W (len(position), count) of linear interpolation at fractional indices ``position``."""
    base = np.clip(np.floor(position).astype(int), 0, count - 2)
    frac = position - base
    weights = np.zeros((position.size, count))
    weights[np.arange(position.size), base] = 1.0 - frac
    weights[np.arange(position.size), base + 1] = frac
    return weights


def rotated_size(grid: ImageGrid) -> int:
    """Rotated-grid pixels covering the map grid at any azimuth, at the map spacing."""
    return sfft.next_fast_len(int(math.ceil(grid.size_px * math.sqrt(2.0))) + 8)


@dataclass(frozen=True)
class PfaResult:
    image: NDArray  # (n, n) complex on the map grid, baseband
    support: KSupport
    geometry: ApertureGeometry


def form_pfa(
    ph: PhaseHistory,
    grid: ImageGrid,
    nominal_half_arc_rad: float,
    band_hz: tuple[float, float],
    window: str = "rect",
    taps: int = 8,
    centre_azimuth_rad: float | None = None,
) -> PfaResult:
    """PFA image of one sub-aperture on ``grid`` (see the module docstring)."""
    if taps < 8 or taps % 2:
        raise ValueError(f"ground_station.interpolation_taps: must be an even number >= 8, got {taps!r}")
    geometry = ApertureGeometry.from_apc(ph.apc_m, centre_azimuth_rad)
    size = rotated_size(grid)
    dk = 2.0 * math.pi / (size * grid.spacing_m)
    support = inscribed_support(ph, geometry, nominal_half_arc_rad, band_hz, dk, window)
    kdata = polar_to_rectangular(ph, geometry, support, taps)
    image_uv = rotated_image(kdata, support, size)
    image = resample_to_map(image_uv, grid.spacing_m, ph, geometry, support, grid)
    return PfaResult(image=image, support=support, geometry=geometry)
