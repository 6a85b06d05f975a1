"""The graph started the way a ROS 2 user starts it: each node's console entry in its own OS process, in a
shuffled order with pauses between, nothing but ``--ros-args --params-file`` and the output paths, no
runner. The flow control alone must give the same recording and image as the in-process run; and Ctrl-C
or SIGTERM at any moment ends any node with exit code 0 and no traceback, the recorder's file readable."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import domain_id
from haps_model.jsonio import read_json
from mission_runs import NO_TILES, REDUCED_PARAMS, recorded_multilook_image

ENTRIES = {
    "recorder": ("haps_bringup", "recorder"),
    "ground_station": ("ground_station", "ground_station"),
    "planner": ("haps_planner", "planner"),
    "platform_sim": ("haps_sim", "platform_sim"),
}


def entry(name: str) -> str:
    from ament_index_python.packages import get_package_prefix

    package, executable = ENTRIES[name]
    return str(Path(get_package_prefix(package)) / "lib" / package / executable)


def start(name: str, out_dir: Path, params: Path, *more: Path) -> subprocess.Popen:
    """As a user types it: the packaged defaults, then the scenario's partial file(s) over them."""
    from haps_model.params import default_params_path

    args = [entry(name), "--ros-args", "--params-file", str(default_params_path()), "--params-file", str(params)]
    for path in more:
        args += ["--params-file", str(path)]
    if name == "recorder":
        args += ["-p", f"output_path:={out_dir / 'mission.mcap'}"]
    if name == "ground_station":
        args += ["-p", f"ground_station.output_dir:={out_dir}"]
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id()), PYTHONUNBUFFERED="1", MPLBACKEND="Agg")
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)  # the entry points default it to LOCALHOST themselves
    log = open(out_dir / f"{name}.log", "wb")  # noqa: SIM115 - the child owns it
    return subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def wait_for(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def interrupt(proc: subprocess.Popen, sig: signal.Signals = signal.SIGINT, timeout_s: float = 30.0) -> int:
    os.killpg(proc.pid, sig)
    return proc.wait(timeout=timeout_s)


def recorded_counts(mcap: Path) -> dict[str, int]:
    from haps_interfaces.mcap_reader import McapBagReader

    counts: dict[str, int] = {}
    for message in McapBagReader(mcap).messages(log_time_order=False):
        counts[message.topic] = counts.get(message.topic, 0) + 1
    return counts


@pytest.fixture(scope="module")
def by_hand(tmp_path_factory):
    """The four nodes started in a shuffled order (seed printed), the sim exits by itself, the rest on SIGINT."""
    out_dir = tmp_path_factory.mktemp("by_hand")
    seed = int(time.time())
    order = list(ENTRIES)
    random.Random(seed).shuffle(order)
    print(f"start order (seed {seed}): {order}")
    procs = {}
    try:
        for name in order:
            procs[name] = start(name, out_dir, REDUCED_PARAMS)
            time.sleep(random.Random(seed + len(procs)).uniform(0.0, 1.5))
        assert procs["platform_sim"].wait(timeout=240.0) == 0
        # the station's products: the CTSSAR ones last (after the mission's last echo block), on its own
        wait_for(lambda: (out_dir / "ctssar.json").exists(), 60.0, "ctssar.json")
        codes = {name: interrupt(procs[name]) for name in ("planner", "ground_station")}
        time.sleep(1.0)  # the station's last diagnostics reach the recorder
        codes["recorder"] = interrupt(procs["recorder"])
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    return out_dir, order, codes


def test_shuffled_start_gives_the_in_process_mission(by_hand, reduced_run):
    out_dir, order, codes = by_hand
    assert codes == {"planner": 0, "ground_station": 0, "recorder": 0}, order
    for name in ENTRIES:
        assert "Traceback" not in (out_dir / f"{name}.log").read_text(), name
    reference = reduced_run
    assert recorded_counts(out_dir / "mission.mcap") == recorded_counts(reference.mcap), order
    # the same data through the same code: the same final image (float32 as published)
    np.testing.assert_array_equal(
        recorded_multilook_image(out_dir / "mission.mcap"), recorded_multilook_image(reference.mcap)
    )
    live = read_json(out_dir / "quality.json")["imaging"]
    ref = read_json(reference.out_dir / "quality.json")["imaging"]
    assert live["subapertures_formed"] == ref["subapertures_formed"] == 36
    assert live["subapertures"] == ref["subapertures"] and live["combined"] == ref["combined"]
    # and the CTSSAR products: the same ring tiles, measured alike; the same flown coverage
    tiles, ref_tiles = (read_json(d / "ctssar.json") for d in (out_dir, reference.out_dir))
    assert [t["targets"] for t in tiles["tiles"]["tiles"]] == [t["targets"] for t in ref_tiles["tiles"]["tiles"]]
    assert tiles["tiles"]["tiles_passing"] == ref_tiles["tiles"]["tiles_formed"] > 0
    assert tiles["coverage"]["measured_km2"] == ref_tiles["coverage"]["measured_km2"]


def test_published_counts_equal_recorded_counts(by_hand):
    """Every node's exit line (what it published, per topic) against the recording."""
    from haps_interfaces.ledger import parse_log_line

    out_dir, _, _ = by_hand
    published: dict[str, int] = {}
    for name in ("planner", "ground_station", "platform_sim"):
        counts = parse_log_line((out_dir / f"{name}.log").read_text())
        assert counts is not None, name
        for topic, count in counts.items():
            published[topic] = published.get(topic, 0) + count
    assert published == recorded_counts(out_dir / "mission.mcap")


def test_ctrl_c_at_any_moment_exits_zero(tmp_path):
    """SIGINT to the planner mid-solve, SIGTERM to the station mid-sweep, SIGINT to the sim mid-flight and
    SIGTERM to the recorder: each exits 0 within seconds, without a traceback; the recording is complete."""
    from haps_interfaces.mcap_reader import McapBagReader

    # Ctrl-C mid-run: the CTSSAR products are not what this checks (tests/data/no_tiles.yaml keeps it quick)
    procs = {
        name: start(name, tmp_path, REDUCED_PARAMS, NO_TILES) for name in ("recorder", "ground_station", "planner")
    }
    try:
        wait_for(lambda: "planning (start-up)" in (tmp_path / "planner.log").read_text(), 30.0, "the first solve")
        assert interrupt(procs["planner"], timeout_s=5.0) == 0  # a solve in progress does not hold it up
        procs["planner"] = start("planner", tmp_path, REDUCED_PARAMS, NO_TILES)
        procs["platform_sim"] = start("platform_sim", tmp_path, REDUCED_PARAMS, NO_TILES)
        wait_for(
            lambda: "sub-aperture 3 formed" in (tmp_path / "ground_station.log").read_text(),
            120.0,
            "the fourth sub-aperture",
        )
        assert interrupt(procs["ground_station"], signal.SIGTERM) == 0
        assert interrupt(procs["platform_sim"], signal.SIGINT) == 0
        assert interrupt(procs["planner"], signal.SIGINT) == 0
        assert interrupt(procs["recorder"], signal.SIGTERM) == 0
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    for name in ENTRIES:
        assert "Traceback" not in (tmp_path / f"{name}.log").read_text(), name
    # the station wrote what it had; the recorder closed its file (a summary section, not a truncated read)
    quality = read_json(tmp_path / "quality.json")["imaging"]
    assert quality["subapertures_formed"] >= 4
    reader = McapBagReader(tmp_path / "mission.mcap")
    assert sum(1 for _ in reader.messages(log_time_order=False)) > 0 and not reader.report.truncated
