"""The coherent image of a recorded mission against a direct backprojection of the same recorded echoes.

Reads a run folder of ``scripts/mission.sh`` (``mission.mcap``, ``params.yaml``, ``coherent_image.npy`` and its
sidecar), decodes every recorded ``/downlink/echo`` block of the CSAR sweep, range-compresses it with the ground
station's own ``rangecomp.phase_history``, keeps one revolution (the pulses the coherent image sums), and
backprojects chips of 64 x 64 pixels at 4 mm around the centre and a corner target of the scene. The coherent
image is interpolated onto the same chips (band-limited, ``coherent.interpolate``) and compared by normalised
difference energy; no gain is fitted. Writes ``benchmarks/results/coherent_vs_bp_recording.json``.

    python benchmarks/coherent_vs_bp_recording.py outputs/run_<date>_<time> [--out results.json]
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import numpy as np
from ground_station import coherent
from ground_station.backprojection import backproject
from ground_station.config import default_scene
from ground_station.grid import ImageGrid
from ground_station.products import read_complex
from ground_station.rangecomp import PhaseHistory, phase_history
from haps_interfaces import topics
from haps_interfaces.echo_codec import msg_to_blocks
from haps_interfaces.mcap_reader import McapBagReader
from haps_model.jsonio import write_json
from haps_model.params import load_params
from haps_model.scene import scene_from_parameters
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import PointCloud2

CHIP_PX = 64
CHIP_SPACING_M = 0.004


def recorded_phase_history(mcap_path: Path, radar) -> PhaseHistory:
    """Every recorded echo block of the CSAR gate (0), range-compressed and stacked in pulse-time order."""
    data, apc, t_s, freq = [], [], [], None
    for message in McapBagReader(mcap_path).messages(topics=[topics.absolute(topics.DOWNLINK_ECHO, "/")]):
        blocks, _, _ = msg_to_blocks(deserialize_message(message.data, PointCloud2))
        block = next((b for b in blocks if b.gate == 0), None)
        if block is None:
            continue
        ph = phase_history(radar, block.iq, block.range_start_m, block.apc_m, block.t_s, block.sample_rate_hz)
        if freq is not None and not np.array_equal(freq, ph.freq_hz):
            raise ValueError(f"{mcap_path}: echo blocks with different range bins (block at t = {block.t_s[0]} s)")
        freq = ph.freq_hz
        data.append(ph.data)
        apc.append(ph.apc_m)
        t_s.append(ph.t_s)
    if freq is None:
        raise ValueError(f"{mcap_path}: no /downlink/echo message recorded")
    order = np.argsort(np.concatenate(t_s))
    return PhaseHistory(freq, np.concatenate(data)[order], np.concatenate(apc)[order], np.concatenate(t_s)[order])


def one_revolution(ph: PhaseHistory) -> PhaseHistory:
    """The first 2 pi of azimuth flown (the k-space ring the coherent image fills once); the CSAR sweep records
    exactly one revolution, so this is every pulse unless more was recorded."""
    azimuth = np.unwrap(np.arctan2(ph.apc_m[:, 1], ph.apc_m[:, 0]))
    swept = np.abs(azimuth - azimuth[0])
    if swept[-1] < math.radians(359.0):
        raise ValueError(f"the recorded echoes span {math.degrees(swept[-1]):.1f} deg, less than a full circle")
    rows = swept < 2.0 * math.pi
    return PhaseHistory(ph.freq_hz, ph.data[rows], ph.apc_m[rows], ph.t_s[rows])


def compare(run_dir: Path) -> dict:
    params_file = str(run_dir / "params.yaml")
    radar = load_params(params_file).radar
    scene = scene_from_parameters(default_scene(params_file))
    image, geometry = read_complex(run_dir / "coherent_image.npy")
    fine = ImageGrid(int(geometry["size_px"]), float(geometry["pixel_spacing_m"]))
    full = one_revolution(recorded_phase_history(run_dir / "mission.mcap", radar))
    weights = coherent.bp_weights(full, radar.carrier_frequency_hz, radar.pulse_bandwidth_hz)
    distance = np.hypot(scene.positions_m[:, 0], scene.positions_m[:, 1])
    chips = {}
    axis = (np.arange(CHIP_PX) - (CHIP_PX - 1) / 2.0) * CHIP_SPACING_M
    for name, index in (("centre", int(np.argmin(distance))), ("corner", int(np.argmax(distance)))):
        east, north = scene.positions_m[index, :2]
        e, n = np.meshgrid(east + axis, north + axis[::-1])
        start = time.perf_counter()
        reference = backproject(full, e, n, weights)
        ours = coherent.interpolate(image, fine, east + axis, north + axis[::-1])
        chips[name] = {
            "target": index,
            "position_m": [float(east), float(north)],
            "bp_s": time.perf_counter() - start,
            "normalised_difference_db": coherent.normalised_difference_db(ours, reference),
            "peak_ratio_db": float(20.0 * np.log10(np.abs(ours).max() / np.abs(reference).max())),
        }
    return {
        "run_dir": str(run_dir),
        "pulses": int(full.num_pulses),
        "chip": {"size_px": CHIP_PX, "pixel_spacing_m": CHIP_SPACING_M},
        "coherent_grid": {"size_px": fine.size_px, "pixel_spacing_m": fine.spacing_m},
        "vs_bp": chips,
        "bound_db": -30.0,
        "pass": all(c["normalised_difference_db"] <= -30.0 for c in chips.values()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).resolve().parent / "results" / "coherent_vs_bp_recording.json"
    )
    args = parser.parse_args()
    result = compare(args.run_dir)
    write_json(args.out, result)
    for name, chip in result["vs_bp"].items():
        print(f"{name}: target {chip['target']}, normalised difference {chip['normalised_difference_db']:.1f} dB")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
