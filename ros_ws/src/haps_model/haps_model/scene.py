"""The point-target scene of the mission YAML (``/**: ros__parameters: scene``), validated. Plain numpy, no ROS.

The simulator synthesises its echoes and the ground station measures image quality at its targets, so both
read it through ``scene_from_parameters``; every rule names the key and the bad value (ParameterError).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .params import ParameterError

REQUIRED_KEYS = ("target_east_m", "target_north_m", "target_rcs_m2", "scene_diameter_m")
CLUTTER_KEYS = ("clutter_enabled", "clutter_seed", "clutter_cell_m", "clutter_diameter_m")
MAX_CLUTTER_CELLS_ACROSS = 2048
OPTIONAL_KEYS = ("target_up_m", *CLUTTER_KEYS)  # ground plane (0) / no clutter when absent
TARGET_KEYS = ("target_east_m", "target_north_m", "target_rcs_m2", "target_up_m")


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

    positions_m: NDArray  # (K, 3)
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
    _check_keys(scene)
    arrays = {key: _number_list(key, scene[key]) for key in TARGET_KEYS if key in scene}
    count = arrays["target_east_m"].size
    for key, array in arrays.items():
        if array.size != count:
            raise ParameterError(f"scene.{key}: has {array.size} values, target_east_m has {count}")
    rcs = arrays["target_rcs_m2"]
    if np.any(rcs <= 0.0):
        raise ParameterError(f"scene.target_rcs_m2: must be positive, got {scene['target_rcs_m2']!r}")
    diameter_m = _diameter(scene["scene_diameter_m"])
    up = arrays.get("target_up_m", np.zeros(count))
    positions = np.stack([arrays["target_east_m"], arrays["target_north_m"], up], axis=-1)
    _check_inside(positions, diameter_m)
    return Scene(positions_m=positions, rcs_m2=rcs.copy(), diameter_m=diameter_m, clutter=_clutter(scene, diameter_m))


def _clutter(scene: Mapping[str, Any], diameter_m: float) -> ClutterSpec | None:
    enabled = scene.get("clutter_enabled", False)
    if not isinstance(enabled, bool):
        raise ParameterError(f"scene.clutter_enabled: expected true or false, got {enabled!r}")
    if not enabled:
        return None
    seed = scene.get("clutter_seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ParameterError(f"scene.clutter_seed: must be a non-negative integer, got {seed!r}")
    cell = _positive("clutter_cell_m", scene.get("clutter_cell_m", 0.5))
    disc = _positive("clutter_diameter_m", scene.get("clutter_diameter_m", diameter_m))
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
    return ClutterSpec(seed=int(seed), cell_m=cell, diameter_m=disc)


def _positive(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ParameterError(f"scene.{key}: must be a positive number, got {value!r}")
    return float(value)


def _check_keys(scene: Mapping[str, Any]) -> None:
    # rclpy ignores a params-file entry no node declares: a misspelt key would silently keep the default.
    if not isinstance(scene, Mapping):
        raise ParameterError(f"scene: expected a mapping of {list(REQUIRED_KEYS)}, got {scene!r}")
    unknown = sorted(set(scene) - set(REQUIRED_KEYS) - set(OPTIONAL_KEYS))
    if unknown:
        raise ParameterError(f"scene.{unknown[0]}: unknown parameter (value {scene[unknown[0]]!r})")
    for key in REQUIRED_KEYS:
        if key not in scene:
            raise ParameterError(f"scene.{key}: missing parameter")


def _number_list(key: str, value: Any) -> NDArray:
    if (
        not isinstance(value, (list, tuple, np.ndarray))
        or len(value) == 0
        or any(isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) for v in value)
    ):
        raise ParameterError(f"scene.{key}: expected a non-empty list of numbers, got {value!r}")
    array = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(array)):
        raise ParameterError(f"scene.{key}: values must be finite, got {value!r}")
    return array


def _diameter(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ParameterError(f"scene.scene_diameter_m: must be a positive number, got {value!r}")
    return float(value)


def _check_inside(positions_m: NDArray, diameter_m: float) -> None:
    outside = np.flatnonzero(np.hypot(positions_m[:, 0], positions_m[:, 1]) > diameter_m / 2.0)
    if outside.size:
        i = int(outside[0])
        raise ParameterError(
            f"scene.target_east_m/target_north_m: target {i} at ({positions_m[i, 0]!r}, "
            f"{positions_m[i, 1]!r}) m lies outside scene_diameter_m {diameter_m!r}"
        )
