"""Fault: downlink outage of k slots in the CSAR sweep (tests/data/faults_outage.yaml), one mission run."""

from __future__ import annotations

import numpy as np
import pytest
from faults_helpers import assert_nothing_lost, c8_statuses, decoded, link_states, run_scenario, scenario_extra
from test_sim_helpers import independent_raw_rate_bps

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return run_scenario("outage", tmp_path_factory.mktemp("faults"))


@pytest.fixture(scope="module")
def outage_slots():
    spec = scenario_extra("outage")["mission"]["ros__parameters"]["faults"]["downlink_outage"]
    return set(range(spec["start_slot"], spec["start_slot"] + spec["num_slots"]))


def test_capacity_is_zero_on_exactly_the_outage_slots(run, outage_slots):
    states = [s for s in link_states(run.mcap) if s["required_bps"] > 0]  # sweep samples
    zero = {int(s["slot"]) for s in states if s["capacity_bps"] == 0.0}
    assert zero == outage_slots
    assert all(s["capacity_bps"] > s["required_bps"] for s in states if int(s["slot"]) not in outage_slots)


def test_c8_error_on_diagnostics_for_exactly_those_slots(run, outage_slots):
    statuses = c8_statuses(run.mcap)
    violated = {s["slot"] for s in statuses if "C8 violated" in s["message"]}
    assert violated == outage_slots
    assert all(s["level"] == 2 for s in statuses if s["slot"] in outage_slots)
    assert set(run.summary["faults"]["downlink_outage"]["c8_slots_in_violation"]) == outage_slots


def test_backlog_grows_then_overflows_with_drops(run, outage_slots):
    from haps_model import load_params

    params = load_params(run.out_dir / "params.yaml")
    states = link_states(run.mcap)
    during = [s for s in states if int(s["slot"]) in outage_slots]
    buffer_bits = np.array([s["buffer_bits"] for s in during])
    stamps = np.array([s["stamp_s"] for s in during])
    capacity_bits = 8.0e9  # platform_sim.buffer_capacity_bits default
    rate = independent_raw_rate_bps(params, run.summary["altitudes_m"][0])  # D_min on the CSAR ring
    outage_s = len(outage_slots) * params.mission.slot_duration_s
    assert capacity_bits / rate < outage_s  # so the buffer must overflow
    # Until it is full the backlog grows at exactly D_min (nothing is carried)...
    filling = np.flatnonzero(buffer_bits + rate * 20.0 < capacity_bits)
    growth = np.diff(buffer_bits[filling]) / np.diff(stamps[filling])
    assert filling.size >= 3 and np.allclose(growth, rate, rtol=1e-9)
    # ... then it stays full (a dropped block's part is purged, so "full" is within one block of B).
    assert 0.9 * capacity_bits < buffer_bits.max() <= capacity_bits * (1 + 1e-12)
    fault = run.summary["faults"]["downlink_outage"]
    assert fault["dropped_blocks_on_board"] > 0 and fault["dropped_bits"] > 0
    # What the station misses is exactly what was dropped on board.
    spans = fault["missing_block_spans_at_station"]
    assert sum(b - a + 1 for a, b in spans) == fault["dropped_blocks_on_board"]


def test_image_formed_from_what_arrived_and_gaps_reported(run):
    image = run.summary["faults"]["downlink_outage"]["image"]
    assert image["subapertures_formed"] > 0 and image["subapertures_skipped"] >= 1
    assert run.summary["image"]["subapertures_formed"] == image["subapertures_formed"]
    assert (run.out_dir / "final_image.png").exists() and (run.out_dir / "quality.json").exists()
    window = run.summary["faults"]["downlink_outage"]["time_window_s"]
    assert window[1] - window[0] == pytest.approx(4 * 80.0)


def test_image_topic_carries_the_running_multilook_with_the_coherent_image_off(run):
    """tests/data/faults_small.yaml has ground_station.coherent_image false: /ground_station/image carries,
    after each sub-aperture formed, the multi-look of those formed so far (recomputed here from the recorded
    sub-aperture images, mission_runs.running_multilook), sub-apertures skipped for the outage included in
    neither; the last one is the final multi-look, published once on /ground_station/multilook_image."""
    from haps_model.jsonio import read_json
    from mission_runs import FLOAT32_ROUNDING, image_array, running_multilook
    from sensor_msgs.msg import Image

    imaging = read_json(run.out_dir / "quality.json")["imaging"]
    assert imaging["config"]["coherent_image"] is False and imaging["coherent"] is None
    formed = imaging["subapertures_formed"]
    images = [image_array(m) for _, m in decoded(run.mcap, "/ground_station/image", Image)]
    subapertures = [image_array(m) for _, m in decoded(run.mcap, "/ground_station/subaperture_image", Image)]
    assert len(images) == len(subapertures) == formed > 1
    expected = running_multilook(subapertures)
    for k, (published, recomputed) in enumerate(zip(images, expected)):
        np.testing.assert_allclose(published, recomputed, rtol=2.5 * FLOAT32_ROUNDING, atol=0.0, err_msg=f"k={k}")
    ((_, multilook),) = decoded(run.mcap, "/ground_station/multilook_image", Image)
    np.testing.assert_array_equal(image_array(multilook), images[-1])  # the same combination, the same rounding


def test_no_recorded_message_lost(run):
    assert_nothing_lost(run.summary)
