"""Parameters of the platform_sim node (ROS-free): its values from a params document, split and validated.

Flat ROS names: ``model.<section>.<key>`` (haps_model), ``scene.<key>`` (the target scene) and
``platform_sim.<key>`` (this node); each value's type and range are in haps_model.schema, the rules between
them here (``NodeConfig.validate``) and in ``SimConfig`` / ``haps_model.params``.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from haps_model import schema
from haps_model.params import ParameterError, load_document

from .simulator import SimConfig

NODE_NAME = "platform_sim"
#: The least keep_last depth of the sim's stream writers (haps_interfaces.topics.QOS): a flow window must fit.
FLOW_DEPTH_LIMIT = 50
PREFIX = "platform_sim."


@dataclass(frozen=True)
class NodeConfig:
    """Node-only settings (stepping and message conventions); see docs/parameters.md."""

    real_time_factor: float = 0.0
    autostep: bool = True
    telemetry_period_s: float = 5.0
    battery_nominal_voltage_v: float = 0.0
    max_echo_per_step: int = 1
    max_echo_rate_hz: float = 0.0
    flow_consumers: tuple[str, ...] = ("ground_station", "recorder", "planner")
    flow_window_steps: int = 10
    flow_settle_s: float = 1.0

    def validate(self, step_s: float) -> None:
        schema.validate(schema.prefixed(dataclasses.asdict(self), "platform_sim"), "platform_sim", partial=True)
        ratio = self.telemetry_period_s / step_s
        if not (abs(ratio - round(ratio)) < 1e-9 * max(ratio, 1.0) and round(ratio)):
            raise ParameterError(
                f"platform_sim.telemetry_period_s: {self.telemetry_period_s!r} s is not a positive "
                f"whole number of steps of {step_s!r} s"
            )
        # Within a window every stream of the sim publishes at most one sample per step (echo: max_echo_per_step),
        # and the shallowest stream writer (/clock, /odom, /battery: haps_interfaces.topics) keeps 50.
        if self.flow_window_steps * self.max_echo_per_step > FLOW_DEPTH_LIMIT:
            raise ParameterError(
                f"platform_sim.flow_window_steps: {self.flow_window_steps} steps x max_echo_per_step "
                f"{self.max_echo_per_step} exceeds the streams' queue depth {FLOW_DEPTH_LIMIT}"
            )


def default_parameters(path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """Flat values for the node: the YAML defaults with ``path`` merged over them, every section checked."""
    return schema.node_values(load_document(path), NODE_NAME)


def split_parameters(values: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any], SimConfig, NodeConfig]:
    """(model flat, scene mapping, SimConfig, NodeConfig) from flat parameter values, validated."""
    model = {k: v for k, v in values.items() if k.startswith("model.")}
    scene = schema.subtree(values, "scene")
    own_flat = {k: v for k, v in values.items() if k.startswith(PREFIX)}
    own = schema.subtree(schema.validate(own_flat, "platform_sim", partial=True), "platform_sim")
    sim = SimConfig.from_parameters(own)
    node = NodeConfig(**{f.name: own[f.name] for f in fields(NodeConfig) if f.name in own})
    node.validate(sim.step_s)
    return model, scene, sim, node
