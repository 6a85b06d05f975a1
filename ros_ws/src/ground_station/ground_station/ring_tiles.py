"""CTSSAR ring tiles: image each coverage tile from the arc of its pass nearest boresight (ROS-free).

A tile (haps_model.coverage) is a small scene about its own centre, synthesised in the tile frame and streamed
with echo gate k >= 1 and ``reference_m`` = the tile centre. On a ring the tile is in the -3 dB beam for
100-450 s (rings 2-3; ring 1: most of the circle); over that pass the bearing from the tile sweeps 20-90 deg and
the incidence sin(theta) changes by up to 10 %, twice the 5 % fractional bandwidth, so a polar-format rectangle
inscribed in the whole pass would lose most of the range band. Each tile is therefore imaged from one arc:

1. Pulses of the gate, deduplicated and put on their presummed pulse grid (slot = round((t - t0) PRF / presum));
   missing slots inside the data are zero-filled, their antenna positions interpolated along the circle about
   the map origin (radius, azimuth, height) and their aim points recomputed (``coverage.boresight_aim_m``, also
   for blocks without ``aim_m``).
2. Arc (``select_arc``): centred on the pulse whose boresight passes nearest the tile centre (largest gain),
   extended symmetrically in bearing (seen from the tile) while (a) the tile centre stays in the -3 dB beam on
   every arc pulse, (b) the inscribed rectangle (pfa.inscribed_support over the arc and its guards) keeps at
   least ``band_fraction`` of the range band 4 pi B sin(theta_c) / c at the centre pulse's incidence, (c) the
   bearing extent stays within ``max_arc_deg``, (d) the guards are in the data and (e) the on-board presum's
   response to the tile centre's Doppler (``presum_gain``) stays >= ``min_presum_gain``; ``limited_by`` says
   which one stopped it. (b) counts both losses of the rectangle: the incidence change over the arc and the
   curvature of the annular sector (k_hi - sqrt(k_hi^2 - kv1^2)); at the default 0.95 it binds first, at 6-8 deg
   on the default rings (a 10 deg CSAR sub-aperture keeps 0.93).
3. Compensation: each pulse's phase history is divided by the one-way power pattern sinc^2(0.886 psi / alpha)
   at the tile centre (psi from the antenna, its aim point and the centre: the echo amplitude carries one factor
   of it) and by the presum response at each frequency, and multiplied by (R_p / R_c)^2 (amplitude ~ 1 / R^2),
   so the k-space support is flat and the rectangular-window PSF theory holds. The tile is seen squinted away
   from the centre pulse (the beam looks at the ring centre): its centre's Doppler is not zero there, and a plain
   mean of ``presum`` raw pulses attenuates it (docs/imaging.md "CTSSAR ring tiles"). The simulator steers its
   tile presums to the tile centre, so the response is 1 and the station runs with ``compensate_presum`` off
   (``ground_station.ring_presum_steered``); the class default (on) is for plainly presummed data.
4. Ground presum (``decimate``): after the tile-centre reference the centre has zero Doppler, so groups of
   ``decimation`` pulses are averaged (odd, centred on the arc's centre pulse), keeping ``decimation_margin`` x
   the tile's azimuth Nyquist rate; PFA then interpolates a few hundred pulses instead of thousands.
5. PFA in the tile frame (antenna positions minus ``reference_m``; the phase history's scene-centre reference is
   the tile centre) on a local ``ImageGrid`` about the tile centre (map-frame axes: east = centre east + local
   east), with the arc centre's bearing as the sub-aperture azimuth.
6. Theory from the processed support (``quality.SubapertureTheory.from_support``: 0.886 2 pi / (N dk), and the
   formulas 0.886 c / (2 B sin theta), 0.886 lambda / (4 sin theta sin(dphi / 2)) for that arc beside it);
   quality and the SNR-aware judgement of the CSAR sub-apertures (``quality.measure_subaperture``,
   ``quality.apply_checks``) with the tile's clutter disc, each target measured with its neighbours' fitted
   responses subtracted (``isolate_targets``: a tile's targets are a few cells apart), the background (noise
   outside the clutter disc, clutter + noise inside) on the image minus all of them.

Streaming: ``ingest`` accumulates blocks per gate in any order (duplicates dropped at formation); a gate is
formed by ``form_ready`` once a pulse later than ``pass_gap_s`` after its last pulse has been seen on any gate
(its pass is over), or by ``flush``/``form``; a gate is formed once: blocks arriving later are counted as late.
One pass per tile: a gate's pulses that pause for more than ``pass_gap_s`` (the tile seen again on another
sweep) are split, and the part holding the pulse nearest boresight is imaged (``other_pass_pulses`` counts the
rest). Raw blocks are kept until their gate is formed (memory: one pass of each open gate, complex64).
Nothing in the data makes ``form`` raise: a tile that cannot be imaged gets a result with ``image`` None,
``passed`` False and its reasons. ``ingest`` raises ValueError (before any state changes) only for a block that
is itself invalid or contradicts its gate's earlier blocks (other reference point or layout).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from haps_model import coverage, geometry
from haps_model.echo_block import EchoBlock
from haps_model.params import SPEED_OF_LIGHT_MPS, RadarParams
from numpy.typing import ArrayLike, NDArray

from . import quality
from .grid import ImageGrid, KSupport
from .pfa import form_pfa, rotated_size
from .rangecomp import PhaseHistory, phase_history

C = SPEED_OF_LIGHT_MPS
REFERENCE_TOLERANCE_M = 1e-3  # blocks of one gate must name the same reference point to this


def presum_gain(range_rate_mps: ArrayLike, freq_hz: ArrayLike, presum: int, prf_hz: float) -> NDArray:
    """Response of the on-board presum (the mean of ``presum`` raw pulses, haps_sim.echo) to a scatterer whose
    range changes at ``range_rate_mps``: the phase advances by x = 4 pi F R' / (c PRF) per raw pulse, so the mean
    is the real Dirichlet kernel sin(n x / 2) / (n sin(x / 2)) (1 at x = 0, first null at n x = 2 pi).
    Arguments broadcast."""
    x = 4.0 * math.pi * np.asarray(freq_hz, dtype=float) * np.asarray(range_rate_mps, dtype=float) / (C * prf_hz)
    half = 0.5 * x
    small = np.abs(np.sin(half)) < 1e-12
    return np.where(small, 1.0, np.sin(presum * half) / (presum * np.where(small, 1.0, np.sin(half))))


@dataclass(frozen=True)
class RingTileConfig:
    """Ring-tile imaging settings (module docstring)."""

    band_fraction: float = 0.95  # (b): the rectangle keeps at least this of 4 pi B sin(theta_c) / c
    max_arc_deg: float = 15.0  # (c): bearing extent of the arc at most this
    window: str = "rect"
    interpolation_taps: int = 8
    # pulses beyond each end of the arc (after the ground presum) for the interpolation: at least this, more when
    # PFA's azimuth kernel reaches further (select_arc)
    guard_pulses: int = 8
    # ground presum (step 4): consecutive pulses averaged while the tile still gets this x its azimuth Nyquist
    # rate (the synthesizer's presum_margin); 0 = none
    decimation_margin: float = 4.0
    image_size_px: int = 384
    pixel_spacing_m: float = 0.25
    pass_gap_s: float = 30.0  # a gate's pass is over once a pulse this much later than its last one is seen
    min_coverage: float = 0.5  # received / grid pulses in the arc
    min_presum_gain: float = 0.7  # (e): the presum's response to the tile centre's Doppler at least this
    compensate_pattern: bool = True  # step 3, pattern, range and presum response (off: raw amplitudes)
    # the on-board presum is the plain mean of raw pulses (haps_sim.echo): limit (e) and its compensation; off
    # for data presummed about the tile centre's range history (no squint loss to limit or undo)
    compensate_presum: bool = True
    # range cells between the tile's clutter disc edge and the background regions (quality: 4 for the CSAR
    # scene's 180 m disc; a 48 m tile disc with 4 cells leaves no clutter region to measure)
    clutter_guard_cells: float = 1.5
    # measure each target with its neighbours' fitted responses subtracted (isolate_targets): a tile's targets
    # are a few cells apart, so a cut through one crosses the others' sidelobes
    isolate_targets: bool = True

    def __post_init__(self) -> None:
        def bad(name: str, rule: str) -> ValueError:
            return ValueError(f"ring_tiles.{name}: must be {rule}, got {getattr(self, name)!r}")

        if not (0.0 < self.band_fraction < 1.0):
            raise bad("band_fraction", "in (0, 1)")
        if not (math.isfinite(self.max_arc_deg) and 0.0 < self.max_arc_deg <= 60.0):
            raise bad("max_arc_deg", "in (0, 60] deg")
        if self.window not in ("rect", "taylor"):
            raise bad("window", "'rect' or 'taylor'")
        taps = self.interpolation_taps
        if isinstance(taps, bool) or int(taps) != taps or taps < 8 or taps % 2:
            raise bad("interpolation_taps", "an even integer >= 8")
        if isinstance(self.guard_pulses, bool) or int(self.guard_pulses) != self.guard_pulses:
            raise bad("guard_pulses", "an integer")
        if self.guard_pulses < taps // 2 + 1:
            raise bad("guard_pulses", f">= taps / 2 + 1 = {taps // 2 + 1}")
        if not (math.isfinite(self.pass_gap_s) and self.pass_gap_s > 0.0):
            raise bad("pass_gap_s", "positive")
        if not (0.0 < self.min_coverage <= 1.0):
            raise bad("min_coverage", "in (0, 1]")
        if not (
            math.isfinite(self.decimation_margin) and (self.decimation_margin == 0.0 or self.decimation_margin >= 1.0)
        ):
            raise bad("decimation_margin", "0 (off) or >= 1")
        if not (0.0 < self.min_presum_gain <= 1.0):
            raise bad("min_presum_gain", "in (0, 1]")
        if not (math.isfinite(self.clutter_guard_cells) and self.clutter_guard_cells >= 0.0):
            raise bad("clutter_guard_cells", ">= 0")
        ImageGrid(self.image_size_px, self.pixel_spacing_m)  # validates size and spacing

    @property
    def grid(self) -> ImageGrid:
        return ImageGrid(self.image_size_px, self.pixel_spacing_m)


@dataclass(frozen=True)
class TileArc:
    """The arc of a pass a tile is imaged from."""

    t_start_s: float  # first and last pulse of the arc itself (guards excluded)
    t_end_s: float
    t_centre_s: float  # the pulse nearest boresight
    bearing_centre_deg: float  # bearing of the antenna from the tile centre (anticlockwise from east)
    bearing_extent_deg: float  # dphi of the theory
    off_boresight_centre_deg: float  # tile centre off boresight at the centre pulse
    off_boresight_max_deg: float  # largest over the arc (<= alpha / 2)
    sin_theta: float  # mean over the arc
    sin_theta_change: float  # (max - min) / centre over the arc
    band_fraction: float  # the rectangle's range extent / 4 pi B sin(theta_c) / c (guards included)
    presum_gain_min: float  # least presum response to the tile centre over the arc (compensated)
    limited_by: str  # "beam", "band", "max_arc", "presum" or "data"
    pulses_arc: int  # grid slots in the arc
    pulses_used: int  # received pulses handed to PFA (arc and guards)
    missing_pulses: int  # zero-filled slots among them
    pulses_received: int  # unique pulses of the gate
    decimation: int  # pulses averaged into one before PFA (odd; 1 = none)
    centre_index: int = field(default=0, repr=False)
    first_index: int = field(default=0, repr=False)  # arc and guard window on the gate's pulse grid
    last_index: int = field(default=0, repr=False)
    guard_first: int = field(default=0, repr=False)
    guard_last: int = field(default=0, repr=False)

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        for key in ("centre_index", "first_index", "last_index", "guard_first", "guard_last"):
            out.pop(key)
        return out


@dataclass
class TileResult:
    """One formed (or unformable) ring tile."""

    gate: int
    centre_m: NDArray  # (3,) map frame
    grid: ImageGrid  # local grid about centre_m, map-frame axes (grid.ImageGrid convention)
    arc: TileArc | None
    theory: quality.SubapertureTheory | None
    support: KSupport | None
    image: NDArray | None  # complex64 (n, n) on ``grid``, baseband; None when not formed or released
    targets: list[quality.TargetQuality]
    targets_map_m: NDArray  # (K, 3) true target positions, map frame
    background: quality.Background | None
    passed: bool
    reasons: list[str]
    formation_time_s: float
    late_pulses: int = 0  # arrived after the tile was formed
    duplicate_pulses: int = 0
    other_pass_pulses: int = 0  # the gate's pulses in other passes (more than pass_gap_s away), not imaged

    def map_east_north(self) -> tuple[NDArray, NDArray]:
        """(east, north) map coordinates of every pixel of ``image``."""
        east, north = self.grid.east_north()
        return east + self.centre_m[0], north + self.centre_m[1]

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "gate": self.gate,
            "centre_m": [float(v) for v in self.centre_m],
            "grid": {"size_px": self.grid.size_px, "pixel_spacing_m": self.grid.spacing_m},
            "arc": None if self.arc is None else self.arc.as_dict(),
            "passed": self.passed,
            "reasons": list(self.reasons),
            "formation_time_s": self.formation_time_s,
            "late_pulses": self.late_pulses,
            "duplicate_pulses": self.duplicate_pulses,
            "other_pass_pulses": self.other_pass_pulses,
            "background": None if self.background is None else self.background.as_dict(),
        }
        if self.theory is not None:
            out.update(quality.summary(self.targets, self.theory))
            out["pass"] = self.passed
            for row in out["targets"]:  # -3 dB widths relative to the theory they are judged against (None: NaN)
                for axis in ("range", "cross"):
                    ratio = row[f"width_{axis}_m"] / getattr(self.theory, f"width_{axis}_m")
                    row[f"width_{axis}_vs_theory"] = ratio if math.isfinite(ratio) else None
        else:
            out.update(targets=[], theory=None)
        return out


@dataclass
class _Gate:
    reference_m: NDArray
    layout: tuple[int, float, int]  # (Ns, sample rate, presum)
    blocks: list[EchoBlock] = field(default_factory=list)
    first_t_s: float = math.inf
    last_t_s: float = -math.inf
    pulses: int = 0


@dataclass(frozen=True)
class _Track:
    """A gate's pulses on the regular pulse grid (missing slots zero-filled)."""

    t_s: NDArray
    apc_m: NDArray  # map frame
    aim_m: NDArray
    range_start_m: NDArray
    iq: NDArray  # (P, Ns) complex64
    received: NDArray  # (P,) bool
    duplicates: int
    other_pass_pulses: int  # pulses of the gate in other passes (not imaged)


