"""Raw SAR echoes of a point-target scene, presummed, as the platform would record them (ROS-free).

Echo model (docs/imaging.md):

* Transmit pulse: baseband LFM chirp g(u) = exp(j pi K u^2) for |u| <= T_p / 2, K = B / T_p, centred on
  u = 0, so the echo of a target at slant range R is g(t - 2R/c) exp(-j 2 pi f_c 2R/c) (stop-and-hop).
* Amplitude: point-target radar equation, received power
  P_r = P_t G_t G_r lambda^2 sigma / ((4 pi)^3 R^4 L_s), times the two-way antenna pattern; samples are
  volts across 1 ohm, so |s|^2 is power in W.
* Antenna pattern: one-way power pattern sinc^2(0.886 psi / alpha) of the angle psi off boresight, with
  alpha the -3 dB beamwidth (15 deg), boresight from the antenna to ``aim_m`` (the scene centre for
  CSAR); the two-way power pattern is its square, so the echo amplitude carries one factor of it.
* Noise: circular complex Gaussian, band-limited to |f| <= B_w / 2 with the in-band density k T F_n of the
  receiver noise of eq. 23 (so E|n|^2 = k T F_n B_w per raw sample, all of it in the band the ground station
  compresses), divided by the presum factor.
* Clutter (``scene.clutter``): a seeded sigma_0 reflectivity field over a disc, synthesised in the phase-history
  domain and band-limited to B_w (haps_sim.clutter); added to the exact point-target echoes.
* Fast time: sample n of pulse p is at t = 2 range_start_m[p] / c + n / f_s, f_s = oversampling B_w; the
  gate start is quantised to multiples of c / (2 f_s) and placed so that the window covers the scene
  (slant extent of its diameter) plus one pulse length plus a margin on both sides.
* Presumming: presummed pulse p is the mean of ``presum`` raw pulses at t_s[p] + (k - (presum-1)/2) / PRF.
  Within that span the antenna follows apc + v tau + a tau^2 / 2. The fast path sums the raw pulses in
  closed form: over a sub-group the range is linear in tau, so the carrier and chirp phases of the raw
  pulses form a geometric series, and the pulses whose chirp covers a sample form a contiguous run.
  Sub-groups are made short enough that the quadratic range term stays below ``phase_tolerance_rad``.
  ``exact_presum=True`` synthesises every raw pulse and averages (reference for tests).
* Steered presum (``steer_presum``, the coverage tiles): before averaging, each raw pulse's carrier phase is
  referred to the scene centre's (the frame origin's) range at the presummed pulse, i.e. multiplied by
  exp(+j 2 pi f_c 2 (|apc(tau_k)| - |apc(0)|) / c): an azimuth prefilter centred on the scene centre's own
  Doppler. A tile is seen squinted away from boresight (its centre's range rate reaches 6 m/s at the edges of a
  pass), and a plain mean would null its echo there; steered, the presum passes the tile's own band about that
  Doppler, and the bearing-rate presum rule of the CSAR circle applies. The range walk within a presum span is
  not steered (the chirp envelope moves |dR/dt| presum / PRF, below 0.2 range cell within a ring tile's arc).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from haps_model import radar as radar_model
from haps_model.coverage import one_way_pattern
from haps_model.echo_block import EchoBlock
from haps_model.params import SPEED_OF_LIGHT_MPS, ParameterError, RadarParams, db_to_linear
from haps_model.scene import Scene, scene_from_parameters
from numpy.typing import ArrayLike, NDArray
from scipy import fft as sfft

from .clutter import ClutterField, chirp_spectrum, fft_length

C = SPEED_OF_LIGHT_MPS
CLUTTER_CHUNK_PULSES = 64


class EchoSynthesizer:
    """Presummed baseband echoes of ``scene`` for a radar ``radar`` (haps_model RadarParams)."""

    def __init__(
        self,
        radar: RadarParams,
        scene: Scene,
        seed: int = 0,
        *,
        oversampling: float = 1.2,
        presum_margin: float = 4.0,
        range_margin_m: float = 20.0,
        phase_tolerance_rad: float = 1.0e-3,
        num_samples: int | None = None,
        steer_presum: bool = False,
    ):
        for name, value, low in (("oversampling", oversampling, 1.2), ("presum_margin", presum_margin, 1.0)):
            if not (math.isfinite(value) and value >= low):
                raise ParameterError(f"echo.{name}: must be >= {low}, got {value!r}")
        if not (math.isfinite(range_margin_m) and range_margin_m >= 0.0):
            raise ParameterError(f"echo.range_margin_m: must be >= 0, got {range_margin_m!r}")
        if not (math.isfinite(phase_tolerance_rad) and phase_tolerance_rad > 0.0):
            raise ParameterError(f"echo.phase_tolerance_rad: must be > 0, got {phase_tolerance_rad!r}")
        self.radar = radar
        self.scene = scene
        self.seed = int(seed)
        self.oversampling = float(oversampling)
        self.presum_margin = float(presum_margin)
        self.range_margin_m = float(range_margin_m)
        self.phase_tolerance_rad = float(phase_tolerance_rad)
        self.sample_rate_hz = self.oversampling * radar.pulse_bandwidth_hz
        self.chirp_rate_hz_per_s = radar.pulse_bandwidth_hz / radar.pulse_duration_s
        self.range_bin_m = C / (2.0 * self.sample_rate_hz)
        self.clutter_field = None if scene.clutter is None else ClutterField(scene.clutter)
        self.steer_presum = bool(steer_presum)
        self._num_samples: int | None = None
        if num_samples is not None:
            needed = self.n_samples()
            if isinstance(num_samples, bool) or int(num_samples) != num_samples or num_samples < needed:
                raise ParameterError(
                    f"echo.num_samples: {num_samples!r} is shorter than the {needed} samples the scene of diameter "
                    f"{scene.diameter_m!r} m needs"
                )
            self._num_samples = int(num_samples)

    # ----------------------------------------------------------------- sizes
    @property
    def noise_power_w(self) -> float:
        """k T F_n B_w, the receiver noise power per raw complex sample (the noise term of eq. 23)."""
        return radar_model.receiver_noise_power_w(self.radar)

    def nyquist_pulses_per_circle(self, ring_radius_m: float, altitude_m: float) -> float:
        """4 pi D sin(theta) / lambda_min: presummed pulses a full circle needs for the scene (docs/imaging.md)."""
        sin_theta = ring_radius_m / math.hypot(ring_radius_m, altitude_m)
        wavelength_min = C / (self.radar.carrier_frequency_hz + self.radar.pulse_bandwidth_hz / 2.0)
        return 4.0 * math.pi * self.scene.diameter_m * sin_theta / wavelength_min

    def presum_factor(self, ring_radius_m: float, altitude_m: float, revolution_s: float) -> int:
        """Raw pulses per presummed pulse: PRF T_rev / (margin x angular Nyquist count), at least 1."""
        for name, value in (
            ("ring_radius_m", ring_radius_m),
            ("altitude_m", altitude_m),
            ("revolution_s", revolution_s),
        ):
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"presum_factor: {name} must be positive, got {value!r}")
        needed = self.presum_margin * self.nyquist_pulses_per_circle(ring_radius_m, altitude_m)
        return max(1, int(math.floor(self.radar.prf_hz * revolution_s / needed)))

    def n_samples(self) -> int:
        """Fast-time samples per pulse: the scene's slant extent at the far beam edge, one pulse, two margins.

        The window length is fixed for the synthesizer (every block has the same Ns); the sample rate is
        oversampling x B_w >= 1.2 B_w; rounded up to a multiple of 8 plus one bin for gate quantisation.
        ``num_samples`` (constructor) lengthens the window (the gate start stays), e.g. so that a coverage tile's
        gate has the Ns of the CSAR gate it shares a /downlink/echo message with.
        """
        if self._num_samples is not None:
            return self._num_samples
        sin_far = math.sin(self.radar.far_edge_angle_rad)
        span_m = self.scene.diameter_m * sin_far + 2.0 * self.range_margin_m + C * self.radar.pulse_duration_s / 2.0
        count = int(math.ceil(span_m / self.range_bin_m)) + 1
        return 8 * int(math.ceil(count / 8))

    def range_gate_m(self, apc_m: NDArray) -> NDArray:
        """Slant range of sample 0 per pulse: R_centre - D sin(theta)/2 - margin - c T_p / 4, quantised down."""
        apc = np.asarray(apc_m, dtype=float)
        slant = np.linalg.norm(apc, axis=-1)
        sin_theta = np.hypot(apc[..., 0], apc[..., 1]) / slant
        start = (
            slant
            - 0.5 * self.scene.diameter_m * sin_theta
            - self.range_margin_m
            - C * self.radar.pulse_duration_s / 4.0
        )
        return np.floor(start / self.range_bin_m) * self.range_bin_m

    def pulse_times(self, start_s: float, duration_s: float, presum: int) -> NDArray:
        """Times of the presummed pulses whose raw pulses (at start + k / PRF) fit in [start, start + duration)."""
        interval = presum / self.radar.prf_hz
        count = int(math.floor(duration_s / interval + 1e-9))
        return start_s + np.arange(count) * interval + (presum - 1) / (2.0 * self.radar.prf_hz)

    # ------------------------------------------------------------ synthesis
    def synthesize(
        self,
        t_s: ArrayLike,
        apc_m: ArrayLike,
        radar_power_w: float,
        presum: int,
        *,
        velocity_mps: ArrayLike | None = None,
        acceleration_mps2: ArrayLike | None = None,
        aim_m: ArrayLike | None = None,
        noise: bool = True,
        exact_presum: bool = False,
    ) -> EchoBlock:
        """Presummed echoes at pulse times ``t_s`` (P,) with antenna phase centres ``apc_m`` (P, 3).

        ``velocity_mps`` / ``acceleration_mps2`` (P, 3) describe the motion over each presum span; when not
        given they are estimated from ``apc_m`` by finite differences (needs P >= 3). ``aim_m`` (3,) or
        (P, 3) is the boresight aim point (default: the scene centre).
        """
        t, apc, vel, acc, aim = self._check_inputs(
            t_s, apc_m, radar_power_w, presum, velocity_mps, acceleration_mps2, aim_m
        )
        ns = self.n_samples()
        gate = self.range_gate_m(apc)
        if exact_presum:
            iq = self._exact(apc, vel, acc, aim, gate, ns, radar_power_w, presum, noise, t)
        else:
            iq = self._fast(apc, vel, acc, aim, gate, ns, radar_power_w, presum)
            if noise:
                iq += self.receiver_noise(t, (t.size, ns), self.noise_power_w / presum)
        if self.clutter_field is not None:
            iq += self._clutter(apc, aim, gate, ns, radar_power_w)
        return EchoBlock(
            t_s=t,
            apc_m=apc,
            range_start_m=gate,
            sample_rate_hz=self.sample_rate_hz,
            presum=int(presum),
            iq=iq.astype(np.complex64),
        )

    def _check_inputs(self, t_s, apc_m, radar_power_w, presum, velocity_mps, acceleration_mps2, aim_m):
        t = np.asarray(t_s, dtype=float).reshape(-1)
        apc = np.asarray(apc_m, dtype=float)
        if apc.shape != (t.size, 3):
            raise ValueError(f"apc_m: expected shape ({t.size}, 3) for {t.size} pulse times, got {apc.shape}")
        if t.size == 0:
            raise ValueError("t_s: no pulses to synthesise")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(apc))):
            raise ValueError("t_s/apc_m: non-finite pulse time or antenna position")
        if isinstance(presum, bool) or int(presum) != presum or presum < 1:
            raise ValueError(f"presum: must be a positive integer, got {presum!r}")
        if not (math.isfinite(radar_power_w) and radar_power_w >= 0.0):
            raise ValueError(f"radar_power_w: must be a finite non-negative power, got {radar_power_w!r}")
        if velocity_mps is None:
            if t.size < 3:
                raise ValueError(f"velocity_mps: needed for a block of {t.size} pulses (fewer than 3 to difference)")
            velocity_mps = np.gradient(apc, t, axis=0, edge_order=2)
        vel = np.broadcast_to(np.asarray(velocity_mps, dtype=float), apc.shape)
        if acceleration_mps2 is None:
            acceleration_mps2 = np.gradient(vel, t, axis=0, edge_order=2) if t.size >= 3 else np.zeros_like(apc)
        acc = np.broadcast_to(np.asarray(acceleration_mps2, dtype=float), apc.shape)
        aim = np.broadcast_to(np.zeros(3) if aim_m is None else np.asarray(aim_m, dtype=float), apc.shape)
        return t, apc, vel, acc, aim

    def target_amplitude(
        self, apc: NDArray, aim: NDArray, target: int, radar_power_w: float
    ) -> tuple[NDArray, NDArray]:
        """(slant range, echo amplitude in sqrt(W)) of one target seen from ``apc`` (..., 3)."""
        return self._scatterer(apc, aim, self.scene.positions_m[target], self.scene.rcs_m2[target], radar_power_w)

    def _scatterer(
        self, apc: NDArray, aim: NDArray, position_m: NDArray, rcs_m2: float, radar_power_w: float
    ) -> tuple[NDArray, NDArray]:
        """(slant range, amplitude in sqrt(W)) of a point scatterer: the radar equation
        (haps_model.radar.point_echo_power_w) times the two-way pattern at its angle off the boresight."""
        los = position_m - apc
        slant = np.linalg.norm(los, axis=-1)
        boresight = aim - apc
        cos_off = np.sum(los * boresight, axis=-1) / (slant * np.linalg.norm(boresight, axis=-1))
        off = np.arccos(np.clip(cos_off, -1.0, 1.0))
        power = radar_model.point_echo_power_w(self.radar, radar_power_w, rcs_m2, slant)
        return slant, np.sqrt(power) * one_way_pattern(off, math.radians(self.radar.beamwidth_deg))

    def presum_subgroups(self, apc, vel, acc, presum) -> int:
        """Sub-groups per presum span so that the quadratic range term stays below the phase tolerance."""
        if presum == 1:
            return 1
        los = apc[:, None, :] - self.scene.positions_m[None, :, :]
        slant = np.linalg.norm(los, axis=-1)
        rdot = np.sum(los * vel[:, None, :], axis=-1) / slant
        rddot = (np.sum(vel * vel, axis=-1)[:, None] + np.sum(los * acc[:, None, :], axis=-1) - rdot**2) / slant
        half_span = presum / (2.0 * self.radar.prf_hz)
        worst = float(np.max(np.abs(rddot)))
        if worst == 0.0:
            return 1
        allowed = math.sqrt(self.phase_tolerance_rad * self.radar.wavelength_m / (2.0 * math.pi * worst))
        return int(min(presum, max(1, math.ceil(half_span / allowed))))

    def _fast(self, apc, vel, acc, aim, gate, ns, radar_power_w, presum) -> NDArray:
        r = self.radar
        prf, tp, fc, kr, fs = (
            r.prf_hz,
            r.pulse_duration_s,
            r.carrier_frequency_hz,
            self.chirp_rate_hz_per_s,
            self.sample_rate_hz,
        )
        groups = self.presum_subgroups(apc, vel, acc, presum)
        bounds = np.linspace(0, presum, groups + 1).round().astype(int)
        max_rate = (
            float(np.max(np.linalg.norm(vel, axis=-1))) + float(np.max(np.linalg.norm(acc, axis=-1))) * presum / prf
        )
        width = int(math.ceil((tp + 2.0 * max_rate * presum / (C * prf)) * fs)) + 3
        pad = width + 1
        out = np.zeros((apc.shape[0], ns + 2 * pad), dtype=complex)
        rows = np.arange(apc.shape[0])[:, None]
        t0 = 2.0 * gate / C
        for ka, kb in zip(bounds[:-1], bounds[1:] - 1):
            kc = 0.5 * (ka + kb)  # sub-group centre (raw index)
            tau = (kc - (presum - 1) / 2.0) / prf
            apc_g = apc + vel * tau + 0.5 * acc * tau**2
            vel_g = vel + acc * tau
            steer_x, steer_phase = 0.0, 0.0  # carrier phase per raw pulse and of the sub-group (steer_presum)
            if self.steer_presum:
                slant_ref = np.linalg.norm(apc_g, axis=-1)
                steer_x = (2.0 * math.pi * fc * 2.0 * np.sum(apc_g * vel_g, axis=-1) / (slant_ref * C * prf))[:, None]
                steer_phase = (2.0 * math.pi * fc * 2.0 * (slant_ref - np.linalg.norm(apc, axis=-1)) / C)[:, None]
            for target in range(self.scene.num_targets):
                slant, amp = self.target_amplitude(apc_g, aim, target, radar_power_w)
                rdot = np.sum((apc_g - self.scene.positions_m[target]) * vel_g, axis=-1) / slant
                delay = 2.0 * slant / C
                step = 2.0 * rdot / (C * prf)  # delay change per raw pulse (s)
                half = abs(step) * (kb - ka) / 2.0
                first = np.ceil((delay - tp / 2.0 - half - t0) * fs).astype(int) - 1
                n = np.clip(first, -pad, ns + pad - width)[:, None] + np.arange(width)[None, :]
                u = t0[:, None] + n / fs - delay[:, None]  # fast time relative to the sub-group delay
                step_c = np.where(step == 0.0, 1e-300, step)[:, None]
                lo = kc + (u - tp / 2.0) / step_c
                hi = kc + (u + tp / 2.0) / step_c
                k_lo = np.maximum(ka, np.ceil(np.minimum(lo, hi)))
                k_hi = np.minimum(kb, np.floor(np.maximum(lo, hi)))
                count = np.maximum(k_hi - k_lo + 1.0, 0.0)
                x = -2.0 * math.pi * (fc + kr * u) * step[:, None] + steer_x
                sin_half = np.sin(x / 2.0)
                small = np.abs(sin_half) < 1e-12
                dirichlet = np.where(small, count, np.sin(count * x / 2.0) / np.where(small, 1.0, sin_half))
                phase = (
                    x * (0.5 * (k_lo + k_hi) - kc)
                    + math.pi * kr * u**2
                    - 2.0 * math.pi * fc * delay[:, None]
                    + steer_phase
                )
                values = ((amp[:, None] / presum) * dirichlet) * np.exp(1j * phase)
                out[rows, n + pad] += values  # indices are distinct within a row
        return out[:, pad : pad + ns]

    def _exact(self, apc, vel, acc, aim, gate, ns, radar_power_w, presum, noise, t) -> NDArray:
        """Every raw pulse synthesised at its exact delay, then averaged (reference path, slow)."""
        r = self.radar
        tp, fc, kr = r.pulse_duration_s, r.carrier_frequency_hz, self.chirp_rate_hz_per_s
        fast = 2.0 * gate[:, None] / C + np.arange(ns)[None, :] / self.sample_rate_hz
        total = np.zeros((apc.shape[0], ns), dtype=complex)
        centre = np.linalg.norm(apc, axis=-1)
        for k in range(presum):
            tau = (k - (presum - 1) / 2.0) / r.prf_hz
            apc_k = apc + vel * tau + 0.5 * acc * tau**2
            pulse = np.zeros_like(total)
            for target in range(self.scene.num_targets):
                slant, amp = self.target_amplitude(apc_k, aim, target, radar_power_w)
                delay = 2.0 * slant[:, None] / C
                u = fast - delay
                inside = np.abs(u) <= tp / 2.0
                pulse += np.where(
                    inside, amp[:, None] * np.exp(1j * (math.pi * kr * u**2 - 2.0 * math.pi * fc * delay)), 0.0
                )
            if noise:
                pulse += self.receiver_noise(t + tau, total.shape, self.noise_power_w)
            if self.steer_presum:  # the scene centre's carrier phase at this raw pulse, referred to the presummed one
                pulse *= np.exp(1j * 2.0 * math.pi * fc * 2.0 * (np.linalg.norm(apc_k, axis=-1) - centre) / C)[:, None]
            total += pulse
        return total / presum  # clutter (if any) is added by synthesize at the presummed pulse

    def receiver_noise(self, t: NDArray, shape: tuple[int, int], power_w: float) -> NDArray:
        """Circular Gaussian noise with density power_w / B_w over |f| <= B_w / 2 and none outside (a receiver
        filter), so the in-band power is power_w; seeded by (seed, first pulse time in ns): reproducible."""
        key = int(round(float(t[0]) * 1e9)) % (2**63)
        rng = np.random.default_rng([self.seed, key])
        bandwidth = self.radar.pulse_bandwidth_hz
        scale = math.sqrt(power_w * self.sample_rate_hz / bandwidth / 2.0)  # white over f_s at that density
        white = scale * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))
        spectrum = sfft.fft(white, axis=-1)
        spectrum[..., np.abs(sfft.fftfreq(shape[-1], 1.0 / self.sample_rate_hz)) > bandwidth / 2.0] = 0.0
        return sfft.ifft(spectrum, axis=-1)

    def clutter_amplitude(self, apc_m: NDArray, aim_m: NDArray, radar_power_w: float) -> NDArray:
        """Echo amplitude (sqrt W) of one clutter cell (RCS sigma_0 d^2) at the scene centre, per pulse."""
        assert self.scene.clutter is not None, "no clutter in the scene"
        rcs = db_to_linear(self.radar.sigma0_db) * self.scene.clutter.cell_m**2
        return self._scatterer(apc_m, aim_m, np.zeros(3), rcs, radar_power_w)[1]

    def _clutter(self, apc: NDArray, aim: NDArray, gate: NDArray, ns: int, radar_power_w: float) -> NDArray:
        """Clutter echoes (haps_sim.clutter): far-field phase history of the field on each pulse's k-space line,
        times the chirp spectrum and the range delay of the scene centre, over |f| <= B / 2, to fast time."""
        field = self.clutter_field
        assert field is not None, "no clutter in the scene"
        r, fs = self.radar, self.sample_rate_hz
        length = fft_length(ns, r.pulse_duration_s, fs)
        freqs = sfft.fftfreq(length, 1.0 / fs)
        band = np.flatnonzero(np.abs(freqs) <= r.pulse_bandwidth_hz / 2.0)
        f = freqs[band]
        chirp = chirp_spectrum(r.pulse_duration_s, self.chirp_rate_hz_per_s, fs, length)[band]
        rf = r.carrier_frequency_hz + f
        slant = np.linalg.norm(apc, axis=-1)
        unit = apc / slant[:, None]
        amplitude = self.clutter_amplitude(apc, aim, radar_power_w)
        out = np.empty((apc.shape[0], ns), dtype=complex)
        for first in range(0, apc.shape[0], CLUTTER_CHUNK_PULSES):
            rows = slice(first, first + CLUTTER_CHUNK_PULSES)
            k = 4.0 * math.pi * rf[None, :] / C
            history = field.spectrum_at(k * unit[rows, 0, None], k * unit[rows, 1, None])
            delay = 2.0 * slant[rows, None] / C
            phase = -2.0 * math.pi * (rf[None, :] * delay - f[None, :] * 2.0 * gate[rows, None] / C)
            spectrum = np.zeros((history.shape[0], length), dtype=complex)
            spectrum[:, band] = amplitude[rows, None] * chirp[None, :] * history * np.exp(1j * phase)
            out[rows] = fs * sfft.ifft(spectrum, axis=-1)[:, :ns]
        return out


def synthesizer_from_parameters(
    radar: RadarParams, scene: Mapping[str, Any], seed: int = 0, **options: Any
) -> EchoSynthesizer:
    """Convenience: EchoSynthesizer from the YAML ``scene`` section."""
    return EchoSynthesizer(radar, scene_from_parameters(scene), seed, **options)
