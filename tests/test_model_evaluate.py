"""evaluate(): a schedule built from the model satisfies every constraint; each perturbation is
caught by the constraint it breaks."""

import dataclasses

import numpy as np
import pytest
from haps_model import build_schedule, evaluate

ALTITUDES = [22_000.0, 26_000.0, 28_000.0]
N = 140


@pytest.fixture(scope="module")
def model_params(model_params):
    """A battery large enough for this fixed (not optimised) plan."""
    return model_params.replace(energy={"battery_initial_wh": 3000.0, "battery_capacity_wh": 3000.0})


@pytest.fixture(scope="module")
def schedule(model_params):
    return build_schedule(model_params, ALTITUDES, N)


def test_built_schedule_is_feasible(model_params, schedule):
    report = evaluate(model_params, schedule)
    assert report.satisfied(1e-9), report.violated(1e-9)
    assert {"C1", "C2", "C8", "C9", "C12", "C14", "C16_min"} <= set(report.slack)


def perturbed(schedule, **changes):
    return dataclasses.replace(schedule, **changes)


@pytest.mark.parametrize(
    ("field", "index", "delta", "constraint"),
    [
        ("x_m", 0, 5.0, "C1"),
        ("z_m", 3, 10.0, "C5"),
        ("speed_mps", 5, 0.5, "C7"),
        ("p_rad_w", 7, 0.1, "C10"),
        ("energy_j", 9, 100.0, "C9"),
        ("p_mot_w", 2, 10.0, "P_Mot_eq29"),
    ],
)
def test_perturbation_is_caught(model_params, schedule, field, index, delta, constraint):
    values = getattr(schedule, field).copy()
    values[index] += delta
    report = evaluate(model_params, perturbed(schedule, **{field: values}))
    assert constraint in report.violated(1e-9)


def test_too_little_comm_power_breaks_c8(model_params, schedule):
    report = evaluate(model_params, perturbed(schedule, p_com_w=schedule.p_com_w * 0.9))
    assert "C8" in report.violated(1e-9)
    assert report.worst()[0] == "C8"


def test_too_little_radar_power_breaks_c12(model_params, schedule):
    report = evaluate(model_params, perturbed(schedule, p_rad_w=schedule.p_rad_w * 0.5))
    assert "C12" in report.violated(1e-9)


def test_small_battery_breaks_c14(model_params):
    small = model_params.replace(energy={"battery_initial_wh": 300.0, "battery_capacity_wh": 300.0})
    report = evaluate(small, build_schedule(small, ALTITUDES, N))
    assert "C14" in report.violated(1e-9)


def test_powers_default_to_the_least_feasible(model_params, schedule):
    """At least powers C8 is met with the configured margin and C12 with equality."""
    report = evaluate(model_params, schedule)
    np.testing.assert_allclose(report.slack["C12"], 0.0, atol=1e-12)
    assert np.all(report.slack["C8"] > 0)
