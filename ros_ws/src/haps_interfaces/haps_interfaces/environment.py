"""Process environment every entry point of the project sets before it touches DDS."""

from __future__ import annotations

import os


def default_localhost_discovery() -> None:
    """DDS discovery on loopback unless the user chose otherwise: a user who sets
    ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` for a multi-host graph keeps it."""
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
