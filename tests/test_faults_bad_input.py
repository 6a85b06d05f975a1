"""Bad input: what a user sees from the CLIs and the nodes (docs/faults.md, bad-input table)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import domain_id
from haps_model.params import ParameterError

ROOT = Path(__file__).resolve().parent.parent


def _yaml(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    return path


FAULTS = "mission:\n  ros__parameters:\n    faults:\n"


@pytest.mark.parametrize(
    "text, expected",
    [
        (
            FAULTS + "      downlink_outage: {start_slot: 2, num_slots: -1}\n",
            "faults.downlink_outage.num_slots: must be >= 0, got -1",
        ),
        (FAULTS + "      link_outage: {start_slot: 2}\n", "faults.link_outage.start_slot: unknown parameter (value 2)"),
        (FAULTS + "      bad_echo: {time_s: 5.0, broken: 1}\n", "faults.bad_echo.broken: unknown parameter (value 1)"),
        (
            FAULTS + "      ground_station_restart: {stop_time_s: 900.0, restart_time_s: 800.0}\n",
            "faults.ground_station_restart.restart_time_s: must be after stop_time_s = 900.0 s, got 800.0",
        ),
        (
            FAULTS + "      base_station_move: {time_s: 10.0, position_m: [1.0, 2.0]}\n",
            "faults.base_station_move.position_m: expected a list of 3 finite numbers, got [1.0, 2.0]",
        ),
        (
            FAULTS + "      downlink_outage: {start_slot: 0, num_slots: 3}\n",
            "faults.downlink_outage.start_slot: must be >= 1",
        ),
    ],
)
def test_faults_section_errors_name_key_and_value(tmp_path, text, expected):
    from haps_bringup.faults import faults_from_document
    from haps_model.params import load_document

    with pytest.raises(ParameterError) as err:
        faults_from_document(load_document(_yaml(tmp_path, text)))
    assert expected in str(err.value)


@pytest.mark.parametrize(
    "text, expected",
    [
        ("/**:\n  ros__parameters:\n    model:\n      mission: {num_sweeps: 3\n", "YAML syntax error"),
        (
            "/**:\n  ros__parameters:\n    model:\n      platform: {mass_kgs: 75.0}\n",
            "model.platform.mass_kgs: unknown parameter (value 75.0)",
        ),
        (
            "/**:\n  ros__parameters:\n    model:\n      platform: {mass_kg: -3.0}\n",
            "model.platform.mass_kg: must be positive, got -3.0",
        ),
        (
            "/**:\n  ros__parameters:\n    model:\n      radar: {look_angle_deg: 95.0}\n",
            "model.radar.look_angle_deg: must be in (0, 90), got 95.0",
        ),
        ("/**:\n  ros__parameters:\n    model:\n      mission: {altitude_max_m: 40000.0}\n", "altitude_max_m"),
        (FAULTS + "      sim_battery_wh: -5.0\n", "faults.sim_battery_wh: must be >= 0, got -5.0"),
        (
            "/**:\n  ros__parameters:\n    scene: {target_rcs_m: [1.0]}\n",
            "scene.target_rcs_m: unknown parameter (value [1.0])",
        ),
        (
            "ground_station:\n  ros__parameters:\n    scene: {scene_diameter_m: -1.0}\n",
            "scene.scene_diameter_m: must be positive, got -1.0",
        ),
    ],
)
def test_haps_mission_exit_code_2_and_stderr_names_the_bad_value(tmp_path, capsys, text, expected):
    from haps_bringup.mission import main

    code = main(["--params", str(_yaml(tmp_path, text)), "--out", str(tmp_path / "run"), "--quiet", "--no-record"])
    assert code == 2
    assert expected in capsys.readouterr().err


def test_haps_plan_exit_codes(tmp_path, capsys):
    from haps_planner.cli import main

    bad = _yaml(tmp_path, "/**:\n  ros__parameters:\n    model:\n      link: {bandwidth_hz: 0.0}\n")
    assert main(["--params", str(bad), "--out", str(tmp_path / "p1")]) == 2
    assert "model.link.bandwidth_hz: must be positive, got 0.0" in capsys.readouterr().err
    small = _yaml(tmp_path, "/**:\n  ros__parameters:\n    model:\n      energy: {battery_initial_wh: 100.0}\n")
    assert main(["--params", str(small), "--out", str(tmp_path / "p2"), "--no-figures"]) == 1
    err = capsys.readouterr().err
    assert "haps-plan: infeasible: C14: battery_initial_wh=100 too small" in err


def test_haps_mission_infeasible_energy_names_c14(tmp_path, capsys):
    from haps_bringup.mission import main

    small = _yaml(tmp_path, "/**:\n  ros__parameters:\n    model:\n      energy: {battery_initial_wh: 100.0}\n")
    code = main(["--params", str(small), "--out", str(tmp_path / "run"), "--quiet", "--no-record", "--timeout", "120"])
    assert code == 1
    assert "haps-mission: mission failed: planner: C14: battery_initial_wh=100 too small" in capsys.readouterr().err


def test_haps_replay_on_a_foreign_file_fails_naming_it(tmp_path):
    foreign = tmp_path / "notes.mcap"
    foreign.write_bytes(b"PK\x03\x04 this is a zip file")
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = subprocess.run(
        [sys.executable, "-m", "haps_bringup.replay", str(foreign), "--delay", "0"],
        capture_output=True,
        text=True,
        timeout=60,
        env=env,
        cwd=ROOT,
    )
    assert proc.returncode == 2
    assert f"haps-replay: {foreign}: not an MCAP file (starts with b'PK\\x03\\x04 thi'" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_offline_imaging_of_a_foreign_file_names_the_file(tmp_path):
    from ground_station.offline import form_image_from_mcap
    from haps_interfaces.mcap_reader import McapFormatError

    foreign = tmp_path / "foreign.mcap"
    foreign.write_text("not a recording")
    with pytest.raises(McapFormatError, match=f"{foreign}: not an MCAP file"):
        form_image_from_mcap(foreign)


def test_offline_imaging_of_a_truncated_recording_reads_to_the_last_chunk(tmp_path):
    from ground_station.offline import form_image_from_mcap
    from haps_interfaces.mcap_reader import TruncatedMcapWarning

    truncated = tmp_path / "truncated.mcap"
    truncated.write_bytes(b"\x89MCAP0\r\n\x01\x02")  # the magic, then half a record
    with pytest.warns(TruncatedMcapWarning, match="truncated"):
        result = form_image_from_mcap(truncated)
    assert result.c8["blocks_received"] == 0


@pytest.mark.parametrize(
    "package, executable",
    [
        ("haps_sim", "platform_sim"),
        ("haps_planner", "planner"),
        ("ground_station", "ground_station"),
        ("haps_bringup", "recorder"),
    ],
)
def test_a_node_started_by_hand_refuses_a_misspelt_key(tmp_path, package, executable):
    """rcl ignores a params-file entry no node declares; started on its own (ros2 run), each node checks its
    params files first: exit 2, one line naming the file, the key and the value, before touching DDS."""
    from ament_index_python.packages import get_package_prefix

    bad = _yaml(tmp_path, "/**:\n  ros__parameters:\n    scene: {target_rcs_m: [1.0]}\n")
    entry = Path(get_package_prefix(package)) / "lib" / package / executable
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    done = subprocess.run(
        [str(entry), "--ros-args", "--params-file", str(bad)], capture_output=True, text=True, timeout=60, env=env
    )
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip() == f"{executable}: {bad}: scene.target_rcs_m: unknown parameter (value [1.0])"
