"""haps_model, the planner's and the ground station's cores are ROS-free: importing them loads no rclpy."""

import subprocess
import sys

import pytest

ROS_FREE = [
    "haps_model", "haps_model.params", "haps_model.atmosphere", "haps_model.geometry", "haps_model.radar",
    "haps_model.link", "haps_model.energy", "haps_model.schedule", "haps_model.transitions", "haps_model.schema",
    "haps_planner.algorithm1", "haps_planner.sca", "haps_planner.exact",
    "haps_sim.simulator", "haps_sim.flight", "haps_sim.downlink",
    "ground_station.pfa", "ground_station.backprojection", "ground_station.quality", "ground_station.c8_monitor",
]


@pytest.mark.parametrize("module", ROS_FREE)
def test_module_imports_no_rclpy(module):
    code = f"import sys, {module}; sys.exit(1 if 'rclpy' in sys.modules else 0)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"{module} pulls in rclpy (or failed to import): {proc.stderr[-500:]}"
