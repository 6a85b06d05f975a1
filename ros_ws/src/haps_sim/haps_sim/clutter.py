"""Distributed clutter for the echo synthesis: a seeded sigma_0 reflectivity field in the phase-history domain.

The field: one scatterer per cell of a square lattice of spacing d (``ClutterSpec.cell_m``) inside the clutter
disc, complex Gaussian with E|a|^2 = sigma_0 d^2 (a point target of RCS sigma_0 x cell area each). Any lattice
finer than the image's resolution gives a stationary mean power sigma_0 per m^2 in the image (Poisson
summation: the reciprocal lattice 2 pi / d lies outside the support of |PSF|^2's spectrum when d < 2 pi /
|K| with |K| the diagonal of the k-space rectangle, 1.0 m for a 10 deg sub-aperture).

Synthesis (per pulse, no loop over scatterers): far field about the scene centre, |x - apc| - |apc| ~ -r.x
with r = apc / |apc|, so the phase history of the field is its 2-D spectrum
S(F, p) = sum_i a_i exp(+j k . x_i), k = (4 pi F / c) (r_east, r_north), on the k-space line of pulse p.
The spectrum is computed once by a 2x zero-padded 2-D FFT (periodic in k with period 2 pi / d, as any
lattice's), and read at every (F, p) with a separable 6 x 6 Kaiser-sinc interpolation. The echo is then
G(f) exp(-j 2 pi (f_c + f) 2 |apc| / c) S(f_c + f, p) over |f| <= B / 2 (band-limited, like the receiver),
inverse-transformed onto the pulse's fast-time window.

Approximations (docs/imaging.md): the far field drops the wavefront curvature (|x|^2 - (r.x)^2) / (2 R),
up to 0.18 m at the edge of a 180 m disc at 20 km, so a clutter scatterer is imaged up to that far from
where an exact point target would be and defocuses in a coherent full-circle image; the amplitude uses the
range and antenna gain of the scene centre (R^-4 varies by 0.1 dB across the disc); the presum's boxcar
Doppler loss (at most 0.22 dB at the scene edge) is not applied. None of these changes the clutter's mean
power in an image by more than 0.1 dB.
"""

from __future__ import annotations

import math

import numpy as np
from haps_model.params import SPEED_OF_LIGHT_MPS
from haps_model.scene import ClutterSpec
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray
from scipy import fft as sfft
from scipy import special

C = SPEED_OF_LIGHT_MPS
KERNEL_TAPS = 6  # per axis; on the 2x oversampled spectrum the interpolation error is about -44 dB
KERNEL_BETA = 6.0


def _kaiser_sinc(offset: NDArray) -> NDArray:
    half = KERNEL_TAPS / 2.0
    arg = np.clip(1.0 - (offset / half) ** 2, 0.0, None)
    return np.sinc(offset) * special.i0(KERNEL_BETA * np.sqrt(arg)) / special.i0(KERNEL_BETA)


