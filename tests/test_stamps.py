"""Sim seconds <-> builtin_interfaces Time / Duration (haps_interfaces.stamps), the one conversion the codecs
use: rounded to the nanosecond as a whole, so a fraction that rounds up carries into the seconds."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from haps_interfaces.plan_codec import schedule_to_msg
from haps_interfaces.stamps import seconds_to_duration, seconds_to_time, time_to_seconds
from test_sim_helpers import default_plan

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize(
    ("seconds", "expected"),
    [
        (0.0, (0, 0)),
        (1.25, (1, 250_000_000)),
        (2.9999999999, (3, 0)),
        (7.0000000004, (7, 0)),
        (59.999999999, (59, 999_999_999)),
    ],
)
def test_seconds_split_into_whole_seconds_and_nanoseconds(seconds, expected):
    stamp, duration = seconds_to_time(seconds), seconds_to_duration(seconds)
    assert (stamp.sec, stamp.nanosec) == expected and (duration.sec, duration.nanosec) == expected
    assert time_to_seconds(stamp) == pytest.approx(seconds, abs=0.5e-9)


def test_plan_points_start_at_the_slot_starts_to_the_nanosecond():
    _, schedule = default_plan()
    msg = schedule_to_msg(schedule, seconds_to_time(1.0))
    starts_ns = [p.time_from_start.sec * 1_000_000_000 + p.time_from_start.nanosec for p in msg.points]
    assert starts_ns == [round(n * schedule.slot_duration_s * 1e9) for n in range(len(msg.points))]


def test_no_other_module_converts_stamps_to_seconds_by_hand():
    """The packages and benchmarks read a stamp as seconds through time_to_seconds only (issue 14: stamp
    conversions in 7 places)."""
    pattern = re.compile(r"\.nanosec\s*\*\s*1e-9|1e-9\s*\*\s*[\w.]+\.nanosec|\.nanosec\s*/\s*1e9")
    assert pattern.search("t = msg.stamp.sec + msg.stamp.nanosec * 1e-9")
    sources = [*ROOT.glob("ros_ws/src/*/*/*.py"), *ROOT.glob("benchmarks/*.py")]
    hand_made = [
        f"{path.relative_to(ROOT)}:{text.count(chr(10), 0, match.start()) + 1}"
        for path in sorted(sources)
        if path.name != "stamps.py"
        for text in [path.read_text()]
        for match in pattern.finditer(text)
    ]
    assert len(sources) > 50 and not hand_made, f"use haps_interfaces.stamps.time_to_seconds: {hand_made}"
