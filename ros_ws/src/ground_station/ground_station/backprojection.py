"""Time-domain backprojection on arbitrary ground points: the exact reference for PFA (ROS-free).

I(x) = sum_p sum_F w(F, p) S(F, p) exp(+j 4 pi F dR_p(x) / c), dR_p(x) = |x - apc_p| - |apc_p|, with the
exact 3-D range (no far-field approximation). The inner sum over F is a range profile, computed per pulse by
a zero-padded inverse FFT (``upsample`` x) and read by linear interpolation; pulses and pixels are processed
in chunks so memory stays bounded whatever their number. ``support`` restricts and weights the (F, p)
samples exactly like the PFA rectangle and window (plus the polar area element k), so the two images
share one point-spread function.
"""

from __future__ import annotations

import math

import numpy as np
from haps_model.params import SPEED_OF_LIGHT_MPS
from numpy.typing import NDArray

from .grid import KSupport
from .pfa import ApertureGeometry
from .rangecomp import PhaseHistory

C = SPEED_OF_LIGHT_MPS


def support_weights(ph: PhaseHistory, geometry: ApertureGeometry, support: KSupport) -> NDArray:
    """w(F, p): window inside the rectangle, 0 outside, times k / k_mid (polar area element)."""
    k = 4.0 * math.pi * ph.freq_hz[None, :] * geometry.sin_theta[:, None] / C
    ku = k * np.cos(geometry.offset_rad)[:, None]
    kv = k * np.sin(geometry.offset_rad)[:, None]
    half = support.dk / 2.0
    wu, wv = support.weights()
    inside = (
        (ku >= support.ku[0] - half)
        & (ku <= support.ku[-1] + half)
        & (kv >= support.kv[0] - half)
        & (kv <= support.kv[-1] + half)
    )
    fu = np.interp(ku, support.ku, wu)  # window value at the exact sample position
    fv = np.interp(kv, support.kv, wv)
    return np.where(inside, fu * fv, 0.0) * k / np.mean(support.ku)


def backproject(
    ph: PhaseHistory,
    east_m: NDArray,
    north_m: NDArray,
    weights: NDArray | None = None,
    upsample: int = 16,
    chunk_pixels: int = 16384,
    chunk_pulses: int = 64,
) -> NDArray:
    """Complex image at ground points (east, north, 0); any array shape, returned in that shape."""
    shape = np.shape(east_m)
    points = np.stack([np.ravel(east_m), np.ravel(north_m), np.zeros(np.size(east_m))], axis=-1)
    data = ph.data if weights is None else ph.data * weights
    used = np.flatnonzero(np.any(data != 0.0, axis=1))  # pulses outside the support contribute nothing
    if used.size < ph.num_pulses:
        ph = PhaseHistory(ph.freq_hz, ph.data[used], ph.apc_m[used], ph.t_s[used])
        data = data[used]
    df = float(ph.freq_hz[1] - ph.freq_hz[0])
    f_ref = float(ph.freq_hz[0])
    nf = ph.freq_hz.size
    length = upsample * int(2 ** math.ceil(math.log2(nf)))
    bin_m = C / (2.0 * length * df)  # dR per profile sample
    image = np.zeros(points.shape[0], dtype=complex)
    square = np.sum(points**2, axis=-1)
    phase_per_m = np.float32(4.0 * math.pi * f_ref / C)
    inverse_bin = 1.0 / bin_m
    for p0 in range(0, ph.num_pulses, chunk_pulses):
        rows = slice(p0, min(p0 + chunk_pulses, ph.num_pulses))
        # profile[m] = sum_n a_n exp(j 2 pi n m / L): the sum over F at dR = m bin_m (referenced to f_ref);
        # shifted so dR = 0 sits at L / 2, plus one wrapped sample for the linear interpolation
        profiles = np.fft.fftshift(np.fft.ifft(data[rows], n=length, axis=1) * length, axes=1)
        profiles = np.concatenate([profiles, profiles[:, :1]], axis=1).astype(np.complex64)
        flat = profiles.ravel()
        row_offset = (np.arange(profiles.shape[0]) * (length + 1) + length // 2)[:, None]
        apc = ph.apc_m[rows]
        centre = np.linalg.norm(apc, axis=-1)[:, None]
        for x0 in range(0, points.shape[0], chunk_pixels):
            px = slice(x0, x0 + chunk_pixels)
            # |x - a| - |a| = (|x|^2 - 2 x.a) / (|x - a| + |a|): exact and free of cancellation
            numerator = square[None, px] - 2.0 * (apc @ points[px].T)
            dr = numerator / (np.sqrt(numerator + centre**2) + centre)
            pos = dr * inverse_bin
            base = np.floor(pos)
            frac = (pos - base).astype(np.float32)
            index = base.astype(np.int64) + row_offset
            lo = flat[index]
            value = lo + frac * (flat[index + 1] - lo)
            phase = phase_per_m * dr.astype(np.float32)
            image[px] += np.sum(value * (np.cos(phase) + 1j * np.sin(phase)), axis=0)
    norm = float(np.sum(weights)) if weights is not None else float(data.size)
    return image.reshape(shape) / norm
