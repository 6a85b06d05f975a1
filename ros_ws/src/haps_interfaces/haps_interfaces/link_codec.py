"""Link telemetry <-> sensor_msgs/JointState named scalars (``/downlink/state``, docs/interfaces.md).

Each ``name``/``position`` pair is one scalar; ``velocity`` and ``effort`` stay empty. The decoder
checks that exactly the documented names are present (any order, no duplicates; ``OPTIONAL_NAMES`` may be
absent, from recordings that predate them, and decode as NaN) and that every value is a number, and raises
``LinkStateError`` (a ValueError) naming the defect.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from builtin_interfaces.msg import Time
from sensor_msgs.msg import JointState

LINK_STATE_NAMES = (
    "slot",
    "capacity_bps",
    "required_bps",
    "distance_m",
    "p_com_w",
    "buffer_bits",
    "buffer_capacity_bits",
    "delivered_bits",
    "dropped_blocks",
    "generated_blocks",
)
"""The scalars of /downlink/state, in publication order (units in the names; counts are plain)."""

OPTIONAL_NAMES = ("buffer_capacity_bits",)
"""Names a recording made before they were published lacks: decoded as NaN (unknown), so old MCAP files replay."""


class LinkStateError(ValueError):
    """A /downlink/state message does not follow the documented convention."""


def link_state_to_msg(state: Mapping[str, float], stamp: Time) -> JointState:
    """A JointState carrying ``state[name]`` for every name of LINK_STATE_NAMES (extra keys ignored)."""
    missing = [name for name in LINK_STATE_NAMES if name not in state]
    if missing:
        raise LinkStateError(f"link state lacks {missing} (needs {list(LINK_STATE_NAMES)})")
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(LINK_STATE_NAMES)
    msg.position = [float(state[name]) for name in LINK_STATE_NAMES]
    return msg


def msg_to_link_state(msg: JointState) -> dict[str, float]:
    """Decode a /downlink/state message into ``{name: value}``; raises LinkStateError if malformed."""
    names = list(msg.name)
    values = list(msg.position)
    if len(names) != len(values):
        raise LinkStateError(f"link state has {len(names)} names but {len(values)} positions")
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise LinkStateError(f"link state repeats {duplicates}")
    unknown = sorted(set(names) - set(LINK_STATE_NAMES))
    missing = [n for n in LINK_STATE_NAMES if n not in names and n not in OPTIONAL_NAMES]
    if unknown or missing:
        raise LinkStateError(f"link state names: unexpected {unknown}, missing {missing}")
    state = dict(zip(names, (float(v) for v in values)))
    for name, value in state.items():
        if not math.isfinite(value):
            raise LinkStateError(f"link state {name} = {value!r} is not finite")
    for name in ("slot", "dropped_blocks", "generated_blocks"):
        value = state[name]
        if not (math.isfinite(value) and value >= 0 and value == int(value)):
            raise LinkStateError(f"link state {name} = {value!r} is not a non-negative whole number")
    for name in OPTIONAL_NAMES:
        state.setdefault(name, math.nan)
    return {name: state[name] for name in LINK_STATE_NAMES}
