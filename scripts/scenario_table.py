"""Print docs/planner.md's scenario-suite table from a fresh run of the suite's own code (tests/scenario_runs.py):
each tests/data/scenario_*.yaml planned by Algorithm 1 with the exact reference (the tests' tolerance), flown by
the simulator core at 1 s steps with the ground station's C8 monitor, the infeasible one refused.

    python scripts/scenario_table.py   (after scripts/bootstrap.sh; about two minutes)
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

LABELS = {
    "default": "`default`",
    "bs_near": "`bs_near` (15 km, -8 km)",
    "bs_far": "`bs_far` (60 km, -30 km)",
    "strong_sun": "`strong_sun` (eta A 0.40 m^2, 1500 Wh)",
    "four_sweeps": "`four_sweeps` (M = 4, 6 kWh)",
}


def feasible_row(name: str) -> str:
    from scenario_runs import fly, plan_scenario

    planned = plan_scenario(name)
    params, result, schedule = planned.params, planned.result, planned.schedule
    exact = {n: r for n, r in result.exact_per_n.items() if r.feasible}
    best = max(r.coverage_km2 for r in exact.values())
    upper = max(r.coverage_upper_km2 for r in exact.values())
    surplus = schedule.p_har_w - schedule.p_mot_w - schedule.p_rad_w - schedule.p_com_w
    flight = fly(params, schedule, step_s=1.0)
    link, monitor = flight.sim["link"], flight.monitor
    altitudes = ", ".join(f"{z:.0f}" for z in result.altitudes_m)
    return (
        f"| {LABELS[name]} | {result.n_star} | {altitudes} | {result.coverage_km2:.2f} | {best:.2f} / {upper:.2f} | "
        f"{1.0 - result.coverage_km2 / upper:.1e} | {result.energy_used_wh:.1f} / {result.transition_energy_wh:.1f} | "
        f"{int(np.count_nonzero(surplus > 0.0))} | {link['c8_violations']} of {link['c8_samples']} / "
        f"{monitor['violations']} of {monitor['telemetry_samples']}, {flight.battery_min_j / 3600.0:.2f} Wh "
        f"(reserve {params.energy.battery_reserve_wh:g}) |"
    )


def infeasible_row() -> str:
    from haps_model.params import load_params
    from haps_planner.algorithm1 import PlanInfeasibleError, plan
    from scenario_runs import SCENARIOS

    try:
        plan(load_params(SCENARIOS["infeasible"]))
    except PlanInfeasibleError as exc:
        least = str(exc).split("needs is ")[-1]
        return f"| `infeasible` (100 Wh) | - | - | - | - | - | refused (C14): least energy {least} | - | - |"
    raise SystemExit("the infeasible scenario was planned")


def main() -> None:
    warnings.simplefilter("ignore", UserWarning)
    print(
        "| scenario | N* | altitudes (m) | coverage (km^2) | exact: best / certified bound (km^2) | "
        "1 - plan / bound | energy used / transitions (Wh) | charging slots | "
        "flown: C8 violations (sim / monitor), least battery |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    for name in LABELS:
        print(feasible_row(name), flush=True)
    print(infeasible_row())


if __name__ == "__main__":
    main()
