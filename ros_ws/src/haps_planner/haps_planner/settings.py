"""The planner's own parameters (section ``planner:`` of haps_mission.yaml) -> PlannerSettings."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from haps_model.params import default_params_path, read_yaml, ros_parameters

from .algorithm1 import METHODS, PlannerSettings
from .exact import ExactSettings
from .sca import ScaSettings


def planner_defaults() -> dict[str, Any]:
    """``planner.*`` parameter names (without the prefix) and defaults from the one YAML."""
    section = ros_parameters(read_yaml(default_params_path()), "planner").get("planner")
    if not isinstance(section, dict):
        raise ValueError(f"{default_params_path()}: no 'planner: ros__parameters: planner' section")
    return dict(section)


def planner_settings_from_mapping(mapping: Mapping[str, Any]) -> PlannerSettings:
    """Build settings from ``{'planner': {...}}`` (a node section) or a flat ``{key: value}``; unknown keys fail."""
    values = dict(planner_defaults())
    given = mapping.get("planner", mapping) if isinstance(mapping, Mapping) else {}
    for key, value in (given or {}).items():
        if key not in values:
            raise ValueError(f"planner.{key}: unknown planner parameter (value {value!r})")
        values[key] = value
    return settings_from_values(values)


def settings_from_values(values: Mapping[str, Any]) -> PlannerSettings:
    def number(key: str, positive: bool = True) -> float:
        value = values[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ValueError(f"planner.{key}: expected a finite number, got {value!r}")
        if positive and value <= 0:
            raise ValueError(f"planner.{key}: must be positive, got {value!r}")
        return float(value)

    method = values["method"]
    if method not in METHODS:
        raise ValueError(f"planner.method: must be one of {METHODS}, got {method!r}")
    n_max = values["n_max"]
    if isinstance(n_max, bool) or not isinstance(n_max, int) or n_max < 1:
        raise ValueError(f"planner.n_max: expected a positive integer, got {n_max!r}")
    iterations = values["sca_max_iterations"]
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
        raise ValueError(f"planner.sca_max_iterations: expected a positive integer, got {iterations!r}")
    number("setpoint_check_period_s")
    n_limit = values["n_limit"]
    if isinstance(n_limit, bool) or not isinstance(n_limit, int) or n_limit < 0:
        raise ValueError(f"planner.n_limit: expected a non-negative integer (0 = no cap), got {n_limit!r}")
    reserve = values["reserve_transitions"]
    if not isinstance(reserve, bool):
        raise ValueError(f"planner.reserve_transitions: expected true or false, got {reserve!r}")
    transition_iterations = values["transition_iterations"]
    iterations_ok = isinstance(transition_iterations, int) and not isinstance(transition_iterations, bool)
    if not iterations_ok or transition_iterations < 1:
        raise ValueError(f"planner.transition_iterations: expected a positive integer, got {transition_iterations!r}")
    return PlannerSettings(
        reserve_transitions=reserve, transition_iterations=transition_iterations,
        method=method, coverage_rtol=number("coverage_rtol", positive=False), n_max=n_max, n_limit=n_limit or None,
        sca=ScaSettings(max_iterations=iterations, rel_tol=number("sca_rel_tol"), margin_rel=number("sca_margin_rel")),
        exact=ExactSettings(tol_radius_rel=number("exact_tol_radius_rel")))
