"""The reduced mission, flown once per test session and shared by the integration test modules.

test_mission_integration.py, test_replay_mission.py, test_replay_live.py, test_multiprocess_mission.py and
test_nodes_by_hand.py need the same in-process run (about 30 s on two shared cores); each asks for it through
the session fixtures ``reduced_run`` and ``reduced_live_image`` (conftest.py), and the first caller pays for
it. Under pytest-xdist the run is shared by the workers too: its folder is in the directory every worker's
basetemp is under (conftest.shared_tmp_root), and an flock on a file beside it lets one worker fly it while
another that needs it waits; a marker written after a complete run tells the others it is there.
"""

from __future__ import annotations

import fcntl
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
from conftest import domain_id
from haps_model.jsonio import read_json

REDUCED_PARAMS = Path(__file__).resolve().parent / "data" / "reduced_mission.yaml"
NO_TILES = Path(__file__).resolve().parent / "data" / "no_tiles.yaml"  # CSAR echoes only, no coverage tiles


def merged_params(folder: Path, name: str, *paths: Path) -> Path:
    """``paths`` merged in order (later wins) into ``folder/name``: one params file for a runner that takes one."""
    import yaml
    from haps_model.params import deep_merge, normalise_node_keys, read_yaml

    merged: dict = {}
    for path in paths:
        merged = deep_merge(merged, normalise_node_keys(read_yaml(path)))
    out = folder / name
    out.write_text(yaml.safe_dump(merged, sort_keys=False))
    return out


REPLAYED_TOPICS = ["/plan/schedule", "/downlink/state", "/downlink/echo"]  # what the replay tests play back
#: files every mission run folder has, from either runner (README "Outputs")
RUN_OUTPUTS = (
    "mission.mcap",
    "metadata.yaml",
    "params.yaml",
    "plan.json",
    "summary.json",
    "quality.json",
    "final_image.png",
    "subaperture.png",
    "coherent_image.npy",
    "coherent_image.json",
    "coherent_image.png",
    "coherent_chips.png",
    "subapertures.json",
    "mission_battery.png",
    "mission_downlink.png",
    "ctssar.json",
    "coverage_map.png",
    "coverage_map.tif",
)
#: the planner's figures, written by the in-process runner (haps_planner.cli.write_plan_outputs)
PLAN_FIGURES = (
    "fig4_convergence.png",
    "fig5_trajectory_3d.png",
    "fig6_comm_power.png",
    "fig7_sar_power.png",
    "fig8_motion_harvest.png",
    "fig9_energy_ratio.png",
)

_RUNS: dict[str, MissionRun] = {}


@dataclass(frozen=True)
class MissionRun:
    """What a finished run left behind: its folder and summary.json."""

    out_dir: Path
    summary: dict[str, Any]

    @property
    def mcap(self) -> Path:
        return self.out_dir / "mission.mcap"

    @property
    def params_file(self) -> Path:
        return self.out_dir / "params.yaml"


