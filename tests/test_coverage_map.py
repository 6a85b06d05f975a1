"""The coverage map (ground_station.coverage_map, issue 12 point 4): the union of the flown -3 dB footprints
against the plan's exact coverage, the control targets, the half-ring and wrong-ring flights, the GeoTIFF read
back with rasterio and the PNG. ROS-free; the flights are synthesised as /odom would sample them (eq. 4-6,
``geometry.circle_motion``), so no mission runs here."""

from __future__ import annotations

import math

import numpy as np
import pytest
import rasterio
from ground_station.coverage_map import (
    MAP_FRAME_CRS_NAME,
    PNG_INSET_ROW_IN,
    TileImage,
    coverage_report,
    flown_footprint,
    flown_positions,
    png_size_in,
    write_coverage_geotiff,
    write_coverage_png,
)
from haps_model import geometry
from haps_model.coverage import coverage_scene_from_parameters
from haps_model.params import load_params
from rasterio.warp import transform as warp_transform

PARAMS = load_params()
RADAR = PARAMS.radar
# the default plan (benchmarks/results/sim.json): N = 152 slots of 20 s per sweep, /odom every 5 s
DEFAULT_ALTITUDES_M = np.array([20000.0, 26187.608, 32000.0])
SLOTS_PER_SWEEP = 152
TELEMETRY_S = 5.0
TRANSITION_S = 600.0  # between sweeps (outside every window: the radar is off)


def fly(altitudes_m, radii_m=None, dt_s=TELEMETRY_S, fraction=None, start_s=10.0):
    """/odom samples (t, position) of uniform flight on every ring (from azimuth 0, counter-clockwise), with
    samples before and after each sweep window too; ``fraction[m]`` of sweep m has the radar on."""
    z = np.asarray(altitudes_m, dtype=float)
    x = geometry.ring_radii_m(RADAR, z) if radii_m is None else np.asarray(radii_m, dtype=float)
    sweep_s = SLOTS_PER_SWEEP * PARAMS.mission.slot_duration_s
    omega = 2.0 * math.pi / sweep_s
    ts, ps, windows = [], [], []
    for m in range(z.size):
        t0 = start_s + m * (sweep_s + TRANSITION_S)
        t = np.arange(t0 - 0.5 * TRANSITION_S, t0 + sweep_s + 0.5 * TRANSITION_S, dt_s)
        pos, _, _ = geometry.circle_motion(x[m], z[m], omega, t, t0)
        ts.append(t)
        ps.append(pos)
        windows.append((t0, t0 + sweep_s * (1.0 if fraction is None else fraction[m])))
    return np.concatenate(ts), np.concatenate(ps), windows


def ellipse_footprint_m2(altitude_m: float) -> float:
    """Area of one -3 dB footprint, independently: the ground section of a cone of half-angle g whose axis is
    b off nadir from height h is an ellipse of semi-axes h sin g cos g / (cos^2 b - sin^2 g) (range) and
    h sin g / sqrt(cos^2 b - sin^2 g) (across)."""
    g, b = 0.5 * math.radians(RADAR.beamwidth_deg), RADAR.look_angle_rad
    den = math.cos(b) ** 2 - math.sin(g) ** 2
    return math.pi * (altitude_m * math.sin(g) * math.cos(g) / den) * (altitude_m * math.sin(g) / math.sqrt(den))


@pytest.fixture(scope="module")
def default_flight():
    t, p, windows = fly(DEFAULT_ALTITUDES_M)
    raster = flown_footprint(RADAR, t, p, windows)
    scene = coverage_scene_from_parameters({}, RADAR, DEFAULT_ALTITUDES_M)
    exact = float(geometry.coverage_exact_m2(RADAR, DEFAULT_ALTITUDES_M))
    return raster, scene, exact, coverage_report(raster, scene, exact)


@pytest.fixture(scope="module")
def half_ring_flight():
    """The default plan with the radar on for only the first half of sweep 3 (azimuth 0..180 deg)."""
    t, p, windows = fly(DEFAULT_ALTITUDES_M, fraction=[1.0, 1.0, 0.5])
    return flown_footprint(RADAR, t, p, windows)


