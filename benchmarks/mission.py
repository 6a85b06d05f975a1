"""Benchmark: the default mission (or ``--params``) in one process and as four processes, back to back in one
run so the ratio is meaningful on a noisy shared machine. Both runs fly the same scenario with the same
flow control; the one-process run skips the planner's extra benchmarks and Figs. 4-9 (plan_extras=False),
which the four-process run does not make either, so the two wall times measure the same work.

    python benchmarks/mission.py [--params tests/data/reduced_mission.yaml]  ->  benchmarks/results/mission.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "mission.json"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=None, help="scenario YAML (default: the default mission)")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    from haps_bringup.domains import lease_domain
    from haps_bringup.mission import MissionOptions, run_mission
    from haps_bringup.multiprocess import ProcessOptions, run_processes
    from haps_model.jsonio import write_json

    with lease_domain() as lease, tempfile.TemporaryDirectory(prefix="haps_bench_") as tmp:
        t = time.perf_counter()
        single = run_mission(
            MissionOptions(
                params_path=args.params,
                out_dir=Path(tmp) / "single",
                progress=False,
                domain_id=lease.domain_id,
                plan_extras=False,
            )
        )
        single_s = time.perf_counter() - t
        t = time.perf_counter()
        multi = run_processes(
            ProcessOptions(params_path=args.params, out_dir=Path(tmp) / "multi", domain_id=lease.domain_id)
        )
        multi_s = time.perf_counter() - t
    recorded_single, recorded_multi = single["messages"]["recorded"], multi["messages"]["recorded"]
    result = {
        "machine": {"python": platform.python_version(), "processor": platform.machine(), "cpus": os.cpu_count()},
        "scenario": str(args.params or "default mission (haps_mission.yaml)"),
        "inprocess_wall_s": single_s,
        "multiprocess_wall_s": multi_s,
        "ratio_multiprocess_over_inprocess": multi_s / single_s,
        "target_ratio_max": 2.0,
        "multiprocess_completed": multi["completed"],
        "recorded_counts_equal": recorded_single == recorded_multi,
        "recorded_counts": {"inprocess": recorded_single, "multiprocess": recorded_multi},
        "note": "same scenario, same flow control (haps_interfaces.flow); inprocess = run_mission without the "
        "planner benchmarks and Figs. 4-9; multiprocess = run_processes (4 OS processes), report from the "
        "recording; both wall times include planning, flight, imaging and the report",
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    write_json(RESULTS, result)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
