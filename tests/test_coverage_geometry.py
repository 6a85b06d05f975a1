"""haps_model.coverage: the -3 dB beam against C1-C4's ring edges, the tile layout, passes, flown footprints."""

from __future__ import annotations

import math

import numpy as np
import pytest
from haps_model import coverage, geometry, radar
from haps_model.params import ParameterError, load_document, load_params

PARAMS = load_params()
RADAR = PARAMS.radar
SCENE = load_document()["/**"]["ros__parameters"]["scene"]
DEFAULT_Z = np.array([20000.0, 26180.0, 32000.0])  # close to the default plan's rings (N* = 152)
OTHER_Z = np.array([21500.0, 24000.0, 29000.0, 31000.0])  # four rings at other altitudes
REVOLUTION_S = 2600.0


def ring_positions(altitudes_m: np.ndarray, samples: int = 361) -> list[np.ndarray]:
    radii = geometry.ring_radii_m(RADAR, altitudes_m)
    t = np.linspace(0.0, REVOLUTION_S, samples)[:-1]
    return [geometry.circle_motion(x, z, 2.0 * math.pi / REVOLUTION_S, t)[0] for x, z in zip(radii, altitudes_m)]


@pytest.mark.parametrize("altitudes", [DEFAULT_Z, OTHER_Z], ids=["default", "four_rings"])
def test_beam_edges_are_the_rings_c1_c4_edges(altitudes):
    """Along the radial through the platform, the -3 dB beam begins and ends at footprint_edges_m (C1-C4)."""
    inner, outer = geometry.footprint_edges_m(RADAR, altitudes)
    radii = geometry.ring_radii_m(RADAR, altitudes)
    for m, (x, z) in enumerate(zip(radii, altitudes)):
        apc = np.array([x, 0.0, z])
        aim = coverage.boresight_aim_m(RADAR, apc)
        assert aim[0] == pytest.approx(x - z * math.tan(RADAR.look_angle_rad), rel=1e-12)
        for edge in (inner[m], outer[m]):
            step = 1e-6 * z  # the beam edge is where the off-boresight angle crosses alpha / 2
            angles = coverage.off_boresight_rad(apc, aim, np.array([[edge - step, 0, 0], [edge + step, 0, 0]]))
            half = 0.5 * math.radians(RADAR.beamwidth_deg)
            assert min(angles) < half < max(angles), (m, edge, np.degrees(angles))
    assert np.allclose(inner[1:], outer[:-1], rtol=1e-12)  # C2: consecutive rings touch


@pytest.mark.parametrize("altitudes", [DEFAULT_Z, OTHER_Z], ids=["default", "four_rings"])
def test_default_tiles_lie_on_their_ring_swath_and_are_seen_in_one_pass(altitudes):
    scene = coverage.coverage_scene_from_parameters(SCENE, RADAR, altitudes)
    inner, outer = geometry.footprint_edges_m(RADAR, altitudes)
    radii = geometry.ring_radii_m(RADAR, altitudes)
    rings = altitudes.size
    assert len(scene.tiles) == 3 * (3 * rings - 1)  # three azimuths; ring 1 has no inner-edge tile
    for tile in scene.tiles:
        r = math.hypot(*tile.centre_m[:2])
        low = max(inner[tile.ring], 0.0)
        width = outer[tile.ring] - low
        want = {"inner": low + 0.08 * width, "middle": low + 0.5 * width, "outer": outer[tile.ring] - 0.08 * width}
        assert r == pytest.approx(want[tile.position], rel=1e-12)
        passes = coverage.ring_pass_intervals_s(
            RADAR, radii[tile.ring], altitudes[tile.ring], 0.0, REVOLUTION_S, tile.centre_m
        )
        assert len(passes) == 1, (tile.index, passes)  # the default azimuths keep a pass off the sweep's start
        # its targets lie within the tile
        offsets = np.hypot(*(tile.targets_map_m - tile.centre_m)[:, :2].T)
        assert offsets.max() < 0.5 * tile.scene.diameter_m
    gates = [t.gate for t in scene.tiles]
    assert gates == list(range(1, len(scene.tiles) + 1))


