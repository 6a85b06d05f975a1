"""Parameter loading and every validation rule: each error names the key and the value."""

import textwrap

import pytest
from haps_model import load_params
from haps_model.params import ParameterError, from_flat, to_flat


def write(tmp_path, body: str):
    path = tmp_path / "params.yaml"
    path.write_text(textwrap.dedent(body))
    return path


def override(tmp_path, section: str, key: str, value: str):
    return write(
        tmp_path,
        f"""
        /**:
          ros__parameters:
            model:
              {section}:
                {key}: {value}
        """,
    )


def test_defaults_load_and_have_sources(model_params):
    assert model_params.mission.num_sweeps == 3
    assert model_params.radar.look_angle_deg == 25.0


def test_partial_override_keeps_other_defaults(tmp_path, model_params):
    params = load_params(override(tmp_path, "energy", "battery_initial_wh", "1500.0"))
    assert params.energy.battery_initial_wh == 1500.0
    assert params.platform == model_params.platform


def test_yaml_syntax_error_names_file_and_line(tmp_path):
    path = write(tmp_path, "/**:\n  ros__parameters:\n    model: [unclosed\n")
    with pytest.raises(ParameterError, match=r"params.yaml:.*line \d+.*YAML syntax error"):
        load_params(path)


def test_unknown_key(tmp_path):
    with pytest.raises(ParameterError, match=r"model\.platform\.mass_lb: unknown parameter \(value 165\)"):
        load_params(override(tmp_path, "platform", "mass_lb", "165"))


def test_removed_coverage_form_is_refused_by_name(tmp_path):
    """The objective is always the exact covered area; a file still setting the old key is told so."""
    with pytest.raises(ParameterError, match=r"model\.mission\.coverage_form: unknown parameter \(value 'paper'\)"):
        load_params(override(tmp_path, "mission", "coverage_form", "paper"))


def test_unknown_section(tmp_path):
    path = write(tmp_path, "/**:\n  ros__parameters:\n    model:\n      engine: {power_w: 1.0}\n")
    with pytest.raises(ParameterError, match=r"model\.engine: unknown parameter section"):
        load_params(path)


@pytest.mark.parametrize(
    ("section", "key", "value", "message"),
    [
        ("platform", "mass_kg", "'heavy'", r"model\.platform\.mass_kg: expected a number, got 'heavy'"),
        ("mission", "num_sweeps", "3.5", r"model\.mission\.num_sweeps: expected an integer, got 3\.5"),
        ("link", "base_station_m", "[1.0, 2.0]", r"model\.link\.base_station_m: expected a list of 3 finite numbers"),
    ],
)
def test_wrong_type(tmp_path, section, key, value, message):
    with pytest.raises(ParameterError, match=message):
        load_params(override(tmp_path, section, key, value))


@pytest.mark.parametrize(
    ("section", "key", "value"),
    [
        ("platform", "mass_kg", "0.0"),
        ("platform", "wing_area_m2", "-35.0"),
        ("radar", "prf_hz", "0.0"),
        ("energy", "battery_initial_wh", "-1.0"),
        ("mission", "slot_duration_s", "0.0"),
    ],
)
def test_non_positive_physical_quantity(tmp_path, section, key, value):
    with pytest.raises(ParameterError, match=rf"model\.{section}\.{key}: must be positive, got {value}"):
        load_params(override(tmp_path, section, key, value))


def test_z_min_not_below_z_max(tmp_path):
    path = write(
        tmp_path,
        """
        /**:
          ros__parameters:
            model:
              mission: {altitude_min_m: 25000.0, altitude_max_m: 25000.0}
        """,
    )
    with pytest.raises(ParameterError, match=r"altitude_min_m: 25000\.0 must be below altitude_max_m 25000\.0"):
        load_params(path)


@pytest.mark.parametrize(("key", "value"), [("altitude_min_m", "15000.0"), ("altitude_max_m", "33000.0")])
def test_altitude_outside_model_range(tmp_path, key, value):
    with pytest.raises(ParameterError, match=rf"model\.mission\.{key}: {value} m is outside .* 20000-32000 m"):
        load_params(override(tmp_path, "mission", key, value))


@pytest.mark.parametrize(
    ("section", "key", "value"),
    [
        ("radar", "look_angle_deg", "0.0"),
        ("radar", "look_angle_deg", "90.0"),
        ("radar", "beamwidth_deg", "-5.0"),
        ("platform", "bank_angle_max_deg", "95.0"),
    ],
)
def test_angle_outside_open_interval(tmp_path, section, key, value):
    with pytest.raises(ParameterError, match=rf"model\.{section}\.{key}: must be in \(0, 90\), got {value}"):
        load_params(override(tmp_path, section, key, value))


def test_efficiency_above_one(tmp_path):
    with pytest.raises(ParameterError, match=r"model\.energy\.charge_efficiency: must be in \(0, 1\], got 1\.2"):
        load_params(override(tmp_path, "energy", "charge_efficiency", "1.2"))


def test_flat_round_trip(model_params):
    assert from_flat(to_flat(model_params)) == model_params


def test_replace_validates(model_params):
    with pytest.raises(ParameterError, match="battery_initial_wh"):
        model_params.replace(energy={"battery_initial_wh": -5.0})
