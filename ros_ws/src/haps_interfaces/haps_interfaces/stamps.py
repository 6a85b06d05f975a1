"""Sim seconds <-> builtin_interfaces/Time (and -> Duration), the one conversion every node, codec and runner
uses."""

from __future__ import annotations

from builtin_interfaces.msg import Duration, Time

NS_PER_S = 1_000_000_000


def seconds_to_time(t_s: float) -> Time:
    """Seconds -> builtin_interfaces/Time (rounded to the nanosecond)."""
    sec, nanosec = _split_ns(t_s)
    return Time(sec=sec, nanosec=nanosec)


def seconds_to_duration(duration_s: float) -> Duration:
    """Seconds -> builtin_interfaces/Duration (rounded to the nanosecond; 2.9999999999 s is 3 s, not 2 s)."""
    sec, nanosec = _split_ns(duration_s)
    return Duration(sec=sec, nanosec=nanosec)


def _split_ns(t_s: float) -> tuple[int, int]:
    """(whole seconds, nanoseconds) of ``t_s`` rounded to the nanosecond as a whole, so a carry reaches sec."""
    ns = int(round(t_s * 1e9))
    return ns // NS_PER_S, ns % NS_PER_S


def time_to_seconds(stamp: Time) -> float:
    """builtin_interfaces/Time (or anything with ``sec`` and ``nanosec``) -> seconds."""
    return stamp.sec + stamp.nanosec * 1e-9
