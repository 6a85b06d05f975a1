""".ci/run stops on a lint, format or type error before the tests: the script itself run on a tiny tree with
the project's ruff and mypy configuration (bootstrap and test script replaced by stubs), once clean and once
with each kind of defect."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("haps_model", "haps_interfaces", "haps_planner", "haps_sim", "ground_station", "haps_bringup")
CLEAN = "def twice(x: int) -> int:\n    return 2 * x\n"
DEFECTS = {
    "format": ("def twice(x: int) -> int:\n    return 2*x\n", "CI: ruff format"),
    "type": ('def twice(x: int) -> int:\n    return "2" * x\n', "CI: mypy found type errors"),
    "lint": ("import os\n\n\n" + CLEAN, "CI: ruff check found problems"),
}


def _tree(root: Path, module_text: str) -> Path:
    """A checkout with .ci/run, the project's mypy.ini and ruff.toml, six packages and stub scripts."""
    (root / ".ci").mkdir(parents=True)
    shutil.copy(ROOT / ".ci" / "run", root / ".ci" / "run")
    for name in ("mypy.ini", "ruff.toml"):
        shutil.copy(ROOT / name, root / name)
    for package in PACKAGES:
        (root / "ros_ws" / "src" / package / package).mkdir(parents=True)
        (root / "ros_ws" / "src" / package / package / "__init__.py").write_text("")
    (root / "ros_ws/src/haps_model/haps_model/probe.py").write_text(module_text)
    for folder in ("tests", "benchmarks", "scripts"):
        (root / folder).mkdir(exist_ok=True)
    (root / "scripts" / "bootstrap.sh").write_text("true\n")  # the real one builds the workspace
    (root / "scripts" / "test.sh").write_text('echo "pytest would run"\n')
    return root


def _ci(root: Path) -> subprocess.CompletedProcess:
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    env["MYPY_CACHE_DIR"] = str(root / ".mypy_cache")
    return subprocess.run(["bash", str(root / ".ci" / "run")], capture_output=True, text=True, env=env, timeout=240)


def test_a_clean_tree_reaches_the_tests(tmp_path):
    result = _ci(_tree(tmp_path, CLEAN))
    assert result.returncode == 0, result.stdout + result.stderr
    assert "pytest would run" in result.stdout


@pytest.mark.parametrize("defect", sorted(DEFECTS))
def test_a_defect_stops_ci_before_the_tests(tmp_path, defect):
    text, reason = DEFECTS[defect]
    result = _ci(_tree(tmp_path, text))
    assert result.returncode == 1, result.stdout + result.stderr
    assert reason in result.stderr
    assert "pytest would run" not in result.stdout
