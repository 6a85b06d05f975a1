"""Closed loop against its references (issue 15 point 5): what the mission flew, an oracle plan that knew
the fault from the start, and the start-up plan flown open loop through the fault. ROS-free.

* closed loop: the coverage of the plan the simulator flew to the end (its rings), if it completed;
* oracle: ``algorithm1.plan`` with the fault in its parameters from the start (same settings, same solver);
  for the weather and efficiency faults the fault is a forecast of the planner's model
  (``oracle_params(params, sim_overrides)``: the simulator's ``platform_sim.*`` disturbances turned into
  ``model.forecast``, so every planner path plans for them);
* open loop: the start-up plan flown by ``MissionSimulator`` through the fault, no re-plan: completed or the
  brown-out. The simulator gets the fault as its own disturbances (``sim_overrides``) and the fault's
  parameters without the forecast: it flies the start-up plan, never the forecast-aware one.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from haps_model import geometry
from haps_model.params import ModelParams
from haps_model.power_factors import FIELDS as DISTURBANCE_FIELDS
from haps_model.power_factors import PowerFactors
from haps_model.schedule import Schedule

SIM_PREFIX = "platform_sim."


def coverage_km2(params: ModelParams, schedule: Schedule) -> float:
    """The covered area of a schedule's rings (the planner's objective, exact form)."""
    return float(geometry.coverage_exact_m2(params.radar, schedule.sweep_altitudes_m)) / 1e6


def forecast_from_disturbances(disturbances: Mapping[str, Any] | PowerFactors) -> dict[str, float]:
    """The ``model.forecast`` mapping (for ``params.replace(forecast=...)``) of the simulator's weather and
    efficiency faults: a ``PowerDisturbances`` (or ``SimConfig.disturbances()``), or a mapping of simulator
    settings with or without the ``platform_sim.`` prefix (``sim_overrides``; other keys are ignored, absent
    ones take the no-fault default)."""
    if isinstance(disturbances, PowerFactors):
        return disturbances.as_dict()
    values = {key.removeprefix(SIM_PREFIX): value for key, value in disturbances.items()}
    forecast = PowerFactors().as_dict()
    forecast.update({key: float(values[key]) for key in DISTURBANCE_FIELDS if key in values})
    return forecast


def oracle_params(params: ModelParams, disturbances: Mapping[str, Any] | PowerFactors) -> ModelParams:
    """The oracle's parameters for the weather and efficiency faults: the planner's model with the simulator's
    disturbances as its forecast, known from the start. ``plan(oracle_params(params, sim_overrides), settings)``
    is the oracle plan; the values are validated as ``model.forecast.*`` (ParameterError naming the value)."""
    return params.replace(forecast=forecast_from_disturbances(disturbances))


def compare_with_oracle(
    params: ModelParams,
    settings: Any,
    flown: Schedule,
    fault_params: ModelParams,
    startup: Schedule,
    *,
    completed: bool,
    step_s: float = 10.0,
    sim_overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The three coverages (km^2; None where the mission did not complete) and the closed-loop/oracle ratio.

    ``fault_params``: the oracle's parameters (``oracle_params`` for a weather or efficiency fault). Its
    forecast, if any, must be the disturbances of ``sim_overrides`` (ValueError otherwise): the open-loop
    flight takes the fault from the simulator's settings, and ``fault_params`` without its forecast."""
    from haps_planner.algorithm1 import PlanInfeasibleError, plan
    from haps_sim.simulator import MissionSimulator, SimConfig

    flown_faults = forecast_from_disturbances(sim_overrides or {})
    if fault_params.forecast.active and flown_faults != fault_params.forecast.as_dict():
        raise ValueError(
            f"compare_with_oracle: the oracle's forecast {fault_params.forecast.as_dict()} is not the open-loop "
            f"flight's disturbances {flown_faults} (sim_overrides={sim_overrides!r})"
        )

    closed = coverage_km2(params, flown) if completed else None
    try:
        oracle_plan = plan(fault_params, settings)
        oracle: dict[str, Any] = {"coverage_km2": oracle_plan.coverage_km2, "N": oracle_plan.n_star}
    except PlanInfeasibleError as exc:
        oracle = {"coverage_km2": None, "infeasible": str(exc)}
    sim_params = fault_params.without_forecast()  # the simulator's physics; the fault is in sim_overrides
    sim = MissionSimulator(sim_params, startup, SimConfig(step_s=step_s, echo_sweeps="none", **(sim_overrides or {})))
    sim.run()
    summary = sim.summary()
    open_loop = {
        "completed": bool(summary["completed"]),
        "coverage_km2": coverage_km2(params, startup) if summary["completed"] else None,
        "brownout": summary["brownout"]["message"] if summary["brownout"] else None,
    }
    ratio = closed / oracle["coverage_km2"] if closed is not None and oracle["coverage_km2"] else None
    return {
        "closed_loop": {"completed": completed, "coverage_km2": closed, "N": flown.slots_per_sweep},
        "oracle": oracle,
        "open_loop": open_loop,
        "closed_over_oracle": ratio,
    }
