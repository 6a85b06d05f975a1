"""The mission with every node in its own OS process, finding the others over DDS (loopback only).

    python -m haps_bringup.multiprocess [--params my.yaml] [--out outputs/<run>] [--echo-rate-hz 25]

Each node runs from its console entry (``ros2 run <pkg> <exe>`` where the ROS 2 CLI exists, else the
colcon-installed ``<prefix>/lib/<pkg>/<exe>``) with ``--ros-args --params-file <run>/params.yaml``, the
same effective parameter file as the single-process runner. Across processes there is no executor
lockstep, so the effective file also sets, for the simulator:

* ``min_echo_subscribers: 2``: hold the sim until the ground station and the recorder subscribe;
* ``max_echo_rate_hz``: at most this many /downlink/echo messages per wall second. The subscribers'
  reliable keep_last 200 queues overflow only if the sim runs 200 blocks ahead; at 25 Hz that takes an
  8 s stall of the ground station, whose longest callback (one PFA sub-aperture) takes under a second,
  and 25 blocks/s is below its average throughput, so its queue does not build up;
* ``real_time_factor``: one step per ``tick_s`` (1 ms) instead of as fast as possible, so the sim's
  executor sleeps instead of spinning while an echo waits for its turn (the cores are shared).

The runner waits for the simulator to finish (its process exits once its echoes are acknowledged) and
for the ground station's outputs (written when the CSAR sweep is over), then stops the others (SIGINT,
wait, SIGTERM, SIGKILL) and writes summary.json (and plan.json, mission figures) from the recording and
the ground station's quality.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .mission import MissionOptions, default_run_dir, effective_parameters

#: (name, package, executable), in start order: the recorder first, the simulator last.
NODE_ENTRIES: tuple[tuple[str, str, str], ...] = (
    ("recorder", "haps_bringup", "recorder"),
    ("ground_station", "ground_station", "ground_station"),
    ("planner", "haps_planner", "planner"),
    ("platform_sim", "haps_sim", "platform_sim"),
)
ECHO_SUBSCRIBERS = 2  # ground station + recorder


@dataclass
class ProcessOptions:
    params_path: Path | None = None
    out_dir: Path | None = None
    domain_id: int | None = None
    echo_rate_hz: float = 25.0
    tick_s: float = 2.0e-2
    timeout_s: float = 1800.0
    stop_grace_s: float = 10.0


@dataclass
class NodeProcess:
    name: str
    command: list[str]
    log_path: Path
    popen: subprocess.Popen | None = None
    signals_sent: list[str] = field(default_factory=list)

    @property
    def returncode(self) -> int | None:
        return None if self.popen is None else self.popen.poll()


def node_command(package: str, executable: str, ros_args: list[str]) -> list[str]:
    """``ros2 run`` where the ROS 2 CLI is installed, else the console entry the colcon build installed."""
    if shutil.which("ros2"):
        return ["ros2", "run", package, executable, "--ros-args", *ros_args]
    from ament_index_python.packages import get_package_prefix

    entry = Path(get_package_prefix(package)) / "lib" / package / executable
    if not entry.is_file():
        raise FileNotFoundError(f"{entry}: console entry of {package}/{executable} missing (run the colcon build)")
    return [str(entry), "--ros-args", *ros_args]


def process_environment(domain_id: int | None) -> dict[str, str]:
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1", MPLBACKEND="Agg")
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    return env


def simulator_pacing(params_file: Path, options: ProcessOptions) -> dict[str, Any]:
    """The sim's cross-process settings (module docstring), from its step in the user's parameters."""
    doc = yaml.safe_load(params_file.read_text())
    step_s = float(((doc.get("platform_sim") or {}).get("ros__parameters", {}).get("platform_sim", {}) or {})
                   .get("step_s", 1.0))
    if not (options.echo_rate_hz > 0 and math.isfinite(options.echo_rate_hz)):
        raise ValueError(f"echo_rate_hz: must be a positive number, got {options.echo_rate_hz!r}")
    if not options.tick_s > 0:
        raise ValueError(f"tick_s: must be positive, got {options.tick_s!r}")
    return {"min_echo_subscribers": ECHO_SUBSCRIBERS, "max_echo_rate_hz": float(options.echo_rate_hz),
            "real_time_factor": step_s / options.tick_s}


class PlanWatch:
    """A node in the runner's own process that reads the planner's latched /plan/status, so that a
    planner ERROR (no feasible plan) ends the run at once instead of at the time-out."""

    def __init__(self, domain_id: int | None):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from haps_interfaces import topics
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.context = Context()
        rclpy.init(context=self.context, args=["haps-multiprocess"],
                   **({} if domain_id is None else {"domain_id": domain_id}))
        self.node = rclpy.create_node("mission_watch", context=self.context)
        self.node.create_subscription(DiagnosticArray, topics.PLAN_STATUS, self._on_status,
                                      topics.QOS[topics.PLAN_STATUS])
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.planner_error: str | None = None

    def _on_status(self, msg) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus

        for status in msg.status:
            if status.name == "planner":
                self.planner_error = status.message if status.level == DiagnosticStatus.ERROR else None

    def spin(self, seconds: float) -> None:
        self.executor.spin_once(timeout_sec=seconds)

    def close(self) -> None:
        import rclpy

        self.executor.remove_node(self.node)
        self.node.destroy_node()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)


class ProcessMission:
    """Start, watch and stop the four node processes of one run."""

    def __init__(self, options: ProcessOptions):
        self.options = options
        self.out_dir = Path(options.out_dir or default_run_dir())
        self.out_dir.mkdir(parents=True, exist_ok=True)
        (self.out_dir / "logs").mkdir(exist_ok=True)
        user = effective_parameters(MissionOptions(params_path=options.params_path), self.out_dir)
        extra = {
            "platform_sim": {"ros__parameters": {"platform_sim": simulator_pacing(user, options)}},
            "ground_station": {"ros__parameters": {"ground_station": {"output_dir": str(self.out_dir)}}},
        }
        self.params_file = effective_parameters(MissionOptions(params_path=user, extra=extra), self.out_dir)
        self.mcap_path = self.out_dir / "mission.mcap"
        self.env = process_environment(options.domain_id)
        self.processes = [NodeProcess(name, node_command(pkg, exe, self._ros_args(name)),
                                      self.out_dir / "logs" / f"{name}.log") for name, pkg, exe in NODE_ENTRIES]

    def _ros_args(self, name: str) -> list[str]:
        args = ["--params-file", str(self.params_file)]
        if name == "recorder":
            args += ["-p", f"output_path:={self.mcap_path}", "-p", "exclude_topics:=[/parameter_events, /rosout]",
                     "-p", "discovery_period_s:=0.2"]
        return args

    def by_name(self, name: str) -> NodeProcess:
        return next(p for p in self.processes if p.name == name)

    def start(self) -> None:
        for proc in self.processes:
            log = open(proc.log_path, "wb")  # noqa: SIM115 - the child keeps it open
            proc.popen = subprocess.Popen(proc.command, env=self.env, stdout=log, stderr=subprocess.STDOUT,
                                          stdin=subprocess.DEVNULL, start_new_session=True)
            log.close()

    def wait_for_mission(self) -> None:
        """Until the sim exits and the ground station has written its outputs; errors name the process."""
        deadline = time.monotonic() + self.options.timeout_s
        sim = self.by_name("platform_sim")
        quality = self.out_dir / "quality.json"
        watch = PlanWatch(self.options.domain_id)
        try:
            while sim.returncode is None or not quality.exists():
                self._check_alive(deadline)
                if watch.planner_error and sim.returncode is None:
                    raise RuntimeError(f"planner: {watch.planner_error}")
                if sim.returncode not in (None, 0):
                    raise RuntimeError(f"platform_sim exited with {sim.returncode}; see {sim.log_path}")
                if sim.returncode == 0 and not quality.exists():
                    deadline = min(deadline, time.monotonic() + 60.0)  # the station ends the sweep itself
                watch.spin(0.1)
        finally:
            watch.close()
        time.sleep(1.0)  # the latched final image and last diagnostics reach the recorder

    def _check_alive(self, deadline: float) -> None:
        for proc in self.processes:
            if proc.name != "platform_sim" and proc.returncode is not None:
                raise RuntimeError(f"{proc.name} exited early with {proc.returncode}; see {proc.log_path}")
        if time.monotonic() > deadline:
            raise TimeoutError(f"mission not finished within {self.options.timeout_s:.0f} s of wall time")

    def stop(self) -> None:
        """SIGINT every running process (the recorder last, so it records the others' last words), then
        SIGTERM and SIGKILL whatever is still running after the grace period."""
        order = ["platform_sim", "planner", "ground_station", "recorder"]
        for name in order:
            proc = self.by_name(name)
            if proc.popen is None or proc.returncode is not None:
                continue
            for sig, grace in ((signal.SIGINT, self.options.stop_grace_s), (signal.SIGTERM, 5.0),
                               (signal.SIGKILL, 5.0)):
                proc.popen.send_signal(sig)
                proc.signals_sent.append(signal.Signals(sig).name)
                try:
                    proc.popen.wait(timeout=grace)
                    break
                except subprocess.TimeoutExpired:
                    continue

    def process_report(self) -> dict[str, Any]:
        return {p.name: {"command": p.command, "returncode": p.returncode, "signals": p.signals_sent,
                         "log": str(p.log_path)} for p in self.processes}


# --------------------------------------------------------------------------------------- outputs


def _stamp_s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def recording_facts(mcap_path: Path) -> dict[str, Any]:
    """What summary.json needs from the recording: counts, last link state and battery, plan status,
    the simulator's final power status, the link margin over the sweeps."""
    from haps_interfaces import topics
    from haps_interfaces.mcap_reader import McapBagReader
    from rclpy.serialization import deserialize_message

    from .recorder_node import message_class

    facts: dict[str, Any] = {"counts": Counter(), "min_margin_bps": math.inf}
    wanted = {topics.DOWNLINK_STATE, topics.BATTERY, topics.PLAN_STATUS, topics.DIAGNOSTICS, topics.PLAN_SCHEDULE}
    for m in McapBagReader(mcap_path).messages():
        facts["counts"][m.topic] += 1
        if m.topic not in wanted:
            continue
        msg = deserialize_message(m.data, message_class(m.type_name))
        if m.topic == topics.DOWNLINK_STATE:
            state = dict(zip(msg.name, msg.position))
            facts["link_state"] = state
            if state.get("slot", 0) >= 1:
                facts["min_margin_bps"] = min(facts["min_margin_bps"], state["capacity_bps"] - state["required_bps"])
        elif m.topic == topics.BATTERY:
            facts["battery_ratio"] = float(msg.percentage)
        elif m.topic == topics.PLAN_SCHEDULE:
            facts["schedule_msg"] = msg
        else:
            for status in msg.status:
                if status.name == "planner":
                    facts["plan_status"] = {"level": int.from_bytes(status.level, "little"), "message": status.message,
                                            **{kv.key: kv.value for kv in status.values}}
                elif status.name == "platform_sim: power":
                    facts["power_status"] = {"level": int.from_bytes(status.level, "little"),
                                             "message": status.message}
    facts["counts"] = dict(facts["counts"])
    return facts


def write_outputs(mission: ProcessMission, wall_s: float) -> dict[str, Any]:
    """summary.json (+ plan.json and the mission figures when the plan was recorded); returns the summary."""
    from haps_interfaces.plan_codec import msg_to_schedule
    from haps_model.params import load_params
    from haps_model.transitions import slot_start_times_s

    from .mission_figures import mission_figures
    from .report import _jsonable, image_summary

    out_dir = mission.out_dir
    quality = json.loads((out_dir / "quality.json").read_text()) if (out_dir / "quality.json").exists() else {}
    facts = recording_facts(mission.mcap_path) if mission.mcap_path.exists() else {"counts": {}}
    status, state = facts.get("plan_status", {}), facts.get("link_state", {})
    c8 = quality.get("c8", {})
    figures = []
    if "schedule_msg" in facts:
        params = load_params(mission.params_file)
        p = params
        schedule = msg_to_schedule(facts["schedule_msg"], p.mission.num_sweeps, p.mission.slot_duration_s,
                                   p.energy.battery_initial_j)
        plan_doc = {"source": "recorded /plan/schedule and /plan/status", "status": status,
                    "N_star": schedule.slots_per_sweep, "altitudes_m": schedule.sweep_altitudes_m.tolist(),
                    "energy_final_j": float(schedule.energy_j[-1])}
        (out_dir / "plan.json").write_text(json.dumps(_jsonable(plan_doc), indent=1))
        starts = slot_start_times_s(params, schedule)
        figures = [path.name for path in mission_figures(mission.mcap_path, schedule, out_dir, starts)]
    power = facts.get("power_status", {})
    summary = {
        "run_dir": str(out_dir),
        "mode": "processes",
        "completed": power.get("level") == 0 and "complete" in power.get("message", ""),
        "N_star": int(status["N_star"]) if "N_star" in status else None,
        "coverage_km2": float(status["coverage_km2"]) if "coverage_km2" in status else None,
        "energy_Wh": {"planned": float(status["energy_used_wh"]) if "energy_used_wh" in status else None},
        "battery_final_ratio": facts.get("battery_ratio"),
        "link": {"min_margin_bps": facts.get("min_margin_bps"), "dropped_blocks": int(state.get("dropped_blocks", 0)),
                 "c8_violations": c8.get("violations"), "c8": {k: (len(v) if isinstance(v, list) else v)
                                                               for k, v in c8.items()}},
        "image": image_summary(quality),
        "outputs": {name: str(out_dir / name) for name in ("quality.json", "final_image.png", "subaperture.png")
                    if (out_dir / name).exists()},
        "messages": {"recorded": facts["counts"], "echo_generated": int(state.get("generated_blocks", 0)),
                     "echo_received_by_ground_station": c8.get("blocks_received")},
        "figures": figures,
        "processes": mission.process_report(),
        "wall_s": wall_s,
    }
    (out_dir / "summary.json").write_text(json.dumps(_jsonable(summary), indent=1))
    return summary


def run_processes(options: ProcessOptions) -> dict[str, Any]:
    """Run one mission as four processes; returns summary.json's content (also after a failure,
    once every process is stopped, the error is raised)."""
    start = time.monotonic()
    mission = ProcessMission(options)
    try:
        mission.start()
        mission.wait_for_mission()
    finally:
        mission.stop()
    return write_outputs(mission, time.monotonic() - start)


def parse_args(argv: list[str] | None) -> ProcessOptions:
    parser = argparse.ArgumentParser(prog="haps_bringup.multiprocess", description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=None, help="mission YAML merged over the defaults")
    parser.add_argument("--out", type=Path, default=None, help="run folder (default outputs/run_<date>_<time>)")
    parser.add_argument("--echo-rate-hz", type=float, default=25.0, help="bound on /downlink/echo messages per s")
    parser.add_argument("--timeout", type=float, default=1800.0, help="wall-time limit in seconds")
    args = parser.parse_args(argv)
    return ProcessOptions(params_path=args.params, out_dir=args.out, echo_rate_hz=args.echo_rate_hz,
                          timeout_s=args.timeout)


def main(argv: list[str] | None = None) -> int:
    from haps_model.params import ParameterError

    try:
        summary = run_processes(parse_args(argv))
    except (ParameterError, FileNotFoundError, ValueError) as exc:
        print(f"haps multiprocess: {exc}", file=sys.stderr)
        return 2
    except (RuntimeError, TimeoutError) as exc:
        print(f"haps multiprocess: mission failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("haps multiprocess: interrupted; every node process was stopped", file=sys.stderr)
        return 130
    clean = all(p["returncode"] == 0 for p in summary["processes"].values())
    print(json.dumps({k: summary[k] for k in ("run_dir", "completed", "coverage_km2", "wall_s")}, indent=2))
    return 0 if clean and summary["completed"] else 1


if __name__ == "__main__":
    sys.exit(main())
