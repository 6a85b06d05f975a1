"""haps_model.schema: the YAML of defaults matches it, user files are checked against it, docs/parameters.md is
generated from it (ROS-free)."""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path

import pytest
from haps_model import params, schema
from haps_model.params import ParameterError, load_document, normalise_node_keys, read_yaml

DOC = Path(__file__).resolve().parent.parent / "docs" / "parameters.md"


def _defaults_document() -> dict:
    return normalise_node_keys(read_yaml(params.default_params_path()))


def test_the_yaml_of_defaults_has_exactly_the_schema_keys_and_types():
    assert schema.yaml_mismatches(_defaults_document()) == []
    # planner: no coverage_form, transition_time_quantum_s, transition_iterations, + the closed loop's six;
    # sim: + scene.clutter_*, + the weather and efficiency faults (harvest_factor, _start_s, _end_s,
    # propulsion_factor, _start_s); both: + the planner's forecast of those faults (model.forecast.*, five);
    # planner: + replan_trend_horizon_s; sim: + the coverage tiles and controls (scene.tile_*, control_*: eleven)
    assert len(schema.node_fields("planner")) == 79 and len(schema.node_fields("platform_sim")) == 101
    assert schema.field("model.energy.battery_capacity_wh").default == 1800.0
    assert schema.field("platform_sim.flow_consumers").default == ("ground_station", "recorder", "planner")


def test_a_drifted_yaml_is_reported_key_by_key():
    document = copy.deepcopy(_defaults_document())
    common = document["/**"]["ros__parameters"]
    del common["planner"]["n_max"]
    common["planner"]["n_maximum"] = 10
    common["model"]["radar"]["prf_hz"] = 1000  # an int where the schema says double
    problems = schema.yaml_mismatches(document)
    assert "/** planner.n_max: missing" in problems
    assert "/** planner.n_maximum: not in the schema" in problems
    assert "/** model.radar.prf_hz: YAML value 1000 is not of type double" in problems


def test_model_dataclasses_and_schema_name_the_same_parameters():
    names = {f"model.{section}.{f.name}" for section, cls in params._SECTIONS.items() for f in dataclasses.fields(cls)}
    assert names == {f.name for f in schema.fields("model")}


def test_planner_choices_are_the_planner_methods():
    from haps_planner.algorithm1 import METHODS

    assert schema.field("planner.method").choices == METHODS


def test_docs_parameters_md_is_up_to_date():
    assert DOC.read_text() == schema.markdown(), f"docs/parameters.md is stale: run `{schema.REGENERATE}`"


def _user_file(tmp_path: Path, text: str) -> dict:
    path = tmp_path / "user.yaml"
    path.write_text(text)
    return load_document(path)


