"""Print docs/planner.md's timing tables (scenarios, scaling) from benchmarks/results/planner.json.

python benchmarks/planner_tables.py   (after python benchmarks/planner.py)
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results" / "planner.json"


def _outcome(sca: dict[str, Any], exact: dict[str, Any]) -> str:
    if not sca.get("feasible", False):
        return "refused: " + sca.get("message", sca.get("error", "?")).split(": ", 1)[-1]
    return (
        f"N* {sca['N_star']}, SCA {sca['coverage_km2']:.3f} / exact {exact['coverage_km2']:.3f} km^2, "
        f"transfers {sca['transition_energy_wh']:.1f} Wh, uncertified N: {exact['uncertified_exact']}"
    )


def scenario_table(doc: dict[str, Any]) -> str:
    rows = ["| scenario | Algorithm 1, all N | exact, all N | exact peak RSS | outcome |", "|---|---|---|---|---|"]
    for name, case in doc["scenarios"].items():
        sca, exact = case["algorithm1"], case["exact"]
        exact_s = exact.get("search_s") or exact["wall_s"]
        sca_s = sca.get("search_s") or sca["wall_s"]
        rows.append(
            f"| {name} | {sca_s:.1f} s | {exact_s:.1f} s | {exact['peak_rss_mb']:.0f} MB | {_outcome(sca, exact)} |"
        )
    return "\n".join(rows)


def scaling_table(doc: dict[str, Any]) -> str:
    rows = [
        "| M | slot (s) | N (slots) | SCA time | SCA peak RSS | exact time | exact peak RSS | exact boxes "
        "| exact status |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in doc["scaling"]:
        sca, exact = row["algorithm1"], row["exact"]
        boxes = f"{exact['boxes_evaluated']:,}".replace(",", " ")
        status = exact["status"]
        if "(" in status:  # "gap ... above tolerance (box limit (400000 boxes))": the reason it stopped
            status = status.split("(", 1)[1].split(" (")[0]
        rows.append(
            f"| {row['M']} | {row['slot_duration_s']:.0f} | {sca['N']} ({sca['slots']}) | {sca['time_s']:.1f} s | "
            f"{sca['peak_rss_mb']:.0f} MB | {exact['time_s']:.1f} s | {exact['peak_rss_mb']:.0f} MB | "
            f"{boxes} | {status}, gap {exact['gap_rel']:.1e} |"
        )
    return "\n".join(rows)


def main() -> None:
    doc = json.loads(RESULTS.read_text())
    print(scenario_table(doc))
    print()
    print(scaling_table(doc))


if __name__ == "__main__":
    main()
