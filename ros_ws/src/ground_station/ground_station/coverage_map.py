"""The coverage map of issue 12 point 4 (ROS-free): the footprint actually illuminated, measured from the flown
``/odom`` and the -3 dB beam, its area against the plan's, the control targets decided, and two products:
``coverage_map.png`` (matplotlib) and a georeferenced GeoTIFF (rasterio) a GIS can open.

Flown footprint. Only antenna positions inside a sweep window (radar on) count. Odometry arrives at the
telemetry period (1-10 s), so within each window the flown path (radius, unwrapped azimuth about the map
origin and altitude, linear between samples) is resampled at equal steps of at most ``max_step_rad`` of
azimuth: thinned where the samples are denser, densified where they are sparser (at 5 s and the default
3040 s sweep they are 0.59 deg apart). Only telemetry gaps of at most ``max_gap_s`` are bridged: across a
longer one the positions are unknown and nothing is assumed. A window's first and last in-window samples are
always used. Each position's -3 dB cone about the boresight of ``haps_model.coverage.boresight_aim_m`` is
intersected with the ground and the union rasterised (``haps_model.coverage.footprint_union``: a cell counts
when its centre is in a beam).

Area error bound. A cell is miscounted only where the true boundary crosses it, each by at most one cell
area p^2, and a curve of L1 length L crosses at most L / p + 2 cells per monotone piece; so
|raster area - true union area| <= L1 perimeter x p (plus 2 p^2 per monotone piece, negligible). The L1
perimeter is read from the raster itself (the count of cell edges between a lit and a dark cell, times p,
which for a disc is 8 R against its Euclidean 2 pi R: the bound is conservative). At the default plan
(outer edge 21.74 km, p = 25 m) it is 4.35 km^2, 0.29 % of the 1485 km^2 coverage; the union of exact
circles at 0.5 deg steps measures within 0.01 % of pi (x_M - z_M tan alpha_2)^2 (tests/test_coverage_map.py).

Map frame and GeoTIFF. East, north in metres, origin at the scene centre (the map origin, the centre of every
CSAR ring), z up. The GeoTIFF is north-up (row 0 = the north edge; ``FootprintRaster`` row 0 is the south
edge, so the rows are flipped on writing), band 1 the illuminated mask (uint8, 1 = illuminated), in a local
engineering CRS named ``MAP_FRAME_CRS_NAME`` (WKT LOCAL_CS, metres, axes east and north): GIS coordinates are
the map frame's own. With ``origin_lat_deg`` / ``origin_lon_deg`` given, the CRS is instead a transverse
Mercator on WGS 84 centred on that point (scale 1, no false easting/northing), so the same coordinates sit on a
base map: at 22 km from the centre its scale error is 6e-6 (x^2 / 2 R^2), under 0.2 m. Either way the tags
``MAP_FRAME_ORIGIN`` and ``MAP_FRAME`` state the origin.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from haps_model.coverage import CoverageScene, FootprintRaster, boresight_aim_m, footprint_union
from haps_model.params import RadarParams
from numpy.typing import ArrayLike, NDArray

DEFAULT_MAX_STEP_RAD = math.radians(0.5)
DEFAULT_MAX_GAP_S = 30.0  # longest telemetry gap bridged by interpolation (3 x the slowest telemetry period)
MAP_FRAME_CRS_NAME = "HAPs map frame, origin at scene centre"
MAP_FRAME_ORIGIN = "scene centre = map frame origin (east 0 m, north 0 m), the centre of every CSAR ring"
LOCAL_CRS_WKT = (
    f'LOCAL_CS["{MAP_FRAME_CRS_NAME}",LOCAL_DATUM["HAPs scene centre",32767],'
    'UNIT["metre",1,AUTHORITY["EPSG","9001"]],AXIS["Easting",EAST],AXIS["Northing",NORTH]]'
)


@dataclass(frozen=True)
class TileImage:
    """One formed tile image: ``magnitude_db`` (rows, cols) on the axes ``east_m`` (cols,) and ``north_m``
    (rows,), pixel-centre offsets from ``centre_m`` (the tile frame the ground station images in), uniformly
    spaced; either row order (north ascending or descending) is accepted and stored north-up (row 0 north)."""

    gate: int
    centre_m: NDArray  # (2,) or (3,) map frame
    east_m: NDArray
    north_m: NDArray
    magnitude_db: NDArray
    label: str = ""  # e.g. "ring 2 inner"; shown beside the gate number
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        east = np.asarray(self.east_m, dtype=float).reshape(-1)
        north = np.asarray(self.north_m, dtype=float).reshape(-1)
        image = np.asarray(self.magnitude_db, dtype=float)
        centre = np.asarray(self.centre_m, dtype=float).reshape(-1)
        if image.shape != (north.size, east.size):
            raise ValueError(
                f"tile gate {self.gate}: magnitude_db has shape {image.shape}, the axes give "
                f"({north.size}, {east.size}) (rows = north_m, cols = east_m)"
            )
        if centre.size not in (2, 3):
            raise ValueError(f"tile gate {self.gate}: centre_m must have 2 or 3 values, got {centre.tolist()}")
        for name, axis in (("east_m", east), ("north_m", north)):
            steps = np.diff(axis)
            if axis.size < 2 or not np.allclose(steps, steps[0], rtol=1e-6, atol=0.0) or steps[0] == 0.0:
                raise ValueError(f"tile gate {self.gate}: {name} must be uniformly spaced with >= 2 values")
        if east[1] < east[0]:
            east, image = east[::-1], image[:, ::-1]
        if north[1] > north[0]:
            north, image = north[::-1], image[::-1]
        object.__setattr__(self, "east_m", east)
        object.__setattr__(self, "north_m", north)
        object.__setattr__(self, "magnitude_db", image)
        object.__setattr__(self, "centre_m", centre[:2])

    @property
    def spacing_m(self) -> tuple[float, float]:
        """(east, north) pixel spacing, both positive."""
        return float(self.east_m[1] - self.east_m[0]), float(self.north_m[0] - self.north_m[1])

    @property
    def bounds_m(self) -> tuple[float, float, float, float]:
        """(west, east, south, north) outer pixel edges in the map frame."""
        de, dn = self.spacing_m
        e, n = self.centre_m
        return (
            e + self.east_m[0] - de / 2,
            e + self.east_m[-1] + de / 2,
            n + self.north_m[-1] - dn / 2,
            n + self.north_m[0] + dn / 2,
        )


# --------------------------------------------------------------------------- the flown footprint


def flown_positions(
    odom_t_s: ArrayLike,
    odom_position_m: ArrayLike,
    sweep_windows_s: Sequence[tuple[float, float]],
    max_step_rad: float = DEFAULT_MAX_STEP_RAD,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
) -> NDArray:
    """The antenna positions (K, 3) that ``flown_footprint`` uses: the odometry samples inside a sweep window,
    resampled so that consecutive positions of a window are at most ``max_step_rad`` apart in azimuth about
    the map origin (module docstring). ValueError names a bad input."""
    t = np.asarray(odom_t_s, dtype=float).reshape(-1)
    p = np.asarray(odom_position_m, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] != t.size:
        raise ValueError(f"odom_position_m: shape {p.shape}, expected ({t.size}, 3) to match odom_t_s")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
        raise ValueError("odom_t_s / odom_position_m: non-finite values")
    if not (math.isfinite(max_step_rad) and max_step_rad > 0.0):
        raise ValueError(f"max_step_rad: must be positive, got {max_step_rad!r}")
    if not max_gap_s > 0.0:
        raise ValueError(f"max_gap_s: must be positive, got {max_gap_s!r}")
    order = np.argsort(t, kind="stable")
    t, p = t[order], p[order]
    used: list[NDArray] = []
    for k, (start, end) in enumerate(sweep_windows_s):
        if not end >= start:
            raise ValueError(f"sweep_windows_s[{k}]: end {end!r} s before start {start!r} s")
        inside = (t >= start) & (t <= end)
        if not inside.any():
            continue
        tw, pw = t[inside], p[inside]
        radius = np.hypot(pw[:, 0], pw[:, 1])
        if np.any(radius < 1.0):
            bad = float(tw[int(np.argmin(radius))])
            raise ValueError(f"odom at t = {bad:.3f} s is within 1 m of the map origin's vertical: no azimuth")
        if np.any(pw[:, 2] <= 0.0):
            bad = float(tw[int(np.argmin(pw[:, 2]))])
            raise ValueError(f"odom at t = {bad:.3f} s is at altitude <= 0 m: no ground footprint")
        azimuth = np.unwrap(np.arctan2(pw[:, 1], pw[:, 0]))
        used.append(_resample(tw, radius, azimuth, pw[:, 2], max_step_rad, max_gap_s))
    return np.concatenate(used) if used else np.zeros((0, 3))


def _resample(
    t: NDArray, radius: NDArray, azimuth: NDArray, altitude: NDArray, max_step: float, max_gap_s: float
) -> NDArray:
    """Polar samples of one window -> positions at most ``max_step`` apart in azimuth, first and last kept.

    The samples are joined into segments (split where the telemetry gap exceeds ``max_gap_s``); along each,
    s = sum of sqrt(d azimuth^2 + (d radius^2 + d altitude^2) / radius^2) (rad: the azimuth step, with the
    radial and vertical motion counted as angle at that radius, so a climb is sampled too) and the path is
    resampled at equal steps of s of at most ``max_step``, which bounds each azimuth step by it."""
    cut = np.flatnonzero(np.diff(t) > max_gap_s) + 1
    out = []
    for idx in np.split(np.arange(t.size), cut):
        r, a, z = radius[idx], azimuth[idx], altitude[idx]
        mean_r = 0.5 * (r[1:] + r[:-1])
        ds = np.sqrt(np.diff(a) ** 2 + (np.diff(r) ** 2 + np.diff(z) ** 2) / mean_r**2)
        keep = np.concatenate([[True], ds > 0.0])  # repeated samples add nothing
        r, a, z = r[keep], a[keep], z[keep]
        s = np.concatenate([[0.0], np.cumsum(ds[ds > 0.0])])
        count = max(int(math.ceil(s[-1] / max_step)), 1) if s[-1] > 0.0 else 0
        si = np.linspace(0.0, s[-1], count + 1)
        ri, ai, zi = np.interp(si, s, r), np.interp(si, s, a), np.interp(si, s, z)
        out.append(np.stack([ri * np.cos(ai), ri * np.sin(ai), zi], axis=-1))
    return np.concatenate(out)


def flown_footprint(
    radar: RadarParams,
    odom_t_s: ArrayLike,
    odom_position_m: ArrayLike,
    sweep_windows_s: Sequence[tuple[float, float]],
    pixel_m: float = 25.0,
    max_step_rad: float = DEFAULT_MAX_STEP_RAD,
    max_gap_s: float = DEFAULT_MAX_GAP_S,
) -> FootprintRaster:
    """Union of the -3 dB ground footprints of the flown antenna positions (``flown_positions``) on a square
    grid of ``pixel_m`` centred on the map origin, its half extent the farthest footprint point plus a pixel.

    ``odom_t_s`` (K,) and ``odom_position_m`` (K, 3) come from nav_msgs/Odometry (map frame, the stamp's time on
    the clock of ``sweep_windows_s``, a list of (start, end) of every sweep with the radar on). No position in a
    window: an empty (all-dark) raster of one pixel's half extent."""
    if not (math.isfinite(pixel_m) and pixel_m > 0.0):
        raise ValueError(f"pixel_m: must be positive, got {pixel_m!r}")
    apc = flown_positions(odom_t_s, odom_position_m, sweep_windows_s, max_step_rad, max_gap_s)
    if not apc.shape[0]:
        return footprint_union(radar, apc.reshape(0, 3), pixel_m, pixel_m)
    aim = boresight_aim_m(radar, apc)
    edge = cone_ground_edge_m(apc, aim, 0.5 * math.radians(radar.beamwidth_deg))
    half_extent = float(np.abs(edge).max()) + pixel_m
    return footprint_union(radar, apc, half_extent, pixel_m, aim)


