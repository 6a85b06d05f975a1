"""Every parameter of the project, defined once (ROS-free): docs/parameters.md is generated from here.

A ``Field`` per ROS parameter: its flat name as a node declares it (``model.energy.battery_capacity_wh``,
``platform_sim.step_s``, the recorder's unprefixed ``output_path``), type, unit, range or choices, a one-line
description and the nodes that apply a runtime change (``dynamic``; every other node declares it read-only).
Defaults are not repeated here: they are the values of ``config/haps_mission.yaml`` (the file a user copies),
whose keys and types must match the schema exactly (``yaml_mismatches``). The few parameters that file leaves
out on purpose (the recorder's output path, ...) carry their default here (``in_yaml=False``).

The schema holds the per-value rules (type, range, choices, length, pattern). Rules between parameters stay
with the code that builds each section (``params._check_relations``, ``haps_sim.parameters.NodeConfig``, ...).
Errors are ``ParameterError`` naming the key, the value and what was expected (type, range or choices).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any


class ParameterError(ValueError):
    """A parameter file or value is invalid; the message names the key and the value."""


BOOL, INTEGER, DOUBLE, STRING = "bool", "integer", "double", "string"
DOUBLE_ARRAY, STRING_ARRAY = "double_array", "string_array"
ARRAY_TYPES = (DOUBLE_ARRAY, STRING_ARRAY)
ALL_NODES = "/**"
#: Parameters rclpy declares by itself; a params file may set them on any node.
ROS_RESERVED = ("start_type_description_service",)
ROS_RESERVED_PREFIXES = ("qos_overrides.",)


@dataclass(frozen=True)
class Range:
    """Allowed interval of a number (of every element of an array); ``step``: integers low, low + step, ..."""

    low: float = -math.inf
    high: float = math.inf
    low_open: bool = False
    high_open: bool = False
    step: int = 0

    def __contains__(self, value: float) -> bool:
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return above and below and (not self.step or (value - self.low) % self.step == 0)

    def __str__(self) -> str:
        if self.low == 0 and self.low_open and self.high == math.inf:
            text = "positive"
        elif self.high == math.inf:
            text = f"{'>' if self.low_open else '>='} {_number(self.low)}"
        else:
            text = (
                f"in {'(' if self.low_open else '['}{_number(self.low)}, "
                f"{_number(self.high)}{')' if self.high_open else ']'}"
            )
        return f"{text}, in steps of {self.step} from {_number(self.low)}" if self.step else text


POSITIVE = Range(0.0, low_open=True)
NON_NEGATIVE = Range(0.0)
AT_LEAST_ONE = Range(1)
EFFICIENCY = Range(0.0, 1.0, low_open=True)
OPEN_ANGLE = Range(0.0, 90.0, low_open=True, high_open=True)

_TYPE_TEXT = {BOOL: "true or false", INTEGER: "an integer", DOUBLE: "a number", STRING: "a string"}


@dataclass(frozen=True)
class Field:
    """One parameter: what it is, its rules and where a runtime change is applied."""

    name: str
    type: str
    unit: str
    description: str
    range: Range | None = None
    choices: tuple[str, ...] = ()
    length: int | None = None  # arrays: exact number of elements
    nonempty: bool = False  # arrays: at least one element
    pattern: str = ""  # strings (every element of a string array) must match it in full
    pattern_text: str = ""  # what the pattern means, for messages and docs
    dynamic: frozenset[str] = frozenset()  # nodes that apply a runtime change; read-only on the others
    node: str = ALL_NODES  # params-file section holding it in haps_mission.yaml
    in_yaml: bool = True
    default: Any = None  # from haps_mission.yaml unless in_yaml is False

    @property
    def section(self) -> str:
        """'model', 'scene', 'platform_sim', 'planner', 'ground_station', 'faults', 'recorder' or 'ros'."""
        if self.node != ALL_NODES:
            return self.node.rsplit("/", 1)[-1]
        return self.name.split(".", 1)[0] if "." in self.name else "ros"

    @property
    def element_type(self) -> str:
        return {DOUBLE_ARRAY: DOUBLE, STRING_ARRAY: STRING}.get(self.type, self.type)

    def is_dynamic(self, node: str) -> bool:
        return node in self.dynamic

    def constraints(self) -> str:
        """The rules as text ('' if none): range, choices, length, pattern."""
        parts = []
        if self.length is not None:
            parts.append(f"{self.length} elements")
        elif self.nonempty:
            parts.append("non-empty")
        if self.range is not None:
            parts.append(f"{'every element ' if self.type in ARRAY_TYPES else ''}{self.range}")
        if self.choices:
            parts.append("one of " + ", ".join(self.choices))
        if self.pattern_text:
            parts.append(self.pattern_text)
        return "; ".join(parts)

    def coerce(self, value: Any) -> Any:
        """The value in the field's type (an int for a double becomes a float, a list a tuple); type only."""
        if self.type not in ARRAY_TYPES:
            return self._scalar(value, value)
        if value is None:  # an empty array in a ROS params file arrives unset
            value = []
        if hasattr(value, "tolist"):  # numpy arrays, array.array (rclpy's double arrays)
            value = value.tolist()
        if not isinstance(value, (list, tuple)):
            raise self._type_error(value)
        return tuple(self._scalar(v, value) for v in value)

    def check(self, value: Any) -> Any:
        """The coerced value if it keeps every rule of the field; ParameterError naming key, value and rule."""
        coerced = self.coerce(value)
        if self.type not in ARRAY_TYPES:
            self._check_scalar(coerced, value, "must be")
            return coerced
        if (self.length is not None and len(coerced) != self.length) or (self.nonempty and not coerced):
            raise self._type_error(value)
        for element in coerced:
            self._check_scalar(element, value, "every element must be")
        return coerced

    def _scalar(self, value: Any, given: Any) -> Any:
        kind = self.element_type
        if kind == BOOL and isinstance(value, bool):
            return value
        if kind == STRING and isinstance(value, str):
            return value
        if kind == INTEGER and not isinstance(value, bool) and isinstance(value, numbers.Integral):
            return int(value)
        if kind == DOUBLE and not isinstance(value, bool) and isinstance(value, numbers.Real) and math.isfinite(value):
            return float(value)
        raise self._type_error(given)

    def _check_scalar(self, value: Any, given: Any, must: str) -> None:
        if self.range is not None and value not in self.range:
            raise ParameterError(f"{self.name}: {must} {self.range}, got {given!r}")
        if self.choices and value not in self.choices:
            raise ParameterError(f"{self.name}: {must} one of {self.choices}, got {given!r}")
        if self.pattern and not re.fullmatch(self.pattern, value):
            raise ParameterError(f"{self.name}: {must} {self.pattern_text}, got {given!r}")

    def _type_error(self, value: Any) -> ParameterError:
        if self.type not in ARRAY_TYPES:
            finite = self.type == DOUBLE and isinstance(value, numbers.Real) and not isinstance(value, bool)
            return ParameterError(
                f"{self.name}: expected {'a finite number' if finite else _TYPE_TEXT[self.type]}, got {value!r}"
            )
        size = (
            f"list of {self.length}" if self.length is not None else "non-empty list of" if self.nonempty else "list of"
        )
        what = "strings" if self.type == STRING_ARRAY else "finite numbers"
        return ParameterError(f"{self.name}: expected a {size} {what}, got {value!r}")


