"""``haps-mission``: the whole mission in one process, every node in one executor.

    haps-mission [--params my.yaml] [--out outputs/<run>] [--no-record] [--quiet]

The planner, the platform simulator, the ground station and the recorder are composed in one
rclpy context and one SingleThreadedExecutor; every node reads the same effective parameter file
(the defaults with the user's file merged over them, saved as ``params.yaml`` in the run folder)
through ``--ros-args --params-file``, exactly as it would under ``ros2 run``. The run folder gets
``mission.mcap`` (+ ``metadata.yaml``), ``plan.json``, ``summary.json``, figures and images.
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from haps_interfaces.environment import default_localhost_discovery
from haps_model import schema
from haps_model.jsonio import dumps
from haps_model.params import ParameterError, from_flat, load_document

from .progress import ProgressLine
from .report import write_summary

default_localhost_discovery()
os.environ.setdefault("MPLBACKEND", "Agg")


@dataclass
class MissionOptions:
    params_path: Path | None = None
    out_dir: Path | None = None
    record: bool = True
    progress: bool = True
    domain_id: int | None = None
    timeout_s: float = 1800.0
    extra: dict[str, Any] = field(default_factory=dict)
    plan_extras: bool = True  # benchmarks, second solve with the moved base station, Figs. 4-9 (False: plan.json only)


def default_run_dir(root: Path = Path("outputs")) -> Path:
    return root / dt.datetime.now().strftime("run_%Y%m%d_%H%M%S")


def effective_parameters(options: MissionOptions, out_dir: Path) -> Path:
    """Defaults + user file (+ programmatic overrides) written as one ROS 2 params file."""
    from haps_model.params import deep_merge, normalise_node_keys

    document = load_document(options.params_path)
    if options.extra:
        document = deep_merge(document, normalise_node_keys(options.extra))
    path = out_dir / "params.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    validate_parameters(path)
    return path


def validate_parameters(path: Path) -> None:
    """Reject unknown keys and bad values of every section before any node starts: rclpy silently ignores a
    params-file entry no node declares, so a misspelt key would otherwise run the mission with the default.
    Each value against its field of haps_model.schema, then the relations of each node's sections."""
    from ground_station.config import config_from_parameters
    from haps_model.scene import scene_from_parameters
    from haps_planner.settings import settings_from_values
    from haps_sim.parameters import split_parameters

    from .faults import faults_from_document

    document = load_document(path)
    schema.validate_document(document)  # every section, the scene included: unknown keys, types, ranges
    own_section = {
        "planner": lambda v: settings_from_values(schema.subtree(v, "planner")),
        "platform_sim": split_parameters,
        "ground_station": lambda v: _check_station(v, config_from_parameters, scene_from_parameters),
    }
    for node, check in own_section.items():  # what each node gets: /** with its own section merged over it
        values = schema.node_values(document, node)
        from_flat(values)  # model relations (altitudes, beam edges, battery)
        if "scene" in schema.NODE_SECTIONS[node]:
            scene_from_parameters(schema.subtree(values, "scene"))
        check(values)
    faults_from_document(document)


def _check_station(values, config_from_parameters, scene_from_parameters) -> None:
    """The station's own section, and its scene against its map grid (a target off the grid is an error)."""
    from ground_station.quality import check_on_grid

    config = config_from_parameters(schema.subtree(values, "ground_station"))
    scene = scene_from_parameters(schema.subtree(values, "scene"))
    try:
        check_on_grid(config.imaging.grid, scene.positions_m)
    except ValueError as exc:
        raise ParameterError(f"scene.target_east_m/target_north_m vs the map grid: {exc}") from None


