"""The streaming former (ImageFormer) and the station survive any gap: missing, duplicate and reordered blocks,
a late start, an early stop, an empty stream; memory stays at about a sub-aperture.

Synthetic CSAR echoes (two targets, 50 m scene, 320 x 0.4 m grid) so that a whole circle takes about a
third of a second to synthesise and a sub-aperture about 0.15 s to form. The targets are 43 m (13 range
cells) apart, so that at no azimuth one lies within the other's +-10-cell sidelobe window. Expectations come from the
geometry (the exact circle: azimuth = rate x t) or from an independent run of the same pulses: the former
is deterministic, so a sub-aperture that receives the same pulses must give the same image bit for bit,
whatever else the stream did.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass

import numpy as np
import pytest
from ground_station import quality
from ground_station.config import config_from_parameters, default_node_parameters
from ground_station.imaging import ImageFormer, ImagingConfig
from ground_station.station import GroundStation
from haps_model.echo_block import EchoBlock
from haps_model.jsonio import read_json
from haps_model.scene import scene_from_parameters
from haps_sim.echo import EchoSynthesizer
from haps_sim.synthetic import Circle, arc_blocks, merge_blocks
from numpy.typing import NDArray

CONFIG = ImagingConfig(image_size_px=320, pixel_spacing_m=0.4)  # +-64 m: targets at 22 m plus 10 range cells
ARC_RAD = math.radians(CONFIG.subaperture_arc_deg)
ALTITUDE_M, REVOLUTION_S, POWER_W = 22000.0, 2600.0, 3.0
PULSES_PER_BLOCK = 32


@pytest.fixture(scope="module")
def scene():
    return scene_from_parameters(
        {
            "target_east_m": [15.27, -15.13],
            "target_north_m": [-15.61, 15.49],
            "target_rcs_m2": [1.0e4, 1.0e4],
            "scene_diameter_m": 50.0,
        }
    )


@pytest.fixture(scope="module")
def circle(model_params) -> Circle:
    return Circle.csar(model_params, ALTITUDE_M, REVOLUTION_S)


@pytest.fixture(scope="module")
def synthesizer(model_params, scene) -> EchoSynthesizer:
    return EchoSynthesizer(model_params.radar, scene, seed=3)


@pytest.fixture(scope="module")
def sweep(synthesizer, circle) -> list[EchoBlock]:
    """A whole anticlockwise circle, azimuth 0 to 360 deg, in blocks of 32 pulses (1.6 deg)."""
    return arc_blocks(synthesizer, circle, 0.0, 360.0, POWER_W, PULSES_PER_BLOCK, noise=True)


@pytest.fixture(scope="module")
def step_rad(model_params, synthesizer, circle) -> float:
    """Azimuth between presummed pulses, from the geometry."""
    presum = synthesizer.presum_factor(circle.radius_m, circle.altitude_m, circle.revolution_s)
    return circle.rate_rad_s * presum / model_params.radar.prf_hz


@dataclass
class Run:
    former: ImageFormer
    images: dict[int, NDArray]  # complex image of every sub-aperture formed, as returned
    formed_after: dict[int, int]  # sub-aperture -> number of blocks ingested when it was returned
    max_buffered_pulses: int

    @property
    def report(self) -> dict:
        return self.former.report()

    def result(self, index: int):
        (result,) = [r for r in self.former.results if r.index == index]
        return result


def run(radar, scene, blocks: list[EchoBlock]) -> Run:
    """Feed ``blocks`` in the given order, then flush; every returned result must carry its image."""
    former = ImageFormer(radar, scene, CONFIG)
    images, formed_after, peak = {}, {}, 0
    for k, block in enumerate(blocks):
        for result in former.ingest(block):
            assert result.index not in images and result.image is not None
            images[result.index] = result.image.copy()
            formed_after[result.index] = k + 1
        peak = max(peak, former.buffered_pulses)
    for result in former.flush():
        assert result.index not in images and result.image is not None
        images[result.index] = result.image.copy()
        formed_after[result.index] = len(blocks)
    return Run(former, images, formed_after, peak)


def true_azimuth_deg(circle: Circle, block: EchoBlock) -> NDArray:
    return np.degrees(circle.rate_rad_s * block.t_s)


def first_deg(circle, block) -> float:
    return float(true_azimuth_deg(circle, block)[0])


def sub_block(block: EchoBlock, rows) -> EchoBlock:
    return EchoBlock(
        block.t_s[rows],
        block.apc_m[rows],
        block.range_start_m[rows],
        block.sample_rate_hz,
        block.presum,
        block.iq[rows],
    )


def expected_outcome(circle: Circle, blocks: list[EchoBlock], step_rad: float) -> dict[int, str]:
    """The documented rules applied to the true azimuths: a bin with no pulse in its arc is missing; one whose
    data do not reach both edges of the arc (within 2 pulses) or hold less than min_coverage of its pulses is
    skipped; the others are formed."""
    azimuth = np.concatenate([circle.rate_rad_s * b.t_s for b in blocks])
    bins = np.floor(azimuth / ARC_RAD).astype(int)
    nominal = round(ARC_RAD / step_rad)
    out = {}
    for j in range(bins.min(), bins.max() + 1):
        own = azimuth[bins == j]
        if own.size == 0:
            out[j] = "missing"
        elif (
            own.min() > j * ARC_RAD + 2 * step_rad
            or own.max() < (j + 1) * ARC_RAD - 2 * step_rad
            or own.size / nominal < CONFIG.min_coverage
        ):
            out[j] = "skipped"
        else:
            out[j] = "formed"
    return out


def untouched(circle: Circle, removed: list[EchoBlock], indices, step_rad: float) -> list[int]:
    """Bins none of whose pulses (arc plus guards) was removed."""
    if not removed:
        return list(indices)
    azimuth = np.concatenate([circle.rate_rad_s * b.t_s for b in removed])
    guard = CONFIG.guard_pulses * step_rad
    return [j for j in indices if not np.any((azimuth >= j * ARC_RAD - guard) & (azimuth <= (j + 1) * ARC_RAD + guard))]


def outcome_of(former: ImageFormer) -> dict[int, str]:
    report = former.report()
    out = {r.index: "formed" for r in former.results}
    for s in report["subapertures_skipped"]:
        assert s["index"] not in out
        out[s["index"]] = "skipped"
    for j in report["subapertures_missing"]:
        assert j not in out
        out[j] = "missing"
    return out


def assert_combined_meets_theory(report: dict) -> None:
    """Combined image: peaks within 0.1 theoretical cell, -3 dB widths within 5 % (the docs/imaging.md thresholds)
    of the mean |PSF|^2 of the sub-apertures actually formed."""
    combined = report["combined"]
    assert combined is not None
    for row in combined["targets"]:
        assert abs(row["error_east_m"]) <= quality.THRESHOLDS["peak_error_cells"] * combined["theory_width_east_m"]
        assert abs(row["error_north_m"]) <= quality.THRESHOLDS["peak_error_cells"] * combined["theory_width_north_m"]
        assert row["width_east_m"] == pytest.approx(
            combined["theory_width_east_m"], rel=quality.THRESHOLDS["width_rel"]
        )
        assert row["width_north_m"] == pytest.approx(
            combined["theory_width_north_m"], rel=quality.THRESHOLDS["width_rel"]
        )


def max_buffer_pulses(step_rad: float) -> int:
    """About two sub-apertures with their guards: the memory bound the former promises."""
    return 2 * (round(ARC_RAD / step_rad) + 2 * CONFIG.guard_pulses)


@pytest.fixture(scope="module")
def first_arc(sweep, circle) -> list[EchoBlock]:
    """Blocks starting below 63 deg: sub-apertures 0-5 complete, 6 partial."""
    return [b for b in sweep if first_deg(circle, b) < 63.0]


@pytest.fixture(scope="module")
def reference(model_params, scene, first_arc) -> Run:
    """The first arc in order, nothing missing."""
    return run(model_params.radar, scene, first_arc)


@pytest.fixture(scope="module")
def big_gap(model_params, scene, sweep, circle) -> tuple[Run, list[EchoBlock], list[EchoBlock]]:
    """The whole circle except the blocks lying within 70 to 290 deg: a jump of 218 deg, across the +-180 deg
    wrap of arctan2 (unwrapping from the previous pulse would put the data after the gap at -70 deg)."""
    lost = [first_deg(circle, b) >= 70.0 and true_azimuth_deg(circle, b)[-1] < 290.0 for b in sweep]
    removed = [b for b, gone in zip(sweep, lost) if gone]
    kept = [b for b, gone in zip(sweep, lost) if not gone]
    return run(model_params.radar, scene, kept), kept, removed


# ------------------------------------------------------------------------------------------------ gaps
def test_reference_forms_every_complete_subaperture_to_theory(reference, circle, first_arc, step_rad):
    assert outcome_of(reference.former) == expected_outcome(circle, first_arc, step_rad)
    assert sorted(reference.images) == [0, 1, 2, 3, 4, 5]
    assert all(quality.all_pass(r.targets) for r in reference.former.results)
    assert reference.report["duplicate_pulses"] == reference.report["late_pulses"] == 0
    assert reference.max_buffered_pulses <= max_buffer_pulses(step_rad)


def test_gap_longer_than_a_subaperture(model_params, scene, reference, circle, first_arc, step_rad):
    """Blocks from 17 to 34 deg lost (17 deg > one 10 deg sub-aperture)."""
    removed = [b for b in first_arc if 17.0 <= first_deg(circle, b) < 34.0]
    kept = [b for b in first_arc if not 17.0 <= first_deg(circle, b) < 34.0]
    gap = run(model_params.radar, scene, kept)
    expected = expected_outcome(circle, kept, step_rad)
    assert expected == {0: "formed", 1: "skipped", 2: "missing", 3: "skipped", 4: "formed", 5: "formed", 6: "skipped"}
    assert outcome_of(gap.former) == expected
    report = gap.report
    assert report["subapertures_missing"] == [2]
    assert all(s["reason"].startswith("partial arc") for s in report["subapertures_skipped"])
    # the sub-apertures the gap does not reach: same pulses, so the same image, and the same quality checks
    clean = untouched(circle, removed, range(6), step_rad)
    assert clean == [0, 4, 5]
    for j in clean:
        assert np.array_equal(gap.images[j], reference.images[j])
        assert quality.all_pass(gap.result(j).targets) and quality.all_pass(reference.result(j).targets)
    # sub-aperture 0 did not wait for the end of the stream
    assert gap.formed_after[0] < len(kept)
    assert_combined_meets_theory(report)
    coverage = report["sweep_coverage"]
    lost = sum(b.num_pulses for b in removed)
    assert coverage["gap_count"] == 1 and coverage["gaps"][0]["pulses"] == lost
    assert coverage["pulses_received"] == sum(b.num_pulses for b in kept)
    assert coverage["gaps"][0]["from_azimuth_deg"] == pytest.approx(first_deg(circle, removed[0]), abs=1e-6)
    assert coverage["gaps"][0]["to_azimuth_deg"] == pytest.approx(true_azimuth_deg(circle, removed[-1])[-1], abs=1e-6)
    assert gap.max_buffered_pulses <= max_buffer_pulses(step_rad)


def test_gap_of_more_than_half_the_circle(big_gap, reference, circle, step_rad, sweep):
    """More than half the circle missing; the data after the gap keep their azimuth."""
    gap, kept, removed = big_gap
    expected = expected_outcome(circle, kept, step_rad)
    assert [j for j, o in expected.items() if o == "formed"] == [*range(0, 7), *range(29, 36)]
    assert [j for j, o in expected.items() if o == "skipped"] == [7, 28]  # the ends of the gap's blocks
    assert outcome_of(gap.former) == expected
    report = gap.report
    assert report["subapertures_missing"] == list(range(8, 28))
    for result in gap.former.results:  # a wrong azimuth would put no peak in place
        assert result.centre_azimuth_rad == pytest.approx((result.index + 0.5) * ARC_RAD, abs=1e-12)
        assert quality.all_pass(result.targets), result.index
    for j in range(6):
        assert np.array_equal(gap.images[j], reference.images[j])
    assert_combined_meets_theory(report)
    coverage = report["sweep_coverage"]
    assert coverage["gap_count"] == 1 and coverage["gaps"][0]["pulses"] == sum(b.num_pulses for b in removed)
    received = sum(b.num_pulses for b in kept)
    assert coverage["revolution_fraction"] == pytest.approx(received * step_rad / (2 * math.pi), rel=1e-9)
    assert coverage["last_azimuth_deg"] == pytest.approx(true_azimuth_deg(circle, sweep[-1])[-1], abs=1e-6)
    # memory: about two sub-apertures, not the arc before the gap
    assert gap.max_buffered_pulses <= max_buffer_pulses(step_rad) < received / 4


def test_late_start_and_early_stop(model_params, scene, big_gap, circle, sweep, step_rad):
    """The station starts listening at 283 deg (inside sub-aperture 28) and the stream ends at 344 deg."""
    gap, _kept, _removed = big_gap
    blocks = [b for b in sweep if 283.0 <= first_deg(circle, b) < 343.0]
    late = run(model_params.radar, scene, blocks)
    expected = expected_outcome(circle, blocks, step_rad)
    assert expected == {28: "skipped", **{j: "formed" for j in range(29, 34)}, 34: "skipped"}
    assert outcome_of(late.former) == expected  # indices from the true azimuth: arctan2 gave -77 deg first
    reasons = {s["index"]: s["reason"] for s in late.report["subapertures_skipped"]}
    assert reasons[28].startswith("partial arc") and reasons[34].startswith("partial arc")
    assert all(quality.all_pass(r.targets) for r in late.former.results)
    for j in range(30, 34):  # the same pulses as in the run with the gap (there 29 lacks part of a guard)
        assert np.array_equal(late.images[j], gap.images[j])
    assert late.report["subapertures_missing"] == []
    assert_combined_meets_theory(late.report)
    coverage = late.report["sweep_coverage"]
    assert coverage["first_azimuth_deg"] == pytest.approx(first_deg(circle, blocks[0]), abs=1e-6)
    assert coverage["fraction"] == 1.0 and coverage["gap_count"] == 0


# ------------------------------------------------------------------------------------ duplicates, order
def test_duplicate_blocks_change_nothing(model_params, scene, reference, first_arc):
    """Every block sent twice, an old block re-sent after its sub-aperture was formed, and a block that
    overlaps two others by half: the duplicates are dropped before imaging, the images are the same."""
    stream, duplicates = [], 0
    for k, block in enumerate(first_arc):
        stream += [block, block]
        duplicates += block.num_pulses
        if k == 20:  # sub-aperture 0 (blocks 0-6) was formed long ago
            stream.append(first_arc[2])
            duplicates += first_arc[2].num_pulses
        if k == 24:  # second half of block 24 (a duplicate) with the first half of block 25 (new, then duplicated)
            half = PULSES_PER_BLOCK // 2
            stream.append(merge_blocks([sub_block(block, slice(half, None)), sub_block(first_arc[25], slice(0, half))]))
            duplicates += 2 * half
    dup = run(model_params.radar, scene, stream)
    report = dup.report
    assert report["duplicate_pulses"] == duplicates
    assert report["late_pulses"] == 0
    assert report["pulses_ingested"] == sum(b.num_pulses for b in stream)
    assert report["sweep_coverage"]["pulses_received"] == sum(b.num_pulses for b in first_arc)
    assert outcome_of(dup.former) == outcome_of(reference.former)
    assert sorted(dup.images) == sorted(reference.images)
    for j, image in reference.images.items():
        assert np.array_equal(dup.images[j], image)


def test_reordered_blocks_within_a_subaperture(model_params, scene, reference, circle, first_arc, step_rad):
    """The blocks between the formation of sub-aperture 0 and that of 1 arrive in reverse order."""
    guard_deg = math.degrees(CONFIG.guard_pulses * step_rad)
    inner = [
        k
        for k, b in enumerate(first_arc)
        if first_deg(circle, b) > 10.0 + guard_deg and true_azimuth_deg(circle, b)[-1] <= 20.0 + guard_deg
    ]
    assert len(inner) >= 4 and inner == list(range(inner[0], inner[-1] + 1))
    stream = first_arc[: inner[0]] + first_arc[inner[0] : inner[-1] + 1][::-1] + first_arc[inner[-1] + 1 :]
    shuffled = run(model_params.radar, scene, stream)
    assert shuffled.report["late_pulses"] == shuffled.report["duplicate_pulses"] == 0
    assert sorted(shuffled.images) == sorted(reference.images)
    for j, image in reference.images.items():
        assert np.array_equal(shuffled.images[j], image)


def test_block_after_its_subaperture_was_formed_is_late(model_params, scene, reference, circle, first_arc):
    """A block from the middle of sub-aperture 1 arrives after 1 was formed: counted late, not imaged;
    sub-aperture 1 is the one formed without that block."""
    blocks = [b for b in first_arc if first_deg(circle, b) < 33.0]  # sub-apertures 0-2
    held = next(k for k, b in enumerate(blocks) if first_deg(circle, b) >= 14.0)  # clear of the guards
    dropped = run(model_params.radar, scene, blocks[:held] + blocks[held + 1 :])
    m = dropped.formed_after[1]  # sub-aperture 1 completed by dropped[m - 1] = blocks[m]
    stream = blocks[:held] + blocks[held + 1 : m + 1] + [blocks[held]] + blocks[m + 1 :] + [blocks[held]]
    late = run(model_params.radar, scene, stream)
    assert late.formed_after[1] == m  # formed before the held block (stream[m]) arrived
    n = blocks[held].num_pulses
    report = late.report
    assert report["late_pulses"] == n and report["late_pulses_by_subaperture"] == [{"index": 1, "pulses": n}]
    assert report["duplicate_pulses"] == n  # its second copy is a duplicate, not late twice
    assert late.result(1).missing_pulses == n
    assert sorted(late.images) == sorted(dropped.images) == [0, 1, 2]
    for j, image in dropped.images.items():
        assert np.array_equal(late.images[j], image)
    assert np.array_equal(late.images[0], reference.images[0])
    assert report["subapertures_missing"] == []


def test_single_pulse_blocks_at_the_start(model_params, scene, reference, circle, first_arc):
    """The first block split into single pulses (no angular rate from one pulse): held, then the same result."""
    blocks = [b for b in first_arc if first_deg(circle, b) < 23.0]  # sub-apertures 0, 1 and their guards
    singles = [sub_block(blocks[0], slice(p, p + 1)) for p in range(blocks[0].num_pulses)]
    split = run(model_params.radar, scene, [singles[0], singles[0], *singles[1:], *blocks[1:]])
    assert split.report["duplicate_pulses"] == 1
    for j in (0, 1):
        assert np.array_equal(split.images[j], reference.images[j])


# --------------------------------------------------------------------------------------- degenerate
def test_empty_and_single_pulse_streams(model_params, scene, reference, circle, first_arc):
    former = ImageFormer(model_params.radar, scene, CONFIG)
    assert former.flush() == []
    report = former.report()
    assert report["subapertures_formed"] == 0 and report["combined"] is None
    assert report["subapertures_missing"] == [] and report["subapertures_skipped"] == []
    assert report["sweep_coverage"]["pulses_received"] == 0 and report["sweep_coverage"]["gaps"] == []
    assert not np.any(former.combined_magnitude())
    json.dumps(report, default=float)  # JSON-ready

    one = ImageFormer(model_params.radar, scene, CONFIG)
    pulse = sub_block(first_arc[3], slice(5, 6))
    assert one.ingest(pulse) == [] and one.ingest(pulse) == [] and one.flush() == []
    report = one.report()
    assert report["duplicate_pulses"] == 1 and report["subapertures_formed"] == 0
    assert [s["index"] for s in report["subapertures_skipped"]] == [0]
    # not wedged: the stream goes on after that flush; 0 is closed (its pulses are late), 1 forms as ever
    blocks = [b for b in first_arc if first_deg(circle, b) < 23.0]
    for block in blocks:
        one.ingest(block)
    one.flush()
    assert [r.index for r in one.results] == [1]
    assert np.array_equal(one.results[0].image, reference.images[1])
    in_zero = sum(int(np.count_nonzero(true_azimuth_deg(circle, b) < 10.0)) for b in blocks)
    report = one.report()
    assert report["late_pulses"] == in_zero - 1 and report["duplicate_pulses"] == 2  # the pulse came back


@pytest.mark.parametrize("seed", [1, 2])
def test_former_never_raises_on_a_scrambled_stream(model_params, scene, circle, first_arc, step_rad, seed):
    """Blocks re-cut into random sizes, shuffled locally, some lost, some repeated: no exception, every pulse
    accounted for, every bin formed at most once and reported, memory bounded."""
    rng = np.random.default_rng(seed)
    pieces = []
    for block in first_arc:
        cuts = np.sort(rng.choice(np.arange(1, block.num_pulses), size=rng.integers(0, 4), replace=False))
        pieces += [sub_block(block, rows) for rows in np.split(np.arange(block.num_pulses), cuts)]
    order = np.argsort(np.arange(len(pieces)) + rng.uniform(0.0, 6.0, len(pieces)))  # local shuffling
    stream = []
    for k in order:
        u = rng.uniform()
        if u < 0.1:
            continue  # lost
        stream.append(pieces[k])
        if u > 0.9:
            stream.append(stream[int(rng.integers(0, len(stream)))])  # a repeat of any piece sent so far
    scrambled = run(model_params.radar, scene, stream)
    report = scrambled.report
    times = np.concatenate([b.t_s for b in stream])
    unique = np.unique(times).size
    assert report["pulses_ingested"] == times.size
    assert report["sweep_coverage"]["pulses_received"] == unique
    assert report["duplicate_pulses"] == times.size - unique
    outcome = outcome_of(scrambled.former)  # formed, skipped and missing are disjoint
    azimuth = circle.rate_rad_s * times
    assert sorted(outcome) == list(range(int(azimuth.min() // ARC_RAD), int(azimuth.max() // ARC_RAD) + 1))
    assert len(scrambled.former.results) == len(scrambled.images) >= 1
    assert np.all(np.isfinite(scrambled.former.combined_magnitude()))
    assert scrambled.max_buffered_pulses <= max_buffer_pulses(step_rad)


def test_clockwise_pass(model_params, scene, synthesizer, circle, step_rad):
    """Flight in decreasing azimuth, 358 to 327 deg: sub-apertures 34 and 33 formed as the stream goes on."""
    clockwise = Circle(circle.radius_m, circle.altitude_m, -circle.revolution_s)
    presum = synthesizer.presum_factor(circle.radius_m, circle.altitude_m, circle.revolution_s)
    t = synthesizer.pulse_times(math.radians(2.0) / circle.rate_rad_s, math.radians(31.0) / circle.rate_rad_s, presum)
    pos, vel, acc = clockwise.state(t)
    blocks = [
        synthesizer.synthesize(
            t[rows], pos[rows], POWER_W, presum, velocity_mps=vel[rows], acceleration_mps2=acc[rows], noise=True
        )
        for rows in (slice(k, k + PULSES_PER_BLOCK) for k in range(0, t.size, PULSES_PER_BLOCK))
    ]
    backwards = run(model_params.radar, scene, blocks)
    assert outcome_of(backwards.former) == {35: "skipped", 34: "formed", 33: "formed", 32: "skipped"}
    assert backwards.formed_after[34] < len(blocks)  # formed once the stream went below 340 deg minus the guard
    assert all(quality.all_pass(r.targets) for r in backwards.former.results)
    assert backwards.max_buffered_pulses <= max_buffer_pulses(step_rad)


# ------------------------------------------------------------------------------------------ station
def station_config(output_dir: str = ""):
    values = default_node_parameters()
    values.update(image_size_px=CONFIG.image_size_px, pixel_spacing_m=CONFIG.pixel_spacing_m, output_dir=output_dir)
    return config_from_parameters(values)


def test_station_account_and_image_parts(model_params, scene, circle, first_arc, caplog):
    """account_block feeds only the C8 monitor, image_block only the former; on_block is both in sequence.
    Rejections are counted with their reason and nothing is logged through Python logging."""
    blocks = [b for b in first_arc if first_deg(circle, b) < 13.0]
    split, whole = (
        GroundStation(model_params, scene, station_config()),
        GroundStation(model_params, scene, station_config()),
    )
    caplog.set_level(logging.DEBUG)
    formed = []
    for seq, block in enumerate(blocks):
        split.account_block(seq, 1.0e6 * block.num_pulses, float(block.t_s[-1]))
        assert split.monitor.blocks_received == seq + 1 and split.former.pulses_ingested == 0
        whole.on_block(block, seq, 1.0e6, float(block.t_s[-1]))
    for seq, block in enumerate(blocks):
        formed += split.image_block(block, seq, 1.0e6, float(block.t_s[-1]))
    assert split.monitor.blocks_received == len(blocks)
    assert [r.index for r in formed] == [0] and formed[0].image is not None
    odd = EchoBlock(block.t_s, block.apc_m, block.range_start_m, block.sample_rate_hz, block.presum + 1, block.iq)
    assert split.image_block(odd, 99, 1.0e6, 0.0) == []
    assert split.rejected == 1 and "echo block 99" in split.rejections[0] and "layout" in split.rejections[0]
    split.reject("undecodable")
    assert split.rejected == 2 and split.rejections[1] == "undecodable"
    assert not [r for r in caplog.records if r.name.startswith("ground_station")]
    a, b = split.finalize(), whole.finalize()
    assert a.c8 == b.c8 and np.array_equal(a.combined_image, b.combined_image)
    assert a.quality["subapertures"] == b.quality["subapertures"]


def test_station_finalize_never_raises(model_params, scene, circle, first_arc, tmp_path):
    """Nothing at all, one pulse, and a stream with a gap: finalize returns a result and writes quality.json."""
    empty = GroundStation(model_params, scene, station_config(str(tmp_path / "empty")))
    result = empty.finalize()
    assert result.quality["subapertures_formed"] == 0 and result.quality["combined"] is None
    assert result.combined_image.shape == (CONFIG.image_size_px,) * 2 and not np.any(result.combined_image)
    assert result.last_subaperture_image is None
    written = read_json(tmp_path / "empty" / "quality.json")
    assert written["imaging"]["subapertures_formed"] == 0 and not (tmp_path / "empty" / "final_image.png").exists()
    assert empty.finalize() is result

    single = GroundStation(model_params, scene, station_config())
    single.on_block(sub_block(first_arc[0], slice(0, 1)), 0, 1.0e6, 1.0)
    assert single.finalize().quality["subapertures_formed"] == 0

    blocks = [b for b in first_arc if first_deg(circle, b) < 43.0]
    kept = [b for b in blocks if not 18.0 <= first_deg(circle, b) < 32.0]  # 2 missing, 1 and 3 partial
    station = GroundStation(model_params, scene, station_config(str(tmp_path / "gap")))
    for seq, block in enumerate(kept):
        station.on_block(block, seq, 1.0e6, float(block.t_s[-1]))
    result = station.finalize()
    imaging = read_json(tmp_path / "gap" / "quality.json")["imaging"]
    assert (
        imaging["subapertures_missing"] == [2]
        and imaging["subapertures_formed"] == result.quality["subapertures_formed"] == 1
    )
    assert {"late_pulses", "duplicate_pulses", "sweep_coverage", "subapertures_skipped"} <= set(imaging)
    assert (tmp_path / "gap" / "final_image.png").exists()