# --------------------------------------------------------------------------- the parameters


def _f(name: str, kind: str, unit: str, rule: Range | tuple[str, ...] | None, description: str, **extra: Any) -> Field:
    """Field with its range or choices given positionally (schema tables stay one line per parameter)."""
    choices = rule if isinstance(rule, tuple) else ()
    return Field(
        name, kind, unit, description, range=rule if isinstance(rule, Range) else None, choices=choices, **extra
    )


def _model(section: str, rows: Iterable[tuple]) -> list[Field]:
    """model.<section>.* fields: every model parameter re-plans on the planner; read-only elsewhere."""
    fields = []
    for key, kind, unit, rule, description, *extra in rows:
        options = {"dynamic": frozenset({"planner"}), **(extra[0] if extra else {})}
        fields.append(_f(f"model.{section}.{key}", kind, unit, rule, description, **options))
    return fields


def _prefixed(prefix: str, rows: Iterable[tuple], **common: Any) -> list[Field]:
    fields = []
    for key, kind, unit, rule, description, *extra in rows:
        fields.append(_f(f"{prefix}{key}", kind, unit, rule, description, **{**common, **(extra[0] if extra else {})}))
    return fields


D, I, S, B = DOUBLE, INTEGER, STRING, BOOL  # noqa: E741 - the tables below stay readable
PLANNER, SIM, STATION, RECORDER = (
    frozenset({"planner"}),
    frozenset({"platform_sim"}),
    frozenset({"ground_station"}),
    frozenset({"recorder"}),
)
NODE_NAME_PATTERN = r"[A-Za-z_][A-Za-z0-9_]*"

