"""Sim seconds <-> builtin_interfaces/Time, the one conversion every node, codec and runner uses."""

from __future__ import annotations

from builtin_interfaces.msg import Time

NS_PER_S = 1_000_000_000


def seconds_to_time(t_s: float) -> Time:
    """Seconds -> builtin_interfaces/Time (rounded to the nanosecond)."""
    ns = int(round(t_s * 1e9))
    return Time(sec=ns // NS_PER_S, nanosec=ns % NS_PER_S)


def time_to_seconds(stamp: Time) -> float:
    """builtin_interfaces/Time (or anything with ``sec`` and ``nanosec``) -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9