def cone_ground_edge_m(apc_m: ArrayLike, aim_m: ArrayLike, half_angle_rad: float, rays: int = 64) -> NDArray:
    """(K, rays, 2) ground points where rays on the cone of ``half_angle_rad`` about apc -> aim meet z = 0."""
    apc = np.atleast_2d(np.asarray(apc_m, dtype=float))
    axis = np.atleast_2d(np.asarray(aim_m, dtype=float)) - apc
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    side = np.cross(axis, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side, axis=-1, keepdims=True)
    up = np.cross(side, axis)
    turn = np.linspace(0.0, 2.0 * math.pi, rays, endpoint=False)[None, :, None]
    ray = math.cos(half_angle_rad) * axis[:, None] + math.sin(half_angle_rad) * (
        np.cos(turn) * side[:, None] + np.sin(turn) * up[:, None]
    )
    if np.any(ray[..., 2] >= 0.0):
        raise ValueError("the -3 dB cone reaches the horizon: no bounded ground footprint")
    return (apc[:, None, :] - ray * (apc[:, None, 2:3] / ray[..., 2:3]))[..., :2]


# --------------------------------------------------------------------------- the report


def l1_perimeter_m(mask: NDArray, pixel_m: float) -> float:
    """Length of the boundary between lit and dark cells (the grid's outside counting as dark), in metres."""
    m = np.pad(np.asarray(mask, dtype=bool), 1)
    edges = np.count_nonzero(m[1:, :] != m[:-1, :]) + np.count_nonzero(m[:, 1:] != m[:, :-1])
    return float(edges) * pixel_m