_FIELDS: tuple[Field, ...] = (
    _f("use_sim_time", B, "", None, "node clock from /clock (the simulator's sim time); declared by rclpy itself"),
    *_model(
        "mission",
        [
            ("num_sweeps", I, "", AT_LEAST_ONE, "M, number of sweeps (rings) [P Table II]"),
            ("slot_duration_s", D, "s", POSITIVE, "Delta, fixed slot length [docs/model.md deviation 3]"),
            ("altitude_min_m", D, "m", POSITIVE, "z_min, C15 [P Table I H1]; within the atmosphere layer 20-32 km"),
            ("altitude_max_m", D, "m", POSITIVE, "z_max, C15 [P Table I H2]; within the atmosphere layer 20-32 km"),
            (
                "start_time_s",
                D,
                "s",
                POSITIVE,
                "sim time at the start of slot 1; /clock starts at 0 (rclpy treats 0 as unset)",
            ),
        ],
    ),
    *_model(
        "platform",
        [
            ("mass_kg", D, "kg", POSITIVE, "platform mass, Zephyr-class [N]"),
            ("wing_area_m2", D, "m^2", POSITIVE, "S~, wing area [N default set]"),
            ("aspect_ratio", D, "", POSITIVE, "R_w, wing aspect ratio [N: 25-30]"),
            ("zero_lift_drag", D, "", POSITIVE, "C (C_D0), zero-lift drag coefficient [N: 0.012-0.015]"),
            ("oswald_efficiency", D, "", EFFICIENCY, "e, Oswald efficiency [N]"),
            ("propeller_efficiency", D, "", EFFICIENCY, "eta_p, propeller efficiency [N]"),
            ("motor_efficiency", D, "", EFFICIENCY, "eta_e, motor efficiency [N]"),
            ("lift_coefficient_max", D, "", POSITIVE, "C_L^max, sets the stall speed of C16 [N: 1.2-1.5]"),
            ("speed_max_mps", D, "m/s", POSITIVE, "V_max, C16 [N default set]"),
            ("bank_angle_max_deg", D, "deg", OPEN_ANGLE, "zeta_max, limits C6 [docs/model.md deviation 3]"),
            ("gravity_mps2", D, "m/s^2", POSITIVE, "g; the paper's Table I uses 9.8 [USSA g0]"),
        ],
    ),
    *_model(
        "atmosphere",
        [
            ("base_pressure_pa", D, "Pa", POSITIVE, "p_b1, pressure at H1 [P Table I, USSA]"),
            ("base_temperature_k", D, "K", POSITIVE, "T_b, temperature at H1 [P Table I, USSA]"),
            (
                "lapse_rate_k_per_m",
                D,
                "K/m",
                None,
                "L_b: USSA 20-32 km layer +1.0 K/km, the paper's 6.7 K/km is tropospheric [docs/model.md deviation 1]",
            ),
            ("base_altitude_m", D, "m", POSITIVE, "H1, bottom of the layer [P Table I]"),
            ("top_altitude_m", D, "m", POSITIVE, "H2, top of the layer [P Table I]"),
            ("molar_mass_kg_per_mol", D, "kg/mol", POSITIVE, "M-bar, molar mass of air [P Table I]"),
            ("gas_constant_j_per_mol_k", D, "J/(mol K)", POSITIVE, "R, universal gas constant [P Table I]"),
            (
                "specific_gas_constant_j_per_kg_k",
                D,
                "J/(kg K)",
                POSITIVE,
                "R_s, specific gas constant of air [P Table I]",
            ),
            ("sea_level_pressure_pa", D, "Pa", POSITIVE, "p_0, for p_R in eq. (35) [P]"),
        ],
    ),
    *_model(
        "radar",
        [
            ("carrier_frequency_hz", D, "Hz", POSITIVE, "f, radar carrier [P Table II]"),
            ("tx_gain_db", D, "dB", None, "G_t, transmit antenna gain [P Table II]"),
            ("rx_gain_db", D, "dB", None, "G_r, receive antenna gain [P Table II]"),
            ("pulse_duration_s", D, "s", POSITIVE, "T_p [P Table II]"),
            ("prf_hz", D, "Hz", POSITIVE, "PRF, pulse repetition frequency [P Table II]"),
            ("pulse_bandwidth_hz", D, "Hz", POSITIVE, "B_w, chirp bandwidth [P Table II]"),
            ("beamwidth_deg", D, "deg", OPEN_ANGLE, "alpha, -3 dB beamwidth [P Table II]"),
            ("look_angle_deg", D, "deg", OPEN_ANGLE, "beta, beam centre off nadir [P Table II]"),
            ("power_max_w", D, "W", POSITIVE, "P_Rad^max = 46 dBm [P Table II]"),
            ("snr_min_db", D, "dB", None, "SNR_min [P Table II]"),
            ("sigma0_db", D, "dB", None, "sigma_0, backscatter coefficient [N]"),
            ("noise_figure_db", D, "dB", None, "F_n, receiver noise figure [N: 5-6 dB]"),
            ("system_loss_db", D, "dB", None, "L_s [assumed, typical]"),
            ("receiver_temperature_k", D, "K", POSITIVE, "T, reference noise temperature [IEEE std]"),
            (
                "bits_per_complex_sample",
                D,
                "bit",
                POSITIVE,
                "8-bit I + 8-bit Q; 1 reproduces eq. (17) literally [docs/model.md deviation 5]",
            ),
        ],
    ),
    *_model(
        "link",
        [
            ("bandwidth_hz", D, "Hz", POSITIVE, "B_c, downlink bandwidth [P Table II]"),
            ("power_max_w", D, "W", POSITIVE, "P_Com^max = 40 dBm [P Table II]"),
            (
                "carrier_frequency_hz",
                D,
                "Hz",
                POSITIVE,
                "downlink carrier, for the free-space gain rho_0 [assumed: same band]",
            ),
            ("tx_gain_db", D, "dB", None, "downlink transmit antenna gain in rho_0 [assumed]"),
            ("rx_gain_db", D, "dB", None, "downlink receive antenna gain in rho_0 [assumed]"),
            ("noise_psd_dbm_per_hz", D, "dBm/Hz", None, "kT0, noise power spectral density [N]"),
            ("noise_figure_db", D, "dB", None, "base-station receiver noise figure [N]"),
            (
                "base_station_m",
                DOUBLE_ARRAY,
                "m",
                None,
                "(x_s, y_s, z_s) [P Table II]; Fig. 6 also uses (20 km, 20 km, 0)",
                {"length": 3, "dynamic": PLANNER | SIM},
            ),
            ("rate_margin", D, "", NON_NEGATIVE, "C8 is strict (D_c > D_min): plans keep D_c >= (1 + margin) D_min"),
        ],
    ),
    *_model(
        "energy",
        [
            ("solar_constant_w_per_m2", D, "W/m^2", POSITIVE, "I_0, solar constant [P]"),
            ("extinction_coefficient", D, "", NON_NEGATIVE, "alpha_int, atmospheric extinction [P]"),
            (
                "solar_efficiency_area_m2",
                D,
                "m^2",
                POSITIVE,
                "eta_h A, effective harvesting area, low sun [N, lowered: docs/planner.md]",
            ),
            (
                "battery_initial_wh",
                D,
                "Wh",
                POSITIVE,
                "E_Ini, C13 [N, lowered so the battery ends nearly empty: docs/planner.md]",
            ),
            (
                "battery_capacity_wh",
                D,
                "Wh",
                POSITIVE,
                "battery capacity, upper bound on E (battery starts full) [assumed]",
            ),
            ("battery_reserve_wh", D, "Wh", NON_NEGATIVE, "C14 lower bound on E; the paper uses 0"),
            ("charge_efficiency", D, "", EFFICIENCY, "eta_b, battery charge efficiency [N]"),
            ("discharge_efficiency", D, "", EFFICIENCY, "eta_c, battery discharge efficiency [N]"),
        ],
    ),
    *_model(
        "forecast",
        [
            (
                "harvest_factor",
                D,
                "",
                Range(0.0, 10.0),
                "the planner's weather forecast: P_Har (eq. 34) x this over the interval below; 1 = eq. 34",
            ),
            ("harvest_factor_start_s", D, "s", NON_NEGATIVE, "sim time the forecast harvest factor starts"),
            ("harvest_factor_end_s", D, "s", NON_NEGATIVE, "sim time it ends (after the start); 0 = never"),
            (
                "propulsion_factor",
                D,
                "",
                Range(0.0, 10.0),
                "the planner's efficiency forecast: P_Mot (eq. 29) x this from the start below on; 1 = eq. 29",
            ),
            ("propulsion_factor_start_s", D, "s", NON_NEGATIVE, "sim time the forecast propulsion factor starts"),
        ],
    ),
    *_prefixed(
        "scene.",
        [
            (
                "target_east_m",
                DOUBLE_ARRAY,
                "m",
                None,
                "east of each point target, map frame (9-target lattice [S])",
                {"nonempty": True},
            ),
            ("target_north_m", DOUBLE_ARRAY, "m", None, "north of each point target, map frame", {"nonempty": True}),
            (
                "target_rcs_m2",
                DOUBLE_ARRAY,
                "m^2",
                POSITIVE,
                "radar cross-section of each target (2.5 m trihedral ~1e4 m^2 at 2 GHz)",
                {"nonempty": True},
            ),
            ("scene_diameter_m", D, "m", POSITIVE, "imaged scene diameter D: range gate and presum [S]"),
            (
                "clutter_enabled",
                B,
                "",
                None,
                "synthesise distributed clutter of model.radar.sigma0_db (docs/imaging.md)",
            ),
            ("clutter_seed", I, "", NON_NEGATIVE, "seed of the clutter reflectivity field (fixed over the mission)"),
            (
                "clutter_cell_m",
                D,
                "m",
                POSITIVE,
                "clutter cell (one complex Gaussian scatterer each); finer than the 0.92 m cross-range cell",
            ),
            ("clutter_diameter_m", D, "m", POSITIVE, "diameter of the clutter disc around the scene centre (<= D)"),
            ("tiles_enabled", B, "", None, "CTSSAR imaging tiles on every ring's swath (haps_model.coverage)"),
            ("tile_diameter_m", D, "m", Range(10.0, 400.0), "diameter of a tile: its echo gate and presum"),
            ("tile_rcs_m2", D, "m^2", POSITIVE, "radar cross-section of each of a tile's three point targets"),
            ("tile_clutter_enabled", B, "", None, "sigma_0 clutter (model.radar.sigma0_db) over 0.8 of each tile"),
            (
                "tile_azimuths_deg",
                DOUBLE_ARRAY,
                "deg",
                None,
                "map azimuths of the default tiles of every ring position; empty: three, staggered",
                {"in_yaml": False, "default": ()},
            ),
            (
                "tile_east_m",
                DOUBLE_ARRAY,
                "m",
                None,
                "explicit tile centres, map frame (replace the default layout); empty: from the plan's rings",
                {"in_yaml": False, "default": ()},
            ),
            (
                "tile_north_m",
                DOUBLE_ARRAY,
                "m",
                None,
                "north of each explicit tile centre (as many as tile_east_m)",
                {"in_yaml": False, "default": ()},
            ),
            (
                "tile_edge_margin_fraction",
                D,
                "",
                Range(0.0, 0.5),
                "inner / outer default tiles sit this fraction of the swath width inside its edges",
            ),
            (
                "control_east_m",
                DOUBLE_ARRAY,
                "m",
                None,
                "explicit control targets, map frame; empty: beyond the coverage and on ring boundaries",
                {"in_yaml": False, "default": ()},
            ),
            (
                "control_north_m",
                DOUBLE_ARRAY,
                "m",
                None,
                "north of each explicit control target",
                {"in_yaml": False, "default": ()},
            ),
            ("control_beyond_m", D, "m", POSITIVE, "default controls lie this far beyond the coverage's outer edge"),
        ],
    ),
    *_prefixed(
        "platform_sim.",
        [
            (
                "step_s",
                D,
                "s",
                POSITIVE,
                "fixed sim step; slot length and start time are whole multiples (a transfer's last step is shorter)",
            ),
            ("real_time_factor", D, "", NON_NEGATIVE, "sim seconds per wall second; 0 = as fast as possible"),
            ("autostep", B, "", None, "step on a steady-clock executor timer; false: the mission runner calls step()"),
            (
                "telemetry_period_s",
                D,
                "s",
                POSITIVE,
                "sim-time period of /odom, /battery, /downlink/state; a whole number of steps",
            ),
            (
                "echo_sweeps",
                S,
                "",
                None,
                "sweeps with synthesised echoes: '1' (CSAR sweep), 'all', 'none' or a list '1,3'",
                {
                    "pattern": r"(?i)\s*(all|none|\d+(\s*,\s*\d+)*)?\s*",
                    "pattern_text": "'all', 'none' or a list like '1,3'",
                },
            ),
            ("pulses_per_block", I, "", AT_LEAST_ONE, "presummed pulses per /downlink/echo message"),
            (
                "buffer_capacity_bits",
                D,
                "bit",
                POSITIVE,
                "on-board raw-data buffer; 8e9 (1 GB) is about 200 s of D_min",
            ),
            ("seed", I, "", NON_NEGATIVE, "seed of the echo thermal noise"),
            ("transition_climb_power", B, "", None, "add W dz/dt / (eta_p eta_e) to eq. (29) during ring transitions"),
            (
                "harvest_factor",
                D,
                "",
                Range(0.0, 10.0),
                "weather fault: P_Har (eq. 34) x this over the interval below; 1 = the plan's model",
            ),
            ("harvest_factor_start_s", D, "s", NON_NEGATIVE, "sim time the harvest factor starts"),
            ("harvest_factor_end_s", D, "s", NON_NEGATIVE, "sim time the harvest factor ends; 0 = never"),
            (
                "propulsion_factor",
                D,
                "",
                Range(0.0, 10.0),
                "efficiency fault: P_Mot (eq. 29) x this from the start below on; 1 = the plan's model",
            ),
            ("propulsion_factor_start_s", D, "s", NON_NEGATIVE, "sim time the propulsion factor starts"),
            (
                "battery_nominal_voltage_v",
                D,
                "V",
                NON_NEGATIVE,
                "fixed pack voltage for current and Ah in /battery; 0 = not modelled (NaN)",
            ),
            ("max_echo_per_step", I, "", AT_LEAST_ONE, "echo messages published per step at most; the rest wait"),
            (
                "max_echo_rate_hz",
                D,
                "Hz",
                NON_NEGATIVE,
                "echo messages per wall second at most (for viewers); 0 = no bound",
            ),
            (
                "flow_consumers",
                STRING_ARRAY,
                "",
                None,
                "node names the sim never outruns (flow/ack, docs/integration.md); [] = none",
                {"pattern": NODE_NAME_PATTERN, "pattern_text": "a node name (letters, digits, '_')", "dynamic": SIM},
            ),
            (
                "flow_window_steps",
                I,
                "",
                Range(1, 50),
                "steps the sim may run ahead of the slowest consumer's acknowledgement",
            ),
            (
                "flow_settle_s",
                D,
                "s",
                Range(0.0, 60.0, high_open=True),
                "wall time with every consumer present before the first step (discovery settles)",
            ),
        ],
    ),
    *_prefixed(
        "planner.",
        [
            (
                "method",
                S,
                "",
                ("algorithm1", "exact"),
                "algorithm1: the paper's SCA (P5) over N; exact: the certified reference solver",
            ),
            (
                "coverage_rtol",
                D,
                "",
                NON_NEGATIVE,
                "N* = least N whose coverage is within this relative tolerance of the best",
            ),
            ("n_max", I, "", AT_LEAST_ONE, "cap on the N search when Proposition 1 gives no bound"),
            ("n_limit", I, "", NON_NEGATIVE, "extra cap on the last N searched, for quick runs; 0 = none"),
            (
                "reserve_transitions",
                B,
                "",
                None,
                "book the ring transfers' energy (a function of the altitudes) in C14; the paper's plan omits them",
            ),
            ("sca_max_iterations", I, "", AT_LEAST_ONE, "iteration cap of one (P5) SCA run"),
            ("sca_rel_tol", D, "", POSITIVE, "(P5) stops at relative coverage change <= this (paper's delta_2)"),
            ("sca_margin_rel", D, "", POSITIVE, "relative safety margin on C6/C11/C14/C16 against solver round-off"),
            ("exact_tol_radius_rel", D, "", POSITIVE, "exact solver stops at certified relative radius gap <= this"),
            (
                "setpoint_check_period_s",
                D,
                "s",
                POSITIVE,
                "sim-time period at which the node checks for a new slot to publish",
            ),
            ("closed_loop", B, "", None, "re-plan the rest of the mission from the flown state on the triggers below"),
            (
                "replan_deviation_wh",
                D,
                "Wh",
                POSITIVE,
                "re-plan when /battery is this far below the plan in force's prediction",
            ),
            (
                "replan_trend_window_s",
                D,
                "s",
                POSITIVE,
                "sim seconds of /battery in the trend fit that predicts a brown-out before the end",
            ),
            ("replan_min_interval_s", D, "s", POSITIVE, "sim seconds after a re-plan before an automatic trigger"),
            (
                "replan_trend_shortfall_wh",
                D,
                "Wh",
                POSITIVE,
                "re-plan when the battery trend takes the lowest level ahead this far below the reserve",
            ),
            (
                "replan_trend_horizon_s",
                D,
                "s",
                POSITIVE,
                "sim seconds a measured battery deficit trend is assumed to last (trend trigger, inferred cloud)",
            ),
            (
                "replan_backlog_bits",
                D,
                "bit",
                POSITIVE,
                "re-plan to drain the on-board backlog when /downlink/state reports more than this with the link up",
            ),
        ],
        dynamic=PLANNER,
    ),
    *_prefixed(
        "ground_station.",
        [
            (
                "subaperture_arc_deg",
                D,
                "deg",
                Range(0.5, 90.0),
                "azimuth arc of one PFA sub-aperture; 10 deg: 0.92 m cross-range [S]",
            ),
            ("image_size_px", I, "px", Range(8), "the map-grid image is image_size_px x image_size_px pixels"),
            ("pixel_spacing_m", D, "m", POSITIVE, "map-grid pixel spacing; rows north to south, columns west to east"),
            ("window", S, "", ("rect", "taylor"), "k-space window: rect, or taylor (nbar 4, -35 dB) [S]"),
            (
                "interpolation_taps",
                I,
                "",
                Range(8, step=2),
                "Kaiser-windowed sinc taps of each PFA interpolation stage [S]",
            ),
            (
                "guard_pulses",
                I,
                "",
                NON_NEGATIVE,
                "pulses kept beyond each end of a sub-aperture arc (>= taps / 2 + 1)",
            ),
            (
                "min_coverage",
                D,
                "",
                EFFICIENCY,
                "least fraction of a sub-aperture's pulses present to form it (gaps zero-filled)",
            ),
            (
                "coherent_image",
                B,
                "",
                None,
                "form the coherent full-circle CSAR image (sector PFA summed in k-space, docs/imaging.md)",
            ),
            (
                "warn_fraction",
                D,
                "",
                Range(0.0, 10.0, high_open=True),
                "C8 WARN when the margin (D_c - D_min) / D_min is below this",
            ),
            (
                "backlog_growth_slots",
                I,
                "",
                AT_LEAST_ONE,
                "C8 WARN when the on-board backlog has grown over this many consecutive slots",
            ),
            (
                "max_echo_bytes",
                I,
                "byte",
                Range(1024),
                "a /downlink/echo message above this size is rejected",
                {"dynamic": STATION},
            ),
            (
                "output_dir",
                S,
                "",
                None,
                "write final_image.png, subaperture.png, quality.json here ('' = do not write)",
            ),
            (
                "csar_sweep",
                I,
                "",
                AT_LEAST_ONE,
                "sweep (1-based) imaged as the CSAR circle; its end triggers the final image",
            ),
            (
                "diagnostics_period_s",
                D,
                "s",
                NON_NEGATIVE,
                "sim-time period of /diagnostics publication",
                {"dynamic": STATION},
            ),
            (
                "ring_band_fraction",
                D,
                "",
                Range(0.0, 1.0, low_open=True, high_open=True),
                "a ring tile's arc keeps at least this fraction of the band in its inscribed PFA rectangle",
            ),
            ("ring_max_arc_deg", D, "deg", Range(0.0, 60.0, low_open=True), "largest bearing extent of a ring arc"),
            ("ring_image_size_px", I, "", Range(16, 4096), "ring-tile image size (px, square)"),
            ("ring_pixel_spacing_m", D, "m", POSITIVE, "ring-tile image pixel spacing"),
            (
                "ring_presum_steered",
                B,
                "",
                None,
                "the data's tile presum is steered to the tile centre (haps_sim always is); false: plain-mean data",
            ),
            (
                "ring_pass_gap_s",
                D,
                "s",
                POSITIVE,
                "a tile's pass is over once echo data this much later than its last pulse arrives",
            ),
            (
                "coverage_pixel_m",
                D,
                "m",
                Range(1.0, 1000.0),
                "cell of the flown-footprint raster (coverage_map.tif); area error <= perimeter x cell",
            ),
            (
                "geotiff_crs",
                S,
                "",
                ("local", "tmerc"),
                "coverage_map.tif CRS: 'local' (map frame, origin the scene centre) or 'tmerc' at the origin below",
            ),
            ("geotiff_origin_lat_deg", D, "deg", Range(-90.0, 90.0), "latitude of the map origin (geotiff_crs tmerc)"),
            ("geotiff_origin_lon_deg", D, "deg", Range(-180.0, 180.0), "longitude of the map origin (tmerc)"),
        ],
    ),
    *_prefixed(
        "faults.",
        [
            (
                "downlink_outage.start_slot",
                I,
                "",
                NON_NEGATIVE,
                "first plan slot (1-based, over all sweeps) with link capacity 0",
            ),
            ("downlink_outage.num_slots", I, "", NON_NEGATIVE, "slots without link (P_Com still drawn); 0 = no outage"),
            (
                "base_station_move.time_s",
                D,
                "s",
                NON_NEGATIVE,
                "sim time the base station moves (planner re-plans); 0 = never",
            ),
            (
                "base_station_move.position_m",
                DOUBLE_ARRAY,
                "m",
                None,
                "new (x_s, y_s, z_s) of the base station",
                {"length": 3},
            ),
            (
                "sim_battery_wh",
                D,
                "Wh",
                NON_NEGATIVE,
                "simulator's initial battery unlike the planner's E_Ini (capacity as planned); 0 = same",
            ),
            (
                "ground_station_restart.stop_time_s",
                D,
                "s",
                NON_NEGATIVE,
                "sim time the ground station node is destroyed; 0 = never",
            ),
            (
                "ground_station_restart.restart_time_s",
                D,
                "s",
                NON_NEGATIVE,
                "sim time a new ground station node starts (> stop_time_s)",
            ),
            (
                "recorder_kill_time_s",
                D,
                "s",
                NON_NEGATIVE,
                "sim time the MCAP writer is abandoned unclosed (as SIGKILL); 0 = never",
            ),
            ("bad_echo.time_s", D, "s", NON_NEGATIVE, "sim time bad blocks are published on /downlink/echo; 0 = never"),
            ("bad_echo.malformed", I, "", NON_NEGATIVE, "blocks with a wrong field layout"),
            ("bad_echo.oversized", I, "", NON_NEGATIVE, "blocks one byte above ground_station.max_echo_bytes"),
        ],
    ),
    *_prefixed(
        "",
        [
            (
                "output_path",
                S,
                "",
                None,
                "MCAP file written (its folder is created)",
                {"in_yaml": False, "default": "recording.mcap"},
            ),
            (
                "topics",
                STRING_ARRAY,
                "",
                None,
                "topics (names or fnmatch patterns) to record; [] = every topic of the recorder's namespace",
                {"in_yaml": False, "default": ()},
            ),
            (
                "exclude_topics",
                STRING_ARRAY,
                "",
                None,
                "topics (names or patterns) never recorded; logs and parameter events are not mission data",
            ),
            (
                "discovery_period_s",
                D,
                "s",
                POSITIVE,
                "wall time between graph scans; well under platform_sim.flow_settle_s",
                {"dynamic": RECORDER},
            ),
            (
                "chunk_size_bytes",
                I,
                "byte",
                AT_LEAST_ONE,
                "uncompressed MCAP chunk size that triggers a write",
                {"in_yaml": False, "default": 1024 * 1024},
            ),
            (
                "max_chunk_interval_s",
                D,
                "s",
                NON_NEGATIVE,
                "a chunk is also written once its oldest message is this old (wall time); 0 = by size only",
                {"in_yaml": False, "default": 5.0},
            ),
        ],
        node="/**/recorder",
    ),
)

