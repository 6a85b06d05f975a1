"""Model parameters: frozen dataclasses loaded from the one mission YAML, validated.

The defaults live in ``config/haps_mission.yaml`` (ROS 2 parameter-file form, section
``/**: ros__parameters: model``); a user file only needs the keys it changes. Every value is SI
except keys ending in ``_deg`` (degrees) and ``_db`` / ``_dbm_per_hz`` (decibels). Each value's type and range
come from ``haps_model.schema``; the rules between parameters (``_check_relations``) are here.
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from . import schema
from .power_factors import PowerFactors
from .schema import ParameterError  # defined beside the schema that raises it; imported from here too


@dataclass(frozen=True)
class MissionParams:
    num_sweeps: int
    slot_duration_s: float
    altitude_min_m: float
    altitude_max_m: float
    start_time_s: float


@dataclass(frozen=True)
class PlatformParams:
    mass_kg: float
    wing_area_m2: float
    aspect_ratio: float
    zero_lift_drag: float
    oswald_efficiency: float
    propeller_efficiency: float
    motor_efficiency: float
    lift_coefficient_max: float
    speed_max_mps: float
    bank_angle_max_deg: float
    gravity_mps2: float

    @property
    def weight_n(self) -> float:
        """W = m g (N), the weight in eq. (29)."""
        return self.mass_kg * self.gravity_mps2

    @property
    def propulsive_efficiency(self) -> float:
        """eta_p eta_e of eq. (29)."""
        return self.propeller_efficiency * self.motor_efficiency

    @property
    def induced_drag_factor(self) -> float:
        """epsilon = 1 / (pi e R_w) of eq. (29)."""
        return 1.0 / (math.pi * self.oswald_efficiency * self.aspect_ratio)

    @property
    def bank_angle_max_rad(self) -> float:
        return math.radians(self.bank_angle_max_deg)


@dataclass(frozen=True)
class AtmosphereParams:
    base_pressure_pa: float
    base_temperature_k: float
    lapse_rate_k_per_m: float
    base_altitude_m: float
    top_altitude_m: float
    molar_mass_kg_per_mol: float
    gas_constant_j_per_mol_k: float
    specific_gas_constant_j_per_kg_k: float
    sea_level_pressure_pa: float


@dataclass(frozen=True)
class RadarParams:
    carrier_frequency_hz: float
    tx_gain_db: float
    rx_gain_db: float
    pulse_duration_s: float
    prf_hz: float
    pulse_bandwidth_hz: float
    beamwidth_deg: float
    look_angle_deg: float
    power_max_w: float
    snr_min_db: float
    sigma0_db: float
    noise_figure_db: float
    system_loss_db: float
    receiver_temperature_k: float
    bits_per_complex_sample: float

    @property
    def wavelength_m(self) -> float:
        return SPEED_OF_LIGHT_MPS / self.carrier_frequency_hz

    @property
    def look_angle_rad(self) -> float:
        """beta: beam centre off nadir."""
        return math.radians(self.look_angle_deg)

    @property
    def far_edge_angle_rad(self) -> float:
        """alpha_1 = beta + alpha / 2 (eq. 7)."""
        return math.radians(self.look_angle_deg + self.beamwidth_deg / 2.0)

    @property
    def near_edge_angle_rad(self) -> float:
        """alpha_2 = beta - alpha / 2 (eq. 7)."""
        return math.radians(self.look_angle_deg - self.beamwidth_deg / 2.0)

    @property
    def snr_min(self) -> float:
        return db_to_linear(self.snr_min_db)


@dataclass(frozen=True)
class LinkParams:
    bandwidth_hz: float
    power_max_w: float
    carrier_frequency_hz: float
    tx_gain_db: float
    rx_gain_db: float
    noise_psd_dbm_per_hz: float
    noise_figure_db: float
    base_station_m: tuple[float, float, float]
    rate_margin: float

    @property
    def reference_gain(self) -> float:
        """rho_0: free-space channel power gain at 1 m, (lambda / 4 pi)^2 G_t G_r (eq. 24)."""
        wavelength = SPEED_OF_LIGHT_MPS / self.carrier_frequency_hz
        gains = db_to_linear(self.tx_gain_db + self.rx_gain_db)
        return (wavelength / (4.0 * math.pi)) ** 2 * gains

    @property
    def noise_power_w(self) -> float:
        """sigma_0^2 = kT0 B_c F at the base station (eq. 26)."""
        dbm = self.noise_psd_dbm_per_hz + 10.0 * math.log10(self.bandwidth_hz) + self.noise_figure_db
        return 1e-3 * db_to_linear(dbm)


@dataclass(frozen=True)
class EnergyParams:
    solar_constant_w_per_m2: float
    extinction_coefficient: float
    solar_efficiency_area_m2: float
    battery_initial_wh: float
    battery_capacity_wh: float
    battery_reserve_wh: float
    charge_efficiency: float
    discharge_efficiency: float

    @property
    def battery_initial_j(self) -> float:
        return self.battery_initial_wh * JOULES_PER_WH

    @property
    def battery_capacity_j(self) -> float:
        return self.battery_capacity_wh * JOULES_PER_WH

    @property
    def battery_reserve_j(self) -> float:
        return self.battery_reserve_wh * JOULES_PER_WH


@dataclass(frozen=True)
class ModelParams:
    """All parameters of the paper's system model (Sec. II), grouped as in the YAML."""

    mission: MissionParams
    platform: PlatformParams
    atmosphere: AtmosphereParams
    radar: RadarParams
    link: LinkParams
    energy: EnergyParams
    forecast: PowerFactors = PowerFactors()  # the planner's knowledge of weather and efficiency (power_factors)
    source: str = field(default="", compare=False)

    def replace(self, **changes: Mapping[str, Any]) -> ModelParams:
        """A copy with some fields of some sections changed, validated again.

        Example: ``params.replace(link={"base_station_m": (2e4, 2e4, 0.0)})``.
        """
        tree = to_tree(self)
        for section, values in changes.items():
            if section not in tree:
                raise ParameterError(f"model.{section}: unknown parameter section")
            tree[section].update(values)
        return from_tree(tree, source=self.source)

    def without_forecast(self) -> ModelParams:
        """A copy whose forecast has no effect (every factor 1): the model as the simulator's physics has it."""
        return dataclasses.replace(self, forecast=PowerFactors())


