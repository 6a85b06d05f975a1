"""The ground station's parameters: values from the mission YAML, validated (ROS-free).

Each value's type and range are the ``ground_station.*`` fields of haps_model.schema; the relations between
them are checked where they matter (``ImagingConfig``: guard pulses against interpolation taps).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from haps_model import schema
from haps_model.params import ParameterError, load_document

from .imaging import ImagingConfig

NODE_SECTION = "ground_station"
IMAGING_KEYS = (
    "subaperture_arc_deg",
    "image_size_px",
    "pixel_spacing_m",
    "window",
    "interpolation_taps",
    "min_coverage",
    "guard_pulses",
    "coherent_image",
)


@dataclass(frozen=True)
class GroundStationConfig:
    imaging: ImagingConfig
    warn_fraction: float
    backlog_growth_slots: int
    max_echo_bytes: int
    output_dir: str
    csar_sweep: int
    diagnostics_period_s: float


def default_node_parameters(path: str | None = None) -> dict[str, Any]:
    """The ``ground_station.*`` values (keys without the prefix): defaults, ``path`` merged over them (every
    section of that file checked: a misspelt key fails instead of leaving the default in use)."""
    return schema.subtree(schema.node_values(load_document(path), NODE_SECTION), NODE_SECTION)


def default_scene(path: str | None = None) -> dict[str, Any]:
    """The ``scene.*`` values (keys without the prefix), as for ``default_node_parameters``."""
    return schema.subtree(schema.node_values(load_document(path), NODE_SECTION), "scene")


def config_from_parameters(values: Mapping[str, Any]) -> GroundStationConfig:
    """Build and validate; errors are ParameterError naming ``ground_station.<key>`` and the value."""
    v = schema.subtree(schema.validate(schema.prefixed(values, NODE_SECTION), NODE_SECTION), NODE_SECTION)
    try:
        imaging = ImagingConfig(**{key: v[key] for key in IMAGING_KEYS})
    except ValueError as exc:
        raise ParameterError(str(exc)) from exc
    return GroundStationConfig(
        imaging=imaging,
        warn_fraction=v["warn_fraction"],
        backlog_growth_slots=v["backlog_growth_slots"],
        max_echo_bytes=v["max_echo_bytes"],
        output_dir=v["output_dir"],
        csar_sweep=v["csar_sweep"],
        diagnostics_period_s=v["diagnostics_period_s"],
    )
