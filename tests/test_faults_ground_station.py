"""Fault: the ground station is killed and restarted mid-mission (tests/data/faults_ground_station.yaml)."""

from __future__ import annotations

import pytest
from faults_helpers import assert_nothing_lost, c8_statuses, decoded, run_scenario
from haps_model.jsonio import read_json

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return run_scenario("ground_station", tmp_path_factory.mktemp("faults"))


def test_restarted_station_resumes_with_the_latched_plan(run):
    record = run.summary["faults"]["ground_station_restart"]
    assert record["stop_time_s"] == 1000.0 and record["restart_time_s"] == 1600.0
    assert record["resumed_time_s"] == 1600.0  # sim time held until it was subscribed and had the plan
    assert record["image"]["subapertures_formed"] > 0  # it imaged the rest of the CSAR sweep
    statuses = c8_statuses(run.mcap)
    assert any(s["values"]["required_source"] == "plan" and float(s["values"]["stamp_s"]) > 1600.0 for s in statuses)


def test_missing_span_reported_in_c8_summary_and_summary_json(run):
    from haps_interfaces.echo_codec import msg_to_blocks
    from haps_interfaces.stamps import time_to_seconds
    from sensor_msgs.msg import PointCloud2

    record = run.summary["faults"]["ground_station_restart"]
    killed = record["killed_station"]
    first = record["restarted_station_first_block_seq"]
    assert record["restarted_station_missing_spans"][0] == [0, first - 1]
    never = record["blocks_never_processed_span"]
    assert never == [killed["last_block_seq"] + 1, first - 1]
    # The recorder saw every block: the never-processed ones were delivered (not lost on board), and the blocks
    # delivered well inside the down time (one 20 s step away from either end) are among them.
    seqs, seqs_while_down = set(), []
    for _, msg in decoded(run.mcap, "/downlink/echo", PointCloud2):
        seq = msg_to_blocks(msg)[1]
        seqs.add(seq)
        stamp = time_to_seconds(msg.header.stamp)
        if 1020.0 < stamp < 1580.0:
            seqs_while_down.append(seq)
    assert set(range(never[0], never[1] + 1)) <= seqs
    assert seqs_while_down and never[0] <= min(seqs_while_down) and max(seqs_while_down) <= never[1]
    quality = read_json(run.out_dir / "quality.json")
    assert quality["c8"]["missing_spans"][0] == [0, first - 1]
    assert run.summary["link"]["c8"]["missing_blocks"] == first


def test_no_recorded_message_lost(run):
    assert_nothing_lost(run.summary)
