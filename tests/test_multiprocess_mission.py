"""The reduced mission with every node in its own OS process (haps_bringup.multiprocess), three graphs at
once: /m1 and /m2 on one domain, and /m1 again on a second domain, that one flying a scenario unlike the
defaults (tests/data/offdefault_mission.yaml: base station off-centre, more battery and sun, five
irregular targets of unequal RCS). Every node runs through a stand-in
``ros2`` wrapper on PATH (tests/data/bin/ros2) that, like ros2cli, does not pass SIGINT on, so the runner
must signal each node's process group. Nothing is lost between processes, no graph hears another, every
process exits cleanly."""

from __future__ import annotations

import math
import os
import threading
from pathlib import Path

import numpy as np
import pytest
from conftest import private_domain
from haps_model.jsonio import read_json
from mission_runs import NO_TILES, REDUCED_PARAMS, RUN_OUTPUTS, check_ctssar, image_array, merged_params

STAND_IN_BIN = Path(__file__).resolve().parent / "data" / "bin"
GRAPHS = {"a": ("/m1", 0), "b": ("/m2", 0), "c": ("/m1", 1)}  # name: (namespace, which domain)
OFF_DEFAULT = Path(__file__).resolve().parent / "data" / "offdefault_mission.yaml"


def off_default_params(folder: Path) -> Path:
    """The reduced mission's resolution with the off-default scenario over it, as one file."""
    import yaml
    from haps_model.params import deep_merge, normalise_node_keys, read_yaml

    merged = deep_merge(normalise_node_keys(read_yaml(REDUCED_PARAMS)), normalise_node_keys(read_yaml(OFF_DEFAULT)))
    path = folder / "offdefault_reduced.yaml"
    path.write_text(yaml.safe_dump(merged, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """name -> (run folder, summary) of the three missions, flown concurrently."""
    from haps_bringup.multiprocess import ProcessOptions, run_processes

    domains = [private_domain().domain_id, private_domain().domain_id]
    path = os.environ["PATH"]
    os.environ["PATH"] = f"{STAND_IN_BIN}{os.pathsep}{path}"
    results: dict[str, object] = {}

    def fly(name: str, namespace: str, domain: int) -> None:
        out_dir = tmp_path_factory.mktemp(f"multiprocess_{name}")
        # graphs a and b (two on one host) without the CTSSAR products (tests/data/no_tiles.yaml); graph c, the
        # off-default scenario, with them: judged in separate processes below
        params = (
            off_default_params(out_dir.parent)
            if name == "c"
            else merged_params(out_dir.parent, f"reduced_{name}.yaml", REDUCED_PARAMS, NO_TILES)
        )
        try:
            results[name] = (
                out_dir,
                run_processes(
                    ProcessOptions(
                        params_path=params, out_dir=out_dir, domain_id=domain, namespace=namespace, timeout_s=300.0
                    )
                ),
            )
        except BaseException as exc:  # noqa: BLE001 - reported by the test that reads it
            results[name] = exc

    try:
        threads = [threading.Thread(target=fly, args=(name, ns, domains[d])) for name, (ns, d) in GRAPHS.items()]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    finally:
        os.environ["PATH"] = path
    for name, result in results.items():
        if isinstance(result, BaseException):
            raise AssertionError(f"graph {name}: {result!r}") from result
    return results


@pytest.fixture(scope="module")
def run(runs):
    """Graph a (namespace /m1), checked in detail below."""
    return runs["a"]


def topic(name: str) -> str:
    return f"/m1/{name}"


@pytest.fixture(scope="module")
def recording(run):
    """(topic -> list of deserialised messages) of the recorder process's MCAP."""
    from haps_bringup.recorder_node import message_class
    from haps_interfaces.mcap_reader import McapBagReader
    from rclpy.serialization import deserialize_message

    out: dict[str, list] = {}
    for m in McapBagReader(run[0] / "mission.mcap").messages():
        out.setdefault(m.topic, []).append(deserialize_message(m.data, message_class(m.type_name)))
    return out


@pytest.fixture(scope="module")
def plan(run, recording):
    """(model params, schedule, sim step s, telemetry period s) of the run."""
    import yaml
    from haps_interfaces.plan_codec import msg_to_schedule
    from haps_model.params import load_params

    params = load_params(run[0] / "params.yaml")
    (msg,) = recording[topic("plan/schedule")]
    schedule = msg_to_schedule(
        msg, params.mission.num_sweeps, params.mission.slot_duration_s, params.energy.battery_initial_j
    )
    from haps_model.params import ros_parameters

    sim = ros_parameters(yaml.safe_load((run[0] / "params.yaml").read_text()), "platform_sim")["platform_sim"]
    return params, schedule, float(sim["step_s"]), float(sim["telemetry_period_s"])


def test_three_graphs_at_once_each_complete_with_exact_counts(runs):
    """Two namespaces on one domain and the same namespace on two domains: each graph recorded exactly what
    its nodes published and only its own topics; a and b (same scenario) have the same counts."""
    counts = {}
    for name, (_, summary) in runs.items():
        namespace, _ = GRAPHS[name]
        assert summary["completed"] is True, (name, summary["completion"], summary["messages"]["mismatches"])
        assert summary["messages"]["mismatches"] == {}
        recorded = summary["messages"]["recorded"]
        assert all(t.startswith(namespace + "/") for t in recorded), (name, sorted(recorded))
        counts[name] = {t.removeprefix(namespace): n for t, n in recorded.items()}
        assert summary["image"]["subapertures_formed"] == 36
        assert summary["messages"]["echo_received_by_ground_station"] == summary["messages"]["echo_generated"] > 0
    assert counts["a"] == counts["b"]
    assert len(runs["c"][1]["image"]["targets"]) == 5  # its own scene, not the other domain's
    # off-centre base station: C8 holds at every telemetry sample (P_Com for each slot's farthest point)
    assert runs["c"][1]["link"]["c8_violations"] == 0 and runs["c"][1]["link"]["c8"]["telemetry_samples"] > 400
    assert runs["a"][1]["domain_id"] == runs["b"][1]["domain_id"] != runs["c"][1]["domain_id"]


def test_every_process_ran_its_console_entry_and_exited_cleanly(run):
    """The sim ends by itself once its echoes are acknowledged; the others stop on the first SIGINT."""
    _, summary = run
    processes = summary["processes"]
    assert set(processes) == {"recorder", "ground_station", "planner", "platform_sim"}
    for name, proc in processes.items():
        assert proc["returncode"] == 0, (name, proc["log"])
        assert proc["command"][:2] == ["ros2", "run"] and proc["orphans_killed"] == 0, name
        assert "Traceback" not in Path(proc["log"]).read_text(), name
    assert processes["platform_sim"]["signals"] == []
    # one SIGINT to the group reached the node behind the wrapper, which does not forward it
    assert all(processes[n]["signals"] == ["SIGINT"] for n in ("recorder", "ground_station", "planner"))


def test_the_processes_found_each_other(run, recording):
    """Plan -> sim (flew to the end) and -> ground station (C8 against the plan's D_min); echoes -> station."""
    _, summary = run
    assert summary["completed"] is True
    sources = set()
    for msg in recording[topic("diagnostics")]:
        for status in msg.status:
            values = {kv.key: kv.value for kv in status.values}
            if status.name.startswith("ground_station") and int(values.get("slot", 0)) >= 1:
                sources.add(values["required_source"])
    assert sources == {"plan"}


def test_no_echo_block_lost_between_processes(run, recording):
    """Blocks the sim generated (its last /downlink/state) = blocks the station took = blocks recorded,
    sequence numbers 0..K-1 without a gap; nothing dropped on board."""
    _, summary = run
    generated = summary["messages"]["echo_generated"]
    assert generated > 0 and summary["link"]["dropped_blocks"] == 0
    assert summary["messages"]["echo_received_by_ground_station"] == generated
    assert summary["messages"]["recorded"][topic("downlink/echo")] == generated
    from haps_interfaces.echo_codec import msg_to_blocks

    sequences = sorted(msg_to_blocks(m)[1] for m in recording[topic("downlink/echo")])
    assert sequences == list(range(generated))


def test_recorder_and_station_kept_up_with_the_simulator(run, plan):
    """Counts from the plan alone: one /clock per step, telemetry every telemetry period and at the end,
    one setpoint per slot, one station diagnostic per link sample and per sweep (+ the sim's final status), and the
    station's C8 monitor took every link sample."""

    _, summary = run
    params, schedule, step_s, telemetry_s = plan
    from haps_sim.flight import FlightPlan

    steps = FlightPlan(params, schedule, step_s).end_step  # a transfer's last step is shorter than step_s
    every = round(telemetry_s / step_s)
    telemetry = steps // every + (1 if steps % every else 0)
    recorded = summary["messages"]["recorded"]
    assert recorded[topic("clock")] == steps
    assert recorded[topic("odom")] == recorded[topic("battery")] == recorded[topic("downlink/state")] == telemetry
    assert recorded[topic("plan/setpoint")] == schedule.num_slots
    # + one streamed-data C8 status per sweep (ground station)
    assert recorded[topic("diagnostics")] == telemetry + 1 + schedule.num_sweeps
    assert recorded[topic("plan/schedule")] == recorded[topic("ground_station/multilook_image")] == 1
    assert summary["link"]["c8"]["telemetry_samples"] == telemetry


def test_outputs_and_image_quality(run, recording):
    """Every output; the CSAR image so far after each sub-aperture, the last one the coherent product on disk
    on the map grid (max over each pixel's fine pixels), across processes as in-process; the combined image."""
    from ground_station.products import read_complex

    out_dir, summary = run
    for name in RUN_OUTPUTS:
        assert (out_dir / name).is_file(), name
    for path in out_dir.glob("*.json"):
        read_json(path)  # strict JSON: ValueError on NaN or Infinity
    quality = read_json(out_dir / "quality.json")["imaging"]
    assert quality["subapertures_formed"] == 36
    images = recording[topic("ground_station/image")]
    assert len(images) == len(recording[topic("ground_station/subaperture_image")]) == 36
    array, geometry = read_complex(out_dir / "coherent_image.npy")
    n, factor = images[-1].height, geometry["factor"]
    on_grid = np.abs(array).reshape(n, factor, n, factor).max(axis=(1, 3))
    np.testing.assert_array_equal(image_array(images[-1]), on_grid)
    cell_m = quality["combined"]["theory_width_east_m"]
    errors = [math.hypot(t["error_east_m"], t["error_north_m"]) for t in quality["combined"]["targets"]]
    assert len(errors) == 9 and max(errors) <= 0.1 * cell_m
    assert summary["link"]["c8_violations"] == 0
    assert 0.0 <= summary["battery_final_ratio"] <= 1.0 and np.isfinite(summary["coverage_km2"])


def test_both_runners_write_one_summary_schema(run, reduced_run):
    """summary.json of the four-process run and of the in-process run of the same mission (tests/mission_runs.py,
    flown once per session) have the same keys, nested sections included; what both runners know agrees."""
    from haps_bringup.report import LinkSummary, MessageSummary, MissionSummary

    processes = run[1]
    one_process = reduced_run.summary
    for summary in (processes, one_process):
        assert set(summary) == set(MissionSummary.__dataclass_fields__)
        assert set(summary["link"]) == set(LinkSummary.__dataclass_fields__)
        assert set(summary["messages"]) == set(MessageSummary.__dataclass_fields__)
        assert set(summary["completion"]) == {"plan_flown", "processes_clean", "recorded_equals_published"}
        assert set(summary["echo_rejected"]) == {"count", "reasons"}
    assert (processes["mode"], one_process["mode"]) == ("processes", "one process")
    station_files = {
        "quality_json",
        "final_image_png",
        "subaperture_png",
        "subapertures_json",
        "coherent_npy",
        "coherent_json",
        "coherent_png",
        "coherent_chips_png",
    }
    station_files |= {"ctssar_json", "coverage_map_png", "coverage_map_tif"}  # the flown coverage, tiles or not
    assert set(processes["outputs"]) == station_files  # graph a flies no coverage tiles (tests/data/no_tiles.yaml)
    assert set(one_process["outputs"]) == station_files | {"ring_tiles_png"}
    for summary in (processes, one_process):  # each listed product is in that run's own folder
        assert all(Path(path).parent == Path(summary["run_dir"]) for path in summary["outputs"].values())
        assert all(Path(path).is_file() for path in summary["outputs"].values()), summary["outputs"]
    assert set(processes["figures"]) == set(one_process["figures"]) and processes["figures"]
    for key in ("N_star", "altitudes_m", "coverage_km2", "coverage_paper_km2"):
        assert processes[key] == pytest.approx(one_process[key], rel=1e-6), key  # plan/status prints 6 decimals
    assert processes["image"]["subapertures_formed"] == one_process["image"]["subapertures_formed"]


def test_off_default_graph_images_its_ring_tiles_and_maps_its_coverage(runs):
    """Graph c (separate processes; base station off-centre, more battery and sun, larger and weaker tiles at
    other azimuths, controls farther out): every ring tile focuses to its arc's theory, the flown coverage is
    the plan's within 0.5 %, the controls are decided, C8 holds per sweep on the streamed data."""
    from haps_interfaces.mcap_reader import McapBagReader

    out_dir, summary = runs["c"]
    assert summary["completed"] is True
    counts: dict[str, int] = {}
    for message in McapBagReader(out_dir / "mission.mcap").messages(topics=["/m1/ground_station/ring_tile"]):
        counts[message.topic] = counts.get(message.topic, 0) + 1
    ctssar = check_ctssar(out_dir, summary, counts.get("/m1/ground_station/ring_tile", 0))
    assert all(t["grid"]["size_px"] > 0 for t in ctssar["tiles"]["tiles"])
    assert summary["ctssar"]["tiles_passing"] == ctssar["tiles"]["tiles_formed"]
