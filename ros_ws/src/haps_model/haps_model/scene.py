"""The point-target scene of the mission YAML (``/**: ros__parameters: scene``), validated. Plain numpy, no ROS.

The simulator synthesises its echoes and the ground station measures image quality at its targets, so both
read it through ``scene_from_parameters``. Keys, types and ranges are the ``scene.*`` fields of
haps_model.schema (the one definition, also behind the ROS declarations); this module adds the relations
between keys. Every error names the key and the bad value (ParameterError).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import schema
from .params import ParameterError

TARGET_KEYS = ("target_east_m", "target_north_m", "target_rcs_m2")
REQUIRED_KEYS = (*TARGET_KEYS, "scene_diameter_m")
CLUTTER_KEYS = ("clutter_enabled", "clutter_seed", "clutter_cell_m", "clutter_diameter_m")  # optional: no clutter
MAX_CLUTTER_CELLS_ACROSS = 2048


@dataclass(frozen=True)
class ClutterSpec:
    """Distributed clutter over a disc of ``diameter_m`` around the scene centre: one complex Gaussian
    scatterer per square cell of ``cell_m`` (mean power sigma_0 x cell area), seeded by ``seed``."""

    seed: int
    cell_m: float
    diameter_m: float


@dataclass(frozen=True)
class Scene:
    """Point targets on the ground in the map frame (east, north, up), metres; the scene centre is the origin."""

    positions_m: NDArray  # (K, 3), up = 0: the targets lie on the ground plane
    rcs_m2: NDArray  # (K,)
    diameter_m: float
    clutter: ClutterSpec | None = None  # distributed clutter (sigma_0 of model.radar), None = none

    @property
    def clutter_radius_m(self) -> float:
        """Radius of the clutter disc around the scene centre (0 without clutter)."""
        return 0.0 if self.clutter is None else self.clutter.diameter_m / 2.0

    @property
    def num_targets(self) -> int:
        return int(self.rcs_m2.size)


def scene_from_parameters(scene: Mapping[str, Any]) -> Scene:
    """The YAML ``scene`` section -> Scene; raises ParameterError naming ``scene.<key>`` and the value."""
    if not isinstance(scene, Mapping):
        raise ParameterError(f"scene: expected a mapping of {list(REQUIRED_KEYS)}, got {scene!r}")
    # unknown keys are errors: rclpy ignores a params-file entry no node declares, so a misspelt key would
    # otherwise keep the default silently; keys, types and ranges are the schema's scene.* fields
    values = schema.subtree(schema.validate(schema.prefixed(scene, "scene"), "scene", partial=True), "scene")
    for key in REQUIRED_KEYS:
        if key not in values:
            raise ParameterError(f"scene.{key}: missing parameter")
    east, north, rcs = (np.asarray(values[key], dtype=float) for key in TARGET_KEYS)
    for key, array in (("target_north_m", north), ("target_rcs_m2", rcs)):
        if array.size != east.size:
            raise ParameterError(f"scene.{key}: has {array.size} values, target_east_m has {east.size}")
    diameter_m = float(values["scene_diameter_m"])
    positions = np.stack([east, north, np.zeros(east.size)], axis=-1)
    _check_inside(positions, diameter_m)
    return Scene(positions_m=positions, rcs_m2=rcs, diameter_m=diameter_m, clutter=_clutter(values, diameter_m))


def _clutter(values: Mapping[str, Any], diameter_m: float) -> ClutterSpec | None:
    """The clutter disc from validated scene values (absent keys take the schema's defaults); the relations
    between keys that a single field's range cannot state are checked here."""

    def get(key: str) -> Any:
        return values[key] if key in values else schema.field(f"scene.{key}").default

    if not get("clutter_enabled"):
        return None
    cell, disc = float(get("clutter_cell_m")), float(get("clutter_diameter_m"))
    if disc > diameter_m:
        raise ParameterError(
            f"scene.clutter_diameter_m: {disc!r} m exceeds scene_diameter_m {diameter_m!r} m "
            "(the range gate and the presum cover the scene only)"
        )
    if disc / cell > MAX_CLUTTER_CELLS_ACROSS:  # the synthesiser's 2x padded FFT grid: 4096^2 complex = 268 MB
        raise ParameterError(
            f"scene.clutter_cell_m: {cell!r} m gives {disc / cell:.0f} cells across clutter_diameter_m {disc!r}, "
            f"more than {MAX_CLUTTER_CELLS_ACROSS}"
        )
    if cell > disc / 4.0:
        raise ParameterError(
            f"scene.clutter_cell_m: {cell!r} m is coarser than a quarter of clutter_diameter_m {disc!r}"
        )
    return ClutterSpec(seed=int(get("clutter_seed")), cell_m=cell, diameter_m=disc)


def _check_inside(positions_m: NDArray, diameter_m: float) -> None:
    outside = np.flatnonzero(np.hypot(positions_m[:, 0], positions_m[:, 1]) > diameter_m / 2.0)
    if outside.size:
        i = int(outside[0])
        raise ParameterError(
            f"scene.target_east_m/target_north_m: target {i} at ({positions_m[i, 0]!r}, "
            f"{positions_m[i, 1]!r}) m lies outside scene_diameter_m {diameter_m!r}"
        )