class Mission:
    """The composed graph of one mission run (in-process, one executor)."""

    def __init__(self, options: MissionOptions):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor

        self.options = options
        self.out_dir = Path(options.out_dir or default_run_dir())
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.params_file = effective_parameters(options, self.out_dir)
        from .faults import FaultDriver, faults_from_document  # fault scenarios (docs/faults.md)

        self.faults = FaultDriver(faults_from_document(yaml.safe_load(self.params_file.read_text())))
        self.context = Context()
        init_kwargs = {} if options.domain_id is None else {"domain_id": options.domain_id}
        # Global arguments of the context: every node reads the one params file, as under ros2 run.
        rclpy.init(
            context=self.context,
            args=["haps-mission", "--ros-args", "--params-file", str(self.params_file)],
            **init_kwargs,
        )
        self.executor = SingleThreadedExecutor(context=self.context)
        self.nodes: dict[str, Any] = {}
        self.ledgers: list = []  # every node's PublicationLedger (haps_interfaces.ledger), a dead one's too
        try:
            self._create_nodes()
        except BaseException:
            self.close()
            raise

    def _node_kwargs(self) -> dict[str, Any]:
        return {"context": self.context}

    def _create_nodes(self) -> None:
        from ground_station.ground_station_node import GroundStationNode
        from haps_planner.planner_node import PlannerNode
        from haps_sim.platform_sim_node import PlatformSimNode
        from rclpy.parameter import Parameter

        kwargs = self._node_kwargs()
        if self.options.record:
            from .recorder_node import Recorder

            self.nodes["recorder"] = Recorder(
                output_path=str(self.out_dir / "mission.mcap"),
                discovery_period_s=0.2,
                exclude_topics=["/parameter_events", "/rosout"],
                **kwargs,
                parameter_overrides=[Parameter("use_sim_time", value=True)],
            )
        self.nodes["ground_station"] = GroundStationNode(
            **kwargs, parameter_overrides=[Parameter("ground_station.output_dir", value=str(self.out_dir))]
        )
        sim_overrides = self.faults.overrides("platform_sim")  # e.g. a smaller battery than the plan assumes
        # the same flow control as across processes: the sim never outruns the station, the recorder or a
        # re-plan from the flown state (the planner holds its acknowledgement while one is due)
        consumers = ["ground_station", "recorder", "planner"] if self.options.record else ["ground_station", "planner"]
        sim_overrides.append(Parameter("platform_sim.flow_consumers", value=consumers))
        self.nodes["platform_sim"] = PlatformSimNode(**kwargs, parameter_overrides=sim_overrides)
        self.nodes["planner"] = PlannerNode(**kwargs)
        self.ledgers += [node.ledger for name, node in self.nodes.items() if name != "recorder"]
        for name, node in self.nodes.items():
            if name != "platform_sim":  # joins once the plan exists: its as-fast-as-possible timer would
                self.executor.add_node(node)  # otherwise starve the planner's solver thread of the GIL
        self.faults.attach(self)

    def published_by_topic(self) -> dict[str, int]:
        """What the nodes published, per topic (the counts the recording is compared with)."""
        counts: dict[str, int] = {}
        for ledger in self.ledgers:
            for topic, count in ledger.counts.items():
                counts[topic] = counts.get(topic, 0) + count
        return counts

    @property
    def sim(self):
        return self.nodes["platform_sim"]

    def wait_for_plan(self, progress: ProgressLine, deadline: float) -> None:
        """Spin the graph without the simulator until the planner has published a plan."""
        planner = self.nodes["planner"]
        while planner.last_result is None:
            self.executor.spin_once(timeout_sec=0.1)
            progress.update(lambda: self._progress_fields(planner))
            if planner.last_status and planner.last_status[0] == "ERROR" and not planner.is_solving():
                raise RuntimeError(f"planner: {planner.last_status[1]}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"no plan within {self.options.timeout_s:.0f} s of wall time")
        self.executor.add_node(self.sim)

    def spin(self) -> None:
        """Spin until the simulator has flown the whole plan (or browned out) and all is delivered."""
        progress = ProgressLine(enabled=self.options.progress)
        deadline = time.monotonic() + self.options.timeout_s
        planner = self.nodes["planner"]
        self.wait_for_plan(progress, deadline)
        while not self.sim.finished:
            self.executor.spin_once(timeout_sec=0.05)
            self.faults.on_turn(self)
            progress.update(lambda: self._progress_fields(planner))
            if time.monotonic() > deadline:
                raise TimeoutError(f"mission did not finish within {self.options.timeout_s:.0f} s of wall time")
        self.faults.before_finish(self)
        self._drain()
        progress.close(lambda: self._progress_fields(planner))

    def _drain(self, quiet_s: float = 0.5, limit_s: float = 30.0) -> None:
        """Let the last messages reach the ground station and the recorder."""
        station = self.nodes["ground_station"]
        published = self.faults.echo_expected_at_station(self)  # = echo published when no fault restarts the GS
        start = time.monotonic()
        while time.monotonic() - start < limit_s:
            self.executor.spin_once(timeout_sec=0.02)
            if station.blocks_received >= published and time.monotonic() - start > quiet_s:
                break

    def _spin_for(self, duration_s: float) -> None:
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def _progress_fields(self, planner) -> dict[str, str]:
        progress = self.sim.progress()
        if progress is None:
            state = "solving" if planner.is_solving() else (planner.last_status or ("", "waiting"))[1]
            return {"phase": "planning", "status": state[:60]}
        fields = {
            "sim time": f"{progress.time_s:7.0f}/{progress.end_time_s:.0f} s",
            "phase": progress.phase,
            "battery": f"{100 * progress.battery_ratio:5.1f} %",
        }
        if math.isfinite(progress.min_margin_bps):
            fields["min link margin"] = f"{progress.min_margin_bps / 1e6:6.2f} Mbit/s"
        fields["echo blocks"] = f"{progress.echo_published}"
        return fields

    def finish(self, wall_s: float) -> dict[str, Any]:
        """Final image, plan outputs, recorder close, summary.json; returns the summary."""
        station = self.nodes["ground_station"].finalize()
        self._spin_for(1.0)  # the final image and last diagnostics reach the recorder
        planner = self.nodes["planner"]
        if "recorder" in self.nodes:
            self.nodes["recorder"].close()
        return write_summary(
            self.out_dir,
            planner=planner,
            sim=self.sim,
            station=station,
            wall_s=wall_s,
            mcap_path=self.out_dir / "mission.mcap" if "recorder" in self.nodes else None,
            published_by_topic=self.published_by_topic(),
            faults=self.faults.report(self, station),
            plan_extras=self.options.plan_extras,
            domain_id=self.context.get_domain_id(),
        )

    def close(self) -> None:
        import rclpy

        for node in reversed(list(self.nodes.values())):
            try:
                if node in self.executor.get_nodes():
                    self.executor.remove_node(node)
                node.destroy_node()
            except Exception as exc:  # keep closing the rest: a half-closed graph must still release DDS
                print(f"[haps-mission] closing {node.get_name()}: {exc}", file=sys.stderr)
        self.nodes.clear()
        self.executor.shutdown()
        rclpy.try_shutdown(context=self.context)


def run_mission(options: MissionOptions) -> dict[str, Any]:
    """Run one whole mission and return ``summary.json``'s content."""
    start = time.monotonic()
    mission = Mission(options)
    try:
        mission.spin()
        return mission.finish(time.monotonic() - start)
    finally:
        mission.close()


def parse_args(argv: list[str] | None) -> MissionOptions:
    parser = argparse.ArgumentParser(prog="haps-mission", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--params", type=Path, default=None, help="mission YAML (ROS 2 params file); keys not given keep their defaults"
    )
    parser.add_argument("--out", type=Path, default=None, help="run folder (default outputs/run_<date>_<time>)")
    parser.add_argument("--no-record", action="store_true", help="do not record mission.mcap")
    parser.add_argument("--quiet", action="store_true", help="no progress display")
    parser.add_argument("--timeout", type=float, default=1800.0, help="wall-time limit in seconds")
    args = parser.parse_args(argv)
    return MissionOptions(
        params_path=args.params,
        out_dir=args.out,
        record=not args.no_record,
        progress=not args.quiet,
        timeout_s=args.timeout,
    )


def main(argv: list[str] | None = None) -> int:
    try:
        options = parse_args(argv)
        summary = run_mission(options)
    except (ParameterError, FileNotFoundError) as exc:
        print(f"haps-mission: {exc}", file=sys.stderr)
        return 2
    except (RuntimeError, TimeoutError) as exc:
        print(f"haps-mission: mission failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("haps-mission: interrupted; the recording is closed and readable", file=sys.stderr)
        return 130
    print(dumps({k: summary[k] for k in ("run_dir", "coverage_km2", "battery_final_ratio", "wall_s")}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
