"""The whole reduced mission, in-process (haps_bringup.mission.run_mission), checked end to end:
plan -> flight -> energy -> downlink/C8 -> image -> recording -> summary. One run per session
(tests/mission_runs.py, the session fixture `reduced_run`), shared with the replay and multi-process tests."""

from __future__ import annotations

import math
import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from haps_interfaces.stamps import time_to_seconds
from mission_runs import (
    FLOAT32_ROUNDING,
    PLAN_FIGURES,
    RUN_OUTPUTS,
    check_ctssar,
    image_array,
    running_multilook,
)

ROOT = Path(__file__).resolve().parents[1]
INTERFACES_MD = ROOT / "docs" / "interfaces.md"
ROSBAG2_REFERENCES = [Path(__file__).resolve().parent / "data" / n for n in ("ref_only_topics.mcap", "ref_talker.mcap")]
FLOAT32_RESOLUTION = 2.0**-24  # BatteryState.percentage is float32: rounding error of a value in [0, 1]


@pytest.fixture(scope="module")
def model(reduced_run):
    from haps_model.params import load_params

    return load_params(reduced_run.params_file)


@pytest.fixture(scope="module")
def messages(reduced_run):
    """Every recorded message, by topic, deserialised (haps_interfaces.mcap_reader + rclpy)."""
    from haps_bringup.recorder_node import message_class
    from haps_interfaces.mcap_reader import McapBagReader
    from rclpy.serialization import deserialize_message

    out: dict[str, list] = {}
    for m in McapBagReader(reduced_run.mcap).messages():
        out.setdefault(m.topic, []).append((m.log_time_ns, deserialize_message(m.data, message_class(m.type_name))))
    return out


@pytest.fixture(scope="module")
def schedule(messages, model):
    from haps_interfaces.plan_codec import msg_to_schedule

    ((_, msg),) = messages["/plan/schedule"]
    return msg_to_schedule(msg, model.mission.num_sweeps, model.mission.slot_duration_s, model.energy.battery_initial_j)


@pytest.fixture(scope="module")
def sim_step_s(reduced_run) -> float:
    import yaml
    from haps_model.params import ros_parameters

    doc = yaml.safe_load(reduced_run.params_file.read_text())
    return float(ros_parameters(doc, "platform_sim")["platform_sim"]["step_s"])


def interface_table() -> dict[str, tuple[str, str]]:
    """docs/interfaces.md topic table: topic -> (pkg/msg/Type, QoS text)."""
    rows = {}
    for line in INTERFACES_MD.read_text().splitlines():
        match = re.match(r"\|\s*`(/[^`]+)`\s*\|\s*([\w/]+)[^|]*\|([^|]*)\|", line)
        if match:
            package, name = match.group(2).split("/")
            rows[match.group(1)] = (f"{package}/msg/{name}", match.group(3).strip())
    return rows


# ---------------------------------------------------------------------------------------------- plan, flight


def test_the_plan_reached_the_simulator_and_the_ground_station(reduced_run, messages):
    """The sim flew it to the end (completed, no brown-out); the ground station compared C8 against the
    plan's D_min on every sweep slot (required_source 'plan', only possible with the plan in hand)."""
    assert reduced_run.summary["completed"] is True and reduced_run.summary["brownout"] is None
    sources = {}
    for _, msg in messages["/diagnostics"]:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name.startswith("ground_station") and int(values.get("slot", 0)) >= 1:
                sources[int(values["slot"])] = values["required_source"]
    assert sources and set(sources.values()) == {"plan"}