def reduced_mission(tmp_root: Path) -> MissionRun:
    """Run the reduced mission in-process once (under ``tmp_root``, shared by every process of the session that
    passes the same root), then return the cached run."""
    if "reduced" not in _RUNS:
        out_dir = tmp_root / "reduced_mission"
        done = tmp_root / "reduced_mission.done"  # written only after a complete run
        with open(tmp_root / "reduced_mission.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)  # another worker flying it: wait for its run (released on exit)
            if not done.exists():
                from haps_bringup.mission import MissionOptions, run_mission

                shutil.rmtree(out_dir, ignore_errors=True)  # what a failed attempt left
                summary = run_mission(
                    MissionOptions(
                        params_path=REDUCED_PARAMS,
                        out_dir=out_dir,
                        progress=False,
                        domain_id=domain_id(),
                        timeout_s=300.0,
                    )
                )
                assert read_json(out_dir / "summary.json")["run_dir"] == summary["run_dir"]
                done.write_text(summary["run_dir"])
        _RUNS["reduced"] = MissionRun(out_dir, read_json(out_dir / "summary.json"))
    return _RUNS["reduced"]


def recorded_multilook_image(mcap: Path, topic: str = "/ground_station/multilook_image"):
    """The non-coherent multi-look the live ground station published (float32, latched, once), as the
    recording holds it."""
    import numpy as np
    from haps_interfaces.mcap_reader import McapBagReader
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import Image

    (msg,) = [deserialize_message(m.data, Image) for m in McapBagReader(mcap).messages([topic])]
    return np.frombuffer(bytes(msg.data), dtype="<f4").reshape(msg.height, msg.width)


#: relative rounding of a float32 value (half an ulp): each published image pixel carries at most this error
FLOAT32_ROUNDING = 2.0**-24


def image_array(msg):
    """A recorded sensor_msgs/Image 32FC1 as a float32 (height, width) array."""
    import numpy as np

    assert msg.encoding == "32FC1", msg.encoding
    return np.frombuffer(bytes(msg.data), dtype="<f4").reshape(msg.height, msg.width)


def running_multilook(subapertures):
    """sqrt(mean |I_j|^2) over the first k sub-aperture magnitudes, for k = 1..K: the multi-look after each
    sub-aperture, recomputed from the published (float32) sub-aperture images, independently of the station.
    Against what the station published (float64 magnitudes combined, then rounded to float32) each pixel
    differs by at most 2 x FLOAT32_ROUNDING relative, plus float64 round-off: one rounding of the inputs
    (sqrt of a mean of (1 + e_j)^2 is within e of 1), one of the output; tests allow 2.5 x."""
    import numpy as np

    power = np.cumsum([np.asarray(s, dtype=float) ** 2 for s in subapertures], axis=0)
    return np.sqrt(power / np.arange(1, len(subapertures) + 1)[:, None, None])


def check_ctssar(run_dir: Path, summary: dict, ring_tiles_recorded: int | None = None) -> dict:
    """The CTSSAR products of a run with coverage tiles, judged against an independent layout and the issue's
    numbers; returns ctssar.json. The tiles and controls expected are laid out again here from the run's
    parameters and the plan's altitudes (haps_model.coverage), the plan's coverage from C1-C4 directly."""
    import math

    import numpy as np
    from haps_model import coverage, geometry
    from haps_model.params import load_params, read_yaml

    params = load_params(run_dir / "params.yaml")
    scene = read_yaml(run_dir / "params.yaml")["/**"]["ros__parameters"]["scene"]
    altitudes = np.asarray(summary["altitudes_m"], dtype=float)
    layout = coverage.coverage_scene_from_parameters(scene, params.radar, altitudes)
    ctssar = read_json(run_dir / "ctssar.json")
    tiles = ctssar["tiles"]
    assert tiles["tiles_formed"] == len(layout.tiles) > 0
    assert tiles["tiles_passing"] == len(layout.tiles), tiles["tiles_failing"]
    for tile, expected in zip(sorted(tiles["tiles"], key=lambda t: t["gate"]), layout.tiles):
        assert tile["gate"] == expected.gate and np.allclose(tile["centre_m"], expected.centre_m, atol=1e-6)
        theory, arc = tile["theory"], tile["arc"]
        # the arc's theory against the formulas (docs/imaging.md): range 0.886 c / (2 B sin theta), widened by at
        # most 1 / band_fraction (the inscribed rectangle keeps that share of the band); cross-range
        # 0.886 lambda / (4 sin theta sin(dphi / 2)), the rectangle's lower k edge 2.5 % below the centre's
        c, radar_p = 299792458.0, params.radar
        rho_r = 0.886 * c / (2.0 * radar_p.pulse_bandwidth_hz * arc["sin_theta"])
        half = math.radians(arc["bearing_extent_deg"]) / 2.0
        rho_x = 0.886 * radar_p.wavelength_m / (4.0 * arc["sin_theta"] * math.sin(half))
        assert rho_r <= theory["width_range_m"] * (1 + 1e-9) <= rho_r / scene_band_fraction(run_dir) * (1 + 1e-9)
        assert abs(theory["width_cross_m"] / rho_x - 1.0) <= 0.05, (tile["gate"], theory, rho_x)
        for target in tile["targets"]:
            # the bounds: within 0.1 resolution cell, -3 dB widths within 5 % of that arc's theory
            assert math.hypot(target["error_range_cells"], target["error_cross_cells"]) <= 0.1, (tile["gate"], target)
            assert abs(target["width_range_m"] / theory["width_range_m"] - 1.0) <= 0.05, (tile["gate"], target)
            assert abs(target["width_cross_m"] / theory["width_cross_m"] - 1.0) <= 0.05, (tile["gate"], target)
    cover = ctssar["coverage"]
    plan_m2 = float(geometry.coverage_exact_m2(params.radar, altitudes))
    assert cover["plan_km2"] == pytest.approx(plan_m2 / 1e6, rel=1e-9)
    assert summary["coverage_km2"] == pytest.approx(plan_m2 / 1e6, rel=1e-9)
    assert summary["coverage_measured_km2"] == cover["measured_km2"]
    error = abs(cover["measured_km2"] * 1e6 - plan_m2) / plan_m2
    assert error <= min(0.005, cover["relative_error_bound"]), cover  # the 0.5 % and the raster bound
    names = {c["name"]: c for c in cover["controls"]}
    assert {c.name for c in layout.controls} == set(names)
    for control in layout.controls:
        assert names[control.name]["illuminated"] is control.expect_illuminated, names[control.name]
    per_sweep = summary["link"]["c8"]["per_sweep"]
    assert [s["sweep"] for s in per_sweep] == list(range(1, altitudes.size + 1))
    for sweep in per_sweep:
        assert sweep["streamed_c8_holds"] and sweep["blocks"] > 0 and sweep["missing_blocks"] == 0, sweep
        low = 1.0 - sweep["largest_block_bits"] / sweep["raw_bits_required"]
        assert low <= sweep["received_fraction"] <= 1.0 + 1e-12, sweep  # (the sum of the blocks rounds)
    if ring_tiles_recorded is not None:  # one /ground_station/ring_tile image per tile
        assert ring_tiles_recorded == len(layout.tiles)
    return ctssar


def scene_band_fraction(run_dir: Path) -> float:
    """ground_station.ring_band_fraction of the run."""
    from haps_model.params import read_yaml

    section = read_yaml(run_dir / "params.yaml")["/**"]["ros__parameters"]["ground_station"]
    return float(section["ring_band_fraction"])