#: The sections each node declares (keyed by the node's role, its default name).
NODE_SECTIONS: dict[str, tuple[str, ...]] = {
    "planner": ("model", "planner"),
    "platform_sim": ("model", "scene", "platform_sim"),
    "ground_station": ("model", "scene", "ground_station"),
    "recorder": ("recorder",),
    "mission": ("faults",),
}
_PREFIXES = {"recorder": "", "ros": ""}


# --------------------------------------------------------------------------- access


@functools.cache
def _schema() -> dict[str, Field]:
    """Name -> Field with the defaults of haps_mission.yaml (read once; its keys and types checked)."""
    from .params import default_params_path, normalise_node_keys, read_yaml

    document = normalise_node_keys(read_yaml(default_params_path()))
    problems = yaml_mismatches(document)
    if problems:
        raise ParameterError(f"{default_params_path()} does not match haps_model.schema: " + "; ".join(problems))
    values = _yaml_leaves(document)
    return {
        f.name: dataclasses.replace(f, default=f.check(values[f.node][f.name]))
        if f.in_yaml
        else dataclasses.replace(f, default=f.check(f.default))
        for f in _FIELDS
    }


def field(name: str) -> Field:
    """The field of a flat ROS name; ParameterError if there is none."""
    try:
        return _schema()[name]
    except KeyError:
        raise ParameterError(f"{name}: unknown parameter") from None