def test_every_sweep_and_slot_was_flown_on_its_ring(messages, schedule, model):
    """/downlink/state names every slot 1..MN; /odom during each sweep is on that sweep's planned ring
    (radius x_m, altitude z_m) to float rounding."""
    from haps_model.transitions import slot_start_times_s

    slots = set()
    for _, msg in messages["/downlink/state"]:
        slots.add(int(round(dict(zip(msg.name, msg.position))["slot"])))
    assert set(range(1, schedule.num_slots + 1)) <= slots
    starts = slot_start_times_s(model, schedule)
    n = schedule.slots_per_sweep
    odom = [(time_to_seconds(m.header.stamp), m.pose.pose.position) for _, m in messages["/odom"]]
    for sweep in range(schedule.num_sweeps):
        t0, t1 = starts[sweep * n], starts[sweep * n] + n * schedule.slot_duration_s
        inside = [p for t, p in odom if t0 < t <= t1]
        assert len(inside) >= n  # telemetry at least once per slot
        radius = np.hypot([p.x for p in inside], [p.y for p in inside])
        np.testing.assert_allclose(radius, schedule.ring_radii_m[sweep], rtol=1e-9)
        np.testing.assert_allclose([p.z for p in inside], schedule.sweep_altitudes_m[sweep], rtol=1e-9)


# ---------------------------------------------------------------------------------------------- energy


def midpoint_leg_changes_j(model, schedule, step_s: float) -> np.ndarray:
    """Each transfer's battery change as the simulator books it: midpoint rule on steps of step_s from
    the leg's start, the last step shorter (haps_model's leg powers and C9 step, no planner code)."""
    from haps_model import energy as energy_model
    from haps_model.transitions import transition_legs, transition_powers_w

    changes = []
    for leg in transition_legs(model, schedule):
        edges = np.append(np.arange(0.0, leg.duration_s, step_s), leg.duration_s)
        edges = edges[np.concatenate([[True], np.diff(edges) > 1e-9])]
        mid, width = 0.5 * (edges[1:] + edges[:-1]), np.diff(edges)
        powers = transition_powers_w(model, schedule, leg, mid)
        surplus = powers["p_har_w"] - powers["p_mot_w"] - powers["p_com_w"]
        changes.append(float(np.sum(energy_model.battery_step_j(model.energy, surplus, width))))
    return np.array(changes)


def test_flown_battery_is_the_plan_minus_the_transitions(reduced_run, schedule, model, sim_step_s):
    """Sweeps fly the plan's powers exactly and the battery discharges on every step, so
    final flown = plan final + the transitions' battery change, booked by the simulator's midpoint rule at
    its step (recomputed here from haps_model's leg powers): both to 1e-9 E_Ini; and that is within the
    midpoint rule's error of the planner's quadrature (haps_model.transitions)."""
    from haps_model.transitions import transition_battery_change_j

    e = model.energy
    transitions_j = float(np.sum(midpoint_leg_changes_j(model, schedule, sim_step_s)))
    model_j = float(np.sum(transition_battery_change_j(model, schedule)))
    assert abs(transitions_j - model_j) <= 1e-4 * abs(model_j)  # O(h^2): 10 s steps on 300 s legs
    energy = reduced_run.summary["energy_Wh"]
    assert energy["flown"] == pytest.approx(energy["planned"], rel=1e-9)
    assert energy["transitions"] == pytest.approx(-transitions_j / 3600.0, rel=1e-9)
    final_j = reduced_run.summary["battery_final_ratio"] * e.battery_capacity_j
    assert final_j == pytest.approx(schedule.energy_j[-1] + transitions_j, abs=1e-9 * e.battery_initial_j)
    assert final_j >= e.battery_reserve_j - 1e-9 * e.battery_initial_j  # the planner's reserve held


