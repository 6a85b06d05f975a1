"""``haps-plan --params <yaml> --out <dir>``: solve the mission plan, write plan.json and Figs. 4-9.

Also ``python -m haps_planner.cli``. Progress (the N being solved) goes to stderr.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

from haps_interfaces.environment import default_localhost_discovery
from haps_model.jsonio import write_json
from haps_model.params import ParameterError, load_document, load_params, ros_parameters

from . import figures
from .algorithm1 import PlanInfeasibleError, plan, run_benchmarks, stderr_progress
from .settings import planner_settings_from_mapping


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def plan_to_json(result, benchmarks: dict, moved=None) -> dict[str, Any]:
    """The plan.json document (see docs/planner.md for every key)."""
    exact = result.exact_per_n.get(result.n_star)
    gap = None if exact is None or not exact.feasible else max(0.0, 1.0 - result.coverage_km2 / exact.coverage_km2)
    gap_upper = (
        None if exact is None or not exact.feasible else max(0.0, 1.0 - result.coverage_km2 / exact.coverage_upper_km2)
    )
    rng = result.search
    doc = {
        "method": result.method,
        "N_star": result.n_star,
        "N_range": [rng.n_lo, rng.n_last],
        "N_hi_kinematic": rng.n_hi_kinematic,
        "N_up_sca": rng.n_up_sca,
        "N_up_exact": rng.n_up_exact,
        "N_bound_exists": rng.bound_exists,
        "p6_min_net_power_w": rng.p6.min_net_power_w,
        "p7_min_net_power_w": _finite(rng.p7.min_net_power_w),
        "coverage_km2": result.coverage_km2,
        "coverage_paper_km2": result.coverage_paper_km2,
        "altitudes_m": result.altitudes_m.tolist(),
        "energy_used_wh": result.energy_used_wh,
        "transition_energy_wh": result.transition_energy_wh,
        "transitions_booked": result.transitions_booked,
        "lowest_battery_wh": result.lowest_battery_wh,
        "schedule": result.schedule.as_dict(),
        "sca_history": {str(n): r.history_km2 for n, r in result.sca_per_n.items() if r.feasible},
        "sca_status": {str(n): r.status for n, r in result.sca_per_n.items()},
        "p7_history_w": rng.p7.history,
        "p7_n_history": getattr(rng.p7, "n_history", []),
        "exact": {
            "coverage_km2": None if exact is None else exact.coverage_km2,
            "coverage_upper_km2": None if exact is None else exact.coverage_upper_km2,
            "altitudes_m": None if exact is None or exact.altitudes_m is None else exact.altitudes_m.tolist(),
            "gap_rel": gap,
            "gap_rel_to_upper_bound": gap_upper,
            "coverage_per_n": {str(n): r.coverage_km2 for n, r in result.exact_per_n.items() if r.feasible},
            "status_per_n": {str(n): r.status for n, r in result.exact_per_n.items()},
            "tolerance_coverage_rel": None if exact is None else exact.tol_coverage_rel,
            "certified": not result.uncertified_exact,
            "uncertified": {str(n): why for n, why in result.uncertified_exact.items()},
        },
        "sca_unconverged": {str(n): why for n, why in result.unconverged_sca.items()},
        "benchmarks": {
            name: {
                "constant_power_w": b.policy.value_w,
                "mode": b.policy.mode,
                "feasible": b.feasible,
                "coverage_km2": b.coverage_km2,
                "energy_used_wh": b.energy_used_wh,
                "altitudes_m": None if b.altitudes_m is None else b.altitudes_m.tolist(),
            }
            for name, b in benchmarks.items()
        },
        "timings_s": result.timings_s,
        "constraints": result.report.summary(),
    }
    if moved is not None:
        doc["base_station_20km_20km"] = {
            "N_star": moved.n_star,
            "coverage_km2": moved.coverage_km2,
            "altitudes_m": moved.altitudes_m.tolist(),
            "p_com_w": moved.schedule.p_com_w.tolist(),
        }
    return doc


def write_plan_outputs(out_dir: Path, params, settings, result, figures_too: bool = True) -> dict[str, Any]:
    """Benchmarks 1-2, the second solve with the base station at (20 km, 20 km, 0), plan.json and
    the figures for an already solved ``result`` (shared by haps-plan and haps-mission)."""
    t = time.perf_counter()
    benchmarks = run_benchmarks(params, result, settings)
    result.timings_s["benchmarks"] = time.perf_counter() - t
    stderr_progress("second solve with the base station at (20 km, 20 km, 0)")
    moved = None
    try:
        moved = plan(params.replace(link={"base_station_m": figures.MOVED_BASE_STATION_M}), settings)
    except PlanInfeasibleError as exc:
        stderr_progress(f"moved base station: infeasible: {exc}")
    doc = plan_to_json(result, benchmarks, moved)
    write_json(out_dir / "plan.json", doc)
    if figures_too:
        paths = figures.all_figures(out_dir, result, moved, benchmarks, params.link.base_station_m)
        stderr_progress("figures: " + ", ".join(p.name for p in paths))
    stderr_progress(f"N*={result.n_star}, coverage {result.coverage_km2:.3f} km2, plan.json in {out_dir}")
    return doc


def main(argv: list[str] | None = None) -> int:
    default_localhost_discovery()  # nothing here uses DDS today; whatever does later stays on loopback
    parser = argparse.ArgumentParser(prog="haps-plan", description=__doc__.splitlines()[0])
    parser.add_argument("--params", type=Path, default=None, help="parameter YAML merged over the defaults")
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    parser.add_argument(
        "--strict",
        action="store_true",
        help="exit 3 if the exact reference leaves any N above its tolerance or an SCA run does not converge",
    )
    args = parser.parse_args(argv)
    try:
        params = load_params(args.params)
        settings = planner_settings_from_mapping(ros_parameters(load_document(args.params), "planner"))
    except (ParameterError, ValueError) as exc:
        print(f"haps-plan: {exc}", file=sys.stderr)
        return 2
    args.out.mkdir(parents=True, exist_ok=True)
    try:
        result = plan(params, settings, progress=stderr_progress, with_exact=True)
    except PlanInfeasibleError as exc:
        print(f"haps-plan: infeasible: {exc}", file=sys.stderr)
        write_json(args.out / "plan.json", {"feasible": False, "error": str(exc)})
        return 1
    write_plan_outputs(args.out, params, settings, result, figures_too=not args.no_figures)
    doubts = strict_doubts(result)
    for line in doubts:
        print(f"haps-plan: warning: {line}", file=sys.stderr)
    return 3 if args.strict and doubts else 0


def strict_doubts(result) -> list[str]:
    """What ``--strict`` refuses: exact searches above their tolerance, SCA runs that did not converge."""
    out = [f"exact N={n}: {why}" for n, why in sorted(result.uncertified_exact.items())]
    return out + [f"SCA N={n}: {why}" for n, why in sorted(result.unconverged_sca.items())]


if __name__ == "__main__":
    sys.exit(main())
