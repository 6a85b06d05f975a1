"""Replay reproduces the image: the reduced mission's recording (tests/mission_runs.py) replayed into a
fresh ground station in a fresh context, and reprocessed offline, gives the live image and metrics."""

from __future__ import annotations

import time

import numpy as np
import pytest
from conftest import domain_id
from haps_model.jsonio import read_json
from mission_runs import REPLAYED_TOPICS


@pytest.fixture(scope="module")
def live_quality(reduced_run) -> dict:
    return read_json(reduced_run.out_dir / "quality.json")["imaging"]


#: what the replays here leave out: the coherent full-circle image, half the imaging work, which no test here
#: compares (the multi-look and the metrics are; tests/test_coherent.py and test_mission_integration.py check it)
NO_COHERENT = ["-p", "ground_station.coherent_image:=false"]


@pytest.fixture(scope="module")
def replayed(reduced_run):
    """Replay plan, link telemetry, echoes and /clock in lockstep into a new GroundStationNode that reads
    the run's params.yaml (without the coherent image, NO_COHERENT); returns (node's result, whether the
    end-of-sweep trigger fired by itself)."""
    import rclpy
    from ground_station.ground_station_node import GroundStationNode
    from haps_bringup.replay import Replayer
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    context = Context()
    rclpy.init(
        context=context,
        domain_id=domain_id(),
        args=["replay-test", "--ros-args", "--params-file", str(reduced_run.params_file), *NO_COHERENT],
    )
    executor = SingleThreadedExecutor(context=context)
    nodes = []
    try:
        station = GroundStationNode(context=context)
        replayer = Replayer(
            str(reduced_run.mcap), topics=REPLAYED_TOPICS, lockstep=True, startup_delay_s=0.5, context=context
        )
        nodes = [station, replayer]
        for node in nodes:
            executor.add_node(node)
        replayer.start()
        deadline = time.monotonic() + 120.0
        while not replayer.done and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert replayer.done and replayer.error is None
        end = time.monotonic() + 0.5
        while time.monotonic() < end:  # the last messages reach the station
            executor.spin_once(timeout_sec=0.02)
        station.wait_idle()  # the station's worker forms what the trigger queued; nobody calls finalize first
        fired = station.result is not None
        return station.finalize(), fired, station.blocks_received, len(replayer.published)
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown(context=context)


def assert_same_metrics(quality: dict, live: dict) -> None:
    """Every sub-aperture's per-target metrics and the combined ones agree with the live run's (1e-6)."""
    assert quality["subapertures_formed"] == live["subapertures_formed"]
    assert quality["subapertures_passing"] == live["subapertures_passing"]
    for ours, theirs in zip(quality["subapertures"], live["subapertures"], strict=True):
        for a, b in zip(ours["targets"], theirs["targets"], strict=True):
            for key in (
                "error_range_cells",
                "error_cross_cells",
                "width_range_m",
                "width_cross_m",
                "pslr_range_db",
                "pslr_cross_db",
                "islr_range_db",
                "islr_cross_db",
                "peak_db",
            ):
                assert a[key] == pytest.approx(b[key], rel=1e-6, abs=1e-9), (ours["index"], a["index"], key)
    for a, b in zip(quality["combined"]["targets"], live["combined"]["targets"], strict=True):
        for key in ("error_east_m", "error_north_m", "width_east_m", "width_north_m", "peak_db"):
            assert a[key] == pytest.approx(b[key], rel=1e-6, abs=1e-9), (a["index"], key)


def assert_same_image(image: np.ndarray, live: np.ndarray) -> None:
    """Identical up to the float32 of the published image: 1e-6 of the image's peak."""
    ours = np.asarray(image, dtype="<f4")
    assert ours.shape == live.shape
    assert np.max(np.abs(ours.astype(float) - live)) <= 1e-6 * float(np.max(live))


def test_replay_delivers_every_message_in_order(reduced_run, replayed):
    result, _fired, blocks, sent = replayed
    recorded = reduced_run.summary["messages"]["recorded"]
    assert blocks == recorded["/downlink/echo"] == reduced_run.summary["messages"]["published"]["echo"]
    assert sent == sum(recorded[t] for t in [*REPLAYED_TOPICS, "/clock"])
    assert result.c8["missing_blocks"] == 0 and result.c8["out_of_order_blocks"] == 0
    assert result.rejected_blocks == 0


def test_replay_ends_the_sweep_by_itself(replayed):
    """No echo follows the CSAR sweep; the telemetry after it plus the block count must end it."""
    _result, fired, _blocks, _sent = replayed
    assert fired


def test_replayed_image_and_metrics_match_the_live_run(replayed, reduced_live_image, live_quality, reduced_run):
    result, *_ = replayed
    assert_same_image(result.combined_image, reduced_live_image)
    assert_same_metrics(result.quality, live_quality)
    live_c8 = reduced_run.summary["link"]["c8"]
    assert result.c8["violations"] == live_c8["violations"] == 0
    assert result.c8["min_margin_fraction"] == pytest.approx(live_c8["min_margin_fraction"], rel=1e-12)


def test_offline_reprocessing_matches_the_live_run(reduced_run, reduced_live_image, live_quality):
    """The run's params.yaml less the coherent image (as NO_COHERENT)."""
    from dataclasses import replace

    from ground_station.config import config_from_parameters, default_node_parameters
    from ground_station.offline import form_image_from_mcap
    from haps_model.params import load_params

    config = config_from_parameters(default_node_parameters(str(reduced_run.params_file)))
    assert config.imaging.coherent_image  # the live run formed it
    config = replace(config, imaging=replace(config.imaging, coherent_image=False))
    result = form_image_from_mcap(
        reduced_run.mcap, load_params(reduced_run.params_file), params_file=str(reduced_run.params_file), config=config
    )
    assert_same_image(result.combined_image, reduced_live_image)
    assert_same_metrics(result.quality, live_quality)
    assert result.c8["blocks_received"] == reduced_run.summary["messages"]["published"]["echo"]
    # the CTSSAR products from the recording: the same ring tiles, measured alike, and the same flown coverage
    live = read_json(reduced_run.out_dir / "ctssar.json")
    assert result.ctssar is not None
    assert [t["targets"] for t in result.ctssar["tiles"]["tiles"]] == [t["targets"] for t in live["tiles"]["tiles"]]
    assert result.ctssar["coverage"]["measured_km2"] == live["coverage"]["measured_km2"]
    assert [s["streamed_c8_holds"] for s in result.c8["per_sweep"]] == [True, True, True]
