"""Fault: the recorder dies mid-mission (writer abandoned unclosed, as after SIGKILL; the SIGKILL of a real
recorder process is tests/test_mcap_ros.py::test_sigkill_keeps_every_complete_chunk)."""

from __future__ import annotations

import warnings

import pytest
from faults_helpers import run_scenario

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return run_scenario("recorder", tmp_path_factory.mktemp("faults"), keep_mission=True)


def test_mcap_reads_back_every_complete_chunk(run):
    from haps_interfaces.mcap_reader import McapBagReader, TruncatedMcapWarning

    watch = run.mission.faults.faults["recorder_kill_time_s"].watch
    record = run.summary["faults"]["recorder_kill"]
    # at the first step boundary at or after 5000 s (20 s steps in tests/data/faults_small.yaml; after a transfer,
    # which lasts its exact length / speed, the boundaries are no longer whole multiples of the step)
    assert 5000.0 <= record["time_s"] < 5000.0 + 20.0 and record["messages_in_complete_chunks"] == watch.on_disk
    assert 0 < watch.on_disk <= len(watch.log)
    reader = McapBagReader(run.mcap)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        read = [(m.topic, m.log_time_ns) for m in reader.messages(log_time_order=False)]
    assert reader.report.truncated and any(issubclass(w.category, TruncatedMcapWarning) for w in caught)
    # Exactly the messages written before the last complete chunk, in the order they were written.
    assert read == watch.log[: watch.on_disk]
    assert record["messages_lost_in_open_chunk"] == len(watch.log) - watch.on_disk


def test_mission_completes_and_outputs_are_written(run):
    assert run.summary["completed"] is True
    assert (
        run.summary["messages"]["recorded"]
        and sum(run.summary["messages"]["recorded"].values())
        == run.summary["faults"]["recorder_kill"]["messages_in_complete_chunks"]
    )
    for name in ("summary.json", "plan.json", "quality.json"):
        assert (run.out_dir / name).exists(), name
