"""Closed loop against its references (issue 15 point 5): what the mission flew, an oracle plan that knew
the fault from the start, and the start-up plan flown open loop through the fault. ROS-free.

* closed loop: the coverage of the plan the simulator flew to the end (its rings), if it completed;
* oracle: ``algorithm1.plan`` with the fault in its parameters from the start (same settings, same solver);
* open loop: the start-up plan flown by ``MissionSimulator`` through the fault, no re-plan: completed or the
  brown-out.
"""

from __future__ import annotations

from typing import Any

from haps_model import geometry
from haps_model.params import ModelParams
from haps_model.schedule import Schedule


def coverage_km2(params: ModelParams, schedule: Schedule) -> float:
    """The covered area of a schedule's rings (the planner's objective, exact form)."""
    return float(geometry.coverage_exact_m2(params.radar, schedule.sweep_altitudes_m)) / 1e6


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
    """The three coverages (km^2; None where the mission did not complete) and the closed-loop/oracle ratio."""
    from haps_planner.algorithm1 import PlanInfeasibleError, plan
    from haps_sim.simulator import MissionSimulator, SimConfig

    closed = coverage_km2(params, flown) if completed else None
    try:
        oracle_plan = plan(fault_params, settings)
        oracle: dict[str, Any] = {"coverage_km2": oracle_plan.coverage_km2, "N": oracle_plan.n_star}
    except PlanInfeasibleError as exc:
        oracle = {"coverage_km2": None, "infeasible": str(exc)}
    sim = MissionSimulator(fault_params, startup, SimConfig(step_s=step_s, echo_sweeps="none", **(sim_overrides or {})))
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