def test_positions_are_resampled_to_the_azimuth_step_inside_the_windows_only():
    step = math.radians(0.5)
    for dt in (1.0, 10.0):  # denser and sparser than 0.5 deg (a sample every 0.12 and 1.18 deg)
        t, p, windows = fly(DEFAULT_ALTITUDES_M[:1], dt_s=dt)
        pos = flown_positions(t, p, windows, max_step_rad=step)
        azimuth = np.unwrap(np.arctan2(pos[:, 1], pos[:, 0]))
        assert np.abs(np.diff(azimuth)).max() <= step * (1 + 1e-9)
        inside = (t >= windows[0][0]) & (t <= windows[0][1])
        span = np.ptp(np.unwrap(np.arctan2(p[inside, 1], p[inside, 0])))  # one full turn
        assert pos.shape[0] == math.ceil(span / step) + 1  # equal steps of at most 0.5 deg, both ends kept
        np.testing.assert_allclose(pos[[0, -1]], p[inside][[0, -1]], atol=1e-6)  # first and last sample
        np.testing.assert_allclose(np.hypot(pos[:, 0], pos[:, 1]), np.hypot(p[0, 0], p[0, 1]), rtol=1e-12)
    # a telemetry gap longer than max_gap_s is not bridged: no position inside it
    t, p, windows = fly(DEFAULT_ALTITUDES_M[:1])
    keep = (t < 1000.0) | (t > 1100.0)
    pos = flown_positions(t[keep], p[keep], windows, max_gap_s=30.0)
    azimuth = np.arctan2(pos[:, 1], pos[:, 0]) % (2 * math.pi)
    sweep_s = SLOTS_PER_SWEEP * PARAMS.mission.slot_duration_s
    gap = (2 * math.pi * (np.array([1000.0, 1100.0]) - 10.0) / sweep_s) % (2 * math.pi)
    assert not np.any((azimuth > gap[0] + 1e-9) & (azimuth < gap[1] - 1e-9))
    with pytest.raises(ValueError, match="odom_position_m"):
        flown_positions(t, p[:, :2], windows)
    with pytest.raises(ValueError, match=r"sweep_windows_s\[0\]"):
        flown_positions(t, p, [(5.0, 1.0)])


def test_default_flight_measures_the_exact_coverage_within_the_pixel_bound(default_flight):
    raster, _, exact, report = default_flight
    assert exact / 1e6 == pytest.approx(1485.0, abs=1.0)  # the plan's 1485 km^2
    bound = report["area_error_bound_km2"] * 1e6
    assert bound <= 0.005 * exact  # the pixel bound itself is within the 0.5 %
    assert abs(raster.area_m2 - exact) <= bound
    assert report["within_error_bound"] and abs(report["relative_difference"]) <= report["relative_error_bound"]
    assert report["outside_planned_km2"] == 0.0  # nothing lit beyond the last outer edge
    _, outer = geometry.footprint_edges_m(RADAR, DEFAULT_ALTITUDES_M)
    for ring, low, high in zip(report["rings"], [0.0, *outer[:-1]], outer):
        planned = math.pi * (high**2 - low**2)
        assert ring["planned_km2"] * 1e6 == pytest.approx(planned, rel=1e-12)
        assert abs(ring["measured_km2"] * 1e6 - planned) <= ring["area_error_bound_km2"] * 1e6
    assert report["pixel_m"] == 25.0


def test_controls_beyond_the_edge_are_dark_and_the_boundaries_lit(default_flight):
    _, scene, _, report = default_flight
    by_name = {c["name"]: c for c in report["controls"]}
    assert {"beyond_0", "beyond_1", "boundary_1_2", "boundary_2_3"} <= set(by_name)
    for name, c in by_name.items():
        assert c["expected"] == name.startswith("boundary")
        assert c["illuminated"] == c["expected"] and c["ok"], c
    assert report["controls_ok"]
    assert report["tiles_illuminated"] == len(scene.tiles) == 24


def test_no_position_in_any_window_lights_nothing(default_flight):
    _, scene, exact, _ = default_flight
    t, p, _ = fly(DEFAULT_ALTITUDES_M[:1])
    raster = flown_footprint(RADAR, t, p, [(t[-1] + 1.0, t[-1] + 100.0)])
    report = coverage_report(raster, scene, exact)
    assert raster.area_m2 == 0.0 and report["measured_km2"] == 0.0 and report["relative_difference"] == -1.0
    assert [c["illuminated"] for c in report["controls"]] == [False] * len(scene.controls)
    assert not report["controls_ok"] and report["tiles_illuminated"] == 0


