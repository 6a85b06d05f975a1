"""Streaming sub-aperture formation (ImageFormer), gaps, combination; offline reprocessing of an MCAP."""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from ground_station import quality
from ground_station.config import config_from_parameters, default_node_parameters, default_scene
from ground_station.imaging import ImageFormer, ImagingConfig
from ground_station.offline import form_image_from_mcap
from haps_interfaces import topics
from haps_interfaces.echo_codec import block_to_msg
from haps_model.scene import scene_from_parameters
from haps_sim.echo import EchoSynthesizer
from haps_sim.synthetic import Circle, arc_blocks
from mcap.writer import Writer
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

CONFIG = ImagingConfig(image_size_px=512, pixel_spacing_m=0.35)


@pytest.fixture(scope="module")
def scene():
    return scene_from_parameters(default_scene())


@pytest.fixture(scope="module")
def blocks(model_params, scene):
    """Blocks over azimuth 8..32 deg (sub-apertures 10-20 and 20-30 deg complete, the ends partial)."""
    circle = Circle.csar(model_params, 22000.0, 2600.0)
    syn = EchoSynthesizer(model_params.radar, scene, seed=2)
    return arc_blocks(syn, circle, 8.0, 24.0, 3.0, pulses_per_block=64, noise=True)


def test_subapertures_formed_as_data_arrives_with_a_gap(model_params, scene, blocks):
    former = ImageFormer(model_params.radar, scene, CONFIG)
    formed_after = []
    dropped = 9  # a block inside sub-aperture 1 (10-20 deg) is lost on the link
    for k, block in enumerate(blocks):
        if k == dropped:
            continue
        for result in former.ingest(block):
            formed_after.append((result.index, k))
    # sub-aperture 1 is formed as soon as pulses past 20 deg plus the guard are in, before the stream ends
    assert formed_after and formed_after[0][0] == 1 and formed_after[0][1] < len(blocks) - 1
    former.flush()
    indices = [r.index for r in former.results]
    assert indices == [1, 2]
    first = former.results[0]
    assert first.missing_pulses == blocks[dropped].num_pulses
    assert former.results[1].missing_pulses == 0
    assert {s["index"] for s in former.skipped} == {0, 3}  # partial arcs at both ends
    assert former.results[0].image is None and former.results[1].image is not None  # one complex image kept
    # the complete sub-aperture meets the thresholds; the one with a gap still puts every peak in place
    assert quality.all_pass(former.results[1].targets)
    assert all(t.checks["position"] for t in first.targets)
    report = former.report()
    assert report["subapertures_formed"] == 2
    combined = report["combined"]
    for row in combined["targets"]:
        assert math.hypot(row["error_east_m"], row["error_north_m"]) < 0.1 * combined["theory_width_north_m"] + 0.1
        assert row["width_east_m"] == pytest.approx(combined["theory_width_east_m"], rel=0.1)


def test_layout_change_is_rejected(model_params, scene, blocks):
    former = ImageFormer(model_params.radar, scene, CONFIG)
    former.ingest(blocks[0])
    odd = blocks[1].__class__(
        blocks[1].t_s,
        blocks[1].apc_m,
        blocks[1].range_start_m,
        blocks[1].sample_rate_hz,
        blocks[1].presum + 1,
        blocks[1].iq,
    )
    with pytest.raises(ValueError, match="layout"):
        former.ingest(odd)


def test_offline_image_from_mcap(tmp_path, model_params, scene, blocks):
    path = tmp_path / "echo.mcap"
    with open(path, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="ros2", library="test")
        schemas = {
            name: writer.register_schema(name=name, encoding="ros2msg", data=b"")
            for name in ("sensor_msgs/msg/PointCloud2", "sensor_msgs/msg/JointState")
        }
        echo_topic, state_topic = topics.absolute(topics.DOWNLINK_ECHO), topics.absolute(topics.DOWNLINK_STATE)
        echo = writer.register_channel(echo_topic, "cdr", schemas["sensor_msgs/msg/PointCloud2"])
        state = writer.register_channel(state_topic, "cdr", schemas["sensor_msgs/msg/JointState"])
        for seq, block in enumerate(blocks):
            stamp_s = float(block.t_s[-1]) + 0.5
            ns = int(stamp_s * 1e9)
            msg = block_to_msg(block, seq, 1.0e6, Time(sec=int(stamp_s), nanosec=ns % 1_000_000_000))
            writer.add_message(echo, log_time=ns, publish_time=ns, data=serialize_message(msg))
            js = JointState(
                name=["slot", "capacity_bps", "required_bps", "buffer_bits", "dropped_blocks"],
                position=[1.0, 4.0e7, 3.1e7, 0.0, 0.0],
            )
            js.header.stamp = msg.header.stamp
            writer.add_message(state, log_time=ns + 1, publish_time=ns + 1, data=serialize_message(js))
        writer.add_message(echo, log_time=10**19, publish_time=10**19, data=b"\x00\x01\x00\x00garbage")
        writer.finish()
    values = default_node_parameters()
    values.update(image_size_px=512, pixel_spacing_m=0.35, output_dir=str(tmp_path / "out"))
    result = form_image_from_mcap(path, model_params, scene, config_from_parameters(values))
    assert result.quality["subapertures_formed"] == 2
    assert result.c8["blocks_received"] == len(blocks) and result.c8["violations"] == 0
    assert result.rejected_blocks == 1 and "undecodable" in result.rejections[0]
    assert (tmp_path / "out" / "quality.json").exists() and (tmp_path / "out" / "final_image.png").exists()
    assert np.isfinite(result.combined_image).all() and result.combined_image.shape == (512, 512)


def test_station_images_only_the_csar_sweep_of_the_plan(model_params, scene, blocks):
    """With a plan, blocks outside sweep 1's time window are counted, not imaged; the sweep end is detected."""
    from ground_station.station import GroundStation
    from haps_model.schedule import build_schedule
    from haps_model.transitions import slot_start_times_s

    values = default_node_parameters()
    values.update(image_size_px=512, pixel_spacing_m=0.35)
    station = GroundStation(model_params, scene, config_from_parameters(values))
    schedule = build_schedule(model_params, [22000.0, 23000.0, 24000.0], 130)
    station.set_plan(schedule)
    start = slot_start_times_s(model_params, schedule)[0]
    assert station.sweep_window_s == pytest.approx((start, start + 130 * model_params.mission.slot_duration_s))
    # the fixture's pulses (azimuth 8-32 deg, t = 58-231 s) lie inside sweep 1's window
    for seq, block in enumerate(blocks):
        station.on_block(block, seq, 1.0e6, float(block.t_s[-1]))
    inside = sum(
        int(np.count_nonzero((b.t_s >= station.sweep_window_s[0]) & (b.t_s < station.sweep_window_s[1])))
        for b in blocks
    )
    assert station.former.pulses_ingested == inside
    assert station.outside_sweep_pulses == sum(b.num_pulses for b in blocks) - inside
    late = blocks[0].__class__(
        blocks[0].t_s + 1.0e5,
        blocks[0].apc_m,
        blocks[0].range_start_m,
        blocks[0].sample_rate_hz,
        blocks[0].presum,
        blocks[0].iq,
    )
    station.on_block(late, len(blocks), 1.0e6, 1.0e5)
    assert station.sweep_complete and station.outside_sweep_pulses == late.num_pulses
    assert station.former.pulses_ingested == inside
    result = station.finalize()
    assert result.c8["blocks_received"] == len(blocks) + 1 and station.finalize() is result
