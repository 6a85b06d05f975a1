"""The ground station's parameters: values from the mission YAML, validated (ROS-free).

Each value's type and range are the ``ground_station.*`` fields of haps_model.schema; the relations between
them are checked where they matter (``ImagingConfig``: guard pulses against interpolation taps).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from haps_model import schema
from haps_model.params import ParameterError, load_document

from .imaging import ImagingConfig
from .ring_tiles import RingTileConfig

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
    ring_tiles: RingTileConfig = field(default_factory=RingTileConfig)
    coverage_pixel_m: float = 25.0
    geotiff_origin_deg: tuple[float, float] | None = None  # (lat, lon) with geotiff_crs tmerc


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
    try:
        ring_tiles = RingTileConfig(
            band_fraction=v["ring_band_fraction"],
            max_arc_deg=v["ring_max_arc_deg"],
            window=v["window"],
            interpolation_taps=v["interpolation_taps"],
            image_size_px=v["ring_image_size_px"],
            pixel_spacing_m=v["ring_pixel_spacing_m"],
            pass_gap_s=v["ring_pass_gap_s"],
            min_coverage=v["min_coverage"],
            compensate_presum=not v["ring_presum_steered"],
        )
    except ValueError as exc:
        raise ParameterError(f"ground_station.{exc}") from exc
    return GroundStationConfig(
        imaging=imaging,
        warn_fraction=v["warn_fraction"],
        backlog_growth_slots=v["backlog_growth_slots"],
        max_echo_bytes=v["max_echo_bytes"],
        output_dir=v["output_dir"],
        csar_sweep=v["csar_sweep"],
        diagnostics_period_s=v["diagnostics_period_s"],
        ring_tiles=ring_tiles,
        coverage_pixel_m=v["coverage_pixel_m"],
        geotiff_origin_deg=(
            (v["geotiff_origin_lat_deg"], v["geotiff_origin_lon_deg"]) if v["geotiff_crs"] == "tmerc" else None
        ),
    )