def fields(*sections: str) -> list[Field]:
    """Fields of the given sections (all if none), in schema order."""
    return [f for f in _schema().values() if not sections or f.section in sections]


def node_fields(node: str) -> list[Field]:
    """The fields a node declares (``NODE_SECTIONS``)."""
    if node not in NODE_SECTIONS:
        raise ParameterError(f"{node}: no such node in haps_model.schema.NODE_SECTIONS")
    return fields(*NODE_SECTIONS[node])


def defaults(*sections: str) -> dict[str, Any]:
    """Flat name -> default of the given sections."""
    return {f.name: f.default for f in fields(*sections)}


def prefix(section: str) -> str:
    """The name prefix of a section: 'model.', 'scene.', ...; '' for the recorder's unprefixed names."""
    return _PREFIXES.get(section, f"{section}.")


def subtree(values: Mapping[str, Any], section: str) -> dict[str, Any]:
    """The values of one section with the section's prefix removed ('planner.method' -> 'method')."""
    names = {f.name for f in fields(section)}
    start = len(prefix(section))
    return {name[start:]: value for name, value in values.items() if name in names}


def prefixed(values: Mapping[str, Any], section: str) -> dict[str, Any]:
    """Keys without the section prefix -> flat names (inverse of ``subtree``)."""
    return {prefix(section) + key: value for key, value in values.items()}


