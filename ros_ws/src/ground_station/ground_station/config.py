"""The ground station's parameters: defaults from the mission YAML, validated (ROS-free)."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from haps_model.params import ParameterError, load_document, ros_parameters

from .imaging import ImagingConfig

NODE_SECTION = "ground_station"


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
    """The ``ground_station:`` section of the YAML (flat keys without the prefix)."""
    document = load_document(path)
    values = ros_parameters(document, NODE_SECTION).get(NODE_SECTION, {})
    if not isinstance(values, Mapping):
        raise ParameterError(f"{NODE_SECTION}.ros__parameters.{NODE_SECTION}: expected a mapping")
    if path is not None:  # a misspelt key would otherwise be ignored and the default used
        known = set(default_node_parameters())
        unknown = sorted(set(values) - known)
        if unknown:
            raise ParameterError(f"{NODE_SECTION}.{unknown[0]}: unknown parameter (value {values[unknown[0]]!r})")
    return dict(values)


def default_scene(path: str | None = None) -> dict[str, Any]:
    return dict(ros_parameters(load_document(path)).get("scene", {}))


def config_from_parameters(values: Mapping[str, Any]) -> GroundStationConfig:
    """Build and validate; errors are ParameterError naming ``ground_station.<key>`` and the value."""

    def number(key: str, kind: type = float) -> Any:
        value = values[key]
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or (kind is int and not isinstance(value, int))
        ):
            raise ParameterError(
                f"{NODE_SECTION}.{key}: expected {'an integer' if kind is int else 'a number'}, got {value!r}"
            )
        return kind(value)

    missing = [
        k
        for k in (
            "subaperture_arc_deg",
            "image_size_px",
            "pixel_spacing_m",
            "window",
            "interpolation_taps",
            "guard_pulses",
            "min_coverage",
            "warn_fraction",
            "backlog_growth_slots",
            "max_echo_bytes",
            "output_dir",
            "csar_sweep",
            "diagnostics_period_s",
        )
        if k not in values
    ]
    if missing:
        raise ParameterError(f"{NODE_SECTION}.{missing[0]}: missing parameter")
    try:
        imaging = ImagingConfig(
            subaperture_arc_deg=number("subaperture_arc_deg"),
            image_size_px=number("image_size_px", int),
            pixel_spacing_m=number("pixel_spacing_m"),
            window=str(values["window"]),
            interpolation_taps=number("interpolation_taps", int),
            min_coverage=number("min_coverage"),
            guard_pulses=number("guard_pulses", int),
        )
    except ValueError as exc:
        raise ParameterError(str(exc)) from exc
    max_bytes = number("max_echo_bytes", int)
    if max_bytes < 1024:
        raise ParameterError(f"{NODE_SECTION}.max_echo_bytes: must be >= 1024, got {max_bytes!r}")
    sweep = number("csar_sweep", int)
    if sweep < 1:
        raise ParameterError(f"{NODE_SECTION}.csar_sweep: must be >= 1, got {sweep!r}")
    period = number("diagnostics_period_s")
    if not period >= 0.0:
        raise ParameterError(f"{NODE_SECTION}.diagnostics_period_s: must be >= 0, got {period!r}")
    warn = number("warn_fraction")
    if not 0.0 <= warn < 10.0:
        raise ParameterError(f"{NODE_SECTION}.warn_fraction: must be in [0, 10), got {warn!r}")
    growth = number("backlog_growth_slots", int)
    if growth < 1:
        raise ParameterError(f"{NODE_SECTION}.backlog_growth_slots: must be >= 1, got {growth!r}")
    return GroundStationConfig(
        imaging=imaging,
        warn_fraction=warn,
        backlog_growth_slots=growth,
        max_echo_bytes=max_bytes,
        output_dir=str(values["output_dir"]),
        csar_sweep=sweep,
        diagnostics_period_s=period,
    )
