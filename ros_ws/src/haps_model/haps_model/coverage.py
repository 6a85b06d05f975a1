"""The CTSSAR coverage scene: imaging tiles on every ring's swath, control targets, the -3 dB beam and its
footprint (ROS-free; docs/imaging.md "CTSSAR rings").

Ring m flies radius x_m at altitude z_m and looks inward at beta off nadir (C1-C4): its boresight meets the
ground at radius x_m - z_m tan(beta) on the platform's own azimuth, and the one-way -3 dB cone (half-angle
alpha / 2) illuminates ground radii [x_m - z_m tan(beta + alpha / 2), x_m - z_m tan(beta - alpha / 2)]
(``geometry.footprint_edges_m``; ring 1's inner edge is negative: its beam crosses the centre).

A tile is a small scene of a few point targets (plus sigma_0 clutter) with its own centre, imaged from the
pass during which its centre is inside the -3 dB beam. The simulator synthesises a tile's echoes in the
tile's frame (target and antenna positions minus the tile centre), so every tile is a ``Scene`` about its own
origin and the echo and imaging code of the CSAR scene apply unchanged. Control targets are points whose
illumination the flown footprints must confirm (in a gap a wrong ring geometry would leave) or refute (just
beyond the outer edge of the coverage).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import geometry, schema
from .params import ParameterError, RadarParams
from .scene import ClutterSpec, Scene

CSAR_GATE = 0  # echo gate of the CSAR scene at the map origin; tile k has gate k + 1
POSITIONS = ("inner", "middle", "outer")
# local target offsets of a tile, in units of the tile diameter, along (radial outward, tangential CCW): the
# three points differ by >= 0.13 D across (>= 30 cross-range cells of a ring sub-aperture for D = 60 m) and
# by distinct sub-cell amounts, so a shifted or mirrored tile image fails the 0.1-cell check
TILE_TARGET_OFFSETS = ((0.0062, 0.0018), (0.118, 0.205), (-0.129, -0.196))
TILE_KEYS = (
    "tiles_enabled",
    "tile_diameter_m",
    "tile_rcs_m2",
    "tile_clutter_enabled",
    "tile_azimuths_deg",
    "tile_east_m",
    "tile_north_m",
    "tile_edge_margin_fraction",
    "control_east_m",
    "control_north_m",
    "control_beyond_m",
)


@dataclass(frozen=True)
class Tile:
    """One imaging tile: ``scene`` holds its targets relative to ``centre_m`` (the tile frame)."""

    index: int  # 0-based; its echo gate is index + 1
    ring: int  # 0-based sweep whose swath holds the centre
    position: str  # "inner", "middle", "outer" of that swath, or "explicit"
    centre_m: NDArray  # (3,) map frame, on the ground
    scene: Scene

    @property
    def gate(self) -> int:
        return self.index + 1

    @property
    def targets_map_m(self) -> NDArray:
        """(K, 3) target positions in the map frame."""
        return self.scene.positions_m + self.centre_m


@dataclass(frozen=True)
class ControlTarget:
    """A ground point whose illumination the flown footprints must decide."""

    name: str
    position_m: NDArray  # (3,) map frame
    expect_illuminated: bool
    why: str


@dataclass(frozen=True)
class CoverageScene:
    tiles: tuple[Tile, ...]
    controls: tuple[ControlTarget, ...]
    inner_edges_m: NDArray  # (M,) planned ground radii of each ring's inner beam edge (ring 1: negative)
    outer_edges_m: NDArray  # (M,) and outer edge

    def tiles_of_ring(self, ring: int) -> tuple[Tile, ...]:
        return tuple(t for t in self.tiles if t.ring == ring)

    def tile_by_gate(self, gate: int) -> Tile:
        if not 1 <= gate <= len(self.tiles):
            raise KeyError(f"echo gate {gate}: no such tile (1..{len(self.tiles)})")
        return self.tiles[gate - 1]


# --------------------------------------------------------------------------- beam geometry


def boresight_aim_m(radar: RadarParams, apc_m: ArrayLike) -> NDArray:
    """Ground point the beam centre hits from ``apc_m`` (..., 3): on the platform's azimuth, towards the map
    origin, at look angle beta off nadir (C1: the scene centre itself on ring 1)."""
    apc = np.asarray(apc_m, dtype=float)
    horizontal = np.hypot(apc[..., 0], apc[..., 1])
    scale = (horizontal - apc[..., 2] * math.tan(radar.look_angle_rad)) / horizontal
    aim = apc * scale[..., None]
    aim[..., 2] = 0.0
    return aim


def off_boresight_rad(apc_m: ArrayLike, aim_m: ArrayLike, points_m: ArrayLike) -> NDArray:
    """Angle between the boresight (apc -> aim) and the line of sight apc -> point, broadcast over the arrays."""
    apc = np.asarray(apc_m, dtype=float)
    boresight = np.asarray(aim_m, dtype=float) - apc
    sight = np.asarray(points_m, dtype=float) - apc
    cosine = np.sum(boresight * sight, axis=-1) / (np.linalg.norm(boresight, axis=-1) * np.linalg.norm(sight, axis=-1))
    return np.arccos(np.clip(cosine, -1.0, 1.0))


def one_way_pattern(off_boresight_rad: ArrayLike, beamwidth_rad: float) -> NDArray:
    """One-way power pattern sinc^2(0.886 psi / alpha) of the angle psi off boresight: 1 on boresight, 1/2 at
    psi = alpha / 2 (the -3 dB beamwidth alpha); the echo amplitude carries one factor (two-way power)."""
    return np.sinc(0.886 * np.asarray(off_boresight_rad) / beamwidth_rad) ** 2


def in_beam(radar: RadarParams, apc_m: ArrayLike, aim_m: ArrayLike, points_m: ArrayLike) -> NDArray:
    """Inside the one-way -3 dB beam: off boresight by at most alpha / 2 (one_way_pattern 1/2 there)."""
    return off_boresight_rad(apc_m, aim_m, points_m) <= 0.5 * math.radians(radar.beamwidth_deg)


def ring_pass_intervals_s(
    radar: RadarParams,
    ring_radius_m: float,
    altitude_m: float,
    sweep_start_s: float,
    sweep_duration_s: float,
    point_m: ArrayLike,
    step_rad: float = math.radians(0.05),
) -> list[tuple[float, float]]:
    """Time intervals of a sweep (uniform flight from azimuth 0, eq. 4-6) during which ``point_m`` is in the
    -3 dB beam; sampled every ``step_rad`` of ring azimuth, each edge to within that step."""
    count = int(math.ceil(2.0 * math.pi / step_rad)) + 1
    t = sweep_start_s + np.linspace(0.0, sweep_duration_s, count)
    omega = 2.0 * math.pi / sweep_duration_s
    apc, _, _ = geometry.circle_motion(ring_radius_m, altitude_m, omega, t, sweep_start_s)
    inside = in_beam(radar, apc, boresight_aim_m(radar, apc), np.asarray(point_m, dtype=float))
    edges = np.flatnonzero(np.diff(inside.astype(np.int8)))
    starts = [0] if inside[0] else []
    starts += [int(i) + 1 for i in edges if not inside[i]]
    ends = [int(i) for i in edges if inside[i]]
    if inside[-1]:
        ends.append(count - 1)
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends) if b > a]


# --------------------------------------------------------------------------- the scene


def coverage_scene_from_parameters(
    scene: Mapping[str, Any], radar: RadarParams, sweep_altitudes_m: ArrayLike, clutter_cell_m: float | None = None
) -> CoverageScene:
    """The tiles and control targets of ``scene.*`` for a plan's sweep altitudes (ParameterError naming the key).

    Default tiles (empty ``tile_east_m``): on every ring's swath at its inner edge, middle and outer edge
    (ring 1: middle and outer, its inner edge being the CSAR scene at the centre), each at the azimuths of
    ``tile_azimuths_deg`` (empty: three, 100 deg apart between 50 and 310 deg, staggered by ring and position,
    so that no pass wraps through the sweep's start at azimuth 0). Explicit centres are assigned to the ring
    whose planned swath holds them. Default controls: one just beyond the outer edge on each of two azimuths, and one on
    every boundary between consecutive rings, just inside the outer ring's inner beam edge (the gap a ring
    placed too far out would leave)."""
    values = _values(scene)
    inner, outer = geometry.footprint_edges_m(radar, np.asarray(sweep_altitudes_m, dtype=float))
    tiles = () if not values["tiles_enabled"] else _tiles(values, inner, outer, clutter_cell_m)
    return CoverageScene(tiles, _controls(values, inner, outer), inner, outer)


def tile_at(
    gate: int, centre_m: ArrayLike, scene: Mapping[str, Any], clutter_cell_m: float | None = None, ring: int = -1
) -> Tile:
    """The tile of echo gate ``gate`` (>= 1) centred at ``centre_m``, as ``coverage_scene_from_parameters`` lays
    it out (targets from the centre's azimuth and ``scene.tile_*``): what a ground station that knows only a
    block's gate and reference point compares its image with. ``ring`` -1 = not known."""
    if gate < 1:
        raise ValueError(f"echo gate {gate}: tiles have gates >= 1 (0 is the CSAR scene)")
    centre = np.asarray(centre_m, dtype=float).reshape(-1)
    radius, azimuth = math.hypot(centre[0], centre[1]), math.atan2(centre[1], centre[0])
    values = _values(scene)
    return _tile(gate - 1, ring, "explicit", radius, azimuth, values, float(values["tile_diameter_m"]), clutter_cell_m)


def _values(scene: Mapping[str, Any]) -> dict[str, Any]:
    given = {key: scene[key] for key in TILE_KEYS if key in scene}
    checked = schema.subtree(schema.validate(schema.prefixed(given, "scene"), "scene", partial=True), "scene")
    out = {key: checked[key] if key in checked else schema.field(f"scene.{key}").default for key in TILE_KEYS}
    for a, b in (("tile_east_m", "tile_north_m"), ("control_east_m", "control_north_m")):
        if len(out[a]) != len(out[b]):
            raise ParameterError(f"scene.{b}: has {len(out[b])} values, {a} has {len(out[a])}")
    return out


def _tiles(values: Mapping[str, Any], inner: NDArray, outer: NDArray, clutter_cell_m: float | None) -> tuple:
    diameter = float(values["tile_diameter_m"])
    centres: list[tuple[int, str, float, float]] = []  # (ring, position, radius, azimuth)
    if len(values["tile_east_m"]):
        for i, (east, north) in enumerate(zip(values["tile_east_m"], values["tile_north_m"])):
            radius = math.hypot(east, north)
            ring = _ring_of(radius, inner, outer)
            if ring is None:
                raise ParameterError(
                    f"scene.tile_east_m/tile_north_m: tile {i} at ({east!r}, {north!r}) m, radius {radius:.1f} m, "
                    f"lies in no ring's swath (coverage out to {outer[-1]:.1f} m)"
                )
            centres.append((ring, "explicit", radius, math.atan2(north, east)))
    else:
        margin = float(values["tile_edge_margin_fraction"])
        azimuths = [math.radians(a) for a in values["tile_azimuths_deg"]]
        for ring in range(inner.size):
            low = max(inner[ring], 0.0)
            width = outer[ring] - low
            radii = {"inner": low + margin * width, "middle": low + 0.5 * width, "outer": outer[ring] - margin * width}
            for p, position in enumerate(POSITIONS):
                if ring == 0 and position == "inner":
                    continue  # ring 1's inner edge is the CSAR scene at the centre
                # 50..310 deg: a pass (at most +-45 deg of ring azimuth about the tile's) never wraps through 0
                own = azimuths or [math.radians(50.0 + 20.0 * p + 10.0 * ring + 100.0 * k) for k in range(3)]
                centres += [(ring, position, radii[position], a) for a in own]
    _check_room(centres, diameter)
    return tuple(_tile(i, *c, values, diameter, clutter_cell_m) for i, c in enumerate(centres))


def _tile(
    index: int,
    ring: int,
    position: str,
    radius: float,
    azimuth: float,
    values: Mapping[str, Any],
    diameter: float,
    clutter_cell_m: float | None,
) -> Tile:
    radial = np.array([math.cos(azimuth), math.sin(azimuth), 0.0])
    tangential = np.array([-math.sin(azimuth), math.cos(azimuth), 0.0])
    local = np.array([diameter * (a * radial + b * tangential) for a, b in TILE_TARGET_OFFSETS])
    clutter = None
    if values["tile_clutter_enabled"]:
        cell = float(clutter_cell_m if clutter_cell_m is not None else schema.field("scene.clutter_cell_m").default)
        clutter = ClutterSpec(seed=1000 + index, cell_m=cell, diameter_m=0.8 * diameter)
    scene = Scene(
        positions_m=local,
        rcs_m2=np.full(len(TILE_TARGET_OFFSETS), float(values["tile_rcs_m2"])),
        diameter_m=diameter,
        clutter=clutter,
    )
    return Tile(index, ring, position, radius * radial, scene)


def _ring_of(radius: float, inner: NDArray, outer: NDArray) -> int | None:
    for ring in range(inner.size):
        if max(inner[ring], 0.0) <= radius <= outer[ring]:
            return ring
    return None


def _check_room(centres: Sequence[tuple[int, str, float, float]], diameter: float) -> None:
    points = np.array([[r * math.cos(a), r * math.sin(a)] for _, _, r, a in centres]).reshape(-1, 2)
    for i in range(len(points)):
        gaps = np.hypot(*(points[i + 1 :] - points[i]).T)
        if gaps.size and gaps.min() < diameter:
            j = i + 1 + int(np.argmin(gaps))
            raise ParameterError(
                f"scene.tile_diameter_m: tiles {i} and {j} are {gaps.min():.1f} m apart, closer than the tile "
                f"diameter {diameter!r} m (their echo gates would hold each other's targets)"
            )


def _controls(values: Mapping[str, Any], inner: NDArray, outer: NDArray) -> tuple[ControlTarget, ...]:
    if len(values["control_east_m"]):
        out = []
        for i, (east, north) in enumerate(zip(values["control_east_m"], values["control_north_m"])):
            radius = math.hypot(east, north)
            inside = radius <= outer[-1]
            why = "inside the planned coverage" if inside else "beyond the planned coverage"
            out.append(ControlTarget(f"control_{i}", np.array([east, north, 0.0]), inside, why))
        return tuple(out)
    beyond = outer[-1] + float(values["control_beyond_m"])
    controls = [
        ControlTarget(
            f"beyond_{k}",
            beyond * np.array([math.cos(a), math.sin(a), 0.0]),
            False,
            f"{values['control_beyond_m']:.0f} m beyond the outer edge of ring {outer.size}",
        )
        for k, a in enumerate((math.radians(100.0), math.radians(250.0)))
    ]
    for ring in range(outer.size - 1):
        # just beyond all that rings 1..ring+1 light (ring 1's beam crosses the centre and reaches -inner[0]):
        # only the next ring's inner beam edge lights it, so it goes dark if that ring sits too far out
        lit_before = max(float(outer[: ring + 1].max()), float(-inner[: ring + 1].min()))
        radius = lit_before + 0.02 * (outer[ring + 1] - inner[ring + 1])
        a = math.radians(200.0 + 50.0 * ring)
        controls.append(
            ControlTarget(
                f"boundary_{ring + 1}_{ring + 2}",
                radius * np.array([math.cos(a), math.sin(a), 0.0]),
                True,
                f"just past what rings 1-{ring + 1} light, inside ring {ring + 2}'s inner beam edge "
                f"(dark if ring {ring + 2} were placed too far out: a gap between the footprints)",
            )
        )
    return tuple(controls)


# --------------------------------------------------------------------------- flown footprint


@dataclass(frozen=True)
class FootprintRaster:
    """Union of -3 dB footprints on a square map grid (cell ``pixel_m``, first cell centre at ``origin_m``)."""

    mask: NDArray  # (rows, cols) bool, row 0 = south edge (north increases with the row index)
    east_m: NDArray  # (cols,) cell centres
    north_m: NDArray  # (rows,)
    pixel_m: float

    @property
    def area_m2(self) -> float:
        return float(self.mask.sum()) * self.pixel_m**2

    def contains(self, points_m: ArrayLike) -> NDArray:
        """Whether each ground point (..., 2 or 3) falls in an illuminated cell (False off the grid)."""
        p = np.asarray(points_m, dtype=float)
        col = np.round((p[..., 0] - self.east_m[0]) / self.pixel_m).astype(int)
        row = np.round((p[..., 1] - self.north_m[0]) / self.pixel_m).astype(int)
        ok = (col >= 0) & (col < self.east_m.size) & (row >= 0) & (row < self.north_m.size)
        out = np.zeros(p.shape[:-1], dtype=bool)
        out[ok] = self.mask[row[ok], col[ok]]
        return out


def footprint_union(
    radar: RadarParams, apc_m: ArrayLike, half_extent_m: float, pixel_m: float, aim_m: ArrayLike | None = None
) -> FootprintRaster:
    """Cells whose centre lies inside the -3 dB beam of at least one antenna position ``apc_m`` (K, 3).

    ``aim_m`` defaults to ``boresight_aim_m`` of each position (the beam looking at the ring centre). Each
    position tests only the cells of its footprint's bounding box (from 64 rays on the -3 dB cone), so the
    cost is K x footprint cells."""
    apc = np.atleast_2d(np.asarray(apc_m, dtype=float))
    aim = boresight_aim_m(radar, apc) if aim_m is None else np.atleast_2d(np.asarray(aim_m, dtype=float))
    count = int(math.ceil(2.0 * half_extent_m / pixel_m))
    axis = -half_extent_m + pixel_m * (np.arange(count) + 0.5)
    mask = np.zeros((count, count), dtype=bool)
    half = 0.5 * math.radians(radar.beamwidth_deg)
    cos_half = math.cos(half)
    for p, a in zip(apc, aim):
        edge = _footprint_edge(p, a, half)
        c0, c1 = np.searchsorted(axis, [edge[:, 0].min() - pixel_m, edge[:, 0].max() + pixel_m])
        r0, r1 = np.searchsorted(axis, [edge[:, 1].min() - pixel_m, edge[:, 1].max() + pixel_m])
        if c1 <= c0 or r1 <= r0:
            continue
        east, north = axis[c0:c1][None, :] - p[0], axis[r0:r1][:, None] - p[1]
        boresight = a - p
        dot = east * boresight[0] + north * boresight[1] - p[2] * boresight[2]
        norm = np.sqrt(east**2 + north**2 + p[2] ** 2) * np.linalg.norm(boresight)
        mask[r0:r1, c0:c1] |= dot >= cos_half * norm
    return FootprintRaster(mask, axis, axis.copy(), float(pixel_m))


def _footprint_edge(apc: NDArray, aim: NDArray, half_angle_rad: float, rays: int = 64) -> NDArray:
    """Ground points (rays, 2) where rays on the cone of ``half_angle_rad`` about apc -> aim meet the ground."""
    axis = (aim - apc) / np.linalg.norm(aim - apc)
    side = np.cross(axis, [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side)
    up = np.cross(side, axis)
    turn = np.linspace(0.0, 2.0 * math.pi, rays, endpoint=False)[:, None]
    ray = math.cos(half_angle_rad) * axis + math.sin(half_angle_rad) * (np.cos(turn) * side + np.sin(turn) * up)
    if np.any(ray[:, 2] >= 0.0):
        raise ValueError(f"the -3 dB cone from {apc.tolist()} reaches the horizon: no bounded footprint")
    return (apc - ray * (apc[2] / ray[:, 2:3]))[:, :2]
