"""The scenario suite (tests/data/scenario_*.yaml): plans cached per session, ROS-free flights, and the
independent C8 check over each slot's arc.

test_scenarios_plan.py, test_scenarios_flight.py and test_c8_in_slot.py share the plans: the first module
that asks for a scenario pays for planning it, the others reuse it. Under pytest the plans are also kept in
SHARED_DIR (set by conftest.py to the directory every xdist worker sees), one pickle per scenario written
under an flock on a file beside it, so a worker reuses what another one planned (or waits for it) instead
of planning it again; outside pytest (scripts/scenario_table.py) SHARED_DIR is None and the cache is per process.

Planning here runs Algorithm 1 together with the exact reference over the same N range (``with_exact=True``,
full resolution, certified to TEST_EXACT_TOL_RADIUS; a few seconds per scenario): the SCA's plan is
what the node publishes and what is checked and flown here, the exact search's certified optimum is what
test_scenarios_plan.py holds it against.
"""

from __future__ import annotations

import fcntl
import math
import os
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from test_sim_helpers import independent_capacity_bps, independent_raw_rate_bps

DATA = Path(__file__).resolve().parent / "data"
SCENARIOS = {
    "default": DATA / "scenario_default.yaml",
    "bs_near": DATA / "scenario_bs_near.yaml",
    "bs_far": DATA / "scenario_bs_far.yaml",
    "strong_sun": DATA / "scenario_strong_sun.yaml",
    "four_sweeps": DATA / "scenario_four_sweeps.yaml",
    "infeasible": DATA / "scenario_infeasible.yaml",
}
FEASIBLE = ("default", "bs_near", "bs_far", "strong_sun", "four_sweeps")
INSTANTS_PER_SLOT = 1000
# the exact search's radius tolerance in the suite (the mission's default is 2e-4): coverage gap <= 5e-5, tight
# enough that its certified upper bound can judge a plan 1e-4 from the optimum (test_scenarios_plan.py)
TEST_EXACT_TOL_RADIUS = 2.5e-5

_PLANS: dict[str, Any] = {}
#: where the plans are shared between the processes of one test session (conftest.py sets it); None: not shared
SHARED_DIR: Path | None = None


@dataclass(frozen=True)
class ScenarioPlan:
    params: Any  # haps_model.params.ModelParams
    result: Any  # haps_planner.algorithm1.PlanResult

    @property
    def schedule(self):
        return self.result.schedule


def plan_scenario(name: str) -> ScenarioPlan:
    """The scenario planned by Algorithm 1 with its own planner settings (cached for the session, in SHARED_DIR
    across the session's processes when it is set)."""
    if name not in _PLANS:
        if SHARED_DIR is None:
            _PLANS[name] = _plan(name)
        else:
            SHARED_DIR.mkdir(parents=True, exist_ok=True)
            path = SHARED_DIR / f"{name}.pickle"
            with open(SHARED_DIR / f"{name}.lock", "w") as lock:
                fcntl.flock(lock, fcntl.LOCK_EX)  # another worker planning it: wait for its plan
                if path.exists():
                    _PLANS[name] = pickle.loads(path.read_bytes())  # written by this session's own code
                else:
                    _PLANS[name] = _plan(name)
                    partial = path.with_suffix(f".{os.getpid()}.part")
                    partial.write_bytes(pickle.dumps(_PLANS[name]))
                    partial.rename(path)  # whole or absent
    return _PLANS[name]


def _plan(name: str) -> ScenarioPlan:
    """Algorithm 1 with the exact reference (the work the cache saves)."""
    from dataclasses import replace

    from haps_model.params import load_document, load_params, ros_parameters
    from haps_planner.algorithm1 import plan
    from haps_planner.settings import planner_settings_from_mapping

    path = SCENARIOS[name]
    params = load_params(path)
    settings = planner_settings_from_mapping(ros_parameters(load_document(path), "planner"))
    settings = replace(settings, exact=replace(settings.exact, tol_radius_rel=TEST_EXACT_TOL_RADIUS))
    return ScenarioPlan(params, plan(params, settings, with_exact=True))