def test_half_ring_drops_half_the_last_annulus_less_one_footprint(default_flight, half_ring_flight):
    """Rotating the footprint over azimuth 0..pi sweeps, at every radius r of ring 3's annulus, the arc
    pi + 2 w(r) (w: the footprint's half-arc there), so the lit area is annulus / 2 + one footprint."""
    raster, scene, exact, _ = default_flight
    inner, outer = geometry.footprint_edges_m(RADAR, DEFAULT_ALTITUDES_M)
    annulus = math.pi * (outer[2] ** 2 - inner[2] ** 2)
    expected = exact - 0.5 * annulus + ellipse_footprint_m2(DEFAULT_ALTITUDES_M[2])
    report = coverage_report(half_ring_flight, scene, exact)
    bound = report["area_error_bound_km2"] * 1e6
    assert abs(half_ring_flight.area_m2 - expected) <= bound
    drop = raster.area_m2 - half_ring_flight.area_m2
    assert drop == pytest.approx(0.5 * annulus - ellipse_footprint_m2(DEFAULT_ALTITUDES_M[2]), abs=2 * bound)
    assert report["rings"][2]["measured_km2"] < 0.6 * report["rings"][2]["planned_km2"]
    # the flown half (north of the east axis) is lit, the other half of ring 3 is dark
    r3 = 0.5 * (inner[2] + outer[2])
    assert half_ring_flight.contains([[0.0, r3, 0.0], [0.0, -r3, 0.0]]).tolist() == [True, False]


def test_off_default_four_rings_at_other_altitudes():
    z = np.array([21000.0, 24000.0, 27500.0, 31000.0])
    t, p, windows = fly(z, dt_s=10.0)
    raster = flown_footprint(RADAR, t, p, windows, pixel_m=50.0)
    scene = coverage_scene_from_parameters({}, RADAR, z)
    exact = float(geometry.coverage_exact_m2(RADAR, z))
    report = coverage_report(raster, scene, exact)
    assert len(report["rings"]) == 4 and report["pixel_m"] == 50.0
    assert abs(raster.area_m2 - exact) <= report["area_error_bound_km2"] * 1e6 <= 0.01 * exact
    assert report["controls_ok"] and sum(c["expected"] for c in report["controls"]) == 3


def test_a_ring_flown_too_far_out_leaves_the_boundary_control_dark():
    radii = geometry.ring_radii_m(RADAR, DEFAULT_ALTITUDES_M) + np.array([0.0, 0.0, 500.0])  # a 500 m gap
    t, p, windows = fly(DEFAULT_ALTITUDES_M, radii_m=radii)
    raster = flown_footprint(RADAR, t, p, windows, pixel_m=50.0)
    scene = coverage_scene_from_parameters({}, RADAR, DEFAULT_ALTITUDES_M)
    report = coverage_report(raster, scene, float(geometry.coverage_exact_m2(RADAR, DEFAULT_ALTITUDES_M)))
    by_name = {c["name"]: c for c in report["controls"]}
    assert by_name["boundary_2_3"]["expected"] and not by_name["boundary_2_3"]["illuminated"]
    assert by_name["boundary_1_2"]["ok"] and not report["controls_ok"]


def test_ring_one_lights_the_disc_out_to_its_far_side_edge():
    """Ring 1's beam crosses the centre: rotated, its far-side edge z_1 tan(beta + alpha / 2) - x_1 (3.42 km)
    bounds the lit disc, beyond its planned outer edge x_1 - z_1 tan(beta - alpha / 2) (3.02 km). The ring 1/2
    boundary control therefore sits past that reach: ring 1 alone leaves it dark, so it can catch a gap."""
    t, p, windows = fly(DEFAULT_ALTITUDES_M[:1])
    raster = flown_footprint(RADAR, t, p, windows)
    inner, outer = geometry.footprint_edges_m(RADAR, DEFAULT_ALTITUDES_M[:1])
    assert -inner[0] > outer[0]
    scene = coverage_scene_from_parameters({}, RADAR, DEFAULT_ALTITUDES_M)
    report = coverage_report(raster, scene, math.pi * inner[0] ** 2)
    assert abs(raster.area_m2 - math.pi * inner[0] ** 2) <= report["area_error_bound_km2"] * 1e6
    assert not {c["name"]: c["illuminated"] for c in report["controls"]}["boundary_1_2"]


