"""The package dependency picture, read from the code (ast over every .py file) and from each package.xml:

    haps_model <- haps_interfaces <- {haps_planner, haps_sim, ground_station} <- haps_bringup

with no other arrow between project packages, and every package.xml declaring (``<exec_depend>``) exactly the
project packages its code imports, and every ROS package it imports.
"""

from __future__ import annotations

import ast
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parent.parent / "ros_ws" / "src"
MIDDLE = {"haps_model", "haps_interfaces"}
ALLOWED = {
    "haps_model": set(),
    "haps_interfaces": {"haps_model"},
    "haps_planner": MIDDLE,
    "haps_sim": MIDDLE,
    "ground_station": MIDDLE,
    "haps_bringup": MIDDLE | {"haps_planner", "haps_sim", "ground_station"},
}
PACKAGES = sorted(p.parent.name for p in SRC.glob("*/package.xml"))
ROS_NAME = re.compile(r"^(rclpy|ament_index_python|\w+_(msgs|srvs|interfaces))$")


def imports(package: str) -> dict[str, list[str]]:
    """Top-level name -> ['file:line', ...] of every absolute import in the package, function-local ones too."""
    found: dict[str, list[str]] = {}
    root = SRC / package
    for path in sorted((root / package).rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for name in names:
                found.setdefault(name.split(".")[0], []).append(f"{path.relative_to(root)}:{node.lineno}")
    return found


def exec_depends(package: str) -> set[str]:
    tree = ET.parse(SRC / package / "package.xml")
    return {(e.text or "").strip() for e in tree.getroot().iter("exec_depend")}


def project_imports(package: str) -> dict[str, list[str]]:
    return {name: where for name, where in imports(package).items() if name in PACKAGES and name != package}


def test_the_picture_names_every_package():
    assert PACKAGES == sorted(ALLOWED)


def test_the_imports_are_read():
    """Guards the reader itself: known arrows are found, so an empty result below means no arrow."""
    assert "haps_model" in project_imports("haps_interfaces")
    assert {"haps_model", "haps_interfaces"} <= set(project_imports("ground_station"))
    assert "rclpy" in imports("haps_sim")


@pytest.mark.parametrize("package", PACKAGES)
def test_project_imports_follow_the_picture(package):
    wrong = {name: where for name, where in project_imports(package).items() if name not in ALLOWED[package]}
    assert not wrong, f"{package} may import only {sorted(ALLOWED[package])}; it imports {wrong}"


@pytest.mark.parametrize("package", PACKAGES)
def test_package_xml_declares_exactly_the_project_packages_imported(package):
    declared = exec_depends(package) & set(PACKAGES)
    assert declared == set(project_imports(package)), f"{package}/package.xml exec_depends {sorted(declared)}"


@pytest.mark.parametrize("package", PACKAGES)
def test_package_xml_declares_every_ros_package_imported(package):
    used = {name: where for name, where in imports(package).items() if ROS_NAME.match(name) and name not in PACKAGES}
    missing = {name: where for name, where in used.items() if name not in exec_depends(package)}
    assert not missing, f"{package}/package.xml lacks <exec_depend> for {missing}"


WIRE_TYPES = {
    "EchoBlock": "haps_model.echo_block",
    "Scene": "haps_model.scene",
    "scene_from_parameters": "haps_model.scene",
}


def test_wire_types_are_imported_from_haps_model():
    """No re-export path (haps_sim.echo, haps_interfaces.echo_codec) for the types that cross the wire."""
    root = SRC.parent.parent
    files = [*SRC.glob("*/*/**/*.py"), *(root / "tests").glob("*.py"), *(root / "benchmarks").glob("*.py")]
    wrong = []
    for path in files:
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.ImportFrom) and node.level == 0:
                wrong += [
                    f"{path.relative_to(root)}:{node.lineno} {node.module}.{alias.name}"
                    for alias in node.names
                    if alias.name in WIRE_TYPES and node.module != WIRE_TYPES[alias.name]
                ]
    assert len(files) > 50 and not wrong, wrong


def private_accesses(source: str) -> list[str]:
    """``obj._name`` of every attribute read or write on anything but ``self`` / ``cls`` (dunders allowed)."""
    found: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(source)):
        if not (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")):
            continue
        if isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
            continue
        found.append((node.lineno, f"{node.lineno}: {ast.unparse(node)}"))
    return [text for _, text in sorted(found)]


def test_the_private_access_reader_sees_it():
    assert private_accesses("sim._pub_echo.publish(m)\nself._ok = monitor._last_seq\n") == [
        "1: sim._pub_echo",
        "2: monitor._last_seq",
    ]


@pytest.mark.parametrize("package", PACKAGES)
def test_no_module_reaches_into_another_objects_private_state(package):
    """Orchestration through public APIs (issue 14): the runners, faults and nodes use what an object exposes
    (a property, a method), never its ``_private`` attributes nor rclpy's."""
    root = SRC / package
    wrong = {
        str(path.relative_to(root)): hits
        for path in sorted((root / package).rglob("*.py"))
        if (hits := private_accesses(path.read_text()))
    }
    assert not wrong, f"private attributes of other objects used: {wrong}"


def test_benchmarks_measure_through_public_api():
    """The benchmarks drive nodes and synthesisers the way users do (public methods), so a refactor of an
    object's internals cannot silently change what a benchmark measures."""
    root = Path(__file__).resolve().parents[1] / "benchmarks"
    wrong = {path.name: hits for path in sorted(root.glob("*.py")) if (hits := private_accesses(path.read_text()))}
    assert not wrong, f"private attributes of other objects used: {wrong}"