def coverage_report(raster: FootprintRaster, coverage_scene: CoverageScene, plan_coverage_m2: float) -> dict[str, Any]:
    """Measured coverage against the plan (a JSON-ready dict, areas in km^2).

    ``measured_km2`` is the raster's lit area, ``plan_km2`` the plan's exact coverage, ``relative_difference``
    (measured - plan) / plan; ``area_error_bound_km2`` = L1 perimeter x pixel bounds the rasterisation error
    (module docstring); ``rings`` the lit area inside each ring's planned annulus [max(inner, 0), outer) of
    ground radius against its planned area (with the same bound for that annulus), ``outside_planned_km2``
    the lit area beyond the last outer edge; ``controls`` every control target, illuminated (its cell lit)
    against expected; ``tiles`` whether each tile's centre is lit."""
    if not (math.isfinite(plan_coverage_m2) and plan_coverage_m2 > 0.0):
        raise ValueError(f"plan_coverage_m2: must be positive, got {plan_coverage_m2!r}")
    p = raster.pixel_m
    east, north = np.meshgrid(raster.east_m, raster.north_m, indexing="xy")
    radius = np.hypot(east, north)
    measured = raster.area_m2
    rings = []
    inner, outer = np.asarray(coverage_scene.inner_edges_m), np.asarray(coverage_scene.outer_edges_m)
    for m in range(outer.size):
        low = max(float(inner[m]), 0.0)
        if m:
            low = max(low, float(outer[m - 1]))  # consecutive annuli share their edge: count each cell once
        annulus = (radius >= low) & (radius < outer[m])
        lit = raster.mask & annulus
        planned = math.pi * (outer[m] ** 2 - low**2)
        area = float(lit.sum()) * p * p
        rings.append(
            {
                "ring": m + 1,
                "inner_edge_m": float(inner[m]),
                "outer_edge_m": float(outer[m]),
                "planned_km2": planned / 1e6,
                "measured_km2": area / 1e6,
                "relative_difference": (area - planned) / planned,
                "area_error_bound_km2": (l1_perimeter_m(lit, p) + l1_perimeter_m(annulus, p)) * p / 1e6,
            }
        )
    outside = float((raster.mask & (radius >= outer[-1])).sum()) * p * p
    controls = []
    for c in coverage_scene.controls:
        lit_here = bool(raster.contains(np.asarray(c.position_m, dtype=float)))
        controls.append(
            {
                "name": c.name,
                "east_m": float(c.position_m[0]),
                "north_m": float(c.position_m[1]),
                "radius_m": float(math.hypot(c.position_m[0], c.position_m[1])),
                "illuminated": lit_here,
                "expected": bool(c.expect_illuminated),
                "ok": lit_here == bool(c.expect_illuminated),
                "why": c.why,
            }
        )
    tiles = [
        {
            "gate": t.gate,
            "ring": t.ring + 1,
            "position": t.position,
            "east_m": float(t.centre_m[0]),
            "north_m": float(t.centre_m[1]),
            "illuminated": bool(raster.contains(np.asarray(t.centre_m, dtype=float))),
        }
        for t in coverage_scene.tiles
    ]
    bound = l1_perimeter_m(raster.mask, p) * p
    return {
        "measured_km2": measured / 1e6,
        "plan_km2": plan_coverage_m2 / 1e6,
        "relative_difference": (measured - plan_coverage_m2) / plan_coverage_m2,
        "pixel_m": p,
        "area_error_bound_km2": bound / 1e6,
        "relative_error_bound": bound / plan_coverage_m2,
        "area_error_bound_rule": "|raster - true union| <= L1 perimeter of the lit cells x pixel",
        "within_error_bound": abs(measured - plan_coverage_m2) <= bound,
        "outside_planned_km2": outside / 1e6,
        "rings": rings,
        "controls": controls,
        "controls_ok": all(c["ok"] for c in controls),
        "tiles": tiles,
        "tiles_illuminated": sum(t["illuminated"] for t in tiles),
        "frame": MAP_FRAME_ORIGIN,
    }