SPEED_OF_LIGHT_MPS = 299_792_458.0
BOLTZMANN_J_PER_K = 1.380649e-23
JOULES_PER_WH = 3600.0

_SECTIONS: dict[str, type] = {
    "mission": MissionParams,
    "platform": PlatformParams,
    "atmosphere": AtmosphereParams,
    "radar": RadarParams,
    "link": LinkParams,
    "energy": EnergyParams,
    "forecast": PowerFactors,
}

MODEL_ALTITUDE_RANGE_M = (20_000.0, 32_000.0)
"""The atmosphere layer in which eq. (30)-(32) hold (USSA 1976, +1 K/km)."""


def default_params_path() -> Path:
    """The packaged default YAML (source tree or the ament share directory)."""
    here = Path(__file__).resolve().parent.parent / "config" / "haps_mission.yaml"
    if here.exists():
        return here
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(prefix) / "share" / "haps_model" / "config" / "haps_mission.yaml"
        if candidate.exists():
            return candidate
    raise FileNotFoundError("haps_mission.yaml not found beside haps_model nor in AMENT_PREFIX_PATH")


def read_yaml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read a parameter file; a syntax error names the file, line and column."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParameterError(f"{path}: cannot read parameter file ({exc.strerror})") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ParameterError(f"{path}:{where}: YAML syntax error: {problem}") from exc
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ParameterError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    return data


ALL_NODES = "/**"


