"""Fault: the simulator's battery is smaller than the planner's E_Ini (tests/data/faults_battery.yaml)."""

from __future__ import annotations

import pytest
from faults_helpers import assert_nothing_lost, decoded, run_scenario

pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    return run_scenario("battery", tmp_path_factory.mktemp("faults"))


def test_brownout_reported_with_time_and_sweep(run):
    fault = run.summary["faults"]["sim_battery_wh"]
    assert fault["sim_battery_wh"] == 1200.0 and fault["planner_battery_wh"] == 1800.0
    brownout = run.summary["brownout"]
    assert brownout is not None and run.summary["completed"] is False
    assert brownout["phase"].startswith("sweep_") and brownout["time_s"] > 0
    assert f"t = {brownout['time_s']:.3f} s" in brownout["message"]
    # 600 Wh less than planned: the plan's battery at the brown-out instant was still above 600 Wh - 0 reserve,
    # so it happened before the end of the mission
    assert brownout["time_s"] < run.summary["faults"]["sim_battery_wh"]["sim_battery_wh"] * 3600.0


def test_battery_never_negative_and_dead_at_the_end(run):
    from sensor_msgs.msg import BatteryState

    fault = run.summary["faults"]["sim_battery_wh"]
    assert fault["battery_min_j"] >= 0.0
    states = [msg for _, msg in decoded(run.mcap, "/battery", BatteryState)]
    assert min(s.percentage for s in states) >= 0.0
    assert states[-1].power_supply_health == BatteryState.POWER_SUPPLY_HEALTH_DEAD


def test_outputs_written_and_mcap_complete(run):
    from haps_interfaces.mcap_reader import McapBagReader

    for name in ("summary.json", "plan.json", "params.yaml", "mission.mcap", "metadata.yaml"):
        assert (run.out_dir / name).exists(), name
    reader = McapBagReader(run.mcap)
    count = sum(1 for _ in reader.messages())
    assert not reader.report.truncated and count == sum(run.summary["messages"]["recorded"].values())
    assert_nothing_lost(run.summary)
