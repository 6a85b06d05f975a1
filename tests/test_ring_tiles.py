"""Ring-tile imaging (ground_station.ring_tiles, issue 12): tiles of rings 2 and 3 of the default geometry focus
to the theory of their arc; a wrong reference point fails; an off-default tile; the streaming rules.

Data: each tile's pass flown uniformly on its ring (altitudes 20 / 26.18 / 32 km, radii from C1-C2), echoes
synthesised in the tile frame (haps_sim.echo with the tile's three targets and sigma_0 clutter, thermal noise at
C12's least P_Rad) for the arc the former selects plus its guards and a few pulses, as the simulator streams
them (map-frame positions, gate, reference point, aim points), in 64-pulse blocks handed over shuffled."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
from ground_station import quality
from ground_station.ring_tiles import RingTileConfig, RingTileFormer, TileResult, presum_gain
from haps_model import coverage
from haps_model.coverage import one_way_pattern
from haps_model.params import load_document
from haps_sim import echo as sim_echo
from ring_tile_data import DEFAULT_Z, TilePass, bearing_rate_presum, tile_pass

SCENE = load_document()["/**"]["ros__parameters"]["scene"]
CONFIG = RingTileConfig()
CASES = [(ring, position) for ring in (1, 2) for position in coverage.POSITIONS]  # 0-based rings 2 and 3


def ids(case: tuple[int, str]) -> str:
    return f"ring{case[0] + 1}-{case[1]}"


@pytest.fixture(scope="module")
def layout(model_params):
    return coverage.coverage_scene_from_parameters(SCENE, model_params.radar, DEFAULT_Z)


def form_shuffled(radar, scene_section, data: TilePass, seed: int = 0, config: RingTileConfig = CONFIG) -> TileResult:
    former = RingTileFormer(radar, scene_section, config)
    order = np.random.default_rng(seed).permutation(len(data.blocks))
    for k in order:
        assert former.ingest(data.blocks[k]) == []  # blocks of one pass: nothing formed before it is over
    former.ingest(data.blocks[order[0]])  # a duplicate block: dropped at formation
    (result,) = former.flush()
    assert former.results() == [result]
    assert result.duplicate_pulses == data.blocks[order[0]].num_pulses and result.other_pass_pulses == 0
    json.dumps(former.report(), allow_nan=False)  # JSON-able
    return result


@pytest.fixture(scope="module")
def formed(model_params, layout):
    """(pass, result) per case, formed once for the module."""
    radar = model_params.radar
    out = {}
    for ring, position in CASES:
        tile = next(t for t in layout.tiles_of_ring(ring) if t.position == position)
        data = tile_pass(radar, tile, ring, seed=tile.gate)
        out[(ring, position)] = (data, form_shuffled(radar, SCENE, data))
    return out


def assert_focused(result: TileResult, data: TilePass, config: RingTileConfig, radar) -> None:
    """Every target within 0.1 cell and -3 dB widths within 5 % of the arc's theory (docs/imaging.md's strict
    tolerances, not relaxed by the SNR), the judgement passes, and the theory is the arc's."""
    assert result.passed, result.reasons + [r.reasons for r in result.targets]
    assert result.image is not None and result.theory is not None and result.arc is not None
    theory, arc = result.theory, result.arc
    for r in result.targets:
        where = f"gate {result.gate} target {r.index}"
        assert max(abs(r.error_range_cells), abs(r.error_cross_cells)) <= 0.1, where
        assert abs(r.width_range_m / theory.width_range_m - 1.0) <= 0.05, where
        assert abs(r.width_cross_m / theory.width_cross_m - 1.0) <= 0.05, where
        assert r.status == "pass", (where, r.checks, r.reasons)
    # the arc the former chose from the received pulses is the one the geometry gives (selected before synthesis)
    assert (arc.t_start_s, arc.t_end_s, arc.t_centre_s) == (data.arc.t_start_s, data.arc.t_end_s, data.arc.t_centre_s)
    assert arc.bearing_extent_deg <= config.max_arc_deg
    assert arc.off_boresight_max_deg <= 0.5 * radar.beamwidth_deg
    assert arc.band_fraction >= config.band_fraction
    assert arc.presum_gain_min >= config.min_presum_gain
    assert arc.missing_pulses == 0 and arc.pulses_used == arc.guard_last - arc.guard_first + 1
    # processed rectangle vs the formulas of that arc: range 0.886 c / (2 B sin theta) widened by at most
    # 1 / band_fraction (to within one k sample); cross-range 0.886 lambda / (4 sin theta sin(dphi / 2)) with
    # k_lo tan(dphi / 2) (the inscribed rectangle's half width) instead of k_c sin(dphi / 2), within a kv sample
    support = result.support
    assert support is not None
    ratio = theory.width_range_m / theory.table_width_range_m
    step = support.dk / support.extent_u  # the rectangle holds a whole number of k samples
    assert 1.0 - step <= ratio <= 1.0 / config.band_fraction + step, ratio
    half = math.radians(arc.bearing_extent_deg) / 2.0
    f_lo = radar.carrier_frequency_hz - radar.pulse_bandwidth_hz / 2.0
    expected = radar.carrier_frequency_hz / f_lo * math.sin(half) / math.tan(half)
    ratio = theory.width_cross_m / theory.table_width_cross_m
    assert abs(ratio - expected) <= support.dk / support.extent_v + 2.0 * arc.sin_theta_change, (ratio, expected)


