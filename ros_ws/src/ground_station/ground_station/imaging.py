"""Streaming image formation over the CSAR circle: ingest echo blocks, form sub-apertures, combine (ROS-free).

Sub-aperture j covers the azimuth arc [j, j + 1) x ``subaperture_arc_deg`` (anticlockwise from east,
unwrapped over the stream) plus ``guard_pulses`` either side for the interpolation taps. The former makes
no assumption on the order, contiguity or uniqueness of the blocks it is given:

* Pulse grid. Presummed pulses lie on a regular grid of interval presum / PRF; a pulse's slot on it
  (round((t - t0) / interval)) is its identity. The slots received so far are kept as sorted runs (as many
  as there are gaps), so a pulse seen before is a duplicate and is dropped before range compression,
  whenever it comes back.
* Azimuth unwrapping. arctan2 is ambiguous by 2 pi; each pulse takes the 2 pi multiple nearest the azimuth
  predicted from the earliest or the latest pulse seen (whichever is nearer in time) and the angular rate
  (measured once, from the first two pulse times). Unwrapping from the previous arrival would be wrong
  after a gap of more than half a turn or for a block that arrives out of order; the prediction only has
  to be right within pi, i.e. the rate within 50 % over a full revolution. The first pulse seen is put in
  [0, 2 pi), so sub-aperture indices of a sweep starting at azimuth 0 are 0..35 whatever arrives first.
* Binning. A pulse goes to the bin j = floor(azimuth / arc) and, when it lies within the guard of a
  boundary, also to the neighbouring bin. Bins are independent buffers, so reordered blocks inside a
  sub-aperture change nothing: a bin is sorted by slot when it is formed.
* Forming. Bin j is formed when the stream has gone beyond its far edge plus the guard (the far edge in
  the direction of flight; clockwise flight works the same way), or at ``flush``. Only the bins that the
  newest pulses can still reach are open, so memory stays at one or two sub-apertures of pulses however
  long a gap is. A pulse whose bin has already been formed (or passed) is counted as late, not imaged:
  forming is not delayed for it, and a sub-aperture is never formed twice.
* Missing pulses inside a bin are zero-filled on the pulse grid (antenna positions interpolated in radius,
  azimuth and height, i.e. along the circle). A bin is skipped, with its reason, when its data do not
  reach both edges of its arc (a hole at an edge shortens the synthetic aperture, so its cross-range
  width would fail the quality check anyway), when less than ``min_coverage`` of its pulses arrived, or
  when PFA cannot form it. Bins with no pulse in their arc between the first and the last bin seen are
  reported as missing.

The multi-look image is the non-coherent combination sqrt(mean |I_j|^2) of the sub-aperture images formed,
on the common map grid (``combined_magnitude``; with the coherent image off each result also carries the
multi-look up to itself, ``multilook``, the running product the node publishes). Nothing the stream
contains makes ``ingest`` or ``flush`` raise, except a block that is itself invalid (layout change,
non-finite times or positions): it raises ValueError before any state changes, so the caller can reject it
and go on.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from haps_model import geometry, schema
from haps_model import radar as radar_model
from haps_model.echo_block import EchoBlock
from haps_model.params import RadarParams
from haps_model.scene import Scene
from numpy.typing import NDArray

from . import quality
from .coherent import CoherentFormer, SectorImage
from .grid import ImageGrid, KSupport
from .pfa import form_pfa
from .rangecomp import PhaseHistory, phase_history

TWO_PI = 2.0 * math.pi
MAX_REPORTED_GAPS = 50  # sweep_coverage lists at most this many gaps (the count is always complete)


@dataclass(frozen=True)
class ImagingConfig:
    subaperture_arc_deg: float = 10.0
    image_size_px: int = 1024
    pixel_spacing_m: float = 0.25
    window: str = "rect"
    interpolation_taps: int = 8
    min_coverage: float = 0.5
    guard_pulses: int = 32
    coherent_image: bool = True

    def __post_init__(self) -> None:
        values = {f"ground_station.{name}": getattr(self, name) for name in self.__dataclass_fields__}
        schema.validate(values, "ground_station", partial=True)  # each value's type and range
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
    image: NDArray | None  # complex, map grid (None once a later call formed more sub-apertures)
    support: KSupport
    theory: quality.SubapertureTheory
    targets: list[quality.TargetQuality]
    num_pulses: int
    missing_pulses: int
    t_start_s: float
    t_end_s: float
    coverage: float = 1.0  # pulses received in the arc / nominal pulses of the arc
    background: quality.Background | None = None  # noise and clutter power measured in the image
    sector: SectorImage | None = None  # its part of the coherent image (None once released, or coherent off)
    # with the coherent image off: the multi-look of the sub-apertures formed up to this one included
    # (combined_magnitude at that point, the running product; None once released)
    multilook: NDArray | None = None

    def summary(self) -> dict[str, Any]:
        out = quality.summary(self.targets, self.theory)
        out.update(
            background=None if self.background is None else self.background.as_dict(),
            index=self.index,
            centre_azimuth_deg=math.degrees(self.centre_azimuth_rad),
            num_pulses=self.num_pulses,
            missing_pulses=self.missing_pulses,
            coverage=self.coverage,
            t_start_s=self.t_start_s,
            t_end_s=self.t_end_s,
        )
        return out


# --------------------------------------------------------------------------- helpers
@dataclass
class _Pulses:
    """Pulses with their grid slot and unwrapped azimuth; ``data`` is the phase history (None before compression)."""

    slot: NDArray  # (P,) int64
    t_s: NDArray
    apc_m: NDArray
    azimuth_rad: NDArray
    data: NDArray | None = None

    @property
    def count(self) -> int:
        return int(self.slot.size)

    def take(self, rows: NDArray) -> _Pulses:
        data = None if self.data is None else self.data[rows]
        return _Pulses(self.slot[rows], self.t_s[rows], self.apc_m[rows], self.azimuth_rad[rows], data)

    @staticmethod
    def join(parts: list[_Pulses]) -> _Pulses:
        """Concatenated and sorted by slot (arrival order does not matter)."""
        slot = np.concatenate([p.slot for p in parts])
        order = np.argsort(slot, kind="stable")
        return _Pulses(
            slot[order],
            np.concatenate([p.t_s for p in parts])[order],
            np.concatenate([p.apc_m for p in parts])[order],
            np.concatenate([p.azimuth_rad for p in parts])[order],
            np.concatenate([p.data for p in parts])[order],
        )


@dataclass
class _Bin:
    """Buffered pulses of one sub-aperture (its arc and its guards), in arrival order."""

    parts: list[_Pulses] = field(default_factory=list)
    inside: int = 0  # pulses within the arc itself (not guards)


class _SlotRuns:
    """The grid slots received so far as sorted, disjoint [start, stop) runs: one run per contiguous stretch."""

    def __init__(self) -> None:
        self.starts: list[int] = []
        self.stops: list[int] = []

    def contains(self, slots: NDArray) -> NDArray:
        if not self.starts:
            return np.zeros(slots.shape, dtype=bool)
        starts, stops = np.asarray(self.starts), np.asarray(self.stops)
        k = np.searchsorted(starts, slots, side="right") - 1
        return (k >= 0) & (slots < stops[np.maximum(k, 0)])

    def add(self, slots: NDArray) -> None:
        """Add sorted, unique slots none of which is contained yet."""
        if slots.size == 0:
            return
        breaks = np.flatnonzero(np.diff(slots) != 1) + 1
        for run in np.split(slots, breaks):
            self._insert(int(run[0]), int(run[-1]) + 1)

    def _insert(self, start: int, stop: int) -> None:
        i = bisect.bisect_left(self.starts, start)
        if i > 0 and self.stops[i - 1] == start:  # extends the previous run
            i -= 1
            self.stops[i] = stop
        else:
            self.starts.insert(i, start)
            self.stops.insert(i, stop)
        if i + 1 < len(self.starts) and self.starts[i + 1] == self.stops[i]:  # now touches the next run
            self.stops[i] = self.stops.pop(i + 1)
            self.starts.pop(i + 1)

    @property
    def count(self) -> int:
        return sum(b - a for a, b in zip(self.starts, self.stops))

    def gaps(self) -> list[tuple[int, int]]:
        """Missing [start, stop) stretches between the first and the last slot received."""
        return list(zip(self.stops[:-1], self.starts[1:]))


class _AzimuthTrack:
    """Unwrapped azimuth from arctan2: the 2 pi multiple nearest the prediction from the nearest anchor."""

    def __init__(self, rate_rad_s: float):
        self.rate_rad_s = rate_rad_s
        self.earliest: tuple[float, float] | None = None  # (t, unwrapped azimuth) of the earliest pulse seen
        self.latest: tuple[float, float] | None = None

    def unwrap(self, t_s: NDArray, wrapped_rad: NDArray) -> NDArray:
        if self.earliest is None:
            k = int(np.argmin(t_s))
            self.earliest = self.latest = (float(t_s[k]), float(wrapped_rad[k] % TWO_PI))
        assert self.earliest is not None and self.latest is not None  # set together
        (t0, a0), (t1, a1) = self.earliest, self.latest
        near_first = np.abs(t_s - t0) <= np.abs(t_s - t1)
        predicted = np.where(near_first, a0 + self.rate_rad_s * (t_s - t0), a1 + self.rate_rad_s * (t_s - t1))
        azimuth = wrapped_rad + TWO_PI * np.round((predicted - wrapped_rad) / TWO_PI)
        first, last = int(np.argmin(t_s)), int(np.argmax(t_s))
        if t_s[first] < t0:
            self.earliest = (float(t_s[first]), float(azimuth[first]))
        if t_s[last] > t1:
            self.latest = (float(t_s[last]), float(azimuth[last]))
        return azimuth

    def predict(self, t_s: float) -> float:
        assert self.earliest is not None, "predict() before unwrap()"
        t0, a0 = self.earliest
        return a0 + self.rate_rad_s * (t_s - t0)


def _wrapped_azimuth(apc_m: NDArray) -> NDArray:
    return np.arctan2(apc_m[:, 1], apc_m[:, 0])


def _rate_from(blocks: list[EchoBlock]) -> float | None:
    """Angular rate (rad/s) from the pulses of ``blocks``, or None while they hold a single pulse time.
    Assumes successive pulse times less than half a turn apart (true within any block of a sweep)."""
    t = np.concatenate([b.t_s for b in blocks])
    azimuth = np.concatenate([_wrapped_azimuth(b.apc_m) for b in blocks])
    t, first = np.unique(t, return_index=True)
    if t.size < 2:
        return None
    azimuth = np.unwrap(azimuth[first])
    return float((azimuth[-1] - azimuth[0]) / (t[-1] - t[0]))


# --------------------------------------------------------------------------- former
class ImageFormer:
    """Ingest echo blocks in any order; returns sub-aperture results as they complete (module docstring)."""

    def __init__(self, radar: RadarParams, scene: Scene, config: ImagingConfig | None = None):
        self.radar = radar
        self.scene = scene
        self.config = config or ImagingConfig()
        self.grid = self.config.grid
        try:  # a target off the map grid would be measured as nothing (NaN): refuse at start
            quality.check_on_grid(self.grid, scene.positions_m)
        except ValueError as exc:
            raise ValueError(f"scene.target_east_m/target_north_m vs the map grid: {exc}") from None
        self.clutter_prediction: dict[str, float] | None = None  # set_radar_plan
        self.arc = math.radians(self.config.subaperture_arc_deg)
        self.band = (
            radar.carrier_frequency_hz - radar.pulse_bandwidth_hz / 2.0,
            radar.carrier_frequency_hz + radar.pulse_bandwidth_hz / 2.0,
        )
        self._freq_hz: NDArray | None = None
        self._layout: tuple[int, float, int] | None = None  # (Ns, sample rate, presum)
        self._pending: list[EchoBlock] = []  # blocks held until the angular rate is known
        self._track: _AzimuthTrack | None = None
        self._t0_s: float | None = None  # time of slot 0 of the pulse grid
        self._received = _SlotRuns()
        self._bins: dict[int, _Bin] = {}
        self._closed: set[int] = set()  # bins evaluated (formed, skipped or found empty)
        self._frontier: float | None = None  # furthest progress (azimuth along the flight direction) seen
        self._index_range: tuple[int, int] | None = None  # first and last bin that received a pulse
        self._late: dict[int, int] = {}  # bin -> pulses that arrived after it was formed
        self._holding: list[SubapertureResult] = []  # results whose complex image is still kept
        self._intensity = np.zeros((self.grid.size_px, self.grid.size_px))
        self.results: list[SubapertureResult] = []  # summaries kept; images dropped after combination
        self.supports: list[KSupport] = []
        self.skipped: list[dict[str, Any]] = []
        self.pulses_ingested = 0
        self.duplicate_pulses = 0
        self.late_pulses = 0
        self.last_image: SubapertureResult | None = None
        self.coherent = (
            CoherentFormer(
                self.grid,
                self.arc,
                radar.carrier_frequency_hz,
                radar.pulse_bandwidth_hz,
                self.config.interpolation_taps,
            )
            if self.config.coherent_image
            else None
        )

    @property
    def buffered_pulses(self) -> int:
        """Pulses held in open sub-apertures (a guard pulse held by two counts twice): the memory in use."""
        held = sum(p.count for b in self._bins.values() for p in b.parts)
        return held + sum(b.num_pulses for b in self._pending)

    # ---------------------------------------------------------------- geometry
    @property
    def pulse_interval_s(self) -> float:
        assert self._layout is not None, "no echo block yet"
        return self._layout[2] / self.radar.prf_hz

    @property
    def _direction(self) -> float:
        assert self._track is not None, "no azimuth rate yet"
        return 1.0 if self._track.rate_rad_s >= 0.0 else -1.0

    @property
    def _step_rad(self) -> float:
        """Azimuth between two presummed pulses."""
        assert self._track is not None, "no azimuth rate yet"
        return abs(self._track.rate_rad_s) * self.pulse_interval_s

    @property
    def _guard_rad(self) -> float:
        return self.config.guard_pulses * self._step_rad

    def _exit(self, j: int) -> float:
        """Progress (azimuth along the flight direction) at which the platform leaves bin j."""
        return max(self._direction * j * self.arc, self._direction * (j + 1) * self.arc)

    def _open_to(self, j: int) -> bool:
        """Bin j can still take pulses: not evaluated, and the stream has not gone beyond it."""
        passed = self._frontier is not None and self._exit(j) + self._guard_rad < self._frontier
        return j not in self._closed and not passed

    # ---------------------------------------------------------------- ingest
    def ingest(self, block: EchoBlock) -> list[SubapertureResult]:
        """One echo block; returns the sub-apertures it completed. Their images stay valid until the next
        call (``last_image`` keeps the newest). ValueError only for an invalid block (nothing is changed)."""
        self._check(block)
        self._release_images()
        self.pulses_ingested += block.num_pulses
        if block.num_pulses == 0:
            return []
        if self._track is None:
            self._pending.append(block)
            rate = _rate_from(self._pending)
            if rate is None:
                return []
            self._start(rate)
        else:
            self._accept(block)
        return self._keep(self._form_ready())

    def _check(self, block: EchoBlock) -> None:
        layout = (block.num_samples, float(block.sample_rate_hz), int(block.presum))
        if self._layout is not None and layout != self._layout:
            raise ValueError(
                f"echo block layout (Ns, sample_rate_hz, presum) = {layout} differs from the stream's {self._layout}"
            )
        if not (np.all(np.isfinite(block.t_s)) and np.all(np.isfinite(block.apc_m))):
            raise ValueError("echo block: non-finite pulse time or antenna position")
        if block.num_pulses and np.any(np.hypot(block.apc_m[:, 0], block.apc_m[:, 1]) <= 0.0):
            raise ValueError("echo block: antenna above the scene centre, azimuth undefined")
        self._layout = layout

    def _start(self, rate_rad_s: float) -> None:
        """The rate is known: process the blocks held so far."""
        self._track = _AzimuthTrack(rate_rad_s)
        pending, self._pending = self._pending, []
        for block in pending:
            self._accept(block)

    def _accept(self, block: EchoBlock) -> None:
        pulses, rows = self._new_pulses(block)
        if pulses.count == 0:
            return
        destinations = self._destinations(pulses)
        needed = np.any(list(destinations.values()), axis=0) if destinations else np.zeros(pulses.count, bool)
        if needed.any():
            pulses.data = self._compress(block, rows, needed)
            for j, mask in destinations.items():
                part = pulses.take(mask)
                target = self._bins.setdefault(j, _Bin())
                target.parts.append(part)
                target.inside += int(np.count_nonzero(np.floor(part.azimuth_rad / self.arc) == j))
        progress = float(np.max(self._direction * pulses.azimuth_rad))
        self._frontier = progress if self._frontier is None else max(self._frontier, progress)

    def _new_pulses(self, block: EchoBlock) -> tuple[_Pulses, NDArray]:
        """The block's pulses not received before (sorted by slot, unwrapped azimuth) and their rows in the
        block; counts the duplicates."""
        if self._t0_s is None:
            self._t0_s = float(np.min(block.t_s))
        slot = np.round((block.t_s - self._t0_s) / self.pulse_interval_s).astype(np.int64)
        slot, rows = np.unique(slot, return_index=True)
        fresh = ~self._received.contains(slot)
        rows, slot = rows[fresh], slot[fresh]
        self.duplicate_pulses += block.num_pulses - int(slot.size)
        self._received.add(slot)
        t, apc = block.t_s[rows], block.apc_m[rows]
        if slot.size == 0:
            return _Pulses(slot, t, apc, np.zeros(0)), rows
        assert self._track is not None, "no azimuth rate yet"
        azimuth = self._track.unwrap(t, _wrapped_azimuth(apc))
        bins = np.floor(azimuth / self.arc).astype(np.int64)
        lo, hi = int(bins.min()), int(bins.max())
        self._index_range = (
            (lo, hi) if self._index_range is None else (min(lo, self._index_range[0]), max(hi, self._index_range[1]))
        )
        return _Pulses(slot, t, apc, azimuth), rows

    def _destinations(self, pulses: _Pulses) -> dict[int, NDArray]:
        """Rows of ``pulses`` going to each open bin (own bin, and the neighbour within the guard)."""
        own = np.floor(pulses.azimuth_rad / self.arc).astype(np.int64)
        guard = self._guard_rad
        below = pulses.azimuth_rad - own * self.arc <= guard  # also in bin j - 1
        above = (own + 1) * self.arc - pulses.azimuth_rad <= guard  # also in bin j + 1
        out: dict[int, NDArray] = {}
        for j in np.unique(own).tolist():
            mine = own == j
            if self._open_to(j):
                out[j] = out.get(j, np.zeros(pulses.count, bool)) | mine
            else:
                self._count_late(j, int(np.count_nonzero(mine)))
            for neighbour, near in ((j - 1, below), (j + 1, above)):
                if (mine & near).any() and self._open_to(neighbour):
                    out[neighbour] = out.get(neighbour, np.zeros(pulses.count, bool)) | (mine & near)
        return out

    def _count_late(self, j: int, count: int) -> None:
        self.late_pulses += count
        self._late[j] = self._late.get(j, 0) + count

    def _compress(self, block: EchoBlock, rows: NDArray, needed: NDArray) -> NDArray:
        """Phase history of the pulses some bin takes (rows of the block), zero for the others: duplicates
        and late pulses are not range-compressed."""
        rows = rows[needed]
        ph = phase_history(
            self.radar,
            block.iq[rows].astype(np.complex128),
            block.range_start_m[rows],
            block.apc_m[rows],
            block.t_s[rows],
            block.sample_rate_hz,
        )
        self._freq_hz = ph.freq_hz
        data = np.zeros((needed.size, ph.data.shape[1]), dtype=complex)
        data[needed] = ph.data
        return data

    # ----------------------------------------------------------------- form
    def _form_ready(self) -> list[SubapertureResult]:
        """Evaluate, in flight order, the bins the stream has gone beyond."""
        ready = [j for j in self._bins if not self._open_to(j)]
        return self._evaluate_all(ready)

    def _evaluate_all(self, indices: list[int]) -> list[SubapertureResult]:
        done = []
        for j in sorted(indices, key=self._exit):
            result = self._evaluate(j, self._bins.pop(j))
            if result is not None:
                done.append(result)
        return done

    def _evaluate(self, j: int, bin_: _Bin) -> SubapertureResult | None:
        self._closed.add(j)
        if bin_.inside == 0:  # guard pulses only: the arc itself has no data (reported as missing)
            return None
        pulses = _Pulses.join(bin_.parts)
        reason, coverage = self._unformable(j, pulses, bin_.inside)
        if reason is None:
            try:
                return self._form(j, pulses, coverage)
            except (ValueError, np.linalg.LinAlgError) as exc:  # e.g. a support too small for PFA
                reason = f"formation failed: {exc}"
        self.skipped.append(
            {
                "index": j,
                "pulses": pulses.count,
                "missing_pulses": int(pulses.slot[-1] - pulses.slot[0] + 1 - pulses.count),
                "coverage": float(coverage),
                "reason": reason,
            }
        )
        return None

    def _nominal_pulses(self) -> int:
        return max(1, int(round(self.arc / max(self._step_rad, 1e-300))))

    def _unformable(self, j: int, pulses: _Pulses, inside: int) -> tuple[str | None, float]:
        """Why bin j cannot be formed (None if it can), and its coverage."""
        nominal = self._nominal_pulses()
        coverage = inside / nominal
        lo, hi = j * self.arc, (j + 1) * self.arc
        own = np.floor(pulses.azimuth_rad / self.arc) == j  # as counted in ``inside``
        span = pulses.slot[-1] - pulses.slot[0] + 1
        if inside < 2:
            return "fewer than two pulses in the arc", coverage
        if span > nominal + 2 * self.config.guard_pulses + 4:  # times and azimuths disagree: bounded memory
            return f"pulse times span {span} pulses, the arc and guards {nominal} + 2 x guard", coverage
        first, last = float(pulses.azimuth_rad[own].min()), float(pulses.azimuth_rad[own].max())
        if first > lo + 2.0 * self._step_rad or last < hi - 2.0 * self._step_rad:
            return (
                f"partial arc: data cover {math.degrees(first):.2f}-{math.degrees(last):.2f} deg of "
                f"[{math.degrees(lo):.2f}, {math.degrees(hi):.2f}) deg",
                coverage,
            )
        if coverage < self.config.min_coverage:
            return f"coverage {coverage:.3f} below min_coverage {self.config.min_coverage}", coverage
        return None, coverage

    def _regularise(self, pulses: _Pulses) -> tuple[PhaseHistory, int]:
        """Pulses on the regular grid; missing ones zero-filled, their antenna positions along the circle."""
        assert pulses.data is not None and self._freq_hz is not None  # range-compressed pulses
        rel = pulses.slot - pulses.slot[0]
        count = int(rel[-1]) + 1
        full = np.zeros((count, pulses.data.shape[1]), dtype=complex)
        full[rel] = pulses.data
        grid = np.arange(count)
        radius = np.interp(grid, rel, np.hypot(pulses.apc_m[:, 0], pulses.apc_m[:, 1]))
        azimuth = np.interp(grid, rel, pulses.azimuth_rad)
        height = np.interp(grid, rel, pulses.apc_m[:, 2])
        apc = geometry.position_on_circle_m(radius, azimuth, height)
        apc[rel] = pulses.apc_m
        times = pulses.t_s[0] + grid * self.pulse_interval_s
        times[rel] = pulses.t_s
        return PhaseHistory(freq_hz=self._freq_hz, data=full, apc_m=apc, t_s=times), count - pulses.count

    def _form(self, j: int, pulses: _Pulses, coverage: float) -> SubapertureResult:
        centre = (j + 0.5) * self.arc
        ph, missing = self._regularise(pulses)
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
        targets, background = quality.measure_subaperture(
            pfa.image,
            self.grid,
            self.scene.positions_m,
            theory,
            expected_level_db=self.expected_levels_db(ph.apc_m[ph.num_pulses // 2]),
            clutter_radius_m=self.scene.clutter_radius_m,
        )
        result = SubapertureResult(
            j,
            centre,
            pfa.image,
            pfa.support,
            theory,
            targets,
            ph.num_pulses,
            int(missing),
            float(pulses.t_s[0]),
            float(pulses.t_s[-1]),
            float(coverage),
            background,
        )
        if self.coherent is not None:  # the same pulses, added coherently (coherent.py)
            result.sector = self.coherent.submit(j, ph, centre)
        self._intensity += np.abs(pfa.image) ** 2
        self.supports.append(pfa.support)
        self.last_image = result
        self.results.append(result)
        if self.coherent is None:  # the running product is then the multi-look so far (one per sub-aperture)
            result.multilook = self.combined_magnitude()
        return result

    def _release_images(self) -> None:
        """Keep one complex image (the newest) once the caller had the results of its last call."""
        for result in self._holding:
            if result is not self.last_image:
                result.image = None
            result.sector = result.multilook = None
        self._holding = [] if self.last_image is None else [self.last_image]

    def _keep(self, results: list[SubapertureResult]) -> list[SubapertureResult]:
        self._holding.extend(results)
        return results

    def expected_levels_db(self, apc_m: NDArray) -> NDArray:
        """Relative peak level of each target from range loss (R^-2 amplitude) and RCS (sqrt sigma)."""
        slant = np.linalg.norm(self.scene.positions_m - apc_m, axis=-1)
        return 10.0 * np.log10(self.scene.rcs_m2 / self.scene.rcs_m2.mean()) - 40.0 * np.log10(slant / slant.mean())

    # ------------------------------------------------------------- finalize
    def flush(self) -> list[SubapertureResult]:
        """Form every bin still open (the last, possibly partial, sub-apertures); the stream may go on after."""
        self._release_images()
        if self._track is not None or not self._pending:
            return self._keep(self._evaluate_all(list(self._bins)))
        # a single pulse time so far: no rate; account and skip it, and let later blocks measure the rate
        self._start(0.0)
        done = self._evaluate_all(list(self._bins))
        self._track, self._frontier = None, None
        return self._keep(done)

    def combined_magnitude(self) -> NDArray:
        """The non-coherent multi-look sqrt(mean |I_j|^2) of the sub-apertures formed so far (map grid)."""
        count = max(len(self.results), 1)
        return np.sqrt(self._intensity / count)

    def missing_subapertures(self) -> list[int]:
        """Bins between the first and the last one seen that got no pulse in their arc in time."""
        if self._index_range is None:
            return []
        evaluated = {r.index for r in self.results} | {s["index"] for s in self.skipped} | set(self._bins)
        lo, hi = self._index_range
        return [j for j in range(lo, hi + 1) if j not in evaluated]

    def sweep_coverage(self) -> dict[str, Any]:
        """Pulses received against the pulse grid between the earliest and the latest, and the gaps."""
        runs = self._received
        received = runs.count
        out: dict[str, Any] = {
            "pulses_received": received,
            "pulses_spanned": 0,
            "fraction": 0.0,
            "revolution_fraction": 0.0,
            "first_azimuth_deg": None,
            "last_azimuth_deg": None,
            "gap_count": 0,
            "gaps": [],
        }
        if received == 0 or self._track is None:
            return out
        earliest, latest = self._track.earliest, self._track.latest
        assert earliest is not None and latest is not None  # pulses were received
        spanned = runs.stops[-1] - runs.starts[0]
        gaps = runs.gaps()
        out.update(
            pulses_spanned=spanned,
            fraction=received / spanned,
            revolution_fraction=received * self._step_rad / TWO_PI,
            first_azimuth_deg=math.degrees(earliest[1]),
            last_azimuth_deg=math.degrees(latest[1]),
            gap_count=len(gaps),
            gaps=[self._gap_summary(a, b) for a, b in gaps[:MAX_REPORTED_GAPS]],
        )
        return out

    def _gap_summary(self, start: int, stop: int) -> dict[str, Any]:
        """A run of missing slots, with the azimuths predicted at its first and last slot."""
        track, t0_s = self._track, self._t0_s
        assert track is not None and t0_s is not None  # pulses were received
        first, last = (math.degrees(track.predict(t0_s + s * self.pulse_interval_s)) for s in (start, stop - 1))
        return {"pulses": stop - start, "from_azimuth_deg": first, "to_azimuth_deg": last}

    def set_radar_plan(self, radar_power_w: float, altitude_m: float, speed_mps: float) -> None:
        """The planned P_Rad, altitude and speed of the imaged sweep: the clutter-to-noise ratio to expect."""
        paper = float(radar_model.echo_snr(self.radar, radar_power_w, altitude_m, speed_mps))
        image = float(radar_model.image_clutter_to_noise(self.radar, radar_power_w, altitude_m, speed_mps))
        self.clutter_prediction = {
            "radar_power_w": float(radar_power_w),
            "altitude_m": float(altitude_m),
            "speed_mps": float(speed_mps),
            "eq25_snr_db": 10.0 * math.log10(paper),
            "predicted_db": 10.0 * math.log10(image),
        }

    def clutter_report(self) -> dict[str, Any] | None:
        """Clutter-to-noise ratio measured over the sub-apertures (ratio of mean powers) against eq. (23) / tan(beta)
        (``radar.image_clutter_to_noise``) and eq. (23) as printed (``eq25_snr_db``: issue 11 calls it eq. (25))."""
        if self.scene.clutter is None:
            return None
        usable = [
            r.background
            for r in self.results
            if r.background is not None and r.background.noise_w and r.background.clutter_plus_noise_w
        ]
        out: dict[str, Any] = {
            "sigma0_db": self.radar.sigma0_db,
            "clutter_diameter_m": self.scene.clutter.diameter_m,
            "cell_m": self.scene.clutter.cell_m,
            "subapertures_measured": len(usable),
            "measured_db": None,
            "prediction": self.clutter_prediction,
            "measured_minus_predicted_db": None,
            "measured_minus_eq25_db": None,
            "reason": None,
        }
        if not usable:
            out["reason"] = "no sub-aperture with both a noise and a clutter region (see subapertures[].background)"
            return out
        noise = float(np.mean([b.noise_w for b in usable]))
        both = float(np.mean([b.clutter_plus_noise_w for b in usable]))
        ratio = (both - noise) / noise
        if ratio <= 0.0:
            out["reason"] = f"clutter region not above the noise (ratio {ratio:.3g})"
            return out
        out["measured_db"] = 10.0 * math.log10(ratio)
        if self.clutter_prediction is not None:
            out["measured_minus_predicted_db"] = out["measured_db"] - self.clutter_prediction["predicted_db"]
            out["measured_minus_eq25_db"] = out["measured_db"] - self.clutter_prediction["eq25_snr_db"]
        else:
            out["reason"] = "no plan received: no P_Rad to predict from"
        return out

    def report(self) -> dict[str, Any]:
        """Quality of every sub-aperture and of the combined image, what is missing, JSON-ready."""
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
            "duplicate_pulses": self.duplicate_pulses,
            "late_pulses": self.late_pulses,
            "late_pulses_by_subaperture": [{"index": j, "pulses": n} for j, n in sorted(self._late.items())],
            "subapertures_formed": len(self.results),
            "subapertures_passing": sum(1 for s in subs if s["pass"]),
            "subapertures_skipped": self.skipped,
            "subapertures_missing": self.missing_subapertures(),
            "sweep_coverage": self.sweep_coverage(),
            "subapertures": subs,
            "combined": combined,
            "clutter": self.clutter_report(),
            "coherent": None if self.coherent is None else self.coherent.report(self.scene.positions_m),
        }
