"""US Standard Atmosphere 1976, layer 20-32 km: eq. (30)-(32) of the paper.

The paper's Table I gives a lapse rate of 6.7 K/km (tropospheric); the USSA layer from 20 to
32 km warms at +1.0 K/km, which is the default (docs/model.md deviation 1). Altitudes are
treated as geopotential metres. Outside the layer the formulas do not hold and an error is raised.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .params import AtmosphereParams, ParameterError


class AltitudeRangeError(ParameterError):
    """An altitude lies outside the layer in which eq. (30)-(32) hold."""


def check_altitude(atmosphere: AtmosphereParams, altitude_m: ArrayLike, name: str = "altitude") -> NDArray:
    """Return the altitudes as an array, or raise naming the first one outside [H1, H2]."""
    z = np.asarray(altitude_m, dtype=float)
    tol = 1e-6  # metres: rounding of a value exactly on the boundary is not an error
    bad = (z < atmosphere.base_altitude_m - tol) | (z > atmosphere.top_altitude_m + tol) | ~np.isfinite(z)
    if np.any(bad):
        value = z[bad].flat[0]
        raise AltitudeRangeError(
            f"{name}: {value!r} m is outside the atmosphere model's range "
            f"{atmosphere.base_altitude_m:.0f}-{atmosphere.top_altitude_m:.0f} m"
        )
    return z


def temperature_k(atmosphere: AtmosphereParams, altitude_m: ArrayLike) -> NDArray:
    """T_p(z) = T_b + L_b (z - H1), eq. (32)."""
    z = check_altitude(atmosphere, altitude_m)
    return atmosphere.base_temperature_k + atmosphere.lapse_rate_k_per_m * (z - atmosphere.base_altitude_m)


def pressure_pa(atmosphere: AtmosphereParams, altitude_m: ArrayLike, gravity_mps2: float) -> NDArray:
    """p_h(z) = p_b1 (T_b / (T_b + L_b (z - H1)))^(g M / (R L_b)), eq. (31).

    With L_b = 0 the layer is isothermal and the limit p_b1 exp(-g M (z - H1) / (R T_b)) is used.
    """
    z = check_altitude(atmosphere, altitude_m)
    a = atmosphere
    dz = z - a.base_altitude_m
    if a.lapse_rate_k_per_m == 0.0:
        return a.base_pressure_pa * np.exp(
            -gravity_mps2 * a.molar_mass_kg_per_mol * dz / (a.gas_constant_j_per_mol_k * a.base_temperature_k)
        )
    exponent = gravity_mps2 * a.molar_mass_kg_per_mol / (a.gas_constant_j_per_mol_k * a.lapse_rate_k_per_m)
    return a.base_pressure_pa * (a.base_temperature_k / (a.base_temperature_k + a.lapse_rate_k_per_m * dz)) ** exponent


def density_kg_per_m3(atmosphere: AtmosphereParams, altitude_m: ArrayLike, gravity_mps2: float) -> NDArray:
    """rho(z) = p_h(z) / (R_s T_p(z)), eq. (30)."""
    return pressure_pa(atmosphere, altitude_m, gravity_mps2) / (
        atmosphere.specific_gas_constant_j_per_kg_k * temperature_k(atmosphere, altitude_m)
    )