def validate(values: Mapping[str, Any], section: str, *, partial: bool = False) -> dict[str, Any]:
    """Check flat values of one section: unknown keys, missing keys (unless ``partial``), every value's rules.

    Returns the coerced values. Messages: ``<name>: unknown parameter (value ...)``, ``<name>: missing
    parameter``, ``<name>: expected <type>, got <value>``, ``<name>: must be <range>, got <value>``."""
    known = {f.name: f for f in fields(section)}
    unknown = [name for name in values if name not in known]
    if unknown:
        raise ParameterError(f"{unknown[0]}: unknown parameter (value {values[unknown[0]]!r})")
    if not partial:
        missing = [name for name in known if name not in values]
        if missing:
            raise ParameterError(f"{missing[0]}: missing parameter")
    return {name: f.check(values[name]) for name, f in known.items() if name in values}


def flatten(tree: Mapping[str, Any], start: str = "") -> dict[str, Any]:
    """Nested mapping -> flat dotted names (``{'model': {'radar': {'prf_hz': 1}}}`` -> ``model.radar.prf_hz``)."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{start}.{key}" if start else str(key)
        if isinstance(value, Mapping) and value:
            flat.update(flatten(value, name))
        else:
            flat[name] = value
    return flat


# --------------------------------------------------------------------------- documents (params files)


def validate_document(document: Mapping[str, Any]) -> None:
    """Check every section of a params document (``params.load_document``): every key known to the node
    section it is in, every value within its field's rules; ParameterError naming the key and the value."""
    for node, params in _node_sections(document).items():
        name = node.rsplit("/", 1)[-1]
        allowed = {f.name: f for f in _schema().values() if f.node in (ALL_NODES, f"{ALL_NODES}/{name}")}
        for key, value in flatten(params).items():
            if key in ROS_RESERVED or key.startswith(ROS_RESERVED_PREFIXES):
                continue
            if key not in allowed:
                raise ParameterError(f"{key}: unknown parameter (value {value!r})")
            allowed[key].check(value)


