"""Benchmark: the reduced mission (tests/data/reduced_mission.yaml) in one process and as four processes,
run back to back in one go so the ratio is meaningful on a noisy shared machine.

    python benchmarks/mission.py   ->  benchmarks/results/mission.json
"""

from __future__ import annotations

import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "tests" / "data" / "reduced_mission.yaml"
RESULTS = ROOT / "benchmarks" / "results" / "mission.json"


def main() -> int:
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    domain = int(os.environ.get("ROS_DOMAIN_ID", "42"))
    from haps_bringup.mission import MissionOptions, run_mission
    from haps_bringup.multiprocess import ProcessOptions, run_processes

    with tempfile.TemporaryDirectory(prefix="haps_bench_") as tmp:
        t = time.perf_counter()
        single = run_mission(MissionOptions(params_path=PARAMS, out_dir=Path(tmp) / "single", progress=False,
                                            domain_id=domain))
        single_s = time.perf_counter() - t
        t = time.perf_counter()
        multi = run_processes(ProcessOptions(params_path=PARAMS, out_dir=Path(tmp) / "multi", domain_id=domain))
        multi_s = time.perf_counter() - t
    result = {
        "machine": {"python": platform.python_version(), "processor": platform.machine(), "cpus": os.cpu_count()},
        "scenario": str(PARAMS.relative_to(ROOT)),
        "single_process_s": single_s,
        "single_process_mission_wall_s": single["wall_s"],
        "multi_process_s": multi_s,
        "multi_process_mission_wall_s": multi["wall_s"],
        "ratio_multi_over_single": multi_s / single_s,
        "echo_blocks": {"single": single["messages"]["recorded"]["/downlink/echo"],
                        "multi": multi["messages"]["recorded"]["/downlink/echo"]},
        "note": "single: run_mission incl. report (plan benchmarks, figures); multi: run_processes, echo rate "
                "bounded at 25 Hz and 20 ms sim ticks, report from the recording only",
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=1))
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