def test_pass_edges_agree_with_the_beam():
    """Inside a pass the tile centre is in the -3 dB beam; one sampling step outside it, it is not."""
    radii = geometry.ring_radii_m(RADAR, DEFAULT_Z)
    tile = coverage.coverage_scene_from_parameters(SCENE, RADAR, DEFAULT_Z).tiles_of_ring(2)[1]
    ((t0, t1),) = coverage.ring_pass_intervals_s(RADAR, radii[2], DEFAULT_Z[2], 100.0, REVOLUTION_S, tile.centre_m)
    omega = 2.0 * math.pi / REVOLUTION_S
    step_s = math.radians(0.05) / omega
    t = np.array([t0 - 1.5 * step_s, t0 + 0.5 * step_s, 0.5 * (t0 + t1), t1 - 0.5 * step_s, t1 + 1.5 * step_s])
    apc = geometry.circle_motion(radii[2], DEFAULT_Z[2], omega, t, 100.0)[0]
    inside = coverage.in_beam(RADAR, apc, coverage.boresight_aim_m(RADAR, apc), tile.centre_m)
    assert inside.tolist() == [False, True, True, True, False]


def test_flown_footprint_union_is_the_planned_coverage_and_decides_the_controls():
    scene = coverage.coverage_scene_from_parameters(SCENE, RADAR, DEFAULT_Z)
    pixel = 25.0
    raster = coverage.footprint_union(RADAR, np.concatenate(ring_positions(DEFAULT_Z)), 23000.0, pixel)
    exact = float(geometry.coverage_exact_m2(RADAR, DEFAULT_Z))
    # cells are counted by their centre: only cells the boundary crosses can be miscounted, at most its L1
    # length (8 R for a disc) x one cell (coverage_map.coverage_report's rigorous bound)
    bound = 8.0 * scene.outer_edges_m[-1] * pixel
    assert abs(raster.area_m2 - exact) < bound
    assert bound / exact < 0.005  # so the 0.5 % can be judged at this cell size
    for control in scene.controls:
        assert bool(raster.contains(control.position_m)) == control.expect_illuminated, control.name