# --------------------------------------------------------------------------- arc selection


def select_arc(
    radar: RadarParams,
    apc_tile_m: NDArray,
    aim_tile_m: NDArray,
    config: RingTileConfig,
    t_s: NDArray,
    presum: int = 1,
    received: NDArray | None = None,
    diameter_m: float | None = None,
) -> TileArc:
    """The arc of a pass (module docstring, step 2) from antenna positions and aim points in the tile frame
    (P, 3), on the regular pulse grid in time order. Geometry only: a test can select the arc before it
    synthesises a single echo. ``diameter_m`` (the tile's) sets the ground presum (``decimation``: the pulses
    per radian of bearing at the centre pulse over ``decimation_margin`` x 2 D sin(theta) / lambda_min, the
    Nyquist rate, made odd); the guards are the reach of PFA's azimuth kernel in averaged pulses (at least
    ``guard_pulses``). ValueError when no arc of at least 5 pulses exists."""
    apc = np.asarray(apc_tile_m, dtype=float)
    aim = np.asarray(aim_tile_m, dtype=float)
    count = apc.shape[0]
    t = np.asarray(t_s, dtype=float)
    got = np.ones(count, dtype=bool) if received is None else np.asarray(received, dtype=bool)
    half_beam = 0.5 * math.radians(radar.beamwidth_deg)
    off = coverage.off_boresight_rad(apc, aim, np.zeros(3))
    bearing = np.unwrap(np.arctan2(apc[:, 1], apc[:, 0]))
    step = np.diff(bearing)
    if count < 3 or not (np.all(step > 0.0) or np.all(step < 0.0)):
        raise ValueError(f"bearing from the tile is not monotonic over the {count} pulses of the pass")
    slant = np.linalg.norm(apc, axis=-1)
    sin_theta = np.hypot(apc[:, 0], apc[:, 1]) / slant
    gain = (
        presum_gain(np.gradient(slant, t), radar.carrier_frequency_hz, presum, radar.prf_hz)
        if config.compensate_presum
        else np.ones(count)
    )
    centre = int(np.argmin(np.where(got, off, np.inf)))
    if off[centre] > half_beam:
        raise ValueError(
            f"the tile centre is never in the -3 dB beam (nearest {math.degrees(off[centre]):.2f} deg off boresight, "
            f"half beamwidth {math.degrees(half_beam):.2f} deg)"
        )
    f_lo = radar.carrier_frequency_hz - radar.pulse_bandwidth_hz / 2.0
    f_hi = radar.carrier_frequency_hz + radar.pulse_bandwidth_hz / 2.0
    nominal = 4.0 * math.pi * radar.pulse_bandwidth_hz * sin_theta[centre] / C
    decimation = 1
    if diameter_m is not None and config.decimation_margin > 0.0:
        wavelength_min = C / f_hi
        # at the centre pulse (so the factor does not depend on how much of the pass was received); over the
        # arc the bearing rate changes by a few per cent, well inside the margin
        needed = config.decimation_margin * 2.0 * diameter_m * float(sin_theta[centre]) / wavelength_min  # per rad
        local = float(np.abs(step[min(centre, step.size - 1)]))
        decimation = max(1, int(math.floor(1.0 / (local * needed))))
        decimation -= 1 - decimation % 2  # odd: the average is centred on a pulse
    # guards: the reach of PFA's decimating azimuth kernel (pfa.interpolate_rows: half-width taps x 0.85 x the
    # output spacing in pulses), at least guard_pulses, in averaged pulses
    k_lo = 4.0 * math.pi * f_lo * float(sin_theta[centre]) / C
    dk = 2.0 * math.pi / (rotated_size(config.grid) * config.pixel_spacing_m)
    spacing = dk / (k_lo * float(np.abs(step[min(centre, step.size - 1)])) * decimation)
    reach = int(math.ceil(config.interpolation_taps * 0.85 * max(1.0, spacing))) + 2
    guard = max(int(config.guard_pulses), reach) * decimation
    delta = np.abs(bearing - bearing[centre])
    max_half = 0.5 * math.radians(config.max_arc_deg)

    def window(half: float) -> tuple[int, int]:
        inside = np.flatnonzero(delta <= half * (1.0 + 1e-12))
        return int(inside[0]), int(inside[-1])

    def fraction(first: int, last: int, half: float) -> float:
        g0, g1 = max(first - guard, 0), min(last + guard, count - 1)
        s = sin_theta[g0 : g1 + 1]
        k_lo = 4.0 * math.pi * f_lo * float(s.max()) / C
        k_hi = 4.0 * math.pi * f_hi * float(s.min()) / C
        kv1 = k_lo * math.tan(half)
        return (math.sqrt(max(k_hi**2 - kv1**2, 0.0)) - k_lo) / nominal

    best: tuple[float, int, int] | None = None
    limit = "data"
    for half in np.unique(delta[delta > 0.0]):
        first, last = window(float(half))
        if first - guard < 0 or last + guard > count - 1:
            limit = "data"
            break
        if np.any(off[first : last + 1] > half_beam):
            limit = "beam"
            break
        if np.any(gain[first : last + 1] < config.min_presum_gain):
            limit = "presum"
            break
        if 2.0 * half > 2.0 * max_half * (1.0 + 1e-12):
            limit = "max_arc"
            break
        if fraction(first, last, float(half)) < config.band_fraction:
            limit = "band"
            break
        best = (float(half), first, last)
    if best is None or best[2] - best[1] < 4:
        raise ValueError(
            f"no arc of at least 5 pulses about the pulse nearest boresight (t = {t[centre]:.2f} s): "
            f"limited by the {limit} at the first step"
        )
    half, first, last = best
    s_arc = sin_theta[first : last + 1]
    g0, g1 = first - guard, last + guard
    used = got[g0 : g1 + 1]
    return TileArc(
        t_start_s=float(t[first]),
        t_end_s=float(t[last]),
        t_centre_s=float(t[centre]),
        bearing_centre_deg=math.degrees(float(bearing[centre])),
        bearing_extent_deg=math.degrees(2.0 * half),
        off_boresight_centre_deg=math.degrees(float(off[centre])),
        off_boresight_max_deg=math.degrees(float(off[first : last + 1].max())),
        sin_theta=float(s_arc.mean()),
        sin_theta_change=float((s_arc.max() - s_arc.min()) / sin_theta[centre]),
        band_fraction=fraction(first, last, half),
        presum_gain_min=float(gain[first : last + 1].min()),
        limited_by=limit,
        pulses_arc=int(last - first + 1),
        pulses_used=int(np.count_nonzero(used)),
        missing_pulses=int(used.size - np.count_nonzero(used)),
        pulses_received=int(np.count_nonzero(got)),
        decimation=decimation,
        centre_index=centre,
        first_index=first,
        last_index=last,
        guard_first=g0,
        guard_last=g1,
    )