@pytest.mark.parametrize("case", CASES, ids=ids)
def test_default_ring_tiles_focus(model_params, formed, case):
    data, result = formed[case]
    assert_focused(result, data, CONFIG, model_params.radar)
    assert result.arc.limited_by == "band"  # at 0.95 the rectangle binds first on the default rings
    # clutter is on in every tile: measured inside the disc (the targets' fitted responses removed)
    assert result.background is not None and result.background.clutter_plus_noise_w is not None
    print(
        f"\n{ids(case)}: gate {result.gate}, arc {result.arc.bearing_extent_deg:.2f} deg "
        f"({result.arc.t_end_s - result.arc.t_start_s:.1f} s, {result.arc.pulses_used} pulses, presum {data.presum}), "
        f"theory {result.theory.width_range_m:.3f} x {result.theory.width_cross_m:.3f} m, "
        f"worst position {max(max(abs(r.error_range_cells), abs(r.error_cross_cells)) for r in result.targets):.4f} "
        f"cell, formation {result.formation_time_s:.2f} s"
    )


@pytest.mark.parametrize("case", [(1, "middle"), (2, "outer")], ids=ids)
def test_tiles_as_the_simulator_streams_them_focus(model_params, layout, case):
    """The simulator's tile gates: presum steered to the tile centre at the bearing-rate presum (150-230 on rings
    2-3), formed with the station's defaults (ground_station.ring_presum_steered: no presum compensation, no
    presum limit); the arc is then limited by the band, as with the Doppler presum, and the tile focuses."""
    ring, position = case
    tile = next(t for t in layout.tiles_of_ring(ring) if t.position == position)
    steered = dataclasses.replace(CONFIG, compensate_presum=False)
    data = tile_pass(model_params.radar, tile, ring, config=steered, seed=tile.gate, steered=True)
    assert data.presum > 100  # the bearing-rate presum, far above the Doppler presum's 8-26
    result = form_shuffled(model_params.radar, SCENE, data, config=steered)
    assert_focused(result, data, steered, model_params.radar)
    assert result.arc.limited_by == "band"


