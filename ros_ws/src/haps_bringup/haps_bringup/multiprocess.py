"""The mission with every node in its own OS process, finding the others over DDS (loopback only).

    python -m haps_bringup.multiprocess [--params my.yaml] [--out outputs/<run>] [--namespace /haps1]

Each node runs from its console entry (``ros2 run <pkg> <exe>`` where the ROS 2 CLI exists, else the
colcon-installed ``<prefix>/lib/<pkg>/<exe>``) with ``--ros-args --params-file <run>/params.yaml`` and
nothing else a user would not type: the simulator paces itself to the ground station and the recorder
(flow control, haps_interfaces.flow), so the processes may start in any order.

Process hygiene: each node gets its own process group (``ros2 run`` is a wrapper that does not pass
SIGINT on), and every signal goes to the whole group: SIGINT, then SIGTERM, then SIGKILL after a grace
period. Members of a group still alive after its leader exited are reported and killed.

Isolation: the run uses the user's ROS_DOMAIN_ID if set, else a private one leased for the run
(haps_bringup.domains); ``--namespace`` moves the whole graph.

``summary.json`` says ``"completed": true`` only when the simulator flew the whole plan, every process
exited 0 with no orphan, and the recording holds exactly what each node says it published, per topic.
"""

from __future__ import annotations

import argparse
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

from haps_interfaces.environment import default_localhost_discovery

from .domains import DomainLease, lease_domain
from .mission import MissionOptions, default_run_dir, effective_parameters
from .progress import ProgressLine

#: (name, package, executable), in the default start order (any order works).
NODE_ENTRIES: tuple[tuple[str, str, str], ...] = (
    ("recorder", "haps_bringup", "recorder"),
    ("ground_station", "ground_station", "ground_station"),
    ("planner", "haps_planner", "planner"),
    ("platform_sim", "haps_sim", "platform_sim"),
)
NODE_NAMES = tuple(name for name, _, _ in NODE_ENTRIES)


@dataclass
class ProcessOptions:
    params_path: Path | None = None
    out_dir: Path | None = None
    domain_id: int | None = None  # None: ROS_DOMAIN_ID if set, else a leased private id
    namespace: str = "/"
    start_order: tuple[str, ...] = NODE_NAMES
    timeout_s: float = 1800.0
    progress: bool = True
    stop_grace_s: float = 10.0


