"""Planner benchmark. Writes benchmarks/results/planner.json.

* One SCA iteration at the default N*: the DPP-built problem re-solved with new Parameter values,
  against a plain rebuild (the same restriction built from scratch with constants and solved,
  what a straightforward implementation does every iteration), and against the project's former
  slow path (a new DPP problem compiled and solved). Interleaved at the same linearisation points,
  so machine noise affects all alike and the ratios are meaningful.
* The scenario suite (exactly the files tests/data/scenario_*.yaml, each with its own planner settings) and
  the issue-13 report's own off-default cases (base station far with eta A 0.3446 m^2, infeasible strong
  sun): Algorithm 1 and the exact reference over the whole N range, each in its own subprocess.
* Scaling: M in {3, 4, 6} sweeps x slot lengths {20, 10, 5} s, Algorithm 1's (P5) SCA and the
  exact reference at one N (the ring-1 stall limit N_hi, where the default's N* sits; a whole
  search costs about this per feasible N), each in its own subprocess. Peak memory is that
  process's ru_maxrss (resident set high-water mark, Python and the solver libraries included).

The headline keys (N_star, algorithm1_s, exact_s, gap_rel, dpp_speedup) are the default scenario's figures,
taken from those sections. Run under a memory cap on a shared machine:
``( ulimit -v 8000000; python benchmarks/planner.py )``;
``--section scenarios`` reruns only the scenario cases and replaces them in the existing planner.json.

* Re-planning from a flight state (issue 15 point 1, ``--section replan``, merged into the existing
  planner.json likewise): in one process, the default start-up plan as the planner node makes it
  (``plan`` with the node's default settings over the whole N range, the exact reference included) and
  ``replan.replan_from_state`` from states of that plan (mid-sweep 1 with the battery below the plan,
  mid-sweep 2 with the plan's battery; and the closed loop's re-plan after a trend at mid-sweep 2, one solve
  under each cause, ``closed_loop.replan_under_causes``), interleaved round by round, each the median of
  ``REPLAN_REPEATS``;
  the ratio replan / start-up is the issue's figure (target < 0.25), in wall time and in the process's CPU
  time (the machine is shared: another job's burst inflates the wall time of whatever runs then).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

OUT = Path(__file__).resolve().parent / "results" / "planner.json"

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "tests" / "data"
# the issue-13 report's cases that are not suite files (the suite's strong sun and bs_far are close to them)
ISSUE_CASES: dict[str, dict[str, Any]] = {
    "base_station_far_sun_0.3446": {
        "energy": {"solar_efficiency_area_m2": 0.3446},
        "link": {"base_station_m": [60000.0, -30000.0, 0.0]},
    },
    "strong_sun_infeasible": {"energy": {"solar_efficiency_area_m2": 0.40, "battery_initial_wh": 1200.0}},
}


def scenario_files() -> dict[str, Path]:
    """The scenario suite: every tests/data/scenario_*.yaml, named by what follows ``scenario_``."""
    return {p.stem.removeprefix("scenario_"): p for p in sorted(SCENARIO_DIR.glob("scenario_*.yaml"))}


# Larger M needs a larger battery (more rings to fly) and, for M = 6, a lower stall speed: with the
# default C_L^max the outer ring's V_max limit and ring 1's stall limit leave no N at all (N_lo 187 > N_hi 186).
SCALING_M = {
    3: {},
    4: {"energy": {"battery_initial_wh": 6000.0, "battery_capacity_wh": 6000.0}},
    6: {
        "energy": {"battery_initial_wh": 16000.0, "battery_capacity_wh": 16000.0},
        "platform": {"lift_coefficient_max": 2.2},
    },
}
SLOT_LENGTHS_S = (20.0, 10.0, 5.0)


def _merge(*changes: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for change in changes:
        for group, values in change.items():
            out.setdefault(group, {}).update(values)
    return out


def _params(changes: dict[str, Any]):
    from haps_model import load_params

    return load_params().replace(
        **{
            group: {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
            for group, values in changes.items()
        }
    )


def run_one_n(changes: dict[str, Any], method: str) -> dict[str, Any]:
    """(P5) by SCA or the exact search at one N, the ring-1 stall limit N_hi (where the default's N*
    sits), in this process: time, outcome and this process's peak RSS."""
    from haps_planner.exact import solve_exact
    from haps_planner.feasibility import kinematic_n_range
    from haps_planner.sca import run_p5

    warnings.simplefilter("ignore", UserWarning)
    params = _params(changes)
    n_lo, n_hi = kinematic_n_range(params, 2000)
    t = time.perf_counter()
    out: dict[str, Any] = {"method": method, "N": n_hi, "N_range_kinematic": [n_lo, n_hi]}
    out["slots"] = params.mission.num_sweeps * n_hi
    if method == "exact":
        res = solve_exact(params, n_hi)
        out.update(feasible=res.feasible, coverage_km2=res.coverage_km2, status=res.status, gap_rel=res.gap_rel)
        out["boxes_evaluated"] = res.boxes_evaluated
    else:
        sca = run_p5(params, n_hi)
        out.update(feasible=sca.feasible, coverage_km2=sca.coverage_km2, status=sca.status)
        out["iterations"] = sca.iterations
    out["time_s"] = time.perf_counter() - t
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def run_case(changes: dict[str, Any], method: str, path: str | None = None) -> dict[str, Any]:
    """One plan (whole N range) in this process; its time, outcome and this process's peak RSS.

    With ``path`` the parameters and planner settings come from that file (a suite scenario), else from
    the defaults with ``changes``."""
    from dataclasses import replace

    from haps_model.params import load_document, load_params, ros_parameters
    from haps_planner.algorithm1 import PlanInfeasibleError, PlannerSettings, plan
    from haps_planner.settings import planner_settings_from_mapping

    warnings.simplefilter("ignore", UserWarning)
    if path is None:
        params, settings = _params(changes), PlannerSettings()
    else:
        params = load_params(path)
        settings = planner_settings_from_mapping(ros_parameters(load_document(path), "planner"))
    settings = replace(settings, method=method)
    t = time.perf_counter()
    out: dict[str, Any] = {"method": method}
    try:
        result = plan(params, settings)
        out.update(
            feasible=True,
            N_star=result.n_star,
            N_range=[result.search.n_lo, result.search.n_last],
            coverage_km2=result.coverage_km2,
            transition_energy_wh=result.transition_energy_wh,
            search_s=result.timings_s.get(method),
            uncertified_exact=len(result.uncertified_exact),
            unconverged_sca=len(result.unconverged_sca),
            worst_exact_gap_rel=max((r.gap_rel for r in result.exact_per_n.values() if r.feasible), default=None),
            slots=params.mission.num_sweeps * result.n_star,
        )
    except PlanInfeasibleError as exc:
        out.update(feasible=False, message=str(exc))
    out["wall_s"] = time.perf_counter() - t
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def in_subprocess(
    changes: dict[str, Any], method: str, one_n: bool = False, timeout_s: float = 900.0, path: Path | None = None
) -> dict[str, Any]:
    spec = {"changes": changes, "method": method, "one_n": one_n, "path": None if path is None else str(path)}
    cmd = [sys.executable, __file__, "--case", json.dumps(spec)]
    t = time.perf_counter()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s, check=False)
    except subprocess.TimeoutExpired:
        return {"method": method, "error": f"timeout after {timeout_s:.0f} s"}
    if proc.returncode != 0:
        return {"method": method, "error": proc.stderr.strip().splitlines()[-1:]}
    doc = json.loads(proc.stdout.strip().splitlines()[-1])
    doc["process_s"] = time.perf_counter() - t
    return doc


