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

from conftest import domain_id
from haps_model.jsonio import read_json

REDUCED_PARAMS = Path(__file__).resolve().parent / "data" / "reduced_mission.yaml"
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
