"""The scene section (haps_model.scene): the default lattice, and every rule naming the key and the value
(types, ranges and keys from the schema's scene fields, the relations between keys from scene.py)."""

from __future__ import annotations

import numpy as np
import pytest
from haps_model.coverage import TILE_KEYS
from haps_model.params import ParameterError, load_document, ros_parameters
from haps_model.scene import CLUTTER_KEYS, REQUIRED_KEYS, scene_from_parameters


def default_section() -> dict:
    return dict(ros_parameters(load_document())["scene"])


def test_default_scene_is_the_nine_target_lattice():
    section = default_section()
    unset = {"tile_azimuths_deg", "tile_east_m", "tile_north_m", "control_east_m", "control_north_m"}  # not in the YAML
    assert set(section) == set(REQUIRED_KEYS) | set(CLUTTER_KEYS) | set(TILE_KEYS) - unset
    scene = scene_from_parameters(section)
    assert scene.num_targets == 9 and scene.positions_m.shape == (9, 3) and scene.diameter_m == 220.0
    assert scene.clutter is None  # clutter_enabled: false
    np.testing.assert_array_equal(scene.positions_m[:, 2], 0.0)  # no target_up_m: the ground plane


def test_scene_keys_are_the_schemas():
    """One definition: the keys scene_from_parameters takes are the schema's scene fields, which the nodes
    declare; a key no node can receive (target_up_m, once accepted here) is unknown."""
    from haps_model import schema

    keys = (*REQUIRED_KEYS, *CLUTTER_KEYS, *TILE_KEYS)  # TILE_KEYS: haps_model.coverage reads them
    assert {f.name for f in schema.fields("scene")} == {f"scene.{key}" for key in keys}
    section = default_section() | {"target_up_m": [1.5] * 9}
    with pytest.raises(ParameterError, match=r"^scene\.target_up_m: unknown parameter \(value \[1\.5"):
        scene_from_parameters(section)


def test_unknown_key_is_named_with_its_value():
    section = default_section() | {"target_rcs_m": [1.0]}
    with pytest.raises(ParameterError) as err:
        scene_from_parameters(section)
    assert str(err.value) == "scene.target_rcs_m: unknown parameter (value [1.0])"


@pytest.mark.parametrize(
    "key, value, match",
    [
        ("target_rcs_m2", [1.0] * 8 + [-1.0], r"^scene\.target_rcs_m2: every element must be positive, got \[1\.0"),
        ("target_east_m", [0.0] * 8, r"^scene\.target_north_m: has 9 values, target_east_m has 8$"),
        ("target_rcs_m2", [1.0] * 10, r"^scene\.target_rcs_m2: has 10 values, target_east_m has 9$"),
        ("target_north_m", [0.0] * 8 + [float("nan")], r"^scene\.target_north_m: expected a non-empty list of finite"),
        ("target_north_m", [], r"^scene\.target_north_m: expected a non-empty list"),
        ("scene_diameter_m", 0.0, r"^scene\.scene_diameter_m: must be positive, got 0\.0"),
        ("scene_diameter_m", True, r"^scene\.scene_diameter_m: expected a number, got True$"),
        ("target_east_m", [0.0] * 8 + [500.0], "outside scene_diameter_m"),
        ("target_east_m", "abc", r"^scene\.target_east_m: expected a non-empty list of finite numbers, got 'abc'"),
        ("scene_diamter_m", 220.0, r"scene\.scene_diamter_m: unknown parameter \(value 220\.0\)"),
    ],
)
def test_scene_rejects_bad_values(key, value, match):
    section = default_section()
    section[key] = value
    with pytest.raises(ParameterError, match=match):
        scene_from_parameters(section)


def test_missing_key_and_non_mapping():
    section = default_section()
    del section["scene_diameter_m"]
    with pytest.raises(ParameterError, match=r"scene\.scene_diameter_m: missing parameter"):
        scene_from_parameters(section)
    with pytest.raises(ParameterError, match="scene: expected a mapping"):
        scene_from_parameters([1.0])


def test_clutter_section_is_read_and_checked():
    scene = scene_from_parameters(default_section() | {"clutter_enabled": True, "clutter_diameter_m": 150.0})
    assert scene.clutter is not None and scene.clutter.diameter_m == 150.0 and scene.clutter_radius_m == 75.0
    with pytest.raises(ParameterError, match=r"scene.clutter_diameter_m: 300.0 m exceeds scene_diameter_m 220.0"):
        scene_from_parameters(default_section() | {"clutter_enabled": True, "clutter_diameter_m": 300.0})
    with pytest.raises(ParameterError, match=r"scene.clutter_cell_m: must be positive, got -1.0"):
        scene_from_parameters(default_section() | {"clutter_enabled": True, "clutter_cell_m": -1.0})
    with pytest.raises(ParameterError, match=r"scene.clutter_cell_m: 0.01 m gives 18000 cells across"):
        scene_from_parameters(default_section() | {"clutter_enabled": True, "clutter_cell_m": 0.01})