def dense_arc_positions_m(schedule, instants: int = INSTANTS_PER_SLOT) -> np.ndarray:
    """Positions at ``instants`` evenly spaced instants of every slot, ends included, shape (MN, instants, 3).

    Written from the flight's definition, not from haps_model.link: slot n flies counter-clockwise on the
    circle through its plan position (x_n, y_n) about the scene centre, from that angle through 2 pi / N.
    """
    radius = np.hypot(schedule.x_m, schedule.y_m)
    start = np.arctan2(schedule.y_m, schedule.x_m)
    fraction = np.linspace(0.0, 1.0, instants)
    angle = start[:, None] + fraction[None, :] * 2.0 * math.pi / schedule.slots_per_sweep
    z = np.broadcast_to(schedule.z_m[:, None], angle.shape)
    return np.stack([radius[:, None] * np.cos(angle), radius[:, None] * np.sin(angle), z], axis=-1)


def capacity_bps(params, p_com_w, distance_m) -> np.ndarray:
    """test_sim_helpers.independent_capacity_bps for arrays (the same Friis gain, noise and Shannon rate)."""
    link = params.link
    wavelength = 299_792_458.0 / link.carrier_frequency_hz
    gain_1m = (wavelength / (4 * math.pi)) ** 2 * 10 ** ((link.tx_gain_db + link.rx_gain_db) / 10)
    noise = 1e-3 * 10 ** ((link.noise_psd_dbm_per_hz + link.noise_figure_db) / 10) * link.bandwidth_hz
    snr = np.asarray(p_com_w, dtype=float) * gain_1m / np.asarray(distance_m, dtype=float) ** 2 / noise
    return link.bandwidth_hz * np.log2(1.0 + snr)


def in_slot_rate_margins(params, schedule, comm_power_w=None, instants: int = INSTANTS_PER_SLOT) -> np.ndarray:
    """D_c / D_min - 1 at ``instants`` instants of every slot (MN, instants), from the link equations written
    out here and in test_sim_helpers (eq. 24-27, 17-18), the plan's P_Com (or ``comm_power_w``) held per slot."""
    p_com = schedule.p_com_w if comm_power_w is None else np.asarray(comm_power_w, dtype=float)
    bs = np.asarray(params.link.base_station_m, dtype=float)
    distance = np.linalg.norm(dense_arc_positions_m(schedule, instants) - bs, axis=-1)
    capacity = capacity_bps(params, p_com[:, None], distance)
    required = np.array([independent_raw_rate_bps(params, float(z)) for z in schedule.z_m])
    return capacity / required[:, None] - 1.0


@dataclass
class Flight:
    """A ROS-free flight: the simulator's summary, the ground station's C8 monitor fed every step, and the
    capacity recomputed independently at every step end of a sweep."""

    sim: dict[str, Any]
    monitor: dict[str, Any]
    battery_min_j: float
    samples: int
    worst_independent_margin: float


def fly(params, schedule, step_s: float = 1.0) -> Flight:
    """Fly ``schedule`` through haps_sim.MissionSimulator (no echoes) and feed every step's /downlink/state
    values to a ground_station C8Monitor, as the nodes do at a telemetry period of one step."""
    from ground_station.c8_monitor import C8Monitor
    from haps_sim.simulator import MissionSimulator, SimConfig

    sim = MissionSimulator(params, schedule, SimConfig(step_s=step_s, echo_sweeps="none"))
    monitor = C8Monitor(params.radar, params.mission.slot_duration_s)
    monitor.set_plan_altitudes(schedule.z_m)
    bs = np.asarray(params.link.base_station_m, dtype=float)
    worst, samples = math.inf, 0
    while (report := sim.step()) is not None:
        monitor.on_link_state(report.link, report.t_end_s)
        if report.powers.slot >= 0:
            samples += 1
            distance = float(np.linalg.norm(report.state.position_m - bs))
            capacity = independent_capacity_bps(params, report.powers.p_com_w, distance)
            required = independent_raw_rate_bps(params, float(schedule.z_m[report.powers.slot]))
            worst = min(worst, capacity / required - 1.0)
    return Flight(sim.summary(), monitor.summary(), sim.battery_min_j, samples, worst)