def decimate(ph: PhaseHistory, received: NDArray, centre_row: int, factor: int) -> tuple[PhaseHistory, NDArray]:
    """Ground presum: the mean of the received pulses of consecutive groups of ``factor`` (odd) pulses, one
    group centred on ``centre_row``; each group takes its middle pulse's time and antenna position (the data are
    referenced to the tile centre, whose own Doppler is then zero: only the tile's small band is left, and the
    boxcar keeps it within the synthesizer's 0.25 dB at the tile's edge). Missing pulses do not count; a group
    with none is missing."""
    if factor <= 1:
        data = np.where(received[:, None], ph.data, 0.0)
        return PhaseHistory(ph.freq_hz, data, ph.apc_m, ph.t_s), received.copy()
    half = factor // 2
    start = (centre_row - half) % factor
    groups = (ph.num_pulses - start) // factor
    rows = start + np.arange(groups * factor).reshape(groups, factor)
    weight = received[rows].astype(float)
    count = weight.sum(axis=1)
    data = np.einsum("gk,gkf->gf", weight, ph.data[rows]) / np.maximum(count, 1.0)[:, None]
    middle = rows[:, half]
    return PhaseHistory(ph.freq_hz, data, ph.apc_m[middle], ph.t_s[middle]), count > 0


# --------------------------------------------------------------------------- target isolation

