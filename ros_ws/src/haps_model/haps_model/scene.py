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
REQUIRED_KEYS = tuple(schema.subtree({f.name: None for f in schema.fields("scene")}, "scene"))


@dataclass(frozen=True)
class Scene:
    """Point targets on the ground in the map frame (east, north, up), metres; the scene centre is the origin."""

    positions_m: NDArray  # (K, 3), up = 0: the targets lie on the ground plane
    rcs_m2: NDArray  # (K,)
    diameter_m: float

    @property
    def num_targets(self) -> int:
        return int(self.rcs_m2.size)


def scene_from_parameters(scene: Mapping[str, Any]) -> Scene:
    """The YAML ``scene`` section -> Scene; raises ParameterError naming ``scene.<key>`` and the value."""
    if not isinstance(scene, Mapping):
        raise ParameterError(f"scene: expected a mapping of {list(REQUIRED_KEYS)}, got {scene!r}")
    # unknown keys are errors: rclpy ignores a params-file entry no node declares, so a misspelt key would
    # otherwise keep the default silently
    values = schema.subtree(schema.validate(schema.prefixed(scene, "scene"), "scene"), "scene")
    east, north, rcs = (np.asarray(values[key], dtype=float) for key in TARGET_KEYS)
    for key, array in (("target_north_m", north), ("target_rcs_m2", rcs)):
        if array.size != east.size:
            raise ParameterError(f"scene.{key}: has {array.size} values, target_east_m has {east.size}")
    diameter_m = float(values["scene_diameter_m"])
    positions = np.stack([east, north, np.zeros(east.size)], axis=-1)
    _check_inside(positions, diameter_m)
    return Scene(positions_m=positions, rcs_m2=rcs, diameter_m=diameter_m)


def _check_inside(positions_m: NDArray, diameter_m: float) -> None:
    outside = np.flatnonzero(np.hypot(positions_m[:, 0], positions_m[:, 1]) > diameter_m / 2.0)
    if outside.size:
        i = int(outside[0])
        raise ParameterError(
            f"scene.target_east_m/target_north_m: target {i} at ({positions_m[i, 0]!r}, "
            f"{positions_m[i, 1]!r}) m lies outside scene_diameter_m {diameter_m!r}"
        )