def test_a_wrong_reference_point_fails(model_params, formed):
    """The same ring-2 blocks with reference_m (and so the expected targets) 0.5 cross-range cells off along the
    arc's cross-range axis: the image is focused but every target sits 0.5 cell from where it should."""
    data, good = formed[(1, "middle")]
    azimuth = math.radians(good.arc.bearing_centre_deg)
    shift = 0.5 * good.theory.width_cross_m * np.array([-math.sin(azimuth), math.cos(azimuth), 0.0])
    moved = [dataclasses.replace(b, reference_m=b.reference_m + shift) for b in data.blocks]
    result = form_shuffled(model_params.radar, SCENE, dataclasses.replace(data, blocks=moved))
    assert not result.passed
    for r in result.targets:
        assert r.checks["position"] is False, (r.index, r.checks)
        assert abs(abs(r.error_cross_cells) - 0.5) < 0.1  # the shift, seen where it was put


def test_off_default_tile_other_diameter_rcs_and_presum(model_params):
    """An explicit tile centre (ring 2), 80 m tiles of 3e3 m^2 targets, and a presum three times coarser than
    the Doppler over the arc needs: the presum response then falls below 0.9 at the arc's
    ends and is compensated; the tile still meets the strict tolerances."""
    radar = model_params.radar
    section = {**SCENE, "tile_east_m": [-4100.0], "tile_north_m": [-5600.0], "tile_diameter_m": 80.0}
    section["tile_rcs_m2"] = 3.0e3
    layout = coverage.coverage_scene_from_parameters(section, radar, DEFAULT_Z)
    (tile,) = layout.tiles
    assert tile.ring == 1 and tile.scene.diameter_m == 80.0
    fine = tile_pass(radar, tile, 1, seed=5)
    data = tile_pass(radar, tile, 1, seed=5, presum=3 * fine.presum)
    result = form_shuffled(radar, section, data, seed=3)
    assert_focused(result, data, CONFIG, radar)
    assert result.arc is not None and result.arc.presum_gain_min < 0.9  # the compensation mattered
    assert np.allclose(result.targets_map_m, tile.targets_map_m)


def test_a_presum_blind_to_the_squint_limits_the_arc(model_params, layout):
    """The CSAR presum rule (bearing rate and tile diameter only: 171 on ring 3's inner tile) nulls the squinted
    tile's echo within a few degrees of the centre pulse: the arc stops where the presum response falls to
    min_presum_gain, and that shorter arc still focuses to its own (coarser) theory; without the limit (data
    presumed Doppler-free) the image of the full arc is defocused and fails."""
    radar = model_params.radar
    tile = next(t for t in layout.tiles_of_ring(2) if t.position == "inner")
    presum = bearing_rate_presum(radar, tile, 2)
    data = tile_pass(radar, tile, 2, seed=4, presum=presum)
    result = form_shuffled(radar, SCENE, data, seed=1)
    assert_focused(result, data, CONFIG, radar)
    assert result.arc is not None and result.arc.limited_by == "presum"
    assert result.arc.bearing_extent_deg < 3.0  # against 7.1 deg at the Doppler presum (9)
    # without the limit and its compensation the band-limited arc holds presum nulls: defocused in cross-range
    blind = RingTileConfig(compensate_presum=False)
    data = tile_pass(radar, tile, 2, config=blind, seed=4, presum=presum)
    result = form_shuffled(radar, SCENE, data, seed=1, config=blind)
    assert result.arc is not None and result.arc.limited_by == "band" and not result.passed
    assert result.theory is not None
    assert all(r.width_cross_m > 1.2 * result.theory.width_cross_m for r in result.targets)