RESIDUAL_FRACTION = 1e-3  # power left by the subtraction of a fitted response (-30 dB): kept out of the background


def point_response(
    ph: PhaseHistory,
    received: NDArray,
    position_m: NDArray,
    pfa_args: tuple[ImageGrid, float, tuple[float, float], str, int],
    centre_azimuth_rad: float,
) -> NDArray:
    """The processing chain's exact response to a unit point at ``position_m`` (tile frame): the ideal phase
    history exp(-j 4 pi F (|t - apc| - |apc|) / c) on the same pulses (missing ones zero), through form_pfa."""
    apc = ph.apc_m
    delta = np.linalg.norm(position_m[None, :] - apc, axis=-1) - np.linalg.norm(apc, axis=-1)
    data = np.exp(-4j * math.pi * ph.freq_hz[None, :] * delta[:, None] / C)
    data[~received] = 0.0
    ideal = PhaseHistory(ph.freq_hz, data, apc, ph.t_s)
    grid, half, band, window, taps = pfa_args
    return form_pfa(ideal, grid, half, band, window, taps, centre_azimuth_rad=centre_azimuth_rad).image


def isolate_targets(
    image: NDArray,
    first: list[quality.TargetQuality],
    ph: PhaseHistory,
    received: NDArray,
    pfa_args: tuple[ImageGrid, float, tuple[float, float], str, int],
    centre_azimuth_rad: float,
    theory: quality.SubapertureTheory,
    expected_level_db: NDArray,
    clutter_radius_m: float,
    clutter_guard_cells: float,
) -> tuple[list[quality.TargetQuality], quality.Background]:
    """Targets measured one at a time on the image minus the other targets' fitted responses, and the
    background measured on the image minus all of them, then judged together (quality.apply_checks).

    Responses: ``point_response`` at each target's peak from ``first`` (a measurement with its neighbours
    present); complex amplitudes by least squares at the peaks (A h = I, K x K). The background is measured
    everywhere except where RESIDUAL_FRACTION of a target's sidelobe envelope would still exceed 5 % of it, so
    the small tile's clutter disc, otherwise lit by the targets' sidelobes throughout, yields a clutter region."""
    grid = pfa_args[0]
    peaks = np.array([[r.peak_east_m, r.peak_north_m, 0.0] for r in first])
    responses = [point_response(ph, received, p, pfa_args, centre_azimuth_rad) for p in peaks]
    splines = [quality.SplineImage(h, grid) for h in responses]
    matrix = np.array([[s(peaks[i, :1], peaks[i, 1:2])[0] for s in splines] for i in range(len(peaks))])
    values = quality.SplineImage(image, grid)(peaks[:, 0], peaks[:, 1])
    amplitudes = np.linalg.solve(matrix, values)
    fitted = [a * h for a, h in zip(amplitudes, responses)]
    total = np.sum(fitted, axis=0)
    background = quality.estimate_background(
        image - total,
        grid,
        theory,
        peaks[:, :2],
        RESIDUAL_FRACTION * np.abs(amplitudes) ** 2,
        clutter_radius_m,
        clutter_guard_cells=clutter_guard_cells,
    )
    targets: list[quality.TargetQuality] = []
    for i, r in enumerate(first):
        target = np.array([[r.true_east_m, r.true_north_m, 0.0]])
        alone = image - (total - fitted[i])
        (one,), _ = quality.measure_subaperture(
            alone, grid, target, theory, clutter_radius_m=clutter_radius_m, clutter_guard_cells=clutter_guard_cells
        )
        one.index = i
        one.level_corrected_db = one.peak_db - float(expected_level_db[i])
        one.reasons = [why for why in one.reasons if why.startswith("not measurable")]
        one.checks, one.thresholds = {}, {}
        level = background.at(r.true_east_m, r.true_north_m, clutter_radius_m)
        one.background_db = None if level is None or not level > 0.0 else 10.0 * math.log10(level)
        targets.append(one)
    quality.apply_checks(targets, theory, background)
    return targets, background


