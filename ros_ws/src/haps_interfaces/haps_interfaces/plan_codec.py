"""Plan <-> trajectory_msgs/JointTrajectory (``/plan/schedule``) and nav_msgs/Path (``/plan/path``).

Column names carry units (docs/interfaces.md); a received plan is checked for the names, the
slot count and finite values, and a malformed one raises ``ValueError`` naming what is wrong.
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from haps_model.schedule import Schedule
from nav_msgs.msg import Path
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from .stamps import seconds_to_duration
from .topics import MAP_FRAME


def schedule_to_msg(schedule: Schedule, stamp: Time) -> JointTrajectory:
    """One trajectory point per slot; positions in ``Schedule.COLUMNS`` order."""
    msg = JointTrajectory()
    msg.header.stamp = stamp
    msg.header.frame_id = MAP_FRAME
    msg.joint_names = list(Schedule.COLUMNS)
    table = schedule.columns()
    for n, row in enumerate(table):
        msg.points.append(
            JointTrajectoryPoint(
                positions=row.tolist(), time_from_start=seconds_to_duration(n * schedule.slot_duration_s)
            )
        )
    return msg


def setpoint_to_msg(schedule: Schedule, slot_index: int, stamp: Time) -> JointTrajectory:
    """The single point of slot ``slot_index`` (0-based), same column names as the plan."""
    msg = JointTrajectory()
    msg.header.stamp = stamp
    msg.header.frame_id = MAP_FRAME
    msg.joint_names = list(Schedule.COLUMNS)
    row = schedule.columns()[slot_index]
    msg.points.append(
        JointTrajectoryPoint(
            positions=row.tolist(), time_from_start=seconds_to_duration(slot_index * schedule.slot_duration_s)
        )
    )
    return msg


def msg_to_schedule(msg: JointTrajectory, num_sweeps: int, slot_duration_s: float, energy_initial_j: float) -> Schedule:
    """Decode a received plan; raises ValueError naming the defect of a malformed message."""
    if list(msg.joint_names) != list(Schedule.COLUMNS):
        raise ValueError(f"plan columns {list(msg.joint_names)} are not {list(Schedule.COLUMNS)}")
    count = len(msg.points)
    if count == 0 or count % num_sweeps:
        raise ValueError(f"plan has {count} slots, not a positive multiple of num_sweeps={num_sweeps}")
    table = np.array([list(p.positions) for p in msg.points], dtype=float)
    if table.shape != (count, len(Schedule.COLUMNS)):
        raise ValueError(
            f"plan points have {table.shape[1] if table.ndim == 2 else '?'} values, expected {len(Schedule.COLUMNS)}"
        )
    if not np.all(np.isfinite(table)):
        row = int(np.argwhere(~np.isfinite(table))[0][0])
        raise ValueError(f"plan slot {row + 1} holds a non-finite value")
    return Schedule.from_columns(table, count // num_sweeps, num_sweeps, slot_duration_s, energy_initial_j)


def schedule_to_path(schedule: Schedule, stamp: Time) -> Path:
    """The slot positions as a nav_msgs/Path for viewers (orientation along the flight direction)."""
    path = Path()
    path.header.stamp = stamp
    path.header.frame_id = MAP_FRAME
    heading = np.arctan2(schedule.y_m, schedule.x_m) + math.pi / 2.0  # counter-clockwise circles
    for x, y, z, yaw in zip(schedule.x_m, schedule.y_m, schedule.z_m, heading):
        pose = PoseStamped()
        pose.header = path.header
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = float(x), float(y), float(z)
        pose.pose.orientation.z = math.sin(yaw / 2.0)
        pose.pose.orientation.w = math.cos(yaw / 2.0)
        path.poses.append(pose)
    return path
