"""Figures of the flown mission, read back from its recording (so they show what was recorded):
battery flown vs planned, and the downlink (capacity, required rate, on-board backlog)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from haps_interfaces import topics
from haps_interfaces.mcap_reader import McapBagReader  # noqa: E402
from haps_interfaces.stamps import time_to_seconds  # noqa: E402
from haps_model.schedule import Schedule  # noqa: E402


def read_series(mcap_path: Path, namespace: str = "/") -> dict[str, np.ndarray]:
    """Battery ratio and link telemetry over sim time from the recording of a graph in ``namespace``."""
    BATTERY, LINK = topics.absolute(topics.BATTERY, namespace), topics.absolute(topics.DOWNLINK_STATE, namespace)
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import BatteryState, JointState

    battery_t, battery_ratio, link_t, link_rows, names = [], [], [], [], None
    for message in McapBagReader(mcap_path).messages(topics=[BATTERY, LINK]):
        if message.topic == BATTERY:
            msg = deserialize_message(message.data, BatteryState)
            battery_t.append(time_to_seconds(msg.header.stamp))
            battery_ratio.append(msg.percentage)
        else:
            msg = deserialize_message(message.data, JointState)
            names = list(msg.name)
            link_t.append(time_to_seconds(msg.header.stamp))
            link_rows.append(list(msg.position))
    series = {
        "battery_t_s": np.array(battery_t),
        "battery_ratio": np.array(battery_ratio),
        "link_t_s": np.array(link_t),
    }
    if names:
        table = np.array(link_rows)
        series.update({name: table[:, i] for i, name in enumerate(names)})
    return series


def recorded_counts(mcap_path: Path) -> dict[str, int]:
    """Messages per topic in the recording."""
    return dict(Counter(m.topic for m in McapBagReader(mcap_path).messages(log_time_order=False)))


def mission_figures(
    mcap_path: Path, schedule: Schedule, out_dir: Path, slot_starts_s: np.ndarray, namespace: str = "/"
) -> list[Path]:
    series = read_series(mcap_path, namespace)
    paths = []
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(series["battery_t_s"] / 3600, series["battery_ratio"], label="flown (/battery)")
    ends = slot_starts_s + schedule.slot_duration_s
    ax.plot(ends / 3600, schedule.energy_j / schedule.energy_initial_j, "--", label="planned (plan, slot ends)")
    ax.set_xlabel("sim time [h]")
    ax.set_ylabel("remaining energy / initial")
    ax.set_title("Battery: flown vs planned (gaps between sweeps: ring transitions)")
    ax.grid(alpha=0.3)
    ax.legend()
    paths.append(_save(fig, out_dir / "mission_battery.png"))
    if "capacity_bps" in series:
        fig, (top, middle, bottom) = plt.subplots(3, 1, figsize=(8, 7.5), sharex=True)
        t = series["link_t_s"] / 3600
        top.plot(t, series["capacity_bps"] / 1e6, label="capacity D_c")
        top.plot(t, series["required_bps"] / 1e6, "--", label="required D_min")
        top.set_ylabel("Mbit/s")
        top.set_title("Downlink (C8) as flown")
        top.legend()
        sweeping = series["required_bps"] > 0
        margin = np.full_like(t, np.nan)
        margin[sweeping] = 100 * (series["capacity_bps"][sweeping] / series["required_bps"][sweeping] - 1)
        middle.plot(t, margin, color="tab:green")
        middle.axhline(0.0, color="k", lw=0.8)
        middle.set_ylabel("C8 margin [%]")
        bottom.plot(t, series["buffer_bits"] / 8e6, color="tab:red")
        bottom.set_ylabel("on-board backlog [MB]")
        bottom.set_xlabel("sim time [h]")
        for ax in (top, middle, bottom):
            ax.grid(alpha=0.3)
        paths.append(_save(fig, out_dir / "mission_downlink.png"))
    return paths


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