_TAPS = np.arange(-KERNEL_TAPS // 2 + 1, KERNEL_TAPS // 2 + 1)
_STEPS = 2048  # fractional positions tabulated per sample: the weights are off by at most 1/4096 sample
_TABLE = _kaiser_sinc(np.arange(_STEPS + 1)[:, None] / _STEPS - _TAPS[None, :])  # (steps + 1, taps)


def _weights(position: NDArray) -> tuple[NDArray, NDArray]:
    """(first tap index, kernel weights (Q, taps)) at fractional sample positions, from the table."""
    base = np.floor(position)
    row = np.rint((position - base) * _STEPS).astype(np.int64)
    return base.astype(np.int64), _TABLE[row]


class ClutterField:
    """The seeded lattice of complex Gaussian scatterers (unit mean power per cell, scaled by the caller)."""

    def __init__(self, spec: ClutterSpec):
        self.spec = spec
        d = spec.cell_m
        count = int(math.ceil(spec.diameter_m / d))
        self.centre_index = count // 2
        offsets = (np.arange(count) - (count - 1) / 2.0) * d  # lattice symmetric about the scene centre
        east, north = np.meshgrid(offsets, offsets, indexing="ij")
        inside = np.hypot(east, north) <= spec.diameter_m / 2.0
        rng = np.random.default_rng([spec.seed, 0xC1A7])
        amplitude = (rng.standard_normal((count, count)) + 1j * rng.standard_normal((count, count))) / math.sqrt(2.0)
        self.amplitude = np.where(inside, amplitude, 0.0)  # E|a|^2 = 1 inside the disc
        self.positions_m = np.stack([east[inside], north[inside]], axis=-1)
        self.offset_m = (self.centre_index - (count - 1) / 2.0) * d  # lattice point c sits at this offset
        self.size = sfft.next_fast_len(2 * count)
        padded = np.zeros((self.size, self.size), dtype=complex)
        rows = (np.arange(count) - self.centre_index) % self.size
        padded[np.ix_(rows, rows)] = self.amplitude
        # spectrum[i, l] = sum a exp(+j 2 pi (i m' + l n') / M), m' = m - centre: the field at k = 2 pi (i, l) / (M d)
        self.spectrum = sfft.ifft2(padded) * self.size**2
        self.dk = 2.0 * math.pi / (self.size * d)
        # every taps x taps neighbourhood of the periodic spectrum as a view: windows[i, l] = spectrum[i + a, l + b]
        # (indices mod size), so an interpolation gathers one window per point (no per-tap index arithmetic)
        wrapped = np.concatenate([self.spectrum, self.spectrum[: KERNEL_TAPS - 1]], axis=0)
        wrapped = np.concatenate([wrapped, wrapped[:, : KERNEL_TAPS - 1]], axis=1)
        self._windows = sliding_window_view(wrapped, (KERNEL_TAPS, KERNEL_TAPS))

    @property
    def num_cells(self) -> int:
        return int(self.positions_m.shape[0])

    def direct(self, k_east: NDArray, k_north: NDArray) -> NDArray:
        """sum_i a_i exp(+j k . x_i) by direct summation (reference for tests; O(cells x points))."""
        a = self.amplitude[self.amplitude != 0.0]
        phase = np.multiply.outer(np.ravel(k_east), self.positions_m[:, 0])
        phase += np.multiply.outer(np.ravel(k_north), self.positions_m[:, 1])
        return (np.exp(1j * phase) @ a).reshape(np.shape(k_east))

    def spectrum_at(self, k_east: NDArray, k_north: NDArray) -> NDArray:
        """sum_i a_i exp(+j k . x_i) at arbitrary k (rad/m), by interpolation of the periodic FFT spectrum."""
        shape = np.shape(k_east)
        ke, kn = np.ravel(k_east), np.ravel(k_north)
        base_e, weight_e = _weights(ke / self.dk)  # (Q,), (Q, T)
        base_n, weight_n = _weights(kn / self.dk)
        values = self._windows[(base_e + _TAPS[0]) % self.size, (base_n + _TAPS[0]) % self.size]  # (Q, T, T)
        out = np.einsum("qa,qa->q", np.matmul(values, weight_n[:, :, None])[:, :, 0], weight_e)
        # the lattice point at index c sits offset_m from the origin in both axes: a linear phase in k
        return (out * np.exp(1j * (ke + kn) * self.offset_m)).reshape(shape)


def chirp_spectrum(pulse_duration_s: float, chirp_rate_hz_per_s: float, sample_rate_hz: float, length: int) -> NDArray:
    """DFT (length ``length``) of the sampled chirp centred on t = 0, divided by f_s: about its spectrum G(f)."""
    half = int(math.floor(pulse_duration_s * sample_rate_hz / 2.0))
    n = np.arange(-half - 1, half + 2)
    u = n / sample_rate_hz
    chirp = np.where(np.abs(u) <= pulse_duration_s / 2.0, np.exp(1j * math.pi * chirp_rate_hz_per_s * u**2), 0.0)
    buffer = np.zeros(length, dtype=complex)
    buffer[n % length] = chirp
    return sfft.fft(buffer) / sample_rate_hz


def fft_length(num_samples: int, pulse_duration_s: float, sample_rate_hz: float) -> int:
    """Window plus one pulse, so the circular synthesis does not wrap the chirp of the farthest cell."""
    return sfft.next_fast_len(num_samples + int(math.ceil(pulse_duration_s * sample_rate_hz)) + 3)