def dpp_vs_rebuild(repeats: int) -> dict[str, Any]:
    from haps_model import load_params
    from haps_planner.feasibility import PowerPolicy
    from haps_planner.sca import ModelTerms, P5Problem, feasible_start, run_p5

    warnings.simplefilter("ignore", UserWarning)
    params = load_params()
    n = 152
    terms = ModelTerms(params)
    start = feasible_start(params, n, PowerPolicy())
    end = run_p5(params, n, terms=terms).altitudes_m
    points = [start + f * (end - start) for f in np.linspace(0.0, 0.99, repeats)]
    dpp_problem = P5Problem(params, n, terms=terms)
    dpp_problem.solve_at(points[0])  # the first solve compiles the DPP problem once
    dpp, plain, former = [], [], []
    for z in points:
        t = time.perf_counter()
        dpp_problem.set_point(z)
        dpp_problem.problem.solve(solver="CLARABEL", canon_backend="SCIPY")
        dpp.append(time.perf_counter() - t)
        t = time.perf_counter()
        problem, _ = dpp_problem.plain_problem_at(z)
        problem.solve(solver="CLARABEL")
        plain.append(time.perf_counter() - t)
        t = time.perf_counter()
        fresh = P5Problem(params, n, terms=terms)
        fresh.set_point(z)
        fresh.problem.solve(solver="CLARABEL", canon_backend="SCIPY")
        former.append(time.perf_counter() - t)
    return {
        "N": n,
        "repeats": repeats,
        "sca_iteration_dpp_s": statistics.mean(dpp),
        "sca_iteration_plain_rebuild_s": statistics.mean(plain),
        "sca_iteration_new_dpp_problem_s": statistics.mean(former),
        "dpp_speedup_vs_plain_rebuild": statistics.mean(plain) / statistics.mean(dpp),
        "dpp_speedup_vs_new_dpp_problem": statistics.mean(former) / statistics.mean(dpp),
    }


