"""The mission's report: plan.json and Figs. 4-9 (planner), mission figures read back from the
recording, and summary.json. ROS-free except for deserialising recorded messages."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from haps_model.jsonio import write_json

WH = 3600.0


def energy_summary(plan_result, sim_summary: dict[str, Any]) -> dict[str, Any]:
    """Planned, flown (sweeps) and transition energy drawn from the battery (Wh), with the books."""
    totals = sim_summary.get("energy_totals", {})
    sweeps, transitions = totals.get("sweeps", {}), totals.get("transitions", {})
    return {
        "planned": plan_result.energy_used_wh,
        "flown": -sweeps.get("battery_change_j", 0.0) / WH,
        "transitions": -transitions.get("battery_change_j", 0.0) / WH,
        "flown_books_wh": {k.removesuffix("_j"): v / WH for k, v in sweeps.items() if k.endswith("_j")},
        "transition_books_wh": {k.removesuffix("_j"): v / WH for k, v in transitions.items() if k.endswith("_j")},
    }


def _mean(values: list[Any]) -> float:
    """Mean, a null (an unmeasurable width, as quality.json writes NaN) counting as NaN."""
    return float(np.mean([math.nan if v is None else v for v in values]))


def image_summary(quality: dict[str, Any]) -> dict[str, Any]:
    """Per target over all sub-aperture images: worst position error (cells), mean -3 dB widths,
    worst PSLR and ISLR; plus the combined image's position error and widths. Full detail per
    sub-aperture stays in quality.json."""
    imaging = quality.get("imaging", quality)
    subapertures = imaging.get("subapertures", [])
    if not subapertures:
        return {"subapertures_formed": 0, "targets": []}
    per_target: dict[int, list[dict[str, Any]]] = {}
    for sub in subapertures:
        for target in sub["targets"]:
            per_target.setdefault(target["index"], []).append(target)
    combined = {t["index"]: t for t in imaging.get("combined", {}).get("targets", [])}
    coherent_report = imaging.get("coherent") or {}
    coherent = {t["index"]: t for t in coherent_report.get("targets", [])}
    targets = []
    for index, rows in sorted(per_target.items()):
        error = max(math.hypot(r["error_range_cells"], r["error_cross_cells"]) for r in rows)
        entry = {
            "index": index,
            "true_east_m": rows[0]["true_east_m"],
            "true_north_m": rows[0]["true_north_m"],
            "position_error_cells_max": error,
            "width_range_m_mean": _mean([r["width_range_m"] for r in rows]),
            "width_cross_m_mean": _mean([r["width_cross_m"] for r in rows]),
            "pslr_db_max": max(max(r["pslr_range_db"], r["pslr_cross_db"]) for r in rows),
            "islr_db_max": max(max(r["islr_range_db"], r["islr_cross_db"]) for r in rows),
            "subapertures_passing": sum(all(r["checks"].values()) for r in rows),
        }
        if index in combined:
            c = combined[index]
            entry["combined_position_error_m"] = math.hypot(c["error_east_m"], c["error_north_m"])
            entry["combined_width_m"] = [c["width_east_m"], c["width_north_m"]]
        if index in coherent:
            k = coherent[index]
            entry["coherent_position_error_m"] = k.get("error_m")
            entry["coherent_width_m"] = [k.get("width_east_m"), k.get("width_north_m")]
            entry["coherent_pslr_db"] = k.get("pslr_db")
            entry["coherent_passes"] = all(k["checks"].values())
        targets.append(entry)
    theory = subapertures[0].get("theory", {})
    return {
        "subapertures_formed": imaging.get("subapertures_formed"),
        "subapertures_passing": imaging.get("subapertures_passing"),
        "theory": theory,
        "combined_theory_width_m": imaging.get("combined", {}).get("theory_width_east_m"),
        "coherent": {
            k: coherent_report.get(k) for k in ("pass", "targets_passing", "full_circle", "phase_residual_rad")
        }
        | {"theory": coherent_report.get("theory")},
        "targets": targets,
    }


def write_summary(
    out_dir: Path,
    *,
    planner,
    sim,
    station,
    wall_s: float,
    mcap_path: Path | None,
    published_by_topic: dict[str, int] | None = None,
    faults: dict[str, Any] | None = None,
    plan_extras: bool = True,
) -> dict[str, Any]:
    """plan.json + figures, mission figures, summary.json; returns the summary. ``published_by_topic``:
    messages every node sent, per topic (the nodes' publication ledgers, haps_interfaces.ledger), stored next
    to the recorded counts."""
    from haps_planner.cli import write_plan_outputs

    result = planner.last_result
    if plan_extras:
        write_plan_outputs(out_dir, planner.last_params, planner.last_settings, result)
    else:  # quick runs (fault tests): plan.json without the benchmarks, the second solve and the figures
        from haps_planner.cli import plan_to_json

        write_json(out_dir / "plan.json", plan_to_json(result, {}))
    sim_summary = sim.summary()
    c8 = station.c8 if station is not None else {}
    summary = {
        "run_dir": str(out_dir),
        "completed": sim_summary.get("completed", False),
        "brownout": sim_summary.get("brownout"),
        "N_star": result.n_star,
        "altitudes_m": result.altitudes_m.tolist(),
        "coverage_km2": result.coverage_km2,
        "coverage_paper_km2": result.coverage_paper_km2,
        "energy_Wh": energy_summary(result, sim_summary),
        "battery_final_ratio": sim_summary["battery"]["final_ratio"],
        "battery_plan_final_ratio": sim_summary["battery"]["plan_final_j"] / sim_summary["battery"]["capacity_j"],
        "link": {
            "min_margin_bps": sim_summary["link"]["min_margin_bps"],
            "dropped_blocks": sim_summary["link"]["dropped_blocks"],
            "c8_violations": c8.get("violations", c8.get("c8_violations")),
            "c8": {k: (len(v) if isinstance(v, list) else v) for k, v in c8.items()},
            "downlink": sim_summary["link"],
        },
        "image": image_summary(station.quality if station is not None else {}),
        "outputs": dict(station.outputs) if station is not None else {},
        # /downlink/echo messages the ground station refused (malformed, oversized), with the reasons
        "echo_rejected": {
            "count": station.rejected_blocks if station is not None else 0,
            "reasons": list(station.rejections[:20]) if station is not None else [],
        },
        "messages": {
            "published": sim_summary.get("published", {}),
            "published_by_topic": dict(sorted((published_by_topic or {}).items())),
        },
        "wall_s": wall_s,
    }
    if faults is not None:
        summary["faults"] = faults  # haps_bringup.faults: what was injected and what the graph saw
    if mcap_path is not None and mcap_path.exists():
        from .mission_figures import mission_figures, recorded_counts

        summary["messages"]["recorded"] = recorded_counts(mcap_path)
        from haps_model.transitions import slot_start_times_s

        starts = slot_start_times_s(planner.last_params, result.schedule)
        summary["figures"] = [p.name for p in mission_figures(mcap_path, result.schedule, out_dir, starts)]
    write_json(out_dir / "summary.json", summary)
    return summary
