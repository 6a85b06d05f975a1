"""Range compression and the scene-centre-referenced phase history (ROS-free).

For pulse p with samples at fast time t = t0_p + n / f_s (t0_p = 2 range_start_m / c), the DFT of the
echo of a target at slant range R is A G(f) exp(-j 2 pi (f_c + f) 2R / c) exp(+j 2 pi f t0_p), with G the
spectrum of the transmitted chirp. Matched filtering with amplitude equalisation over the nominal band
(|f| <= B/2: X conj(G) / |G|^2, i.e. the matched filter followed by a flat spectral weight, so that the
range response is that of a rectangular spectrum of width exactly B) and the removal of the reference
phase of the scene centre at range R0_p = |apc_p| give

    S(F, p) = sum_i A_i exp(-j 4 pi F (R_i - R0_p) / c),   F = f_c + f,

the phase history PFA and backprojection expect (docs/imaging.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from haps_model.params import SPEED_OF_LIGHT_MPS, RadarParams
from numpy.typing import NDArray
from scipy import fft as sfft

C = SPEED_OF_LIGHT_MPS


@dataclass(frozen=True)
class PhaseHistory:
    """Range-compressed, scene-centre-referenced data S(F, p) of a set of pulses."""

    freq_hz: NDArray  # (Nf,) RF frequency F of each column, ascending
    data: NDArray  # (P, Nf) complex
    apc_m: NDArray  # (P, 3) antenna phase centre, map frame
    t_s: NDArray  # (P,) pulse time

    @property
    def num_pulses(self) -> int:
        return int(self.t_s.size)


def reference_spectrum(radar: RadarParams, sample_rate_hz: float, nfft: int) -> NDArray:
    """DFT (length nfft) of the sampled transmit chirp centred on t = 0 (negative times wrapped)."""
    kr = radar.pulse_bandwidth_hz / radar.pulse_duration_s
    half = int(math.floor(radar.pulse_duration_s * sample_rate_hz / 2.0))
    n = np.arange(-half - 1, half + 2)
    u = n / sample_rate_hz
    chirp = np.where(np.abs(u) <= radar.pulse_duration_s / 2.0, np.exp(1j * math.pi * kr * u**2), 0.0)
    buffer = np.zeros(nfft, dtype=complex)
    buffer[n % nfft] = chirp
    return sfft.fft(buffer)


def fft_length(radar: RadarParams, num_samples: int, sample_rate_hz: float) -> int:
    """Linear (not circular) correlation length: Ns + chirp samples, rounded to a fast FFT size."""
    return sfft.next_fast_len(num_samples + int(math.ceil(radar.pulse_duration_s * sample_rate_hz)) + 3)


def phase_history(
    radar: RadarParams,
    iq: NDArray,
    range_start_m: NDArray,
    apc_m: NDArray,
    t_s: NDArray,
    sample_rate_hz: float,
    guard_bins: int = 8,
    chunk_pulses: int = 512,
) -> PhaseHistory:
    """S(F, p) for |F - f_c| <= B / 2 plus ``guard_bins`` bins each side (interpolation support); chunked."""
    pulses, ns = iq.shape
    nfft = fft_length(radar, ns, sample_rate_hz)
    freqs = sfft.fftfreq(nfft, 1.0 / sample_rate_hz)
    band = np.flatnonzero(np.abs(freqs) <= radar.pulse_bandwidth_hz / 2.0 + guard_bins * sample_rate_hz / nfft + 1e-6)
    band = band[np.argsort(freqs[band])]
    f = freqs[band]
    reference = reference_spectrum(radar, sample_rate_hz, nfft)[band]
    equaliser = np.conj(reference) / np.abs(reference) ** 2
    rf = radar.carrier_frequency_hz + f
    out = np.empty((pulses, band.size), dtype=np.complex128)
    centre_range = np.linalg.norm(apc_m, axis=-1)
    for first in range(0, pulses, chunk_pulses):
        rows = slice(first, min(first + chunk_pulses, pulses))
        spectrum = sfft.fft(iq[rows], nfft, axis=1)[:, band]
        delay_ref = 2.0 * centre_range[rows, None] / C
        start = 2.0 * np.asarray(range_start_m)[rows, None] / C
        out[rows] = spectrum * equaliser * np.exp(2j * math.pi * (rf * delay_ref - f * start))
    return PhaseHistory(freq_hz=rf, data=out, apc_m=np.asarray(apc_m, dtype=float), t_s=np.asarray(t_s, dtype=float))