def scenarios() -> dict[str, Any]:
    """The suite's files and the issue's extra cases, Algorithm 1 and the exact reference each."""
    methods = ("algorithm1", "exact")
    doc = {name: {m: in_subprocess({}, m, path=path) for m in methods} for name, path in scenario_files().items()}
    doc.update({name: {m: in_subprocess(changes, m) for m in methods} for name, changes in ISSUE_CASES.items()})
    return doc


REPLAN_REPEATS = 3
# (name, where, battery as a fraction of the plan's level there). Default mission: the plan ends at the
# reserve, so mid-sweep 1 admits at most about 3 % below plan (5 % lacks 36.9 Wh: kept, it times the refusal)
REPLAN_CASES = (
    ("mid_sweep_1_battery_2pct_below_plan", "mid-sweep 1", 0.98),
    ("mid_sweep_1_battery_5pct_below_plan", "mid-sweep 1", 0.95),
    ("mid_sweep_2_plan_battery", "mid-sweep 2", 1.0),
)


CAUSES_CASE = "mid_sweep_1_trend_both_causes"
CAUSES_LOSS = 0.02  # the harvest fraction the trend says is lost (both causes admit a plan at mid-sweep 1)


def cause_hypotheses(params, schedule, sim_time_s: float) -> list[tuple[str, dict[str, float]]]:
    """The two forecasts the battery watch makes of a ``CAUSES_LOSS`` harvest loss at ``sim_time_s`` (a cloud for an
    hour, or the propulsion factor that draws as much), as ``BatteryWatch.forecast_hypotheses`` lays them."""
    import numpy as np
    from haps_model import energy as energy_model
    from haps_model.power_factors import PowerFactors
    from haps_model.transitions import slot_start_times_s

    j = int(np.searchsorted(slot_start_times_s(params, schedule), sim_time_s)) - 1
    z, v, bank = schedule.z_m[j], schedule.speed_mps[j], schedule.bank_rad[j]
    p_har = float(energy_model.harvest_power_w(params.energy, params.atmosphere, z, params.platform.gravity_mps2))
    p_mot = float(energy_model.propulsion_power_w(params.platform, params.atmosphere, z, v, bank))
    clear = PowerFactors().as_dict()
    return [
        (
            "harvest",
            dict(
                clear,
                harvest_factor=1.0 - CAUSES_LOSS,
                harvest_factor_start_s=sim_time_s,
                harvest_factor_end_s=sim_time_s + 3600.0,
            ),
        ),
        (
            "propulsion",
            dict(clear, propulsion_factor=1.0 + CAUSES_LOSS * p_har / p_mot, propulsion_factor_start_s=sim_time_s),
        ),
    ]


