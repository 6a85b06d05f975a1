"""The cores are ROS-free: importing them loads no rclpy (README "Packages", column "rclpy?").

The cores are discovered, not listed: every module of haps_model, haps_interfaces, haps_planner, haps_sim and
ground_station except those in ``ROS_BY_NATURE``, so a new module is checked without touching this file.
haps_bringup is left out as a whole: it composes and records the graph, rclpy is what it is for.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parent.parent / "ros_ws" / "src"
CHECKED_PACKAGES = ("haps_model", "haps_interfaces", "haps_planner", "haps_sim", "ground_station")

#: The modules that need rclpy by nature, and why; everything else of CHECKED_PACKAGES must import without it.
ROS_BY_NATURE = {
    "haps_interfaces.flow": "FlowAcknowledger / FlowGate run inside nodes: rclpy Node, Clock and QoS at module level",
    "haps_interfaces.parameters": "declares a node's parameters with rclpy ParameterDescriptors",
    "haps_planner.planner_node": "the planner node",
    "haps_sim.platform_sim_node": "the platform_sim node",
    "ground_station.ground_station_node": "the ground_station node",
    "ground_station.offline": "decodes the CDR payloads of a recording with rclpy.serialization",
}

# Imports the given modules in order and prints the index of the first after which rclpy is loaded.
CHILD = """
import importlib, sys
for index, name in enumerate(sys.argv[1:]):
    importlib.import_module(name)
    if "rclpy" in sys.modules:
        print(index)
        break
"""


def package_modules(package: str) -> list[str]:
    """Dotted names of every module of ``package`` (its __init__ as the package name), sorted."""
    root = SRC / package
    names = []
    for path in sorted((root / package).rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        names.append(".".join(parts[:-1] if parts[-1] == "__init__" else parts))
    return names


def core_modules() -> list[str]:
    return [m for p in CHECKED_PACKAGES for m in package_modules(p) if m not in ROS_BY_NATURE]


def modules_loading_rclpy(modules: list[str]) -> list[str]:
    """Those of ``modules`` whose import loads rclpy; one fresh interpreter, restarted after each offender
    (once rclpy is in sys.modules the next imports would prove nothing)."""
    offenders, rest = [], list(modules)
    while rest:
        proc = subprocess.run([sys.executable, "-c", CHILD, *rest], capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, f"importing {rest} failed: {proc.stderr[-2000:]}"
        if not proc.stdout.strip():
            break
        index = int(proc.stdout)
        offenders.append(rest[index])
        rest = rest[index + 1 :]
    return offenders


def test_discovery_sees_the_cores_and_the_exceptions_exist():
    cores = core_modules()
    for module in (
        "haps_model.params",
        "haps_model.scene",
        "haps_model.echo_block",
        "haps_interfaces.topics",
        "haps_interfaces.echo_codec",
        "haps_planner.sca",
        "haps_sim.echo",
        "ground_station.station",
    ):
        assert module in cores
    every = {m for p in CHECKED_PACKAGES for m in package_modules(p)}
    assert set(ROS_BY_NATURE) <= every, f"stale exceptions: {sorted(set(ROS_BY_NATURE) - every)}"


def test_cores_import_without_rclpy():
    cores = core_modules()
    offenders = modules_loading_rclpy(cores)
    assert not offenders, f"these core modules load rclpy on import: {offenders} (checked {len(cores)} modules)"


@pytest.mark.parametrize("module", sorted(ROS_BY_NATURE))
def test_exceptions_really_need_rclpy(module):
    """An exception that no longer loads rclpy belongs with the cores: drop it from ROS_BY_NATURE."""
    assert modules_loading_rclpy([module]) == [module], f"{module} imports without rclpy now"