def node_values(document: Mapping[str, Any], node: str) -> dict[str, Any]:
    """The checked values a node gets from a params document (``/**`` with its own section merged over it):
    every field of the node, its default where the document has none. The whole document is checked first."""
    from .params import ros_parameters

    validate_document(document)
    given = flatten(ros_parameters(document, node))
    return {f.name: f.check(given.get(f.name, f.default)) for f in node_fields(node)}


def yaml_mismatches(document: Mapping[str, Any]) -> list[str]:
    """Differences between a defaults document and the schema: missing or extra keys, other types."""
    leaves = _yaml_leaves(document)
    problems = []
    for f in _FIELDS:
        if not f.in_yaml:
            if f.name in leaves.get(f.node, {}):
                problems.append(f"{f.node} {f.name}: set in the YAML but declared in_yaml=False")
            continue
        if f.name not in leaves.get(f.node, {}):
            problems.append(f"{f.node} {f.name}: missing")
            continue
        value = leaves[f.node][f.name]
        if not _same_type(f, value):
            problems.append(f"{f.node} {f.name}: YAML value {value!r} is not of type {f.type}")
    names = {(f.node, f.name) for f in _FIELDS}
    problems += [
        f"{node} {key}: not in the schema"
        for node, values in leaves.items()
        for key in values
        if (node, key) not in names
    ]
    return problems