def test_recorded_battery_follows_the_plan_slot_by_slot(messages, schedule, model, sim_step_s):
    """/battery at every slot end on the telemetry grid (all of sweep 1, where the lead-in aligns them) =
    plan E(n) + transitions flown before it, within float32 rounding of the percentage (+ 1e-9 E_Ini)."""
    from haps_model.transitions import slot_start_times_s

    e = model.energy
    by_time = {round(time_to_seconds(m.header.stamp), 6): m.percentage for _, m in messages["/battery"]}
    legs = np.concatenate([[0.0], np.cumsum(midpoint_leg_changes_j(model, schedule, sim_step_s))])
    ends = slot_start_times_s(model, schedule) + schedule.slot_duration_s
    n = schedule.slots_per_sweep
    tolerance = FLOAT32_RESOLUTION * e.battery_capacity_j + 1e-9 * e.battery_initial_j
    checked = []
    for i, t in enumerate(ends):
        ratio = by_time.get(round(float(t), 6))
        if ratio is not None:
            assert abs(ratio * e.battery_capacity_j - (schedule.energy_j[i] + legs[i // n])) <= tolerance, i
            checked.append(i)
    assert set(range(n)) <= set(checked)


# ---------------------------------------------------------------------------------------------- link, C8


def test_c8_holds_with_the_plans_margin(reduced_run, schedule, model):
    """No violation and nothing dropped; the plan keeps D_c >= (1 + mu) D_min, and the least P_Com makes it
    an equality at the worst slot, so the flown margin is mu D_min(z_m) up to rounding (1e-9 of D_c)."""
    from haps_model.radar import raw_data_rate_bps

    link = reduced_run.summary["link"]
    assert link["c8_violations"] == 0 and link["dropped_blocks"] == 0
    assert link["c8"]["missing_blocks"] == 0 and link["downlink"]["max_backlog_bits"] == 0.0
    mu = model.link.rate_margin
    d_min = raw_data_rate_bps(model.radar, schedule.sweep_altitudes_m)
    assert link["min_margin_bps"] >= mu * float(np.min(d_min)) - 1e-9 * float(np.max(d_min)) * (1 + mu)
    assert link["c8"]["min_margin_fraction"] >= mu * (1 - 1e-6)


# ---------------------------------------------------------------------------------------------- image


def _quality(reduced_run) -> dict:
    from haps_model.jsonio import read_json

    return read_json(reduced_run.out_dir / "quality.json")["imaging"]


def worst_pslr_db(spacing_m: float, band_cell_m: float, image_snr_db: float) -> float:
    """Worst PSLR a correct rect processor can show in the lattice: the -13.26 dB sidelobe (at 1.43 / B)
    plus, in phase, the far sidelobes of two neighbours one spacing away (sinc envelope 1 / (pi d)) and
    4 sigma of one quadrature of the thermal noise (image SNR ``image_snr_db``), all relative to the peak."""
    sidelobe = 10 ** (-13.26 / 20.0)
    distance = spacing_m / band_cell_m - 1.43  # from a neighbour to the first sidelobe, in 1 / B units
    neighbours = 2.0 / (math.pi * distance)
    noise = 4.0 * 10 ** (-image_snr_db / 20.0) / math.sqrt(2.0)
    return 20.0 * math.log10(sidelobe + neighbours + noise)


def test_every_subaperture_images_the_lattice_to_theory(reduced_run, model):
    """36 sub-apertures of 10 deg; every target in each: peak within 0.1 cell, -3 dB widths within 5 %,
    standard ISLR below its bound at the measured SNR, level spread <= 0.5 dB (docs/imaging.md). PSLR: median within
    0.5 dB of the rect -13.26 dB
    (noise and neighbours average out), worst below :func:`worst_pslr_db` for the nominal 70 m lattice and the
    scene's ~42 dB image SNR (haps_mission.yaml, scene comment)."""
    quality = _quality(reduced_run)
    arc_deg = quality["config"]["subaperture_arc_deg"]
    assert quality["subapertures_formed"] == round(360.0 / arc_deg)
    pslrs = []
    for sub in quality["subapertures"]:
        theory = sub["theory"]
        assert sub["missing_pulses"] == 0
        limit_db = worst_pslr_db(70.0, theory["width_range_m"] / 0.886, 42.0)
        for t in sub["targets"]:
            where = f"sub-aperture {sub['index']}, target {t['index']}"
            assert max(abs(t["error_range_cells"]), abs(t["error_cross_cells"])) <= 0.1, where
            assert t["width_range_m"] == pytest.approx(theory["width_range_m"], rel=0.05), where
            assert t["width_cross_m"] == pytest.approx(theory["width_cross_m"], rel=0.05), where
            # standard ISLR (ideal -9.68 dB) against the bound at the target's measured SNR (about -7.8 dB at
            # 42 dB; docs/imaging.md "Thresholds at the measured SNR"), never looser than that formula
            assert max(t["islr_range_db"], t["islr_cross_db"]) <= t["thresholds"]["islr_db"], where
            assert t["thresholds"]["islr_db"] <= -7.0 and t["status"] == "pass", where
            assert max(t["pslr_range_db"], t["pslr_cross_db"]) <= limit_db, where
            pslrs += [t["pslr_range_db"], t["pslr_cross_db"]]
        assert sub["level_spread_db"] <= 0.5
    assert float(np.median(pslrs)) == pytest.approx(-13.26, abs=0.5)


def test_combined_image_puts_every_target_within_a_tenth_of_a_cell(reduced_run):
    """Non-coherent combination: each peak within 0.1 of the combined PSF's -3 dB width (the cell) of
    truth, widths within 5 % of that theory; summary.json carries the same per-target figures."""
    combined = _quality(reduced_run)["combined"]
    cell_m = combined["theory_width_east_m"]
    assert len(combined["targets"]) == 9
    for t in combined["targets"]:
        assert math.hypot(t["error_east_m"], t["error_north_m"]) <= 0.1 * cell_m, t
        assert t["width_east_m"] == pytest.approx(combined["theory_width_east_m"], rel=0.05)
        assert t["width_north_m"] == pytest.approx(combined["theory_width_north_m"], rel=0.05)
    targets = reduced_run.summary["image"]["targets"]
    assert len(targets) == 9
    for entry in targets:
        for key in (
            "combined_position_error_m",
            "position_error_cells_max",
            "width_range_m_mean",
            "width_cross_m_mean",
            "pslr_db_max",
            "islr_db_max",
        ):
            assert math.isfinite(entry[key]), (entry["index"], key)
        assert entry["combined_position_error_m"] <= 0.1 * cell_m


def test_final_images_are_published_when_the_csar_sweep_ends(messages, schedule, model):
    """The end-of-sweep trigger (telemetry after the sweep + every generated block arrived) fires without
    echoes of later sweeps: the latched multi-look and the last (full) CSAR image are recorded before sweep 2
    starts, not at mission end."""
    from haps_model.transitions import slot_start_times_s

    ((_, multilook),) = messages["/ground_station/multilook_image"]
    (_, last) = messages["/ground_station/image"][-1]
    sweep2_start = slot_start_times_s(model, schedule)[schedule.slots_per_sweep]
    for image in (multilook, last):
        assert (image.encoding, image.height, image.width) == ("32FC1", 448, 448)
        assert time_to_seconds(image.header.stamp) < sweep2_start


# ---------------------------------------------------------------------------------------------- recording


def test_every_interface_topic_is_recorded_with_its_type_and_qos(reduced_run):
    """docs/interfaces.md is the contract: each topic present, its type, reliability and durability."""
    from haps_interfaces.mcap_reader import read_channels
    from haps_interfaces.mcap_schema import type_hash

    channels = read_channels(reduced_run.mcap)
    table = interface_table()
    assert len(table) == 16  # with /platform_sim/plan (the plan the simulator flies), /ground_station/ring_tile
    # flow control is the one topic of the table that is never recorded (recorder_node)
    assert "/flow/ack" not in channels
    del table["/flow/ack"]
    for topic, (type_name, qos_text) in table.items():
        assert topic in channels, topic
        channel = channels[topic]
        assert channel.type_name == type_name, topic
        assert channel.type_hash == type_hash(type_name)
        offers = channel.qos_profiles
        assert offers and all(q.is_reliable for q in offers), topic
        assert all(q.is_transient_local == ("transient_local" in qos_text) for q in offers), topic


def test_no_message_dropped_between_nodes(reduced_run, schedule):
    """Recorded count = what the nodes published (the nodes' per-topic publication ledgers), on every topic; the
    ground station took every echo block the simulator sent; the latched plan is there once."""
    published = reduced_run.summary["messages"]["published_by_topic"]
    recorded = reduced_run.summary["messages"]["recorded"]
    for topic in interface_table():
        assert recorded.get(topic) == published.get(topic), topic
    sim = reduced_run.summary["messages"]["published"]
    assert recorded["/downlink/echo"] == sim["echo"] == reduced_run.summary["link"]["c8"]["blocks_received"]
    assert sim["echo"] == reduced_run.summary["link"]["downlink"]["generated_blocks"]
    assert recorded["/clock"] == sim["clock"] and recorded["/odom"] == sim["odom"]
    assert recorded["/plan/schedule"] == 1 and recorded["/plan/path"] == 1
    assert recorded["/plan/setpoint"] == schedule.num_slots  # one per slot (docs/interfaces.md)
    assert reduced_run.summary["link"]["c8"]["telemetry_samples"] == published["/downlink/state"]


def test_recording_decodes_with_mcap_ros2_and_counts_agree(reduced_run):
    """An independent reader (mcap_ros2's decoder, from the schema text in the file) decodes the first
    message of every channel; message counts per channel agree with haps_interfaces.mcap_reader."""
    from haps_interfaces.mcap_reader import McapBagReader
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    ours = Counter(m.topic for m in McapBagReader(reduced_run.mcap).messages(log_time_order=False))
    with open(reduced_run.mcap, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        stats = reader.get_summary().statistics
        counts = {reader.get_summary().channels[cid].topic: n for cid, n in stats.channel_message_counts.items()}
        assert counts == dict(ours)
        first = {}
        for _schema, channel, _message, decoded in reader.iter_decoded_messages(log_time_order=False):
            if channel.topic not in first:
                first[channel.topic] = decoded
            if len(first) == len(counts):
                break
    assert first["/plan/schedule"].joint_names[:3] == ["x_m", "y_m", "z_m"]
    assert first["/downlink/echo"].fields[0].name == "t_s"
    assert first["/ground_station/image"].encoding == "32FC1"


def test_recording_has_rosbag2s_structure(reduced_run):
    """Against files rosbag2 itself wrote: profile, schema and message encodings, chunk compression, and
    the channel metadata keys (ours adds topic_type_hash, as Jazzy's rosbag2 does)."""
    from mcap.reader import make_reader

    def structure(path: Path):
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            summary = reader.get_summary()
            return (
                reader.get_header().profile,
                {s.encoding for s in summary.schemas.values()},
                {c.message_encoding for c in summary.channels.values()},
                {c.compression for c in summary.chunk_indexes},
                set().union(*(set(c.metadata) for c in summary.channels.values())),
                [m for m in reader.iter_metadata()],
            )

    ours = structure(reduced_run.mcap)
    compressions = set()
    for ref_path in ROSBAG2_REFERENCES:
        ref = structure(ref_path)
        assert ours[:3] == ref[:3], ref_path.name
        compressions |= ref[3]
        assert ref[4] <= ours[4] and ours[4] == {"offered_qos_profiles", "topic_type_hash"}
    assert ours[3] == {"zstd"} and ours[3] <= compressions  # rosbag2 writes zstd chunks (or none: '')
    total = sum(reduced_run.summary["messages"]["recorded"].values())
    assert f"message_count: {total}" in ours[5][-1].metadata["serialized_metadata"]
    assert (reduced_run.out_dir / "metadata.yaml").read_text().startswith("rosbag2_bagfile_information:")


# ---------------------------------------------------------------------------------------------- outputs


def test_summary_and_outputs(reduced_run, schedule, model):
    """summary.json holds the headline figures; the run folder holds every output the README promises, its
    JSON files strict JSON (no NaN or Infinity)."""
    from haps_model.geometry import coverage_exact_m2
    from haps_model.jsonio import read_json

    s = reduced_run.summary
    assert s["coverage_km2"] == pytest.approx(
        float(coverage_exact_m2(model.radar, schedule.sweep_altitudes_m)) / 1e6, rel=1e-9
    )
    assert set(s["energy_Wh"]) >= {"planned", "flown", "transitions"}
    assert 0.0 <= s["battery_final_ratio"] <= 1.0
    assert set(s["link"]) >= {"min_margin_bps", "dropped_blocks", "c8_violations"}
    assert 0 < s["wall_s"] < 300
    expected = [*RUN_OUTPUTS, *PLAN_FIGURES]
    missing = [name for name in expected if not (reduced_run.out_dir / name).is_file()]
    assert not missing
    for path in reduced_run.out_dir.glob("*.json"):
        read_json(path)  # ValueError on NaN or Infinity


def test_coherent_image_of_the_circle_meets_the_j0_theory(reduced_run, messages):
    """The coherent full-circle image: every lattice target within the issue-11 bounds of the annulus PSF,
    the coherent image so far on /ground_station/image after every sub-aperture (the last one the full
    product on disk, shown on the map grid), the multi-look once on its own topic, and each sub-aperture
    on disk as complex data."""
    from ground_station.products import read_complex
    from haps_model.jsonio import read_json

    imaging = read_json(reduced_run.out_dir / "quality.json")["imaging"]
    coherent = imaging["coherent"]
    assert coherent["full_circle"] and coherent["pass"] and coherent["targets_passing"] == 9
    assert imaging["coherent_errors"] == [] and coherent["errors"] == []
    formed = imaging["subapertures_formed"]
    images = [image_array(m) for _, m in messages["/ground_station/image"]]
    subapertures = [image_array(m) for _, m in messages["/ground_station/subaperture_image"]]
    assert len(images) == len(subapertures) == formed == 36
    # the last message is the final product: coherent_image.npy's magnitude reduced to the map grid as the
    # node does (the largest of each pixel's factor x factor fine pixels; both float32 |complex64|: equal)
    array, geometry = read_complex(reduced_run.out_dir / "coherent_image.npy")
    n, factor = images[-1].shape[0], geometry["factor"]
    assert array.shape == (n * factor, n * factor)
    np.testing.assert_array_equal(images[-1], np.abs(array).reshape(n, factor, n, factor).max(axis=(1, 3)))
    # ... and the images before it are partial sums: the first (one sub-aperture) is not the product
    assert not np.allclose(images[0], images[-1], rtol=0.1)
    # the multi-look: once, equal to the combination of the published sub-apertures, recomputed here
    ((_, multilook),) = messages["/ground_station/multilook_image"]
    np.testing.assert_allclose(
        image_array(multilook), running_multilook(subapertures)[-1], rtol=2.5 * FLOAT32_ROUNDING, atol=0.0
    )
    listing = read_json(reduced_run.out_dir / "subapertures.json")["subapertures"]
    assert [e["index"] for e in listing] == [s["index"] for s in imaging["subapertures"]]
    array, geometry = read_complex(listing[-1]["sector_file"])
    assert array.shape == (geometry["size_px"], geometry["size_px"]) and "carrier_east_rad_m" in geometry


def test_ctssar_ring_tiles_coverage_controls_and_c8_per_sweep(reduced_run):
    """The reduced mission with the default coverage tiles: every tile of every ring focuses (0.1 cell, widths
    within 5 % of its arc's theory), the flown footprint is the plan's exact coverage within 0.5 % (and within
    the raster's own bound), the controls beyond the coverage are dark and those on the ring boundaries lit,
    C8 holds on every sweep from the streamed echo data, one /ground_station/ring_tile image per tile."""
    summary = reduced_run.summary
    ctssar = check_ctssar(
        reduced_run.out_dir, summary, summary["messages"]["recorded"].get("/ground_station/ring_tile", 0)
    )
    assert ctssar["outputs"]["coverage_map_tif"].endswith("coverage_map.tif")
    assert summary["outputs"]["ring_tiles_png"].endswith("ring_tiles.png")
    # every sweep carried echoes (check_ctssar: blocks on every sweep), ring 1 the CSAR gate as well
    assert all(s["blocks_generated"] > 0 for s in summary["link"]["c8"]["per_sweep"])


def test_ctssar_per_sweep_status_on_diagnostics(messages):
    """One /diagnostics status per sweep with the streamed-data C8 check, each OK."""
    statuses = [
        s for _, array in messages["/diagnostics"] for s in array.status if " sweep " in s.name and "C8" in s.name
    ]
    assert [s.name.rsplit(" ", 1)[-1] for s in statuses] == ["1", "2", "3"]
    assert all(int.from_bytes(s.level, "little") == 0 for s in statuses), [s.message for s in statuses]