def test_a_missing_half_ring_loses_its_half_annulus():
    """Off-default: the outer ring flown over half its circle only; the area lost is half its annulus
    (less what the beam's width across reaches beyond the half, at most one footprint width each side)."""
    rings = ring_positions(DEFAULT_Z)
    half = rings[2][: rings[2].shape[0] // 2]
    pixel = 50.0
    raster = coverage.footprint_union(RADAR, np.concatenate([rings[0], rings[1], half]), 23000.0, pixel)
    inner, outer = geometry.footprint_edges_m(RADAR, DEFAULT_Z)
    annulus = math.pi * (outer[2] ** 2 - inner[2] ** 2)
    full = float(geometry.coverage_exact_m2(RADAR, DEFAULT_Z))
    lost = full - raster.area_m2
    across = 2.0 * DEFAULT_Z[2] / math.cos(RADAR.look_angle_rad) * math.tan(math.radians(RADAR.beamwidth_deg) / 2)
    spill = 2.0 * across * (outer[2] - inner[2])  # the two ends: at most a footprint width of the annulus each
    assert annulus / 2.0 - spill < lost < annulus / 2.0 + 2.0 * math.pi * outer[2] * pixel


def test_explicit_tiles_and_controls_and_their_errors():
    scene = {**SCENE, "tile_east_m": [5000.0, -15000.0], "tile_north_m": [5000.0, 2000.0]}
    scene |= {"control_east_m": [30000.0, 100.0], "control_north_m": [0.0, 0.0], "tile_diameter_m": 80.0}
    layout = coverage.coverage_scene_from_parameters(scene, RADAR, DEFAULT_Z)
    assert [t.ring for t in layout.tiles] == [1, 2]
    assert [c.expect_illuminated for c in layout.controls] == [False, True]
    assert layout.tiles[0].scene.diameter_m == 80.0
    same = coverage.tile_at(layout.tiles[1].gate, layout.tiles[1].centre_m, scene)
    assert np.allclose(same.targets_map_m, layout.tiles[1].targets_map_m, rtol=0.0, atol=1e-9)
    with pytest.raises(ParameterError, match=r"scene.tile_east_m/tile_north_m: tile 0 at \(40000.0, 0.0\)"):
        coverage.coverage_scene_from_parameters(
            {**SCENE, "tile_east_m": [40000.0], "tile_north_m": [0.0]}, RADAR, DEFAULT_Z
        )
    with pytest.raises(ParameterError, match="scene.tile_north_m: has 0 values, tile_east_m has 1"):
        coverage.coverage_scene_from_parameters({**SCENE, "tile_east_m": [4000.0]}, RADAR, DEFAULT_Z)
    with pytest.raises(ParameterError, match="scene.tile_diameter_m"):
        coverage.coverage_scene_from_parameters(
            {**SCENE, "tile_east_m": [5000.0, 5030.0], "tile_north_m": [0.0, 0.0]}, RADAR, DEFAULT_Z
        )
    with pytest.raises(ParameterError, match="scene.tile_diameter_m"):
        coverage.coverage_scene_from_parameters({**SCENE, "tile_diameter_m": 1.0}, RADAR, DEFAULT_Z)


@pytest.mark.parametrize("altitudes", [DEFAULT_Z, OTHER_Z], ids=["default", "four_rings"])
def test_the_echo_gate_follows_the_swath_to_the_inner_and_outer_edge_of_every_ring(altitudes):
    """A point just inside a ring's inner or outer beam edge (C1-C4) is in the beam on that ring, and the echo
    gate a tile there gets (synthesised in the tile's frame, as haps_sim does) holds its slant range over the
    whole pass; just outside the edge the ring never sees it."""
    from haps_sim.echo import EchoSynthesizer

    inner, outer = geometry.footprint_edges_m(RADAR, altitudes)
    radii = geometry.ring_radii_m(RADAR, altitudes)
    omega = 2.0 * math.pi / REVOLUTION_S
    tile = coverage.coverage_scene_from_parameters(SCENE, RADAR, altitudes).tiles[0]
    syn = EchoSynthesizer(RADAR, tile.scene)
    half_window_m = syn.n_samples() * syn.range_bin_m
    for m in range(1, altitudes.size):  # the CTSSAR rings (ring 1's inner edge is across the centre)
        width = outer[m] - inner[m]
        for edge, inward in ((inner[m], 1.0), (outer[m], -1.0)):
            inside = np.array([edge + inward * 0.01 * width, 0.0, 0.0]) @ rotation_z(2.0)
            outside = np.array([edge - inward * 0.01 * width, 0.0, 0.0]) @ rotation_z(2.0)
            args = (RADAR, radii[m], altitudes[m], 0.0, REVOLUTION_S)
            assert not coverage.ring_pass_intervals_s(*args, outside), (m, edge)
            ((a, b),) = coverage.ring_pass_intervals_s(*args, inside)
            t = np.linspace(a, b, 25)
            apc = geometry.circle_motion(radii[m], altitudes[m], omega, t)[0]
            local = apc - inside
            gate = syn.range_gate_m(local)
            slant = np.linalg.norm(local, axis=-1)
            # the gate (in the tile's frame it brackets the tile by construction) lies in the swath's slant-range
            # span of eq. (18): at its far end for the inner edge, its near end for the outer one, where the point
            # crosses the beam's centre plane (mid-pass). The point sits 1 % of the ground swath inside the edge,
            # i.e. within 1 % x sin(look at the edge) / mean sin(look) < 1.3 % of the slant span from it: 2 % bound
            near, far = radar.slant_range_limits_m(RADAR, altitudes[m])
            centre = slant[t.size // 2]
            assert gate[t.size // 2] < centre < gate[t.size // 2] + half_window_m and near <= centre <= far
            assert abs(centre - (far if inward > 0 else near)) < 0.02 * (far - near), (m, edge, centre, near, far)


def rotation_z(angle_rad: float) -> np.ndarray:
    """Row-vector rotation about the vertical (points @ R)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
