"""Streaming image formation over the CSAR circle: ingest echo blocks, form sub-apertures, combine (ROS-free).

Pulses are range-compressed on arrival (rangecomp.phase_history) and buffered by azimuth. Sub-aperture j
covers the azimuth arc [j, j + 1) x ``subaperture_arc_deg`` (anticlockwise from east, unwrapped over the
stream) plus a few guard pulses either side for the interpolation taps; it is formed by PFA as soon as a
pulse beyond its guard arrives, then its pulses are dropped, so memory stays at about one sub-aperture.
Missing pulses (dropped blocks) are zero-filled on the regular pulse grid and counted; a sub-aperture with
less than ``min_coverage`` of its pulses is skipped and reported. The final image is the non-coherent
combination sqrt(mean |I_j|^2) of the sub-aperture images on the common map grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from haps_model.params import RadarParams
from haps_sim.echo import EchoBlock, Scene
from numpy.typing import NDArray

from . import quality
from .grid import ImageGrid, KSupport
from .pfa import form_pfa
from .rangecomp import PhaseHistory, phase_history


@dataclass(frozen=True)
class ImagingConfig:
    subaperture_arc_deg: float = 10.0
    image_size_px: int = 1024
    pixel_spacing_m: float = 0.25
    window: str = "rect"
    interpolation_taps: int = 8
    min_coverage: float = 0.5
    guard_pulses: int = 32

    def __post_init__(self) -> None:
        if not (math.isfinite(self.subaperture_arc_deg) and 0.5 <= self.subaperture_arc_deg <= 90.0):
            raise ValueError(
                f"ground_station.subaperture_arc_deg: must be in [0.5, 90], got {self.subaperture_arc_deg!r}"
            )
        if self.window not in ("rect", "taylor"):
            raise ValueError(f"ground_station.window: must be 'rect' or 'taylor', got {self.window!r}")
        if isinstance(self.interpolation_taps, bool) or self.interpolation_taps < 8 or self.interpolation_taps % 2:
            raise ValueError(
                f"ground_station.interpolation_taps: must be an even integer >= 8, got {self.interpolation_taps!r}"
            )
        if not 0.0 < self.min_coverage <= 1.0:
            raise ValueError(f"ground_station.min_coverage: must be in (0, 1], got {self.min_coverage!r}")
        if self.guard_pulses < self.interpolation_taps // 2 + 1:
            raise ValueError(
                f"ground_station.guard_pulses: must be >= taps / 2 + 1 = {self.interpolation_taps // 2 + 1}, "
                f"got {self.guard_pulses!r}"
            )
        ImageGrid(self.image_size_px, self.pixel_spacing_m)  # validates size and spacing

    @property
    def grid(self) -> ImageGrid:
        return ImageGrid(self.image_size_px, self.pixel_spacing_m)


@dataclass
class SubapertureResult:
    index: int
    centre_azimuth_rad: float
    image: NDArray | None  # complex, map grid (None once a later sub-aperture is formed)
    support: KSupport
    theory: quality.SubapertureTheory
    targets: list[quality.TargetQuality]
    num_pulses: int
    missing_pulses: int
    t_start_s: float
    t_end_s: float

    def summary(self) -> dict[str, Any]:
        out = quality.summary(self.targets, self.theory)
        out.update(
            index=self.index,
            centre_azimuth_deg=math.degrees(self.centre_azimuth_rad),
            num_pulses=self.num_pulses,
            missing_pulses=self.missing_pulses,
            t_start_s=self.t_start_s,
            t_end_s=self.t_end_s,
        )
        return out


@dataclass
class _Buffer:
    t: list[NDArray] = field(default_factory=list)
    apc: list[NDArray] = field(default_factory=list)
    data: list[NDArray] = field(default_factory=list)
    azimuth: list[NDArray] = field(default_factory=list)

    def arrays(self) -> tuple[NDArray, NDArray, NDArray, NDArray]:
        return (
            np.concatenate(self.t),
            np.concatenate(self.apc),
            np.concatenate(self.data),
            np.concatenate(self.azimuth),
        )

    def replace(self, keep: NDArray, t, apc, data, azimuth) -> None:
        self.t, self.apc, self.data, self.azimuth = [t[keep]], [apc[keep]], [data[keep]], [azimuth[keep]]


class ImageFormer:
    """Ingest echo blocks in arrival order; returns sub-aperture results as they complete."""

    def __init__(self, radar: RadarParams, scene: Scene, config: ImagingConfig | None = None):
        self.radar = radar
        self.scene = scene
        self.config = config or ImagingConfig()
        self.grid = self.config.grid
        self.arc = math.radians(self.config.subaperture_arc_deg)
        self.band = (
            radar.carrier_frequency_hz - radar.pulse_bandwidth_hz / 2.0,
            radar.carrier_frequency_hz + radar.pulse_bandwidth_hz / 2.0,
        )
        self._buffer = _Buffer()
        self._freq_hz: NDArray | None = None
        self._layout: tuple[int, float, int] | None = None  # (Ns, sample rate, presum)
        self._last_azimuth: float | None = None
        self._next_index: int | None = None
        self._intensity = np.zeros((self.grid.size_px, self.grid.size_px))
        self.results: list[SubapertureResult] = []  # summaries kept; images dropped after combination
        self.supports: list[KSupport] = []
        self.skipped: list[dict[str, Any]] = []
        self.pulses_ingested = 0
        self.last_image: SubapertureResult | None = None

    # ---------------------------------------------------------------- ingest
    def ingest(self, block: EchoBlock) -> list[SubapertureResult]:
        layout = (block.num_samples, float(block.sample_rate_hz), int(block.presum))
        if self._layout is None:
            self._layout = layout
        elif layout != self._layout:
            raise ValueError(
                f"echo block layout (Ns, sample_rate_hz, presum) = {layout} differs from the stream's {self._layout}"
            )
        ph = phase_history(
            self.radar,
            block.iq.astype(np.complex128),
            block.range_start_m,
            block.apc_m,
            block.t_s,
            block.sample_rate_hz,
        )
        self._freq_hz = ph.freq_hz
        azimuth = self._unwrap(np.arctan2(block.apc_m[:, 1], block.apc_m[:, 0]))
        self._buffer.t.append(ph.t_s)
        self._buffer.apc.append(ph.apc_m)
        self._buffer.data.append(ph.data)
        self._buffer.azimuth.append(azimuth)
        self.pulses_ingested += block.num_pulses
        if self._next_index is None:
            self._next_index = int(math.floor(azimuth[0] / self.arc))
        return self._form_ready(final=False)

    def _unwrap(self, azimuth: NDArray) -> NDArray:
        if self._last_azimuth is not None:
            azimuth = azimuth + 2.0 * math.pi * np.round((self._last_azimuth - azimuth[0]) / (2.0 * math.pi))
        azimuth = np.unwrap(azimuth)
        self._last_azimuth = float(azimuth[-1])
        return azimuth

    def _pulse_step_rad(self, azimuth: NDArray) -> float:
        steps = np.abs(np.diff(azimuth))
        return float(np.median(steps)) if steps.size else 0.0

    def _form_ready(self, final: bool) -> list[SubapertureResult]:
        done = []
        while self._buffer.t and self._next_index is not None:
            t, apc, data, azimuth = self._buffer.arrays()
            guard = self.config.guard_pulses * self._pulse_step_rad(azimuth)
            j = self._next_index
            lo, hi = j * self.arc, (j + 1) * self.arc
            if not final and azimuth.max() < hi + guard:
                break
            if final and azimuth.max() < lo:
                break
            use = (azimuth >= lo - guard) & (azimuth <= hi + guard)
            result = self._form(j, t[use], apc[use], data[use], azimuth[use], guard)
            if result is not None:
                done.append(result)
            self._buffer.replace(azimuth >= hi - guard, t, apc, data, azimuth)
            self._next_index = j + 1
            if final and azimuth.max() < hi:
                break
        return done

    # ----------------------------------------------------------------- form
    def _regularise(self, t, apc, data) -> tuple[PhaseHistory, int]:
        """Pulses on the regular presummed grid; missing pulses zero-filled, APC interpolated."""
        interval = self._layout[2] / self.radar.prf_hz
        slot = np.round((t - t[0]) / interval).astype(int)
        count = int(slot[-1]) + 1
        times = t[0] + np.arange(count) * interval
        full = np.zeros((count, data.shape[1]), dtype=complex)
        full[slot] = data
        positions = np.stack([np.interp(times, t, apc[:, k]) for k in range(3)], axis=-1)
        positions[slot] = apc
        return PhaseHistory(freq_hz=self._freq_hz, data=full, apc_m=positions, t_s=times), count - t.size

    def _form(self, j, t, apc, data, azimuth, guard) -> SubapertureResult | None:
        centre = (j + 0.5) * self.arc
        nominal = max(1, int(round(self.arc / max(self._pulse_step_rad(azimuth), 1e-12))))
        inside = (azimuth >= j * self.arc) & (azimuth < (j + 1) * self.arc)
        # the nominal arc must be covered; guard pulses are used when present (not at the ends of the sweep)
        step = self._pulse_step_rad(azimuth)
        covered_lo = azimuth.min() <= j * self.arc + 2.0 * step
        covered_hi = azimuth.max() >= (j + 1) * self.arc - 2.0 * step
        ph, missing = self._regularise(t, apc, data) if t.size >= 2 else (None, 0)
        present = int(np.count_nonzero(inside))
        coverage = (present - min(missing, present)) / nominal
        if ph is None or coverage < self.config.min_coverage or not (covered_lo and covered_hi):
            self.skipped.append(
                {
                    "index": j,
                    "pulses": int(t.size),
                    "missing_pulses": int(missing),
                    "coverage": float(coverage),
                    "reason": "partial arc or too many missing pulses",
                }
            )
            return None
        pfa = form_pfa(
            ph,
            self.grid,
            self.arc / 2.0,
            self.band,
            self.config.window,
            self.config.interpolation_taps,
            centre_azimuth_rad=centre,
        )
        theory = quality.SubapertureTheory.from_support(
            pfa.support,
            float(np.mean(pfa.geometry.sin_theta)),
            self.arc,
            self.radar.pulse_bandwidth_hz,
            self.radar.wavelength_m,
        )
        targets = quality.measure_targets(
            pfa.image,
            self.grid,
            self.scene.positions_m,
            theory,
            expected_level_db=self.expected_levels_db(ph.apc_m[ph.num_pulses // 2]),
        )
        result = SubapertureResult(
            j, centre, pfa.image, pfa.support, theory, targets, ph.num_pulses, int(missing), float(t[0]), float(t[-1])
        )
        self._intensity += np.abs(pfa.image) ** 2
        self.supports.append(pfa.support)
        if self.last_image is not None:  # keep one complex image only: memory stays bounded
            self.last_image.image = None
        self.last_image = result
        self.results.append(result)
        return result

    def expected_levels_db(self, apc_m: NDArray) -> NDArray:
        """Relative peak level of each target from range loss (R^-2 amplitude) and RCS (sqrt sigma)."""
        slant = np.linalg.norm(self.scene.positions_m - apc_m, axis=-1)
        return 10.0 * np.log10(self.scene.rcs_m2 / self.scene.rcs_m2.mean()) - 40.0 * np.log10(slant / slant.mean())

    # ------------------------------------------------------------- finalize
    def flush(self) -> list[SubapertureResult]:
        """Form what is left (the last partial sub-aperture, if it has enough pulses)."""
        return self._form_ready(final=True)

    def combined_magnitude(self) -> NDArray:
        count = max(len(self.results), 1)
        return np.sqrt(self._intensity / count)

    def report(self) -> dict[str, Any]:
        """Quality of every sub-aperture and of the combined image, JSON-ready."""
        subs = [r.summary() for r in self.results]
        combined = (
            quality.measure_combined(self.combined_magnitude(), self.grid, self.scene.positions_m, self.supports)
            if self.results
            else None
        )
        return {
            "grid": {
                "size_px": self.grid.size_px,
                "pixel_spacing_m": self.grid.spacing_m,
                "convention": "rows north to south (row 0 = north edge), columns west to east, centred on the origin",
            },
            "config": self.config.__dict__.copy(),
            "pulses_ingested": self.pulses_ingested,
            "subapertures_formed": len(self.results),
            "subapertures_passing": sum(1 for s in subs if s["pass"]),
            "subapertures_skipped": self.skipped,
            "subapertures": subs,
            "combined": combined,
        }