def node_key(node: str) -> str:
    """The params-file key of a node section, matching that node name in any namespace: 'planner',
    '/planner' and '/**/planner' all give '/**/planner' (rcl's wildcard, so ``-r __ns:=/haps1`` still finds
    it); '/**' stays itself, and a key naming an explicit namespace ('/m1/planner') is kept as written."""
    if node == ALL_NODES or node.startswith(ALL_NODES + "/"):
        return node
    name = node.removeprefix("/")
    return f"{ALL_NODES}/{name}" if "/" not in name else node


def normalise_node_keys(document: Mapping[str, Any]) -> dict[str, Any]:
    """The document with node sections canonical: a section whose parameters are all prefixed by its node's
    name (``planner: ros__parameters: planner: {...}``, the project's convention) is folded into ``/**``,
    where a plain ``-p planner.x:=...`` given after the file overrides it (a node-specific section would win
    over any ``-p`` in rcl); any other section stays under its ``node_key``."""
    out: dict[str, Any] = {}
    for key, value in document.items():
        canonical = node_key(str(key))
        name = canonical.rsplit("/", 1)[-1]
        params = value.get("ros__parameters") if isinstance(value, dict) else None
        if canonical != ALL_NODES and isinstance(params, dict) and params and set(params) == {name}:
            canonical = ALL_NODES
        if isinstance(value, dict) and isinstance(out.get(canonical), dict):
            out[canonical] = deep_merge(out[canonical], value)
        else:
            out[canonical] = value
    return out


def ros_parameters(document: Mapping[str, Any], node: str = ALL_NODES) -> dict[str, Any]:
    """The ``ros__parameters`` a node gets from a parameter file: ``/**`` with the node's own section merged
    over it (``ros_parameters(doc, "planner")["planner"]`` is the planner's subtree wherever it was written)."""
    merged = _section_parameters(document, ALL_NODES)
    if node != ALL_NODES:
        own = _section_parameters(document, node_key(node)) or _section_parameters(document, node)
        merged = deep_merge(merged, own)
    return merged


def _section_parameters(document: Mapping[str, Any], node: str) -> dict[str, Any]:
    section = document.get(node, {}) or {}
    if not isinstance(section, dict):
        raise ParameterError(f"{node}: expected a mapping with 'ros__parameters'")
    params = section.get("ros__parameters", {}) or {}
    if not isinstance(params, dict):
        raise ParameterError(f"{node}.ros__parameters: expected a mapping")
    return params


