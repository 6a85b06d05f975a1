"""Topic names and the QoS chosen for each (docs/interfaces.md is the table of record).

Names are relative (``-r __ns:=/haps1`` moves the whole graph, ``/clock`` included: every node of the
project remaps its time source to its namespace's ``clock``, see ``node_arguments``); the service is private
to the planner. ``absolute`` gives the name a recording holds for a graph in a namespace.

Latched topics (the plan, the final multi-look image) are reliable + transient_local with depth 1 so a late
subscriber gets the last value; streams are reliable with a history deep enough that a burst
(one slot of echo blocks, a backlog flush) never overwrites an undelivered sample in-process.

The names import without rclpy (the codecs and the ROS-free cores use them); the QoS profiles are rclpy
objects, so ``latched``, ``stream`` and ``QOS`` (built on first use) load rclpy only when a node asks.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from rclpy.qos import QoSProfile

CLOCK = "clock"
PLAN_PATH = "plan/path"
PLAN_SCHEDULE = "plan/schedule"
PLAN_SETPOINT = "plan/setpoint"
PLAN_STATUS = "plan/status"
#: the plan the simulator flies: the planner's first plan, then after every in-flight adoption the flown slots
#: with the adopted remainder (MissionSimulator.adopt_plan); the ground station's C8 monitor follows it
PLAN_IN_FORCE = "platform_sim/plan"
REPLAN_SERVICE = "~/replan"
ODOM = "odom"
BATTERY = "battery"
DOWNLINK_STATE = "downlink/state"
DOWNLINK_ECHO = "downlink/echo"
DIAGNOSTICS = "diagnostics"
SUBAPERTURE_IMAGE = "ground_station/subaperture_image"
#: the CSAR image so far, one message per sub-aperture formed: the coherent image (or, with
#: ground_station.coherent_image false, the running multi-look); the last one is the final product
IMAGE = "ground_station/image"
MULTILOOK_IMAGE = "ground_station/multilook_image"  # the final non-coherent multi-look, latched, once
#: one CTSSAR ring tile image per tile as it is formed (frame_id ring_tile_<gate>: a grid about the tile centre)
RING_TILE_IMAGE = "ground_station/ring_tile"

#: The remap every node of the project adds for itself: rclpy's time source subscribes the absolute /clock;
#: this points it at ``<namespace>/clock``, where the graph's simulator publishes (a no-op in the root
#: namespace). A user's own ``-r /clock:=...`` on the command line still takes precedence.
CLOCK_REMAP = ("--ros-args", "-r", "/clock:=clock")

MAP_FRAME = "map"
BASE_FRAME = "base_link"


def absolute(name: str, namespace: str = "/") -> str:
    """The fully qualified name of a relative topic in ``namespace`` ('downlink/echo', '/m1' -> '/m1/downlink/echo')."""
    if name.startswith("/"):
        return name
    return f"{namespace.rstrip('/')}/{name}"


def node_arguments() -> dict:
    """Keyword arguments for ``rclpy.node.Node`` that every node of the project passes: the time source remap
    (``CLOCK_REMAP``); global arguments (``--params-file``, ``-r __ns:=``) still apply."""
    return {"cli_args": list(CLOCK_REMAP)}


def latched() -> QoSProfile:
    """Reliable, transient_local, keep_last 1: the last message reaches late subscribers."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def stream(depth: int) -> QoSProfile:
    """Reliable, volatile, keep_last ``depth``."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


def kept(depth: int) -> QoSProfile:
    """Reliable, transient_local, keep_last ``depth``: for the streams the flow control does not gate (the
    station's and the planner's outputs). A subscriber that matches late (the recorder discovering the
    station under load) still gets what was published before, and one that stalls loses nothing within
    ``depth`` samples; ``depth`` is chosen above what one mission publishes (docs/interfaces.md)."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL,
    )


def _qos_table() -> dict[str, QoSProfile]:
    return {
        CLOCK: stream(100),  # a window of flow-controlled steps (haps_interfaces.flow) must fit: depth >= window
        PLAN_PATH: latched(),
        PLAN_SCHEDULE: latched(),
        PLAN_SETPOINT: kept(5000),  # one per slot: 456 by default
        PLAN_STATUS: latched(),
        PLAN_IN_FORCE: kept(20),  # every version (a few per mission) reaches a late subscriber, the last one last
        ODOM: stream(50),
        BATTERY: stream(50),
        DOWNLINK_STATE: stream(100),
        DOWNLINK_ECHO: stream(200),
        DIAGNOSTICS: kept(5000),  # one C8 status per telemetry sample: 1927 by default
        SUBAPERTURE_IMAGE: kept(40),  # 36 of 10 deg per CSAR circle (4 MB each at the default grid)
        IMAGE: kept(40),  # the CSAR image after each sub-aperture (4 MB each at the default grid)
        MULTILOOK_IMAGE: latched(),
        RING_TILE_IMAGE: kept(100),  # 24 tiles by default (0.6 MB each at 384 px), all kept for a late subscriber
    }


def __getattr__(name: str) -> Any:
    """``QOS``, the profile of every topic, built on first access (PEP 562) so the names stay ROS-free."""
    if name == "QOS":
        globals()["QOS"] = table = _qos_table()
        return table
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
