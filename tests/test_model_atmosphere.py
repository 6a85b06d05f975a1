"""US Standard Atmosphere 1976 check values (docs/model.md deviation 1), within 0.1 %."""

import pytest
from haps_model import atmosphere
from haps_model.atmosphere import AltitudeRangeError

# (altitude m, pressure Pa, temperature K, density kg/m^3) from the USSA 1976 tables.
USSA_1976 = [
    (20_000.0, 5474.89, 216.65, 0.088035),
    (25_000.0, 2511.02, 221.65, 0.039466),
    (32_000.0, 868.02, 228.65, 0.013225),
]


@pytest.mark.parametrize(("altitude", "pressure", "temperature", "density"), USSA_1976)
def test_ussa_values(model_params, altitude, pressure, temperature, density):
    atm, g = model_params.atmosphere, model_params.platform.gravity_mps2
    assert atmosphere.pressure_pa(atm, altitude, g) == pytest.approx(pressure, rel=1e-3)
    assert atmosphere.temperature_k(atm, altitude) == pytest.approx(temperature, rel=1e-3)
    assert atmosphere.density_kg_per_m3(atm, altitude, g) == pytest.approx(density, rel=1e-3)


def test_temperature_rises_in_the_layer(model_params):
    """+1 K/km between 20 and 32 km: the paper's 6.7 K/km would cool instead."""
    atm = model_params.atmosphere
    assert atmosphere.temperature_k(atm, 32_000.0) - atmosphere.temperature_k(atm, 20_000.0) == pytest.approx(12.0)


@pytest.mark.parametrize("altitude", [19_999.0, 32_001.0, float("nan")])
def test_altitude_outside_layer_is_rejected(model_params, altitude):
    with pytest.raises(AltitudeRangeError, match="outside the atmosphere model's range"):
        atmosphere.density_kg_per_m3(model_params.atmosphere, [25_000.0, altitude], 9.80665)
