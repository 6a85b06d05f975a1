"""The mission's report: plan.json and Figs. 4-9 (planner), mission figures read back from the
recording, and summary.json. ROS-free except for deserialising recorded messages."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from haps_model.jsonio import write_json

WH = 3600.0
MAX_REJECTION_REASONS = 20
CONTROL_KEYS = ("name", "radius_m", "illuminated", "expected", "ok")


@dataclass
class LinkSummary:
    min_margin_bps: float | None  # smallest D_c - D_min over the sweeps (bit/s)
    dropped_blocks: int
    c8_violations: int | None
    c8: dict[str, Any]  # the ground station's C8 summary, lists as their lengths
    downlink: dict[str, Any] | None  # the simulator's link summary (None across processes: not recorded)


@dataclass
class MessageSummary:
    published_by_topic: dict[str, int]  # the nodes' publication ledgers
    recorded: dict[str, int] | None  # per topic in mission.mcap (None without a recording)
    mismatches: dict[str, dict[str, int]] | None  # topics whose recorded count differs (None without recording)
    published: dict[str, int] | None  # the simulator's own counters per stream (None across processes)
    echo_generated: int | None
    echo_received_by_ground_station: int | None


@dataclass
class MissionSummary:
    """summary.json: one schema for both runners (haps-mission and haps-mission-processes); a value a runner
    cannot know is null, never a missing key."""

    run_dir: str
    mode: str  # "one process" or "processes"
    namespace: str
    domain_id: int | None
    completed: bool
    completion: dict[str, bool | None]  # plan_flown, processes_clean, recorded_equals_published
    brownout: Any
    N_star: int | None
    altitudes_m: list[float] | None
    coverage_km2: float | None
    coverage_measured_km2: float | None  # union of the flown -3 dB footprints (ground station, from /odom)
    coverage_paper_km2: float | None
    energy_Wh: dict[str, Any]
    battery_final_ratio: float | None
    battery_min_ratio: float | None  # the lowest battery fraction flown (telemetry in the process runner)
    battery_plan_final_ratio: float | None
    link: LinkSummary
    image: dict[str, Any]
    outputs: dict[str, str]
    echo_rejected: dict[str, Any]  # /downlink/echo messages the station refused: count, first reasons
    messages: MessageSummary
    ctssar: dict[str, Any] | None = None  # ring tiles, flown coverage, controls, C8 per sweep (ctssar_summary)
    figures: list[str] = field(default_factory=list)
    faults: dict[str, Any] | None = None  # haps_bringup.faults: what was injected and what the graph saw
    processes: dict[str, Any] | None = None  # per process: return code, signals, orphans (processes only)
    wall_s: float = 0.0

    def write(self, out_dir: Path) -> dict[str, Any]:
        """Write ``out_dir/summary.json``; returns its content."""
        summary = asdict(self)
        write_json(out_dir / "summary.json", summary)
        return summary


def count_mismatches(published: dict[str, int], recorded: dict[str, int]) -> dict[str, dict[str, int]]:
    """Topics whose recorded count differs from the published one (either side missing counts as 0)."""
    return {
        topic: {"published": published.get(topic, 0), "recorded": recorded.get(topic, 0)}
        for topic in sorted(set(published) | set(recorded))
        if published.get(topic, 0) != recorded.get(topic, 0)
    }


def c8_counts(c8: dict[str, Any]) -> dict[str, Any]:
    """The C8 summary with its lists (spans, slots) replaced by their lengths; the per-sweep reports kept."""
    return {k: (len(v) if isinstance(v, list) and k != "per_sweep" else v) for k, v in c8.items()}


def ctssar_summary(ctssar: dict[str, Any] | None) -> dict[str, Any] | None:
    """The ground station's CTSSAR report (ctssar.json) shortened: the flown coverage against the plan, the
    controls, and per tile its verdict, arc and worst target errors (full detail stays in ctssar.json)."""
    if not ctssar:
        return None
    tiles, cover = ctssar.get("tiles", {}), ctssar.get("coverage", {})
    rows = []
    for tile in tiles.get("tiles", []):
        targets = tile.get("targets", [])
        rows.append(
            {
                "gate": tile.get("gate"),
                "centre_m": tile.get("centre_m"),
                "pass": tile.get("passed"),
                "arc_deg": (tile.get("arc") or {}).get("bearing_extent_deg"),
                "position_error_cells_max": max(
                    (math.hypot(t["error_range_cells"], t["error_cross_cells"]) for t in targets), default=None
                ),
                "reasons": tile.get("reasons", [])[:3],
            }
        )
    keys = ("measured_km2", "plan_km2", "relative_difference", "relative_error_bound", "controls_ok")
    return {
        "tiles_formed": tiles.get("tiles_formed"),
        "tiles_passing": tiles.get("tiles_passing"),
        "tiles_failing": tiles.get("tiles_failing"),
        "coverage": {k: cover.get(k) for k in keys},
        "controls": [{k: c.get(k) for k in CONTROL_KEYS} for c in cover.get("controls", [])],
        "tiles": rows,
    }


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
            "subapertures_passing": sum(r.get("status") == "pass" for r in rows),
            "subapertures_failing": sum(r.get("status") == "fail" for r in rows),
            "subapertures_not_judged": sum(r.get("status") == "not judged" for r in rows),
            "peak_to_background_db_mean": _mean([r.get("peak_to_background_db") for r in rows]),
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
        "clutter": imaging.get("clutter"),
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
    namespace: str = "/",
    domain_id: int | None = None,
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
    published = dict(sorted((published_by_topic or {}).items()))
    recorded = None
    figures: list[str] = []
    if mcap_path is not None and mcap_path.exists():
        from haps_model.transitions import slot_start_times_s

        from .mission_figures import mission_figures, recorded_counts

        recorded = recorded_counts(mcap_path)
        starts = slot_start_times_s(planner.last_params, result.schedule)
        figures = [p.name for p in mission_figures(mcap_path, result.schedule, out_dir, starts)]
    mismatches = None if recorded is None else count_mismatches(published, recorded)
    battery = sim_summary["battery"]
    return MissionSummary(
        run_dir=str(out_dir),
        mode="one process",
        namespace=namespace,
        domain_id=domain_id,
        completed=sim_summary.get("completed", False),
        completion={
            "plan_flown": sim_summary.get("completed", False),
            "processes_clean": None,
            "recorded_equals_published": None if mismatches is None else not mismatches,
        },
        brownout=sim_summary.get("brownout"),
        N_star=result.n_star,
        altitudes_m=result.altitudes_m.tolist(),
        coverage_km2=result.coverage_km2,
        coverage_measured_km2=((station.ctssar or {}).get("coverage") or {}).get("measured_km2") if station else None,
        coverage_paper_km2=result.coverage_paper_km2,
        energy_Wh=energy_summary(result, sim_summary),
        battery_final_ratio=battery["final_ratio"],
        battery_min_ratio=battery["min_j"] / battery["capacity_j"],
        battery_plan_final_ratio=battery["plan_final_j"] / battery["capacity_j"],
        link=LinkSummary(
            min_margin_bps=sim_summary["link"]["min_margin_bps"],
            dropped_blocks=sim_summary["link"]["dropped_blocks"],
            c8_violations=c8.get("violations", c8.get("c8_violations")),
            c8=c8_counts(c8),
            downlink=sim_summary["link"],
        ),
        image=image_summary(station.quality if station is not None else {}),
        outputs={**station.outputs, **(station.ctssar or {}).get("outputs", {})} if station is not None else {},
        echo_rejected={
            "count": station.rejected_blocks if station is not None else 0,
            "reasons": list(station.rejections[:MAX_REJECTION_REASONS]) if station is not None else [],
        },
        messages=MessageSummary(
            published_by_topic=published,
            recorded=recorded,
            mismatches=mismatches,
            published=sim_summary.get("published", {}),
            echo_generated=sim_summary["link"].get("generated_blocks"),
            echo_received_by_ground_station=c8.get("blocks_received"),
        ),
        ctssar=ctssar_summary(station.ctssar if station is not None else None),
        figures=figures,
        faults=faults,
        wall_s=wall_s,
    ).write(out_dir)