def test_streaming_rules(model_params, layout):
    """form_ready waits for the pass to be over; late blocks are counted, not re-formed; gate 0 is not a tile;
    a block naming another reference point for its gate is refused before any state changes."""
    radar = model_params.radar
    tile = next(t for t in layout.tiles_of_ring(1) if t.position == "outer")
    data = tile_pass(radar, tile, 1, seed=9)
    former = RingTileFormer(radar, SCENE)
    for block in data.blocks[1:]:
        assert former.ingest(block) == []
    last = max(float(b.t_s.max()) for b in data.blocks)
    assert former.form_ready(last + CONFIG.pass_gap_s) == []  # not yet beyond the gap
    with pytest.raises(ValueError, match=rf"echo gate {tile.gate}: reference_m .* differs"):
        former.ingest(dataclasses.replace(data.blocks[0], reference_m=data.blocks[0].reference_m + 1.0))
    assert former.ingest(dataclasses.replace(data.blocks[0], gate=0)) == []
    assert former.ignored_blocks == 1 and former.open_gates() == [tile.gate]
    former.ingest(data.blocks[0])  # the first block, late but before formation
    # the same tile seen again later (another sweep): a separate pass, not mixed into this one
    again = dataclasses.replace(data.blocks[2], t_s=data.blocks[2].t_s - 400.0)
    former.ingest(again)
    (result,) = former.form_ready(last + CONFIG.pass_gap_s + 1.0)
    assert result.other_pass_pulses == again.num_pulses
    assert result.gate == tile.gate and result.passed and former.open_gates() == []
    assert former.ingest(data.blocks[3]) == [] and result.late_pulses == data.blocks[3].num_pulses
    report = former.report()
    assert report["tiles_formed"] == 1 and report["late_pulses"] == data.blocks[3].num_pulses
    assert former.flush() == []


def test_an_unformable_tile_says_why(model_params, layout):
    """Blocks that end before the pulse nearest boresight: no symmetric arc, a result with its reason."""
    radar = model_params.radar
    tile = next(t for t in layout.tiles_of_ring(2) if t.position == "middle")
    data = tile_pass(radar, tile, 2, seed=2, margin_pulses=0)
    early = [b for b in data.blocks if b.t_s.max() < data.arc.t_centre_s]
    former = RingTileFormer(radar, SCENE)
    for block in early:
        former.ingest(block)
    (result,) = former.flush()
    assert not result.passed and result.image is None
    assert any("not formed" in why for why in result.reasons), result.reasons


def test_pattern_and_presum_response_against_independent_forms():
    """one_way_pattern is the simulator's; presum_gain is the mean of the raw pulses' phasors."""
    psi = np.linspace(0.0, math.radians(10.0), 50)
    alpha = math.radians(15.0)
    assert sim_echo.one_way_pattern is one_way_pattern  # one definition, haps_model.coverage
    assert np.allclose(
        one_way_pattern(psi, alpha),
        (np.sin(np.pi * 0.886 * psi / alpha) / (np.pi * 0.886 * psi / alpha + 1e-300)) ** 2 + (psi == 0),
    )
    assert one_way_pattern(alpha / 2.0, alpha) == pytest.approx(0.5, abs=1e-3)
    presum, prf, freq = 17, 1000.0, 2.0e9
    rate = np.array([0.0, 0.3, 1.1, 2.5])
    k = np.arange(presum) - (presum - 1) / 2.0
    phase = -4.0 * math.pi * freq * rate[:, None] * k[None, :] / (2.99792458e8 * prf)
    assert np.allclose(presum_gain(rate, freq, presum, prf), np.mean(np.exp(1j * phase), axis=1).real, atol=1e-12)
    assert np.allclose(np.mean(np.exp(1j * phase), axis=1).imag, 0.0, atol=1e-12)


def test_config_errors_name_the_value():
    with pytest.raises(ValueError, match=r"ring_tiles.band_fraction: must be in \(0, 1\), got 1.5"):
        RingTileConfig(band_fraction=1.5)
    with pytest.raises(ValueError, match=r"ring_tiles.guard_pulses: must be >= taps / 2 \+ 1 = 5, got 3"):
        RingTileConfig(guard_pulses=3)
    assert quality.CLUTTER_GUARD_CELLS == 4.0  # the CSAR default is unchanged