def _node_sections(document: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    out = {}
    for node, section in document.items():
        params = section.get("ros__parameters") if isinstance(section, Mapping) else None
        if not isinstance(params, Mapping):
            raise ParameterError(f"{node}: expected a mapping with 'ros__parameters', got {section!r}")
        out[str(node)] = dict(params)
    return out


def _yaml_leaves(document: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    return {node: flatten(params) for node, params in _node_sections(document).items()}


def _same_type(f: Field, value: Any) -> bool:
    """Exactly the field's type, as a ROS params file would type it (no int for a double)."""
    python = {BOOL: bool, INTEGER: int, DOUBLE: float, STRING: str}[f.element_type]
    if f.type in ARRAY_TYPES:
        return isinstance(value, list) and all(type(v) is python for v in value)
    return type(value) is python


# --------------------------------------------------------------------------- docs/parameters.md

REGENERATE = "python scripts/parameters_doc.py"
_SECTION_TITLES = {
    "ros": "rclpy (every node)",
    "model": "model (haps_model.params, every node but the recorder)",
    "scene": "scene (targets; platform_sim and ground_station)",
    "platform_sim": "platform_sim",
    "planner": "planner",
    "ground_station": "ground_station",
    "faults": "faults (the haps-mission node `mission`)",
    "recorder": "recorder (section `/**/recorder`, unprefixed names)",
}


def markdown() -> str:
    """docs/parameters.md: one table per section, every field of the schema."""
    lines = [
        "# Parameters",
        "",
        f"Generated from `haps_model/schema.py` by `{REGENERATE}` (a test checks it is up to date); defaults from",
        "`ros_ws/src/haps_model/config/haps_mission.yaml`. Units are SI (angles in deg, gains in dB where the name",
        "says). Every node declares its parameters with a ROS descriptor (description with the unit, range,",
        "constraints), so `ros2 param describe /planner model.energy.battery_capacity_wh` shows them. *Dynamic on*",
        "names the nodes that apply a runtime change (`ros2 param set`); every other node declares the parameter",
        "read-only and refuses a change with the reason. Sources: [P] the paper, [N] a value the paper does not give",
        "(docs/model.md, *Default parameters and their sources*), [S] an imaging choice (docs/imaging.md), [USSA] US",
        "Standard Atmosphere 1976.",
        "",
        "| node | declares |",
        "|---|---|",
        *[f"| `{node}` | {', '.join(sections)} |" for node, sections in NODE_SECTIONS.items()],
    ]
    for section, title in _SECTION_TITLES.items():
        lines += [
            "",
            f"## {title}",
            "",
            "| name | type | default | unit | range / choices | dynamic on | description |",
            "|---|---|---|---|---|---|---|",
        ]
        for f in fields(section):
            dynamic = ", ".join(sorted(f.dynamic)) or "-"
            default = _yaml_text(f.default) + ("" if f.in_yaml else " (not in the YAML)")
            lines.append(
                f"| `{f.name}` | {f.type} | {default} | {f.unit or '-'} | "
                f"{f.constraints().replace('|', '/') or '-'} | {dynamic} | {f.description} |"
            )
    return "\n".join(lines) + "\n"


def _yaml_text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple):
        return "[" + ", ".join(_yaml_text(v) for v in value) + "]"
    if isinstance(value, str):
        return f'"{value}"'
    return repr(value)


def _number(value: float) -> str:
    return "inf" if value == math.inf else f"{value:g}"