@pytest.mark.parametrize(
    "text, expected",
    [
        (
            "/**:\n  ros__parameters:\n    scene: {target_hight_m: [1.0]}\n",
            "scene.target_hight_m: unknown parameter (value [1.0])",
        ),
        (
            "/**:\n  ros__parameters:\n    platform_sim: {stepsize_s: 2.0}\n",
            "platform_sim.stepsize_s: unknown parameter (value 2.0)",
        ),
        (
            "/**:\n  ros__parameters:\n    ground_station: {windows: taylor}\n",
            "ground_station.windows: unknown parameter (value 'taylor')",
        ),
        ("/**:\n  ros__parameters:\n    speed: 3\n", "speed: unknown parameter (value 3)"),
        ("/**/recorder:\n  ros__parameters:\n    discovery_s: 1.0\n", "discovery_s: unknown parameter (value 1.0)"),
        (
            "/**:\n  ros__parameters:\n    scene: {target_rcs_m2: [1.0, -2.0]}\n",
            "scene.target_rcs_m2: every element must be positive, got [1.0, -2.0]",
        ),
        (
            "/**:\n  ros__parameters:\n    scene: {scene_diameter_m: -1.0}\n",
            "scene.scene_diameter_m: must be positive, got -1.0",
        ),
        (
            "/**:\n  ros__parameters:\n    platform_sim: {flow_window_steps: 80}\n",
            "platform_sim.flow_window_steps: must be in [1, 50], got 80",
        ),
        (
            "/**:\n  ros__parameters:\n    ground_station: {interpolation_taps: 9}\n",
            "ground_station.interpolation_taps: must be >= 8, in steps of 2 from 8, got 9",
        ),
        (
            "/**:\n  ros__parameters:\n    planner: {method: fast}\n",
            "planner.method: must be one of ('algorithm1', 'exact'), got 'fast'",
        ),
        ("/**:\n  ros__parameters:\n    planner: {n_max: 10.5}\n", "planner.n_max: expected an integer, got 10.5"),
        (
            "/**/recorder:\n  ros__parameters:\n    discovery_period_s: 0.0\n",
            "discovery_period_s: must be positive, got 0.0",
        ),
        (
            "/**:\n  ros__parameters:\n    platform_sim: {flow_consumers: [ground/station]}\n",
            "platform_sim.flow_consumers: every element must be a node name (letters, digits, '_'), "
            "got ['ground/station']",
        ),
    ],
)
def test_every_section_of_a_user_file_is_checked(tmp_path, text, expected):
    with pytest.raises(ParameterError) as err:
        schema.validate_document(_user_file(tmp_path, text))
    assert str(err.value) == expected


def test_a_user_file_may_give_an_integer_for_a_double(tmp_path):
    document = _user_file(
        tmp_path,
        "/**:\n  ros__parameters:\n    model:\n      radar: {prf_hz: 1000}\n    platform_sim: {flow_consumers: []}\n",
    )
    values = schema.node_values(document, "platform_sim")
    assert values["model.radar.prf_hz"] == 1000.0 and isinstance(values["model.radar.prf_hz"], float)
    assert values["platform_sim.flow_consumers"] == ()


def test_a_node_section_is_checked_with_what_that_node_gets(tmp_path):
    document = _user_file(
        tmp_path, "planner:\n  ros__parameters:\n    model:\n      energy: {battery_initial_wh: 900}\n"
    )
    assert schema.node_values(document, "planner")["model.energy.battery_initial_wh"] == 900.0
    assert schema.node_values(document, "platform_sim")["model.energy.battery_initial_wh"] == 1800.0


def test_ranges_and_descriptions_read_as_a_user_expects():
    battery = schema.field("model.energy.battery_capacity_wh")
    assert (battery.unit, battery.constraints(), battery.dynamic) == ("Wh", "positive", frozenset({"planner"}))
    assert "upper bound on E" in battery.description
    assert schema.field("model.link.base_station_m").dynamic == {"planner", "platform_sim"}
    assert str(schema.Range(0.0, 60.0, high_open=True)) == "in [0, 60)"
    assert all(
        f.description and f.type in schema.ARRAY_TYPES + (schema.BOOL, schema.INTEGER, schema.DOUBLE, schema.STRING)
        for f in schema.fields()
    )


def test_python_api_defaults_are_the_schema_defaults():
    """The dataclasses' own defaults (for direct Python use) repeat the YAML's: they must not drift."""
    from ground_station.imaging import ImagingConfig
    from haps_bringup.mcap_recorder import DEFAULT_CHUNK_SIZE_BYTES
    from haps_sim.parameters import NodeConfig
    from haps_sim.simulator import SimConfig

    for cls, section in ((SimConfig, "platform_sim"), (NodeConfig, "platform_sim"), (ImagingConfig, "ground_station")):
        for f in dataclasses.fields(cls):
            if f.name != "record_history":
                assert schema.field(f"{section}.{f.name}").default == f.default, (cls.__name__, f.name)
    assert schema.field("chunk_size_bytes").default == DEFAULT_CHUNK_SIZE_BYTES
