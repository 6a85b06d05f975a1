"""The planner's own parameters (``planner.*`` in haps_mission.yaml) -> PlannerSettings."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from haps_model import schema

from .algorithm1 import PlannerSettings
from .exact import ExactSettings
from .sca import ScaSettings


def planner_defaults() -> dict[str, Any]:
    """``planner.*`` parameter names (without the prefix) and defaults (haps_model.schema, from the one YAML)."""
    return schema.subtree(schema.defaults("planner"), "planner")


def planner_settings_from_mapping(mapping: Mapping[str, Any]) -> PlannerSettings:
    """Build settings from ``{'planner': {...}}`` (a node section) or a flat ``{key: value}``; unknown keys fail."""
    given = mapping.get("planner", mapping) if isinstance(mapping, Mapping) else {}
    return settings_from_values({**planner_defaults(), **(given or {})})


def settings_from_values(values: Mapping[str, Any]) -> PlannerSettings:
    """Every ``planner.*`` value (keys without the prefix), checked by the schema (ParameterError, a ValueError)."""
    v = schema.subtree(schema.validate(schema.prefixed(values, "planner"), "planner"), "planner")
    return PlannerSettings(
        reserve_transitions=v["reserve_transitions"],
        method=v["method"],
        coverage_rtol=v["coverage_rtol"],
        n_max=v["n_max"],
        n_limit=v["n_limit"] or None,
        sca=ScaSettings(
            max_iterations=v["sca_max_iterations"], rel_tol=v["sca_rel_tol"], margin_rel=v["sca_margin_rel"]
        ),
        exact=ExactSettings(tol_radius_rel=v["exact_tol_radius_rel"]),
    )
