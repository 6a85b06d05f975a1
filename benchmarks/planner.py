"""Planner benchmark: Algorithm 1, one SCA iteration with the DPP-built problem vs rebuilt from scratch,
the exact reference search, and the SCA gap at N*. Writes benchmarks/results/planner.json.

DPP and rebuild iterations are interleaved in one run (same linearisation points), so machine noise
affects both alike and the ratio is meaningful.
"""

from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import numpy as np
from haps_model import load_params
from haps_model.jsonio import write_json
from haps_planner.algorithm1 import PlannerSettings, plan
from haps_planner.feasibility import PowerPolicy
from haps_planner.sca import ModelTerms, P5Problem, feasible_start

OUT = Path(__file__).resolve().parent / "results" / "planner.json"


def main(repeats: int = 15) -> dict:
    params = load_params()
    # One pass of each search (the paper's Algorithm 1 over every N; the exact reference), on the
    # same parameters; then the default plan, which re-plans once to reserve the ring transitions.
    t = time.perf_counter()
    result = plan(params, PlannerSettings(method="algorithm1", reserve_transitions=False))
    algorithm1_s = time.perf_counter() - t
    t = time.perf_counter()
    exact = plan(params, PlannerSettings(method="exact", reserve_transitions=False))
    exact_s = time.perf_counter() - t
    t = time.perf_counter()
    default = plan(params, PlannerSettings())
    default_plan_s = time.perf_counter() - t
    n = result.n_star
    terms = ModelTerms(params)
    start = feasible_start(params, n, PowerPolicy())
    points = [start + f * (result.altitudes_m - start) for f in np.linspace(0.0, 0.99, repeats)]
    dpp_problem = P5Problem(params, n, terms=terms)
    dpp_problem.solve_at(points[0])  # the first solve compiles the DPP problem once
    dpp, rebuild = [], []
    for z in points:
        t = time.perf_counter()
        dpp_problem.solve_at(z)
        dpp.append(time.perf_counter() - t)
        t = time.perf_counter()
        P5Problem(params, n, terms=terms).solve_at(z)
        rebuild.append(time.perf_counter() - t)
    exact_at_n = exact.exact_per_n[n] if n in exact.exact_per_n else None
    exact_cov = exact_at_n.coverage_km2 if exact_at_n is not None else exact.coverage_km2
    doc = {
        "N_star": n,
        "algorithm1_s": algorithm1_s,
        "algorithm1_n_searched": len(result.sca_per_n),
        "sca_iteration_dpp_s": statistics.mean(dpp),
        "sca_iteration_rebuild_s": statistics.mean(rebuild),
        "dpp_speedup": statistics.mean(rebuild) / statistics.mean(dpp),
        "exact_s": exact_s,
        "coverage_sca_km2": result.coverage_km2,
        "coverage_exact_km2": exact_cov,
        "gap_rel": max(0.0, 1.0 - result.coverage_km2 / exact_cov),
        "exact_certified_gap_rel_at_n_star": None if exact_at_n is None else exact_at_n.gap_rel,
        "repeats": repeats,
        "default_plan_s": default_plan_s,
        "default_plan_passes": default.transition_iterations,
        "default_plan_transition_reserve_wh": default.transition_reserve_wh,
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    write_json(OUT, doc)
    return doc


if __name__ == "__main__":
    print(json.dumps(main(), indent=1))