def deep_merge(base: Mapping[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """Recursively merge ``override`` into a copy of ``base`` (override wins)."""
    merged: dict[str, Any] = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def load_document(path: str | os.PathLike[str] | None = None) -> dict[str, Any]:
    """The default parameter document with the user's file (if any) merged over it."""
    document = normalise_node_keys(read_yaml(default_params_path()))
    if path is not None:
        document = deep_merge(document, normalise_node_keys(read_yaml(path)))
    return document


def load_params(path: str | os.PathLike[str] | None = None) -> ModelParams:
    """Load and validate the model parameters (defaults, overridden by ``path``)."""
    document = load_document(path)
    tree = ros_parameters(document).get("model")
    if not isinstance(tree, dict):
        raise ParameterError(f"{path or default_params_path()}: no '/**: ros__parameters: model' section")
    return from_tree(tree, source=str(path or default_params_path()))


def from_tree(tree: Mapping[str, Any], source: str = "") -> ModelParams:
    """Build ModelParams from the nested ``model`` mapping; every rule names key and value."""
    unknown = sorted(set(tree) - set(_SECTIONS))
    if unknown:
        raise ParameterError(f"model.{unknown[0]}: unknown parameter section (known: {', '.join(_SECTIONS)})")
    sections = {}
    for name, cls in _SECTIONS.items():
        values = tree.get(name)
        if not isinstance(values, Mapping):
            raise ParameterError(f"model.{name}: missing or not a mapping (got {values!r})")
        sections[name] = _build_section(name, cls, values)
    params = ModelParams(**sections, source=source)
    _check_relations(params)
    return params


def from_flat(flat: Mapping[str, Any], source: str = "ros parameters") -> ModelParams:
    """Build ModelParams from dotted ROS parameter names such as ``model.radar.prf_hz``."""
    tree: dict[str, dict[str, Any]] = {}
    for name, value in flat.items():
        parts = name.split(".")
        if parts[0] != "model":
            continue
        if len(parts) != 3:
            raise ParameterError(f"{name}: expected model.<section>.<key>")
        tree.setdefault(parts[1], {})[parts[2]] = value
    return from_tree(tree, source=source)


def to_tree(params: ModelParams) -> dict[str, dict[str, Any]]:
    """The nested mapping form (as in the YAML ``model`` section)."""
    return {name: dataclasses.asdict(getattr(params, name)) for name in _SECTIONS}


def to_flat(params: ModelParams) -> dict[str, Any]:
    """Dotted ROS parameter names -> values (tuples as lists), for declaring node parameters."""
    flat = {}
    for section, values in to_tree(params).items():
        for key, value in values.items():
            flat[f"model.{section}.{key}"] = list(value) if isinstance(value, tuple) else value
    return flat


def _build_section(name: str, cls: type, values: Mapping[str, Any]) -> Any:
    """One dataclass from its YAML mapping; per-value rules from the schema (unknown, missing, type, range)."""
    checked = schema.validate(schema.flatten(values, f"model.{name}"), "model", partial=True)
    missing = [f.name for f in dataclasses.fields(cls) if f"model.{name}.{f.name}" not in checked]
    if missing:
        raise ParameterError(f"model.{name}.{missing[0]}: missing parameter")
    try:
        return cls(**{f.name: checked[f"model.{name}.{f.name}"] for f in dataclasses.fields(cls)})
    except ParameterError:
        raise
    except ValueError as exc:  # a section's own rule between its values (PowerFactors)
        raise ParameterError(str(exc)) from None


def _check_relations(params: ModelParams) -> None:
    mission, radar, energy = params.mission, params.radar, params.energy
    lo, hi = MODEL_ALTITUDE_RANGE_M
    for key in ("altitude_min_m", "altitude_max_m"):
        value = getattr(mission, key)
        if not lo <= value <= hi:
            raise ParameterError(
                f"model.mission.{key}: {value!r} m is outside the atmosphere model's "
                f"range {lo:.0f}-{hi:.0f} m (eq. 30-32 hold only in that layer)"
            )
    if mission.altitude_min_m >= mission.altitude_max_m:
        raise ParameterError(
            f"model.mission.altitude_min_m: {mission.altitude_min_m!r} must be below "
            f"altitude_max_m {mission.altitude_max_m!r}"
        )
    if radar.look_angle_deg - radar.beamwidth_deg / 2.0 <= 0.0:
        raise ParameterError(
            f"model.radar.beamwidth_deg: {radar.beamwidth_deg!r} puts the near beam edge at or "
            f"past nadir for look_angle_deg {radar.look_angle_deg!r}"
        )
    if radar.look_angle_deg + radar.beamwidth_deg / 2.0 >= 90.0:
        raise ParameterError(
            f"model.radar.beamwidth_deg: {radar.beamwidth_deg!r} puts the far beam edge at or "
            f"past the horizon for look_angle_deg {radar.look_angle_deg!r}"
        )
    if energy.battery_initial_wh > energy.battery_capacity_wh:
        raise ParameterError(
            f"model.energy.battery_initial_wh: {energy.battery_initial_wh!r} exceeds "
            f"battery_capacity_wh {energy.battery_capacity_wh!r}"
        )
    if energy.battery_reserve_wh >= energy.battery_initial_wh:
        raise ParameterError(
            f"model.energy.battery_reserve_wh: {energy.battery_reserve_wh!r} is not below "
            f"battery_initial_wh {energy.battery_initial_wh!r}"
        )


def db_to_linear(value_db: float) -> float:
    return 10.0 ** (value_db / 10.0)