def test_geotiff_is_north_up_in_the_map_frame(half_ring_flight, tmp_path):
    inner, outer = geometry.footprint_edges_m(RADAR, DEFAULT_ALTITUDES_M)
    r3 = 0.5 * (inner[2] + outer[2])
    tile = TileImage(
        gate=7,
        centre_m=np.array([0.0, r3, 0.0]),
        east_m=np.arange(-4, 5) * 0.5,
        north_m=np.arange(-2, 3) * 0.5,  # ascending (row 0 south): stored north-up
        magnitude_db=np.arange(45.0).reshape(5, 9),
    )
    written = write_coverage_geotiff(tmp_path / "coverage_map.tif", half_ring_flight, [tile])
    assert [p.name for p in written] == ["coverage_map.tif", "coverage_map_gate7.tif"]
    raster = half_ring_flight
    with rasterio.open(written[0]) as ds:
        assert ds.crs.to_wkt().startswith(f'LOCAL_CS["{MAP_FRAME_CRS_NAME}"')
        assert ds.count == 1 and ds.dtypes[0] == "uint8" and ds.res == (25.0, 25.0)
        west, south, east, north = ds.bounds
        p = raster.pixel_m
        assert (west, south) == pytest.approx((raster.east_m[0] - p / 2, raster.north_m[0] - p / 2), abs=1e-6)
        assert (east, north) == pytest.approx((raster.east_m[-1] + p / 2, raster.north_m[-1] + p / 2), abs=1e-6)
        assert ds.transform.e < 0  # north-up
        band = ds.read(1)
        assert int(band.sum()) * p * p == raster.area_m2
        lit, dark = (0.0, r3), (0.0, -r3)  # ring 3 flown only north of the east axis
        assert band[ds.index(*lit)] == 1 and band[ds.index(*dark)] == 0
        assert band[ds.index(0.0, 0.0)] == 1  # the scene centre (ring 1 crosses it)
        assert "scene centre" in ds.tags()["MAP_FRAME_ORIGIN"]
    with rasterio.open(written[1]) as ds:
        assert ds.bounds == pytest.approx((-2.25, r3 - 1.25, 2.25, r3 + 1.25))
        # row 0 of the file is the north row: the input's last row (north = +1 m)
        np.testing.assert_array_equal(ds.read(1)[0], np.arange(36.0, 45.0))
        assert ds.tags()["GATE"] == "7"


def test_geotiff_with_a_geographic_origin_is_a_transverse_mercator_centred_there(tmp_path):
    t, p, windows = fly(DEFAULT_ALTITUDES_M[:1])
    raster = flown_footprint(RADAR, t, p, windows, pixel_m=100.0)
    path = write_coverage_geotiff(tmp_path / "c.tif", raster, origin_lat_deg=47.0, origin_lon_deg=8.0)[0]
    with rasterio.open(path) as ds:
        lon, lat = warp_transform(ds.crs, "EPSG:4326", [0.0, 0.0], [0.0, 10000.0])
        assert lon == pytest.approx([8.0, 8.0], abs=1e-9) and lat[0] == pytest.approx(47.0, abs=1e-9)
        # 10 km north: 10 km / (the WGS 84 meridian radius of curvature at 47 deg, 6.3668e6 m)
        assert lat[1] - 47.0 == pytest.approx(math.degrees(1e4 / 6.3668e6), rel=1e-3)
    with pytest.raises(ValueError, match="origin_lat_deg"):
        write_coverage_geotiff(tmp_path / "d.tif", raster, origin_lat_deg=47.0)


def test_png_is_written_with_every_tile(default_flight, tmp_path):
    from matplotlib.image import imread

    raster, scene, _, _ = default_flight
    axis = (np.arange(32) - 15.5) * 1.0
    peak = -np.hypot(*np.meshgrid(axis, axis)) / 2.0
    images = [
        TileImage(tile.gate, tile.centre_m, axis, axis, peak, label=f"ring {tile.ring + 1} {tile.position}")
        for tile in scene.tiles
    ]
    path = write_coverage_png(tmp_path / "coverage_map.png", raster, scene, images, dpi=60)
    picture = imread(path)
    width_in, height_in = png_size_in(len(images))
    assert picture.shape[:2] == (round(height_in * 60), round(width_in * 60))
    assert height_in > png_size_in(0)[1] + 2 * PNG_INSET_ROW_IN  # 24 tiles: three rows of insets
    assert picture[..., :3].std() > 0.05  # not a blank canvas
    with pytest.raises(ValueError, match="gate 3"):
        TileImage(3, (0.0, 0.0), axis, axis[:4], peak)