# --------------------------------------------------------------------------- former


class RingTileFormer:
    """Ring-tile images from echo blocks of gates >= 1, in any order (module docstring)."""

    def __init__(
        self,
        radar: RadarParams,
        scene_section: Mapping[str, Any],
        config: RingTileConfig | None = None,
        clutter_cell_m: float | None = None,
    ):
        self.radar = radar
        self.scene_section = dict(scene_section)
        self.config = config or RingTileConfig()
        self.clutter_cell_m = clutter_cell_m
        self.grid = self.config.grid
        self.band = (
            radar.carrier_frequency_hz - radar.pulse_bandwidth_hz / 2.0,
            radar.carrier_frequency_hz + radar.pulse_bandwidth_hz / 2.0,
        )
        self._gates: dict[int, _Gate] = {}
        self._formed: dict[int, TileResult] = {}
        self.latest_time_s = -math.inf
        self.ignored_blocks = 0  # gate 0 (the CSAR scene): not a tile
        self.late_pulses = 0

    # ----------------------------------------------------------------- ingest
    def ingest(self, block: EchoBlock) -> list[TileResult]:
        """Keep a block of its gate; returns the tiles ``form_ready`` forms now that its pulses were seen."""
        gate = int(block.gate)
        if gate < 1:
            self.ignored_blocks += 1
            return []
        reference = self._check(block)
        if gate in self._formed:
            self.late_pulses += block.num_pulses
            self._formed[gate].late_pulses += block.num_pulses
            self.latest_time_s = max(self.latest_time_s, float(np.max(block.t_s)))
            return self.form_ready()
        state = self._gates.get(gate)
        if state is None:
            state = self._gates[gate] = _Gate(reference, (block.num_samples, float(block.sample_rate_hz), block.presum))
        state.blocks.append(block)
        state.first_t_s = min(state.first_t_s, float(np.min(block.t_s)))
        state.last_t_s = max(state.last_t_s, float(np.max(block.t_s)))
        state.pulses += block.num_pulses
        self.latest_time_s = max(self.latest_time_s, state.last_t_s)
        return self.form_ready()

    def _check(self, block: EchoBlock) -> NDArray:
        p = block.num_pulses
        reference = np.asarray(block.reference_m, dtype=float).reshape(-1)
        if reference.shape != (3,) or not np.all(np.isfinite(reference)):
            raise ValueError(f"echo gate {block.gate}: reference_m must be 3 finite values, got {block.reference_m!r}")
        if p == 0 or block.iq.shape != (p, block.num_samples) or block.apc_m.shape != (p, 3):
            raise ValueError(
                f"echo gate {block.gate}: inconsistent block shapes (iq {block.iq.shape}, apc {block.apc_m.shape})"
            )
        if not (np.all(np.isfinite(block.t_s)) and np.all(np.isfinite(block.apc_m))):
            raise ValueError(f"echo gate {block.gate}: non-finite pulse time or antenna position")
        if block.aim_m is not None and np.shape(block.aim_m) != (p, 3):
            raise ValueError(f"echo gate {block.gate}: aim_m shape {np.shape(block.aim_m)}, expected ({p}, 3)")
        state = self._gates.get(int(block.gate))
        if state is not None:
            if np.max(np.abs(reference - state.reference_m)) > REFERENCE_TOLERANCE_M:
                raise ValueError(
                    f"echo gate {block.gate}: reference_m {reference.tolist()} differs from the gate's "
                    f"{state.reference_m.tolist()} (earlier blocks)"
                )
            layout = (block.num_samples, float(block.sample_rate_hz), block.presum)
            if layout != state.layout:
                raise ValueError(
                    f"echo gate {block.gate}: layout (Ns, f_s, presum) {layout} differs from {state.layout}"
                )
        return reference

    # ------------------------------------------------------------------ form
    def form_ready(self, now_s: float | None = None) -> list[TileResult]:
        """Form the gates whose pass is over: a pulse (or ``now_s``) more than ``pass_gap_s`` after their last."""
        now = self.latest_time_s if now_s is None else max(self.latest_time_s, float(now_s))
        ready = [g for g, s in self._gates.items() if now - s.last_t_s > self.config.pass_gap_s]
        return [self.form(g) for g in sorted(ready, key=lambda g: self._gates[g].last_t_s)]

    def flush(self) -> list[TileResult]:
        """Form every gate still open."""
        return [self.form(g) for g in sorted(self._gates, key=lambda g: self._gates[g].last_t_s)]

    def results(self) -> list[TileResult]:
        """Every tile formed so far, by gate."""
        return [self._formed[g] for g in sorted(self._formed)]

    def open_gates(self) -> list[int]:
        return sorted(self._gates)

    def release_images(self) -> None:
        """Drop the complex images kept in the results (summaries stay)."""
        for result in self._formed.values():
            result.image = None

    def form(self, gate: int) -> TileResult:
        """Form gate ``gate`` now from the pulses received (KeyError if it has none or was formed)."""
        if gate in self._formed:
            raise KeyError(f"echo gate {gate}: already formed")
        state = self._gates.pop(gate)  # KeyError: no pulses
        start = time.perf_counter()
        tile = coverage.tile_at(gate, state.reference_m, self.scene_section, self.clutter_cell_m)
        result = TileResult(
            gate=gate,
            centre_m=state.reference_m.copy(),
            grid=self.grid,
            arc=None,
            theory=None,
            support=None,
            image=None,
            targets=[],
            targets_map_m=tile.targets_map_m,
            background=None,
            passed=False,
            reasons=[],
            formation_time_s=0.0,
        )
        try:
            quality.check_on_grid(self.grid, tile.scene.positions_m)
            self._form_into(result, state, tile)
        except (ValueError, np.linalg.LinAlgError) as exc:
            result.reasons.append(f"not formed: {exc}")
            result.passed = False
        result.formation_time_s = time.perf_counter() - start
        self._formed[gate] = result
        return result

    def _form_into(self, result: TileResult, state: _Gate, tile: coverage.Tile) -> None:
        track = self._track(state)
        result.duplicate_pulses, result.other_pass_pulses = track.duplicates, track.other_pass_pulses
        centre = state.reference_m
        apc_t, aim_t = track.apc_m - centre, track.aim_m - centre
        arc = select_arc(
            self.radar, apc_t, aim_t, self.config, track.t_s, state.layout[2], track.received, tile.scene.diameter_m
        )
        result.arc = arc
        covered = np.count_nonzero(track.received[arc.first_index : arc.last_index + 1]) / arc.pulses_arc
        if covered < self.config.min_coverage:
            raise ValueError(f"coverage {covered:.3f} of the arc below min_coverage {self.config.min_coverage}")
        rows = slice(arc.guard_first, arc.guard_last + 1)
        ph = phase_history(
            self.radar,
            track.iq[rows].astype(np.complex128),
            track.range_start_m[rows],
            apc_t[rows],
            track.t_s[rows],
            state.layout[1],
        )
        data = ph.data * self._gain_correction(apc_t, aim_t, track.t_s, state.layout[2], rows, ph.freq_hz)
        ph, received = decimate(
            PhaseHistory(ph.freq_hz, data, ph.apc_m, ph.t_s),
            track.received[rows],
            arc.centre_index - arc.guard_first,
            arc.decimation,
        )
        half = 0.5 * math.radians(arc.bearing_extent_deg)
        pfa = form_pfa(
            ph,
            self.grid,
            half,
            self.band,
            self.config.window,
            self.config.interpolation_taps,
            centre_azimuth_rad=math.radians(arc.bearing_centre_deg),
        )
        theory = quality.SubapertureTheory.from_support(
            pfa.support, arc.sin_theta, 2.0 * half, self.radar.pulse_bandwidth_hz, self.radar.wavelength_m
        )
        expected = self._expected_levels_db(
            tile, apc_t[arc.first_index : arc.last_index + 1], aim_t[arc.first_index : arc.last_index + 1]
        )
        radius, guard = tile.scene.clutter_radius_m, self.config.clutter_guard_cells
        targets, background = quality.measure_subaperture(
            pfa.image,
            self.grid,
            tile.scene.positions_m,
            theory,
            expected_level_db=expected,
            clutter_radius_m=radius,
            clutter_guard_cells=guard,
        )
        if self.config.isolate_targets and len(targets) > 1:
            pfa_args = (self.grid, half, self.band, self.config.window, self.config.interpolation_taps)
            targets, background = isolate_targets(
                pfa.image,
                targets,
                ph,
                received,
                pfa_args,
                math.radians(arc.bearing_centre_deg),
                theory,
                expected,
                radius,
                guard,
            )
        result.theory, result.support, result.targets, result.background = theory, pfa.support, targets, background
        result.image = pfa.image.astype(np.complex64)
        result.passed = quality.all_pass(targets)
        failing = [r.index for r in targets if r.status == "fail"]
        if failing:
            result.reasons.append(f"targets {failing} fail a judged check")
        if not any(r.status == "pass" for r in targets):
            result.reasons.append("no target passed every check")

    def _gain_correction(
        self, apc_t: NDArray, aim_t: NDArray, t_s: NDArray, presum: int, rows: slice, freq_hz: NDArray
    ) -> NDArray:
        """(P, Nf) factor of step 3 for the pulses ``rows``: (R / R_c)^2 / (one-way pattern x presum response at
        the tile centre); 1 when ``compensate_pattern`` is off."""
        slant_all = np.linalg.norm(apc_t, axis=-1)
        apc_t, aim_t, slant = apc_t[rows], aim_t[rows], slant_all[rows]
        if not self.config.compensate_pattern:
            return np.ones((slant.size, freq_hz.size))
        off = coverage.off_boresight_rad(apc_t, aim_t, np.zeros(3))
        pattern = coverage.one_way_pattern(off, math.radians(self.radar.beamwidth_deg))
        rate = np.gradient(slant_all, t_s)[rows]
        # within the arc the response is >= min_presum_gain; a guard pulse near a null is not blown up
        response = np.maximum(presum_gain(rate[:, None], freq_hz[None, :], presum, self.radar.prf_hz), 0.25)
        if not self.config.compensate_presum:
            response = np.ones_like(response)
        return ((slant / slant[slant.size // 2]) ** 2 / pattern)[:, None] / response

    def _expected_levels_db(self, tile: coverage.Tile, apc_t: NDArray, aim_t: NDArray) -> NDArray:
        """Relative peak level per target after the compensation at the centre: RCS, the residual range and
        pattern difference to the centre, averaged over the arc's pulses."""
        alpha = math.radians(self.radar.beamwidth_deg)
        ref = coverage.one_way_pattern(coverage.off_boresight_rad(apc_t, aim_t, np.zeros(3)), alpha)
        r_c = np.linalg.norm(apc_t, axis=-1)
        levels = []
        for position, rcs in zip(tile.scene.positions_m, tile.scene.rcs_m2):
            pattern = coverage.one_way_pattern(coverage.off_boresight_rad(apc_t, aim_t, position), alpha)
            r_t = np.linalg.norm(apc_t - position, axis=-1)
            amplitude = float(np.mean(pattern / ref * (r_c / r_t) ** 2)) * math.sqrt(rcs)
            levels.append(20.0 * math.log10(amplitude))
        out = np.array(levels)
        return out - out.mean()

    def _track(self, state: _Gate) -> _Track:
        """The gate's pulses on the regular grid, sorted, duplicates dropped, gaps zero-filled (step 1)."""
        t = np.concatenate([b.t_s for b in state.blocks])
        apc = np.concatenate([b.apc_m for b in state.blocks])
        aims = [coverage.boresight_aim_m(self.radar, b.apc_m) if b.aim_m is None else b.aim_m for b in state.blocks]
        aim = np.concatenate(aims)
        gate = np.concatenate([b.range_start_m for b in state.blocks])
        iq = np.concatenate([b.iq for b in state.blocks])
        interval = state.layout[2] / self.radar.prf_hz
        slot = np.round((t - t.min()) / interval).astype(np.int64)
        unique, first = np.unique(slot, return_index=True)
        duplicates = int(slot.size - unique.size)
        # one pass only: the gate's pulses split where they pause for more than pass_gap_s (a tile seen again on
        # another sweep), the part holding the pulse nearest boresight kept
        breaks = np.flatnonzero(np.diff(t[first]) > self.config.pass_gap_s) + 1
        other = 0
        if breaks.size:
            off = coverage.off_boresight_rad(apc[first], aim[first], state.reference_m)
            parts = np.split(np.arange(unique.size), breaks)
            keep = next(p for p in parts if int(np.argmin(off)) in p)
            other = int(unique.size - keep.size)
            unique, first = unique[keep] - unique[keep[0]], first[keep]
        count = int(unique[-1]) + 1
        received = np.zeros(count, dtype=bool)
        received[unique] = True
        grid = np.arange(count)
        full_t = t[first[0]] + grid * interval
        full_t[unique] = t[first]
        radius = np.interp(grid, unique, np.hypot(apc[first, 0], apc[first, 1]))
        azimuth = np.interp(grid, unique, np.unwrap(np.arctan2(apc[first, 1], apc[first, 0])))
        height = np.interp(grid, unique, apc[first, 2])
        full_apc = geometry.position_on_circle_m(radius, azimuth, height)
        full_apc[unique] = apc[first]
        full_aim = coverage.boresight_aim_m(self.radar, full_apc)
        full_aim[unique] = aim[first]
        full_gate = np.interp(grid, unique, gate[first])
        full_iq = np.zeros((count, iq.shape[1]), dtype=np.complex64)
        full_iq[unique] = iq[first]
        return _Track(full_t, full_apc, full_aim, full_gate, full_iq, received, duplicates, other)

    # ---------------------------------------------------------------- report
    def report(self) -> dict[str, Any]:
        """JSON-ready summary of every tile formed and of the gates still open."""
        results = self.results()
        times = [r.formation_time_s for r in results]
        return {
            "config": asdict(self.config),
            "tiles_formed": len(results),
            "tiles_passing": sum(1 for r in results if r.passed),
            "tiles_failing": [r.gate for r in results if not r.passed],
            "open_gates": self.open_gates(),
            "ignored_blocks": self.ignored_blocks,
            "late_pulses": self.late_pulses,
            "formation_time_s": {
                "mean": float(np.mean(times)) if times else None,
                "max": float(np.max(times)) if times else None,
            },
            "tiles": [r.summary() for r in results],
        }
