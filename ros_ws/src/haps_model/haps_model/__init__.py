"""The HAPs-SAR system model of the paper (Sec. II and the constraints of P1), ROS-free.

Modules: ``schema`` (every ROS parameter once: type, unit, range, description, runtime changes),
``params`` (YAML loading and validation), ``atmosphere`` (eq. 30-32), ``geometry``
(eq. 1-16, C1-C7), ``radar`` (eq. 17-23), ``link`` (eq. 24-28), ``energy`` (eq. 29-38) and
``schedule`` (full schedules and ``evaluate``, the constraint check of P1), ``transitions`` (the ring
transfers and the mission timeline) and ``flight_state`` (``FlightState``: a measured state located in the
plan in force, the battery booked from it, the equivalent E_Ini'); the other types that cross the wire:
``echo_block`` (``EchoBlock``) and ``scene`` (``Scene``, ``scene_from_parameters``).
"""

from .flight_state import FlightState
from .params import ModelParams, ParameterError, load_params
from .schedule import ConstraintReport, Schedule, build_schedule, evaluate, least_powers, sweep_kinematics

__all__ = [
    "FlightState",
    "ModelParams",
    "ParameterError",
    "load_params",
    "Schedule",
    "ConstraintReport",
    "build_schedule",
    "evaluate",
    "least_powers",
    "sweep_kinematics",
]
