"""Parameters of the platform_sim node, read from the one mission YAML (ROS-free).

Flat ROS names: ``model.<section>.<key>`` (haps_model), ``scene.<key>`` (the target scene) and
``platform_sim.<key>`` (this node, section ``platform_sim: ros__parameters: platform_sim:``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from haps_model.params import ParameterError, from_tree, load_document, ros_parameters, to_flat

from .simulator import SimConfig

NODE_NAME = "platform_sim"
#: The least keep_last depth of the sim's stream writers (haps_interfaces.topics.QOS): a flow window must fit.
FLOW_DEPTH_LIMIT = 50
PREFIX = "platform_sim."


@dataclass(frozen=True)
class NodeConfig:
    """Node-only settings (stepping and message conventions); see the YAML comments."""

    real_time_factor: float = 0.0
    autostep: bool = True
    telemetry_period_s: float = 5.0
    battery_nominal_voltage_v: float = 0.0
    max_echo_per_step: int = 1
    max_echo_rate_hz: float = 0.0
    flow_consumers: tuple[str, ...] = ("ground_station", "recorder")
    flow_window_steps: int = 10
    flow_settle_s: float = 1.0

    def validate(self, step_s: float) -> None:
        if not (self.real_time_factor >= 0 and math.isfinite(self.real_time_factor)):
            raise ParameterError(f"platform_sim.real_time_factor: must be >= 0 (0 = as fast as possible), "
                                 f"got {self.real_time_factor!r}")
        ratio = self.telemetry_period_s / step_s
        if not (self.telemetry_period_s > 0 and abs(ratio - round(ratio)) < 1e-9 * max(ratio, 1.0) and round(ratio)):
            raise ParameterError(f"platform_sim.telemetry_period_s: {self.telemetry_period_s!r} s is not a positive "
                                 f"whole number of steps of {step_s!r} s")
        if isinstance(self.max_echo_rate_hz, bool) or not isinstance(self.max_echo_rate_hz, (int, float)) \
                or not (self.max_echo_rate_hz >= 0 and math.isfinite(self.max_echo_rate_hz)):
            raise ParameterError("platform_sim.max_echo_rate_hz: must be >= 0 (0 = no bound), "
                                 f"got {self.max_echo_rate_hz!r}")
        if not (self.battery_nominal_voltage_v >= 0 and math.isfinite(self.battery_nominal_voltage_v)):
            raise ParameterError(f"platform_sim.battery_nominal_voltage_v: must be >= 0 (0 = not modelled), "
                                 f"got {self.battery_nominal_voltage_v!r}")
        for name, least in (("max_echo_per_step", 1), ("flow_window_steps", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < least:
                raise ParameterError(f"platform_sim.{name}: invalid value {value!r}")
        # Within a window every stream of the sim publishes at most one sample per step (echo: max_echo_per_step),
        # and the shallowest stream writer (/clock, /odom, /battery: haps_interfaces.topics) keeps 50.
        if self.flow_window_steps * self.max_echo_per_step > FLOW_DEPTH_LIMIT:
            raise ParameterError(f"platform_sim.flow_window_steps: {self.flow_window_steps} steps x max_echo_per_step "
                                 f"{self.max_echo_per_step} exceeds the streams' queue depth {FLOW_DEPTH_LIMIT}")
        if not (isinstance(self.flow_settle_s, (int, float)) and 0 <= self.flow_settle_s < 60):
            raise ParameterError(f"platform_sim.flow_settle_s: must be in [0, 60) s, got {self.flow_settle_s!r}")
        bad = [c for c in self.flow_consumers if not (isinstance(c, str) and c and "/" not in c)]
        if bad:
            raise ParameterError(f"platform_sim.flow_consumers: {bad[0]!r} is not a node name")


def default_parameters(path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Flat defaults for the node: the YAML (with ``path`` merged over it) as ROS parameter names."""
    document = load_document(path)
    common = ros_parameters(document)
    flat = to_flat(from_tree(common.get("model", {})))
    scene = common.get("scene")
    if not isinstance(scene, Mapping):
        raise ParameterError("scene: missing '/**: ros__parameters: scene' section in the mission YAML")
    flat.update({f"scene.{key}": value for key, value in scene.items()})
    own = ros_parameters(document, NODE_NAME).get("platform_sim", {}) or {}
    known = {f.name for f in fields(SimConfig)} | {f.name for f in fields(NodeConfig)}
    unknown = sorted(set(own) - known)
    if unknown:
        raise ParameterError(f"platform_sim.{unknown[0]}: unknown parameter (value {own[unknown[0]]!r})")
    for cls in (SimConfig, NodeConfig):
        for f in fields(cls):
            if f.name != "record_history":
                flat[PREFIX + f.name] = own.get(f.name, f.default)
    return flat


def split_parameters(values: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any], SimConfig, NodeConfig]:
    """(model flat, scene mapping, SimConfig, NodeConfig) from flat parameter values, validated."""
    model = {k: v for k, v in values.items() if k.startswith("model.")}
    scene = {k.removeprefix("scene."): v for k, v in values.items() if k.startswith("scene.")}
    own = {k.removeprefix(PREFIX): v for k, v in values.items() if k.startswith(PREFIX)}
    sim = SimConfig.from_parameters(own)
    node_values = {f.name: own[f.name] for f in fields(NodeConfig) if f.name in own}
    if "flow_consumers" in node_values:  # ROS has no empty array in a params file: unset (None) means []
        node_values["flow_consumers"] = tuple(node_values["flow_consumers"] or ())
    node = NodeConfig(**node_values)
    node.validate(sim.step_s)
    return model, scene, sim, node
