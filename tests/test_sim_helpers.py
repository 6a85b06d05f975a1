"""Shared pieces of the platform simulator tests (no tests here): a fake synthesiser and plans."""

from __future__ import annotations

import math

import numpy as np
from haps_model import load_params
from haps_model.schedule import build_schedule, evaluate

# A plan that satisfies every constraint of (P1) under the default parameters (checked below).
PLAN_ALTITUDES_M = (20000.0, 25000.0, 28000.0)
PLAN_SLOTS = 152


def default_plan(params=None, altitudes=PLAN_ALTITUDES_M, slots=PLAN_SLOTS, **kwargs):
    params = params or load_params()
    schedule = build_schedule(params, list(altitudes), slots, **kwargs)
    return params, schedule


def with_battery(params, wh: float):
    return params.replace(energy={"battery_initial_wh": wh, "battery_capacity_wh": wh})


class FakeSynthesizer:
    """Stands in for haps_sim.echo.EchoSynthesizer: fixed presum, tiny deterministic iq, records calls."""

    def __init__(self, presum: int = 400, samples: int = 8, seed: int = 0):
        self.presum, self.samples, self.seed = presum, samples, seed
        self.calls: list[dict] = []

    def presum_factor(self, ring_radius_m: float, altitude_m: float, revolution_s: float) -> int:
        assert ring_radius_m > 0 and altitude_m > 0 and revolution_s > 0
        return self.presum

    def synthesize(self, t_s, apc_m, radar_power_w, presum, *, velocity_mps=None, acceleration_mps2=None, aim_m=None):
        from haps_model.echo_block import EchoBlock

        t = np.asarray(t_s, dtype=float)
        self.calls.append(
            {
                "t_s": t.copy(),
                "apc_m": np.array(apc_m),
                "radar_power_w": radar_power_w,
                "presum": presum,
                "velocity_mps": velocity_mps,
                "aim_m": aim_m,
            }
        )
        rng = np.random.default_rng([self.seed, int(round(t[0] * 1e6))])
        iq = rng.standard_normal((t.size, self.samples)) + 1j * rng.standard_normal((t.size, self.samples))
        slant = np.linalg.norm(apc_m, axis=-1)
        return EchoBlock(
            t_s=t,
            apc_m=np.array(apc_m, dtype=float),
            range_start_m=slant - 100.0,
            sample_rate_hz=1.2e8,
            presum=int(presum),
            iq=iq.astype(np.complex64),
        )


def independent_noise_over_gain_w_m2(params) -> float:
    """sigma^2 / rho_0 written out here (independent of haps_model.link): the noise power kT0 B_c F (W) over
    the free-space channel gain at 1 m, (lambda / 4 pi)^2 G_t G_r."""
    link = params.link
    wavelength = 299_792_458.0 / link.carrier_frequency_hz
    gain_1m = (wavelength / (4 * math.pi)) ** 2 * 10 ** ((link.tx_gain_db + link.rx_gain_db) / 10)
    noise_w = 1e-3 * 10 ** ((link.noise_psd_dbm_per_hz + link.noise_figure_db) / 10) * link.bandwidth_hz
    return noise_w / gain_1m


def independent_capacity_bps(params, p_com_w: float, distance_m: float) -> float:
    """Shannon capacity written out here, for checks independent of haps_model.link."""
    snr = p_com_w / (distance_m**2 * independent_noise_over_gain_w_m2(params))
    return params.link.bandwidth_hz * math.log2(1 + snr)


def independent_raw_rate_bps(params, altitude_m: float) -> float:
    """D_min = b B_w [(2/c)(R_far - R_near) + T_p] PRF, with R = z / cos(beam edge angle)."""
    r = params.radar
    near = altitude_m / math.cos(math.radians(r.look_angle_deg - r.beamwidth_deg / 2))
    far = altitude_m / math.cos(math.radians(r.look_angle_deg + r.beamwidth_deg / 2))
    window_s = 2 * (far - near) / 299_792_458.0 + r.pulse_duration_s
    return r.bits_per_complex_sample * r.pulse_bandwidth_hz * window_s * r.prf_hz


def assert_plan_feasible(params, schedule) -> None:
    report = evaluate(params, schedule)
    assert report.satisfied(), report.violated()