@dataclass
class NodeProcess:
    name: str
    command: list[str]
    log_path: Path
    popen: subprocess.Popen | None = None
    signals_sent: list[str] = field(default_factory=list)
    orphans_killed: int = 0

    @property
    def returncode(self) -> int | None:
        return None if self.popen is None else self.popen.poll()

    def signal_group(self, sig: signal.Signals) -> bool:
        """Send ``sig`` to the node's whole process group; False if the group is gone."""
        if self.popen is None:
            return False
        try:
            os.killpg(self.popen.pid, sig)
        except ProcessLookupError:
            return False
        self.signals_sent.append(sig.name)
        return True

    def group_alive(self) -> bool:
        if self.popen is None:
            return False
        try:
            os.killpg(self.popen.pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True


def node_command(package: str, executable: str, ros_args: list[str]) -> list[str]:
    """``ros2 run`` where the ROS 2 CLI is installed, else the console entry the colcon build installed."""
    if shutil.which("ros2"):
        return ["ros2", "run", package, executable, "--ros-args", *ros_args]
    from ament_index_python.packages import get_package_prefix

    entry = Path(get_package_prefix(package)) / "lib" / package / executable
    if not entry.is_file():
        raise FileNotFoundError(f"{entry}: console entry of {package}/{executable} missing (run the colcon build)")
    return [str(entry), "--ros-args", *ros_args]


def process_environment(domain_id: int) -> dict[str, str]:
    env = dict(os.environ, PYTHONUNBUFFERED="1", MPLBACKEND="Agg", ROS_DOMAIN_ID=str(domain_id))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return env


def check_namespace(namespace: str) -> str:
    parts = namespace.strip("/").split("/") if namespace.strip("/") else []
    if not namespace.startswith("/") or not all(
        p and (p[0].isalpha() or p[0] == "_") and all(c.isalnum() or c == "_" for c in p) for p in parts
    ):
        raise ValueError(f"namespace: {namespace!r} is not an absolute ROS namespace (e.g. /haps1)")
    return "/" + "/".join(parts)


class PlanWatch:
    """A node in the runner's own process that reads the planner's latched plan/status, so that a
    planner ERROR (no feasible plan) ends the run at once instead of at the time-out."""

    def __init__(self, domain_id: int, namespace: str):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from haps_interfaces import topics
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import BatteryState

        self.context = Context()
        rclpy.init(context=self.context, args=["haps-multiprocess"], domain_id=domain_id)
        self.node = rclpy.create_node("mission_watch", namespace=namespace, context=self.context)
        self.node.create_subscription(
            DiagnosticArray, topics.PLAN_STATUS, self._on_status, topics.QOS[topics.PLAN_STATUS]
        )
        # for the progress line only: the newest sample is enough (best effort, depth 1; not a flow consumer)
        newest = QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(Clock, topics.CLOCK, self._on_clock, newest)
        self.node.create_subscription(BatteryState, topics.BATTERY, self._on_battery, newest)
        self.sim_time_s = 0.0
        self.battery_ratio: float | None = None
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.planner_error: str | None = None

    def _on_status(self, msg) -> None:
        from diagnostic_msgs.msg import DiagnosticStatus

        for status in msg.status:
            if status.name == "planner":
                self.planner_error = status.message if status.level == DiagnosticStatus.ERROR else None

    def _on_clock(self, msg) -> None:
        from haps_interfaces.stamps import time_to_seconds

        self.sim_time_s = time_to_seconds(msg.clock)

    def _on_battery(self, msg) -> None:
        self.battery_ratio = float(msg.percentage)

    def progress_fields(self) -> dict[str, str]:
        fields = {"sim time": f"{self.sim_time_s:7.0f} s"}
        if self.battery_ratio is not None:
            fields["battery"] = f"{100 * self.battery_ratio:5.1f} %"
        if self.planner_error:
            fields["planner"] = self.planner_error[:60]
        return fields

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
        self.namespace = check_namespace(options.namespace)
        unknown = sorted(set(options.start_order) ^ set(NODE_NAMES))
        if unknown or len(options.start_order) != len(NODE_NAMES):
            raise ValueError(f"start_order: {list(options.start_order)} must name each of {list(NODE_NAMES)} once")
        self.out_dir = Path(options.out_dir or default_run_dir())
        self.out_dir.mkdir(parents=True, exist_ok=True)
        (self.out_dir / "logs").mkdir(exist_ok=True)
        extra = {"/**": {"ros__parameters": {"ground_station": {"output_dir": str(self.out_dir)}}}}
        self.params_file = effective_parameters(
            MissionOptions(params_path=options.params_path, extra=extra), self.out_dir
        )
        self.mcap_path = self.out_dir / "mission.mcap"
        self._lease: DomainLease | None = None
        if options.domain_id is None:
            self._lease = lease_domain()
            self.domain_id = self._lease.domain_id
        else:
            self.domain_id = int(options.domain_id)
        self.env = process_environment(self.domain_id)
        entries = {name: (pkg, exe) for name, pkg, exe in NODE_ENTRIES}
        self.processes = [
            NodeProcess(name, node_command(*entries[name], self._ros_args(name)), self.out_dir / "logs" / f"{name}.log")
            for name in options.start_order
        ]

    def _ros_args(self, name: str) -> list[str]:
        args = ["--params-file", str(self.params_file)]
        if self.namespace != "/":
            args += ["-r", f"__ns:={self.namespace}"]
        if name == "recorder":
            args += ["-p", f"output_path:={self.mcap_path}"]
        return args

    def by_name(self, name: str) -> NodeProcess:
        return next(p for p in self.processes if p.name == name)

    def start(self) -> None:
        for proc in self.processes:
            with open(proc.log_path, "wb") as log:  # the child keeps its own descriptor
                proc.popen = subprocess.Popen(
                    proc.command,
                    env=self.env,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    stdin=subprocess.DEVNULL,
                    start_new_session=True,
                )

    def wait_for_mission(self) -> None:
        """Until the sim exits and the ground station has written its outputs; errors name the process."""
        deadline = time.monotonic() + self.options.timeout_s
        sim = self.by_name("platform_sim")
        quality = self.out_dir / "quality.json"
        # the CTSSAR products are the station's last (after the mission's last echo block); a mission that ends
        # early (brown-out) never sends that block, and the station writes them when it is stopped
        ctssar = self.out_dir / "ctssar.json"
        ctssar_deadline = math.inf
        watch = PlanWatch(self.domain_id, self.namespace)
        progress = ProgressLine(enabled=self.options.progress)
        try:
            while (
                sim.returncode is None
                or not quality.exists()
                or (not ctssar.exists() and time.monotonic() < ctssar_deadline)
            ):
                if sim.returncode is not None and ctssar_deadline == math.inf:
                    ctssar_deadline = time.monotonic() + 60.0
                progress.update(watch.progress_fields)
                self._check_alive(deadline)
                if watch.planner_error and sim.returncode is None:
                    raise RuntimeError(f"planner: {watch.planner_error}")
                if sim.returncode not in (None, 0):
                    raise RuntimeError(f"platform_sim exited with {sim.returncode}; see {sim.log_path}")
                if sim.returncode == 0 and not quality.exists():
                    deadline = min(deadline, time.monotonic() + 60.0)  # the station ends the sweep itself
                watch.spin(0.1)
            progress.close(watch.progress_fields)
        finally:
            watch.close()

    def _check_alive(self, deadline: float) -> None:
        for proc in self.processes:
            if proc.name != "platform_sim" and proc.returncode is not None:
                raise RuntimeError(f"{proc.name} exited early with {proc.returncode}; see {proc.log_path}")
        if time.monotonic() > deadline:
            raise TimeoutError(f"mission not finished within {self.options.timeout_s:.0f} s of wall time")

    def stop(self) -> None:
        """Stop every process group: the simulator and planner first, then the ground station, and the
        recorder last after a second, so it records the others' last words."""
        for name in ("platform_sim", "planner", "ground_station"):
            self._stop_one(self.by_name(name))
        if self.by_name("recorder").returncode is None:
            time.sleep(1.0)
        self._stop_one(self.by_name("recorder"))
        if self._lease is not None:
            self._lease.release()

    def _stop_one(self, proc: NodeProcess) -> None:
        if proc.popen is None:
            return
        for sig, grace in ((signal.SIGINT, self.options.stop_grace_s), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if proc.returncode is not None:
                break
            proc.signal_group(sig)
            try:
                proc.popen.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                continue
        self._reap_group(proc)

    def _reap_group(self, proc: NodeProcess) -> None:
        """Members of the group left behind by an exited leader (a wrapper's child) are orphans: kill them."""
        end = time.monotonic() + self.options.stop_grace_s
        while proc.group_alive() and time.monotonic() < end:
            time.sleep(0.1)
        if proc.group_alive():
            proc.orphans_killed += 1
            proc.signal_group(signal.SIGKILL)

    def process_report(self) -> dict[str, Any]:
        return {
            p.name: {
                "command": p.command,
                "returncode": p.returncode,
                "signals": p.signals_sent,
                "orphans_killed": p.orphans_killed,
                "log": str(p.log_path),
            }
            for p in self.processes
        }

    def published_counts(self) -> dict[str, int]:
        """Per topic, what the nodes say they published (the line each writes at exit)."""
        from haps_interfaces.ledger import parse_log_line

        counts: Counter = Counter()
        for proc in self.processes:
            if proc.log_path.exists():
                counts.update(parse_log_line(proc.log_path.read_text(errors="replace")) or {})
        return dict(counts)


# --------------------------------------------------------------------------------------- outputs


def recording_facts(mcap_path: Path, namespace: str = "/") -> dict[str, Any]:
    """What summary.json needs from the recording: counts, last link state and battery, plan status,
    the simulator's final power status, the link margin over the sweeps."""
    from haps_interfaces import topics
    from haps_interfaces.mcap_reader import McapBagReader
    from rclpy.serialization import deserialize_message

    from .recorder_node import message_class

    name = {
        key: topics.absolute(key, namespace)
        for key in (topics.DOWNLINK_STATE, topics.BATTERY, topics.PLAN_STATUS, topics.DIAGNOSTICS, topics.PLAN_SCHEDULE)
    }
    facts: dict[str, Any] = {"counts": Counter(), "min_margin_bps": math.inf}
    for m in McapBagReader(mcap_path).messages():
        facts["counts"][m.topic] += 1
        if m.topic not in name.values():
            continue
        msg = deserialize_message(m.data, message_class(m.type_name))
        if m.topic == name[topics.DOWNLINK_STATE]:
            state = dict(zip(msg.name, msg.position))
            facts["link_state"] = state
            if state.get("slot", 0) >= 1:
                facts["min_margin_bps"] = min(facts["min_margin_bps"], state["capacity_bps"] - state["required_bps"])
        elif m.topic == name[topics.BATTERY]:
            facts["battery_ratio"] = float(msg.percentage)
            facts["battery_min_ratio"] = min(facts.get("battery_min_ratio", 1.0), float(msg.percentage))
        elif m.topic == name[topics.PLAN_SCHEDULE]:
            facts["schedule_msg"] = msg
        else:
            for status in msg.status:
                if status.name == "planner":
                    facts["plan_status"] = {
                        "level": int.from_bytes(status.level, "little"),
                        "message": status.message,
                        **{kv.key: kv.value for kv in status.values},
                    }
                elif status.name == "platform_sim: power":
                    facts["power_status"] = {"level": int.from_bytes(status.level, "little"), "message": status.message}
    facts["counts"] = dict(facts["counts"])
    return facts


def write_outputs(mission: ProcessMission, wall_s: float) -> dict[str, Any]:
    """summary.json (+ plan.json and the mission figures when the plan was recorded); returns the summary."""
    from ground_station.ring_station import CTSSAR_FILES
    from ground_station.station import OUTPUT_FILES  # the station's products: key -> file name in the run folder
    from haps_interfaces.plan_codec import msg_to_schedule
    from haps_model.jsonio import read_json, write_json
    from haps_model.params import load_params
    from haps_model.transitions import slot_start_times_s

    from .mission_figures import mission_figures
    from .report import (
        MAX_REJECTION_REASONS,
        LinkSummary,
        MessageSummary,
        MissionSummary,
        c8_counts,
        count_mismatches,
        ctssar_summary,
        image_summary,
    )

    out_dir = mission.out_dir
    quality = read_json(out_dir / "quality.json") if (out_dir / "quality.json").exists() else {}
    ctssar = read_json(out_dir / "ctssar.json") if (out_dir / "ctssar.json").exists() else None
    facts = recording_facts(mission.mcap_path, mission.namespace) if mission.mcap_path.exists() else {"counts": {}}
    status, state = facts.get("plan_status", {}), facts.get("link_state", {})
    c8 = quality.get("c8", {})
    figures: list[str] = []
    altitudes_m = battery_plan_final_ratio = None
    if "schedule_msg" in facts:
        params = load_params(mission.params_file)
        p = params
        schedule = msg_to_schedule(
            facts["schedule_msg"], p.mission.num_sweeps, p.mission.slot_duration_s, p.energy.battery_initial_j
        )
        plan_doc = {
            "source": "recorded plan/schedule and plan/status",
            "status": status,
            "N_star": schedule.slots_per_sweep,
            "altitudes_m": schedule.sweep_altitudes_m.tolist(),
            "energy_final_j": float(schedule.energy_j[-1]),
        }
        write_json(out_dir / "plan.json", plan_doc)
        altitudes_m = plan_doc["altitudes_m"]
        battery_plan_final_ratio = plan_doc["energy_final_j"] / p.energy.battery_capacity_j
        starts = slot_start_times_s(params, schedule)
        figures = [
            path.name for path in mission_figures(mission.mcap_path, schedule, out_dir, starts, mission.namespace)
        ]
    power = facts.get("power_status", {})
    published = dict(sorted(mission.published_counts().items()))
    mismatches = count_mismatches(published, facts["counts"])
    processes = mission.process_report()
    flown = power.get("level") == 0 and "complete" in power.get("message", "")
    clean = all(p["returncode"] == 0 and not p["orphans_killed"] for p in processes.values())
    # the power status is ERROR only for a brown-out; the recording has its message, not the simulator's record
    brownout = {"message": power["message"]} if power.get("level") == 2 else None
    return MissionSummary(
        run_dir=str(out_dir),
        mode="processes",
        namespace=mission.namespace,
        domain_id=mission.domain_id,
        completed=bool(flown and clean and not mismatches and published),
        completion={"plan_flown": flown, "processes_clean": clean, "recorded_equals_published": not mismatches},
        brownout=brownout,
        N_star=int(status["N_star"]) if "N_star" in status else None,
        altitudes_m=altitudes_m,
        coverage_km2=float(status["coverage_km2"]) if "coverage_km2" in status else None,
        coverage_measured_km2=((ctssar or {}).get("coverage") or {}).get("measured_km2"),
        coverage_paper_km2=float(status["coverage_paper_km2"]) if "coverage_paper_km2" in status else None,
        energy_Wh={"planned": float(status["energy_used_wh"]) if "energy_used_wh" in status else None},
        battery_final_ratio=facts.get("battery_ratio"),
        battery_min_ratio=facts.get("battery_min_ratio"),
        battery_plan_final_ratio=battery_plan_final_ratio,
        link=LinkSummary(
            min_margin_bps=facts.get("min_margin_bps"),
            dropped_blocks=int(state.get("dropped_blocks", 0)),
            c8_violations=c8.get("violations"),
            c8=c8_counts(c8),
            downlink=None,
        ),
        image=image_summary(quality),
        outputs={
            key: str(out_dir / name)
            for key, name in {**OUTPUT_FILES, **CTSSAR_FILES}.items()
            if (out_dir / name).exists()
        },
        echo_rejected={
            "count": quality.get("rejected_blocks", 0),
            "reasons": list(quality.get("rejections", [])[:MAX_REJECTION_REASONS]),
        },
        messages=MessageSummary(
            published_by_topic=published,
            recorded=facts["counts"],
            mismatches=mismatches,
            published=None,
            echo_generated=int(state.get("generated_blocks", 0)),
            echo_received_by_ground_station=c8.get("blocks_received"),
        ),
        ctssar=ctssar_summary(ctssar),
        figures=figures,
        processes=processes,
        wall_s=wall_s,
    ).write(out_dir)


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
    parser.add_argument("--namespace", default="/", help="namespace of the whole graph (default /)")
    parser.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help="ROS domain id (default: ROS_DOMAIN_ID if set, else a free private one)",
    )
    parser.add_argument("--timeout", type=float, default=1800.0, help="wall-time limit in seconds")
    parser.add_argument("--quiet", action="store_true", help="no progress line")
    args = parser.parse_args(argv)
    return ProcessOptions(
        params_path=args.params,
        out_dir=args.out,
        namespace=args.namespace,
        domain_id=args.domain_id,
        timeout_s=args.timeout,
        progress=not args.quiet,
    )


def main(argv: list[str] | None = None) -> int:
    from haps_model.jsonio import dumps
    from haps_model.params import ParameterError

    default_localhost_discovery()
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
    print(dumps({k: summary[k] for k in ("run_dir", "completed", "coverage_km2", "wall_s")}, indent=2))
    return 0 if summary["completed"] else 1


if __name__ == "__main__":
    sys.exit(main())
