"""Fault: malformed and oversized blocks on /downlink/echo (tests/data/faults_bad_echo.yaml)."""

from __future__ import annotations

import pytest
from faults_helpers import assert_nothing_lost, run_scenario

pytestmark = pytest.mark.ros


def test_bad_blocks_rejected_logged_counted_and_mission_completes(tmp_path, capfd):
    run = run_scenario("bad_echo", tmp_path)
    err = capfd.readouterr().err
    assert run.summary["completed"] is True
    rejected = run.summary["echo_rejected"]
    assert rejected["count"] == 3 and run.summary["faults"]["bad_echo"]["rejected_by_station"] == 3
    assert sum("fields ['x', 'y', 'z'] are not" in r for r in rejected["reasons"]) == 2
    assert sum("message of 1048577 bytes exceeds the limit of 1048576 bytes" in r for r in rejected["reasons"]) == 1
    # through the ROS logger (node prefix), throttled: the first of a burst is logged, the count is in quality
    assert "[ground_station]: downlink/echo block rejected (1 so far): fields ['x', 'y', 'z'] are not" in err
    # the injected blocks were published, recorded, and nothing else was lost
    assert run.summary["messages"]["recorded"]["/downlink/echo"] == 3
    assert_nothing_lost(run.summary)
