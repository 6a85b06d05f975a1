"""Entry points: after ``. scripts/bootstrap.sh`` the user commands are on PATH, the bootstrap refuses a shell
that is not bash, and every entry point keeps DDS discovery on loopback unless the user chose otherwise.

The discovery checks run each console script for real, in a subprocess whose environment lacks
ROS_AUTOMATIC_DISCOVERY_RANGE, with ``rclpy.context.Context.init`` (what ``rclpy.init`` calls to create the
DDS context) replaced by a probe that records the variable and stops the program there."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
INSTALL = ROOT / "ros_ws" / "install"
COMMANDS = {"haps-plan": "haps_planner", "haps-mission": "haps_bringup", "haps-replay": "haps_bringup"}
NODE_ENTRIES = [
    ("haps_bringup", "recorder"),
    ("haps_planner", "planner"),
    ("ground_station", "ground_station"),
    ("haps_sim", "platform_sim"),
]
RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"

#: Runs a console script (a path) or a module (-m NAME) with the given arguments; prints what it saw as JSON:
#: the discovery range when the DDS context was about to be created, and at the end.
PROBE = r"""
import json, os, runpy, sys
import rclpy.context

seen = {}


class Stop(BaseException):
    pass


def probe_init(self, *args, **kwargs):
    seen["at_init"] = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "<unset>")
    raise Stop  # no DDS participant is ever created


rclpy.context.Context.init = probe_init
target, *argv = sys.argv[1:]
try:
    if target == "-m":
        sys.argv = [argv[0], *argv[1:]]
        runpy.run_module(argv[0], run_name="__main__", alter_sys=True)
    else:
        sys.argv = [target, *argv]
        runpy.run_path(target, run_name="__main__")
except (Stop, SystemExit, KeyboardInterrupt):
    pass
seen["at_exit"] = os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "<unset>")
print("PROBE " + json.dumps(seen))
"""


def bash(script: str, env: dict[str, str] | None = None, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["bash", "-c", script],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=cwd,
        env=env if env is not None else dict(os.environ),
    )


# ------------------------------------------------------------------------------------------- PATH


def test_bootstrap_puts_the_three_commands_on_path():
    proc = bash(". scripts/bootstrap.sh && command -v haps-plan haps-mission haps-replay")
    assert proc.returncode == 0, proc.stderr
    found = proc.stdout.split()
    assert found == [str(INSTALL / "bin" / name) for name in COMMANDS]
    for name, package in COMMANDS.items():
        assert Path(found[list(COMMANDS).index(name)]).resolve() == (INSTALL / "lib" / package / name).resolve()
    # only those: the node executables' names (planner, recorder, ...) are too generic for PATH
    assert sorted(p.name for p in (INSTALL / "bin").iterdir()) == sorted(COMMANDS)


def test_a_missing_link_comes_back_without_a_rebuild_and_runs():
    link = INSTALL / "bin" / "haps-replay"
    link.unlink(missing_ok=True)
    proc = bash(". scripts/bootstrap.sh && . scripts/bootstrap.sh && haps-replay --help && haps-plan --help")
    assert proc.returncode == 0, proc.stderr
    assert "building the workspace" not in proc.stderr
    assert link.is_symlink() and link.resolve() == (INSTALL / "lib" / "haps_bringup" / "haps-replay").resolve()
    assert "usage: haps-replay" in proc.stdout and "usage: haps-plan" in proc.stdout


def test_bootstrap_keeps_a_users_discovery_range():
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    proc = bash(f'. scripts/bootstrap.sh && echo "range=${RANGE}"', env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[-1] == "range=SUBNET"
    env.pop(RANGE)
    proc = bash(f'. scripts/bootstrap.sh && echo "range=${RANGE}"', env=env)
    assert proc.stdout.split()[-1] == "range=LOCALHOST"


@pytest.mark.skipif(shutil.which("dash") is None, reason="needs dash, a POSIX shell that is not bash")
def test_sourcing_from_a_posix_shell_fails_in_one_line_and_creates_nothing():
    before = sorted(os.listdir("/"))
    proc = subprocess.run(
        ["dash", "-c", f". {ROOT}/scripts/bootstrap.sh && echo sourced"],
        capture_output=True,
        text=True,
        timeout=60,
        cwd="/",
    )
    assert proc.returncode != 0
    assert "sourced" not in proc.stdout
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "needs bash" in lines[0], proc.stderr
    assert sorted(os.listdir("/")) == before
    assert not Path("/.venv").exists()


# ------------------------------------------------------------------------------------ discovery range


def probe(target: list[str], range_value: str | None) -> subprocess.Popen:
    env = {k: v for k, v in os.environ.items() if k != RANGE}
    if range_value is not None:
        env[RANGE] = range_value
    return subprocess.Popen(
        [sys.executable, "-c", PROBE, *target],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        cwd=ROOT,
    )


def probe_results(targets: dict[str, list[str]], range_value: str | None) -> dict[str, dict[str, str]]:
    """Run every target at once (imports dominate; two cores); {name: what the probe saw}."""
    procs = {name: probe(target, range_value) for name, target in targets.items()}
    seen = {}
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=120)
        lines = [line for line in out.splitlines() if line.startswith("PROBE ")]
        assert lines, (name, out[-2000:], err[-2000:])
        seen[name] = json.loads(lines[-1].removeprefix("PROBE "))
    return seen


NODE_TARGETS = {exe: [str(INSTALL / "lib" / package / exe)] for package, exe in NODE_ENTRIES}
#: Entry points that stop before creating a context (--help), or read a file only: the range at exit.
TOOL_TARGETS = {
    "haps-plan": [str(INSTALL / "lib" / "haps_planner" / "haps-plan"), "--help"],
    "haps-mission": [str(INSTALL / "lib" / "haps_bringup" / "haps-mission"), "--help"],
    "ground_station.offline": ["-m", "ground_station.offline", "--help"],
}
#: haps-replay creates its context after parsing: the probe stops it there (the file is never opened).
REPLAY_TARGET = {"haps-replay": [str(INSTALL / "lib" / "haps_bringup" / "haps-replay"), "no-such.mcap"]}


@pytest.mark.parametrize("range_value, expected", [(None, "LOCALHOST"), ("SUBNET", "SUBNET")])
def test_entry_points_default_the_discovery_range_to_localhost(range_value, expected):
    """Unset: every entry point has LOCALHOST when it creates its DDS context (nodes, haps-replay) or by
    the time it exits (--help). A user's SUBNET is kept."""
    seen = probe_results({**NODE_TARGETS, **TOOL_TARGETS, **REPLAY_TARGET}, range_value)
    moment = {name: "at_init" for name in [*NODE_TARGETS, *REPLAY_TARGET]} | {name: "at_exit" for name in TOOL_TARGETS}
    wrong = {name: seen[name] for name, key in moment.items() if seen[name].get(key) != expected}
    assert not wrong, f"expected {expected}: {wrong}"