# --------------------------------------------------------------------------- the PNG

PNG_INSET_COLUMNS = 8
PNG_WIDTH_IN = 13.0
PNG_MAP_IN = 9.0  # side of the square map axes (in)
PNG_INSET_ROW_IN = 1.75  # height of each row of tile insets (in)
LIT_COLOUR = "#2b8cbe"


def png_size_in(tile_images: int) -> tuple[float, float]:
    """Figure size (width, height) in inches of ``write_coverage_png`` with that many tile insets."""
    return PNG_WIDTH_IN, PNG_MAP_IN + 1.3 + PNG_INSET_ROW_IN * math.ceil(tile_images / PNG_INSET_COLUMNS)


def write_coverage_png(
    path: str | Path,
    raster: FootprintRaster,
    coverage_scene: CoverageScene,
    tile_images: Sequence[TileImage] = (),
    title: str = "",
    dynamic_range_db: float = 40.0,
    dpi: int = 110,
) -> Path:
    """``coverage_map.png``: the planned annuli (shaded per ring, ring edges as circles), the illuminated
    footprint, every planned tile as an enlarged box labelled with its gate number (solid where an image is
    given, dashed where not; the image itself drawn at its true extent inside), the control targets (marker:
    o = expected illuminated, X = expected dark; colour: green = measured illuminated, red = measured dark),
    and below the map a row of zoomed insets, one per tile image (gate, label, peak-normalised dB)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Patch, Rectangle

    images = sorted(tile_images, key=lambda ti: ti.gate)
    width_in, height_in = png_size_in(len(images))
    fig = Figure(figsize=(width_in, height_in))
    FigureCanvasAgg(fig)

    def rect(left_in: float, bottom_in: float, w_in: float, h_in: float) -> tuple[float, float, float, float]:
        return left_in / width_in, bottom_in / height_in, w_in / width_in, h_in / height_in

    ax = fig.add_axes(rect(0.9, height_in - PNG_MAP_IN - 0.45, PNG_MAP_IN, PNG_MAP_IN))
    inner, outer = np.asarray(coverage_scene.inner_edges_m), np.asarray(coverage_scene.outer_edges_m)
    colours = ["tab:blue", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive"]
    handles: list[Any] = []
    for m in range(outer.size):
        low = max(float(inner[m]), 0.0)
        colour = colours[m % len(colours)]
        ax.add_patch(Circle((0, 0), float(outer[m]), fill=False, ls="-", lw=1.4, color=colour))
        if low > 0.0:
            ax.add_patch(Circle((0, 0), low, fill=False, ls=(0, (6, 4)), lw=1.4, color=colour))
        handles.append(
            Line2D([], [], color=colour, label=f"ring {m + 1} planned [{low / 1e3:.2f}, {outer[m] / 1e3:.2f}] km")
        )
    p = raster.pixel_m
    extent = (
        raster.east_m[0] - p / 2,
        raster.east_m[-1] + p / 2,
        raster.north_m[0] - p / 2,
        raster.north_m[-1] + p / 2,
    )
    lit = np.ma.masked_where(~raster.mask, np.ones(raster.mask.shape))
    ax.imshow(
        lit, origin="lower", extent=extent, cmap=ListedColormap([LIT_COLOUR]), alpha=0.45, interpolation="nearest"
    )
    handles.append(
        Patch(color=LIT_COLOUR, alpha=0.45, label=f"illuminated (flown, -3 dB): {raster.area_m2 / 1e6:.2f} km^2")
    )
    span = max(extent[1] - extent[0], extent[3] - extent[2], 2.0 * float(outer[-1]))
    box = 0.018 * span
    by_gate = {ti.gate: ti for ti in images}
    for tile in coverage_scene.tiles:
        e, n = float(tile.centre_m[0]), float(tile.centre_m[1])
        have = tile.gate in by_gate
        ax.add_patch(
            Rectangle((e - box / 2, n - box / 2), box, box, fill=False, lw=1.0, ls="-" if have else "--", color="navy")
        )
        ax.annotate(str(tile.gate), (e + box / 2, n + box / 2), fontsize=7, color="navy")
    for ti in images:
        west, east, south, north = ti.bounds_m
        top = np.nanmax(ti.magnitude_db)
        ax.imshow(ti.magnitude_db - top, extent=(west, east, south, north), cmap="gray", vmin=-dynamic_range_db, vmax=0)
        if ti.gate not in {t.gate for t in coverage_scene.tiles}:  # an image without a planned tile
            e, n = ti.centre_m
            ax.add_patch(Rectangle((e - box / 2, n - box / 2), box, box, fill=False, lw=1.0, color="purple"))
            ax.annotate(str(ti.gate), (e + box / 2, n + box / 2), fontsize=7, color="purple")
    handles.append(Line2D([], [], marker="s", ls="", mfc="none", mec="navy", label="tile (box enlarged; gate number)"))
    for c in coverage_scene.controls:
        lit_here = bool(raster.contains(np.asarray(c.position_m, dtype=float)))
        ax.plot(
            c.position_m[0],
            c.position_m[1],
            marker="o" if c.expect_illuminated else "X",
            ms=9,
            ls="",
            color="tab:green" if lit_here else "tab:red",
            mec="k",
        )
    handles += [
        Line2D([], [], marker="o", ls="", color="0.6", mec="k", label="control, expected illuminated"),
        Line2D([], [], marker="X", ls="", color="0.6", mec="k", label="control, expected dark"),
        Line2D([], [], marker="s", ls="", color="tab:green", label="measured illuminated"),
        Line2D([], [], marker="s", ls="", color="tab:red", label="measured dark"),
    ]
    reach = 0.5 * span * 1.02
    ax.set_xlim(-reach, reach)
    ax.set_ylim(-reach, reach)
    ax.set_aspect("equal")
    ax.set_xlabel("east (m), map frame, origin at the scene centre")
    ax.set_ylabel("north (m)")
    ax.set_title(title or f"CTSSAR coverage: {raster.area_m2 / 1e6:.2f} km^2 illuminated, pixel {p:g} m")
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7.5, borderaxespad=0.0)
    if images:
        fig.text(
            0.5 / width_in,
            (height_in - PNG_MAP_IN - 1.15) / height_in,
            f"tile images: metres from each tile's centre (east, north), dB re its peak ({dynamic_range_db:g} dB)",
            fontsize=8,
        )
    for k, ti in enumerate(images):
        row, col = divmod(k, PNG_INSET_COLUMNS)
        side = PNG_INSET_ROW_IN - 0.45
        left = 0.5 + col * (PNG_WIDTH_IN - 0.7) / PNG_INSET_COLUMNS
        inset = fig.add_axes(rect(left, height_in - PNG_MAP_IN - 1.3 - (row + 1) * PNG_INSET_ROW_IN + 0.3, side, side))
        top = np.nanmax(ti.magnitude_db)
        west, east, south, north = ti.bounds_m
        e, n = ti.centre_m
        inset.imshow(
            ti.magnitude_db - top,
            extent=(west - e, east - e, south - n, north - n),
            cmap="gray",
            vmin=-dynamic_range_db,
            vmax=0,
        )
        inset.set_title(f"gate {ti.gate}" + (f" {ti.label}" if ti.label else ""), fontsize=7)
        inset.tick_params(labelsize=5)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


# --------------------------------------------------------------------------- the GeoTIFF


def map_frame_crs(origin_lat_deg: float | None = None, origin_lon_deg: float | None = None) -> Any:
    """rasterio CRS of the map frame: the local engineering CRS, or with both origin coordinates a transverse
    Mercator on WGS 84 centred there (scale 1, false easting and northing 0)."""
    from rasterio.crs import CRS  # type: ignore[import-untyped]

    if origin_lat_deg is None and origin_lon_deg is None:
        return CRS.from_wkt(LOCAL_CRS_WKT)
    if origin_lat_deg is None or origin_lon_deg is None:
        raise ValueError(f"origin_lat_deg {origin_lat_deg!r}, origin_lon_deg {origin_lon_deg!r}: give both or neither")
    if not (-90.0 < origin_lat_deg < 90.0 and -180.0 <= origin_lon_deg <= 180.0):
        raise ValueError(
            f"origin ({origin_lat_deg!r}, {origin_lon_deg!r}) deg: latitude in (-90, 90), longitude in [-180, 180]"
        )
    centre = f"+lat_0={origin_lat_deg!r} +lon_0={origin_lon_deg!r}"
    return CRS.from_proj4(f"+proj=tmerc {centre} +k=1 +x_0=0 +y_0=0 +datum=WGS84 +units=m +no_defs")


def write_coverage_geotiff(
    path: str | Path,
    raster: FootprintRaster,
    tile_images: Sequence[TileImage] | None = None,
    origin_lat_deg: float | None = None,
    origin_lon_deg: float | None = None,
    tags: Mapping[str, Any] | None = None,
) -> list[Path]:
    """The illuminated mask as a north-up GeoTIFF (band 1, uint8, 1 = illuminated, 0 = dark) in the map frame
    (module docstring: east, north metres from the scene centre; ``map_frame_crs``), and each tile image as
    its own float32 GeoTIFF of magnitude (dB) beside it, ``<stem>_gate<k>.tif`` in the same CRS, so a GIS
    overlays them. Returns the paths written, the mask first."""
    import rasterio  # type: ignore[import-untyped]
    from affine import Affine

    crs = map_frame_crs(origin_lat_deg, origin_lon_deg)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    p = raster.pixel_m
    west, top = float(raster.east_m[0]) - p / 2, float(raster.north_m[-1]) + p / 2
    common = {
        "MAP_FRAME": "east, north in metres, z up",
        "MAP_FRAME_ORIGIN": MAP_FRAME_ORIGIN,
        "MAP_FRAME_ORIGIN_LAT_LON_DEG": "none (local engineering CRS)"
        if origin_lat_deg is None
        else f"{origin_lat_deg!r}, {origin_lon_deg!r}",
    }
    data = raster.mask[::-1].astype(np.uint8)  # row 0 = the north edge
    profile = {
        "driver": "GTiff",
        "width": data.shape[1],
        "height": data.shape[0],
        "count": 1,
        "dtype": "uint8",
        "crs": crs,
        "transform": Affine(p, 0.0, west, 0.0, -p, top),  # x = west + p col, y = top - p row
        "compress": "deflate",
        "nodata": None,
    }
    with rasterio.open(path, "w", **profile) as out:
        out.write(data, 1)
        out.set_band_description(1, "illuminated (union of the flown -3 dB footprints), 1 = lit")
        out.update_tags(
            **common,
            PIXEL_M=f"{p!r}",
            ILLUMINATED_KM2=f"{raster.area_m2 / 1e6:.6f}",
            **{str(k): str(v) for k, v in (tags or {}).items()},
        )
    written = [path]
    for ti in tile_images or ():
        de, dn = ti.spacing_m
        w, _, _, n = ti.bounds_m
        tile_path = path.with_name(f"{path.stem}_gate{ti.gate}.tif")
        with rasterio.open(
            tile_path,
            "w",
            driver="GTiff",
            width=ti.east_m.size,
            height=ti.north_m.size,
            count=1,
            dtype="float32",
            crs=crs,
            transform=Affine(de, 0.0, w, 0.0, -dn, n),
            compress="deflate",
        ) as out:
            out.write(ti.magnitude_db.astype(np.float32), 1)
            out.set_band_description(1, "image magnitude (dB)")
            out.update_tags(
                **common,
                GATE=str(ti.gate),
                LABEL=ti.label,
                TILE_CENTRE_EAST_NORTH_M=f"{ti.centre_m[0]!r}, {ti.centre_m[1]!r}",
            )
        written.append(tile_path)
    return written