def replan_section(repeats: int = REPLAN_REPEATS) -> dict[str, Any]:
    """Start-up plan against re-plans from a state of it, timed side by side in this process."""
    from haps_model import FlightState, load_params
    from haps_model.flight_state import model_change_to_j
    from haps_model.transitions import slot_start_times_s
    from haps_planner.algorithm1 import PlanInfeasibleError, plan
    from haps_planner.closed_loop import replan_under_causes
    from haps_planner.replan import replan_from_state
    from haps_planner.settings import planner_settings_from_mapping

    warnings.simplefilter("ignore", UserWarning)
    params = load_params()
    settings = planner_settings_from_mapping({})  # the planner node's defaults
    startup_s: list[float] = []
    startup_cpu: list[float] = []
    replan_s: dict[str, list[float]] = {name: [] for name in [*(c[0] for c in REPLAN_CASES), CAUSES_CASE]}
    replan_cpu: dict[str, list[float]] = {name: [] for name in replan_s}
    load_before = os.getloadavg()
    outcome: dict[str, dict[str, Any]] = {}
    startup = None
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        startup = plan(params, settings, with_exact=True)
        startup_s.append(time.perf_counter() - t)
        startup_cpu.append(time.process_time() - c)
        s = startup.schedule
        n = s.slots_per_sweep
        starts = slot_start_times_s(params, s)
        where_t = {"mid-sweep 1": float(starts[n // 2] + 7.0), "mid-sweep 2": float(starts[n + n // 2] + 3.0)}
        for name, where, fraction in REPLAN_CASES:
            sim_t = where_t[where]
            planned = s.energy_initial_j + model_change_to_j(params, s, sim_t)[0]
            state = FlightState(sim_t, fraction * planned)
            t, c = time.perf_counter(), time.process_time()
            try:
                res = replan_from_state(params, s, state, settings)
                row: dict[str, Any] = {
                    "feasible": True,
                    "status": res.status,
                    "committed_sweeps": res.committed_sweeps,
                    "adoption_slot": res.adoption_slot,
                    "altitudes_m": [float(z) for z in res.schedule.sweep_altitudes_m],
                    "coverage_km2": res.coverage_km2,
                    "exact_certified": bool(res.exact is not None and res.exact.certified),
                    "sca_gap_rel": res.sca_gap_rel,
                    "reserve_margin_wh": res.reserve_margin_j / 3600.0,
                    "parts_last_run_s": res.timings_s,
                }
            except PlanInfeasibleError as exc:
                row = {"feasible": False, "message": str(exc)}
            replan_s[name].append(time.perf_counter() - t)
            replan_cpu[name].append(time.process_time() - c)
            outcome[name] = {"where": where, "battery_fraction_of_plan": fraction, "sim_time_s": sim_t} | row
        # the closed loop's re-plan after a trend: one solve under each cause (closed_loop.replan_under_causes)
        sim_t = where_t["mid-sweep 1"]
        state = FlightState(sim_t, s.energy_initial_j + model_change_to_j(params, s, sim_t)[0])
        t, c = time.perf_counter(), time.process_time()
        chosen = replan_under_causes(params, s, state, settings, cause_hypotheses(params, s, sim_t))
        replan_s[CAUSES_CASE].append(time.perf_counter() - t)
        replan_cpu[CAUSES_CASE].append(time.process_time() - c)
        outcome[CAUSES_CASE] = {
            "where": "mid-sweep 1",
            "battery_fraction_of_plan": 1.0,
            "sim_time_s": sim_t,
            "feasible": True,
            "status": f"flown: {chosen.cause}; refused: {[cause for cause, _ in chosen.refused]}",
            "coverage_km2": chosen.result.coverage_km2,
            "exact_certified": bool(chosen.result.exact is not None and chosen.result.exact.certified),
            "sca_gap_rel": chosen.result.sca_gap_rel,
        }
    assert startup is not None
    t_startup, c_startup = statistics.median(startup_s), statistics.median(startup_cpu)
    cases = {}
    for name, times in replan_s.items():
        t_replan, c_replan = statistics.median(times), statistics.median(replan_cpu[name])
        cases[name] = outcome[name] | {
            "replan_s": t_replan,
            "replan_runs_s": times,
            "ratio_replan_to_startup": t_replan / t_startup,
            "replan_cpu_s": c_replan,
            "replan_cpu_runs_s": replan_cpu[name],
            "ratio_replan_to_startup_cpu": c_replan / c_startup,
        }
    return {
        "what": "default mission; start-up = plan() with the node's default settings (all N, exact included); "
        "re-plan = replan_from_state at the plan's N (SCA warm-started + exact at one N); medians, interleaved; "
        "wall (perf_counter) and this process's CPU time (process_time, less sensitive to other jobs)",
        "load_average_before_after": [list(load_before), list(os.getloadavg())],
        "repeats": repeats,
        "startup": {
            "N_star": startup.n_star,
            "coverage_km2": startup.coverage_km2,
            "startup_s": t_startup,
            "startup_runs_s": startup_s,
            "startup_cpu_s": c_startup,
            "startup_cpu_runs_s": startup_cpu,
        },
        "cases": cases,
        "target_ratio": 0.25,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def headline(doc: dict[str, Any]) -> dict[str, Any]:
    """The default scenario's figures at the top of planner.json (the keys the issues' targets name), taken
    from the measured sections: Algorithm 1's and the exact reference's search times, the relative gap of
    Algorithm 1's coverage below the exact optimum, the DPP speed-up against a plain rebuild and, once the
    replan section is measured, the worst ratio re-plan / start-up over its feasible re-plans."""
    default = doc["scenarios"]["default"]
    sca, exact = default["algorithm1"], default["exact"]
    extra: dict[str, Any] = {}
    if "replan" in doc:
        ratios = [c["ratio_replan_to_startup"] for c in doc["replan"]["cases"].values() if c["feasible"]]
        extra["replan_to_startup_ratio_max"] = max(ratios, default=None)
    return extra | {
        "N_star": sca["N_star"],
        "algorithm1_s": sca["search_s"],
        "exact_s": exact["search_s"],
        "coverage_sca_km2": sca["coverage_km2"],
        "coverage_exact_km2": exact["coverage_km2"],
        "gap_rel": 1.0 - sca["coverage_km2"] / exact["coverage_km2"],
        "dpp_speedup": doc["sca_iteration"]["dpp_speedup_vs_plain_rebuild"],
    }


def with_headline(doc: dict[str, Any]) -> dict[str, Any]:
    """``doc`` with a fresh headline first (an older headline in a reread planner.json is replaced)."""
    top = headline(doc)
    return top | {key: value for key, value in doc.items() if key not in top}


def main(repeats: int = 15, section: str = "all") -> dict[str, Any]:
    t0 = time.perf_counter()
    if section == "replan":
        from haps_model.jsonio import read_json, write_json

        doc = read_json(OUT)
        doc["replan"] = replan_section()
        doc["replan_wall_s"] = time.perf_counter() - t0
        write_json(OUT, with_headline(doc))
        return doc
    if section == "scenarios":
        from haps_model.jsonio import read_json, write_json

        doc = read_json(OUT)
        doc["scenarios"] = scenarios()
        doc["scenarios_wall_s"] = time.perf_counter() - t0
        write_json(OUT, with_headline(doc))
        return doc
    doc: dict[str, Any] = {"sca_iteration": dpp_vs_rebuild(repeats)}
    doc["scenarios"] = scenarios()
    scaling = []
    for m, changes in SCALING_M.items():
        for slot_s in SLOT_LENGTHS_S:
            case = _merge(changes, {"mission": {"num_sweeps": m, "slot_duration_s": slot_s}})
            row = {"M": m, "slot_duration_s": slot_s}
            for method in ("algorithm1", "exact"):
                row[method] = in_subprocess(case, method, one_n=True)
                print(f"M={m} slot={slot_s} {method}: {row[method]}", file=sys.stderr, flush=True)
            scaling.append(row)
    doc["scaling"] = scaling
    doc["replan"] = replan_section()
    doc["peak_memory_method"] = "ru_maxrss of a fresh subprocess per case (includes Python, numpy, cvxpy)"
    doc["benchmark_wall_s"] = time.perf_counter() - t0
    OUT.parent.mkdir(parents=True, exist_ok=True)
    from haps_model.jsonio import write_json

    doc = with_headline(doc)
    write_json(OUT, doc)
    return doc


if __name__ == "__main__":
    parser = argparse.ArgumentParser()
    parser.add_argument("--case", help="internal: run one case (JSON) and print its result")
    parser.add_argument(
        "--section",
        choices=("all", "scenarios", "replan"),
        default="all",
        help="scenarios / replan: rerun only that section and merge it into planner.json",
    )
    args = parser.parse_args()
    if args.case:
        spec = json.loads(args.case)
        if spec.get("one_n"):
            print(json.dumps(run_one_n(spec["changes"], spec["method"])))
        else:
            print(json.dumps(run_case(spec["changes"], spec["method"], spec.get("path"))))
    else:
        print(json.dumps(main(section=args.section), indent=1))
