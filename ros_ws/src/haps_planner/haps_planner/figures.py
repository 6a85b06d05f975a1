"""Figures in the kind of the paper's Figs. 4-9 (matplotlib, Agg backend), importable for reuse.

Each function takes plain arrays/results and writes one PNG, returning its path.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from haps_model.schedule import Schedule  # noqa: E402

#: The second base-station position of Figs. 6-7 (the paper's): haps-plan solves the plan again with it.
MOVED_BASE_STATION_M = (20_000.0, 20_000.0, 0.0)


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def convergence(
    p7_history_w: list[float], p7_n_history: list[float], p5_history_km2: list[float], n_star: int, path: Path
) -> Path:
    """Fig. 4: (a) (P7) objective and N bound per iteration, (b) (P5) coverage per iteration at N*."""
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(10, 4))
    it = np.arange(1, len(p7_history_w) + 1)
    ax_a.plot(it, p7_history_w, "o-", label="sum_m (P_Mot - P_Har) [W]")
    ax_a.set_xlabel("iteration k")
    ax_a.set_ylabel("(P7) objective [W]")
    ax_n = ax_a.twinx()
    ax_n.plot(it, p7_n_history, "s--", color="tab:red", label="N^k")
    ax_n.set_ylabel("N upper bound N^k", color="tab:red")
    ax_a.set_title("(a) convergence of (P7)")
    ax_b.plot(np.arange(len(p5_history_km2)), p5_history_km2, "o-")
    ax_b.set_xlabel("iteration k (0 = start)")
    ax_b.set_ylabel("coverage S [km^2]")
    ax_b.set_title(f"(b) convergence of (P5) at N*={n_star}")
    for ax in (ax_a, ax_b):
        ax.grid(True, alpha=0.3)
    return _save(fig, path)


def trajectory_3d(schedule: Schedule, base_station_m, path: Path, arrows_per_ring: int = 8) -> Path:
    """Fig. 5: 3-D trajectory, red arrows for the flight direction, magenta base station."""
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(111, projection="3d")
    n = schedule.slots_per_sweep
    for m in range(schedule.num_sweeps):
        sl = slice(m * n, (m + 1) * n)
        x, y, z = schedule.x_m[sl] / 1e3, schedule.y_m[sl] / 1e3, schedule.z_m[sl] / 1e3
        ax.plot(np.append(x, x[0]), np.append(y, y[0]), np.append(z, z[0]), label=f"sweep {m + 1}")
        idx = np.linspace(0, n - 1, arrows_per_ring, endpoint=False).astype(int)
        dx, dy = -y[idx], x[idx]  # counter-clockwise tangent
        norm = np.hypot(dx, dy)
        length = 0.15 * np.max(np.hypot(x, y))
        ax.quiver(
            x[idx], y[idx], z[idx], dx / norm * length, dy / norm * length, 0 * dx, color="red", arrow_length_ratio=0.4
        )
    bs = np.asarray(base_station_m) / 1e3
    ax.scatter([bs[0]], [bs[1]], [bs[2]], color="magenta", s=60, marker="^", label="base station")
    ax.set_xlabel("x [km]")
    ax.set_ylabel("y [km]")
    ax.set_zlabel("z [km]")
    ax.set_title("Optimised HAPs-SAR 3-D trajectory")
    ax.legend(loc="upper left", fontsize=8)
    return _save(fig, path)


def per_slot(
    series: dict[str, np.ndarray], ylabel: str, title: str, path: Path, styles: dict[str, str] | None = None
) -> Path:
    """One per-slot curve per entry (Figs. 6-9)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for label, values in series.items():
        ax.plot(np.arange(1, len(values) + 1), values, (styles or {}).get(label, "-"), label=label)
    ax.set_xlabel("time slot n")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def _bs_label(base_station_m) -> str:
    x, y, z = (float(v) / 1e3 for v in base_station_m)
    return f"BS ({x:g} km, {y:g} km, {z:g} km)"


def base_station_effect_caption(reference: Schedule, moved: Schedule, moved_label: str) -> str:
    """Why the base station hardly moves P_Rad: it enters only through the energy budget, via P_Com."""
    dt = reference.slot_duration_s / 3600.0
    extra_wh = float(np.sum(moved.p_com_w) - np.sum(reference.p_com_w)) * dt
    drawn_wh = float(np.sum(reference.p_mot_w + reference.p_rad_w + reference.p_com_w)) * dt
    dz = float(np.max(np.abs(moved.sweep_altitudes_m - reference.sweep_altitudes_m)))
    if moved.num_slots != reference.num_slots:
        return f"{moved_label}: a different N ({moved.slots_per_sweep}), so the slots do not line up"
    dp = float(np.max(np.abs(moved.p_rad_w / reference.p_rad_w - 1.0)))
    return (
        "The base station acts on P_Rad only through the energy budget. With it at "
        f"{moved_label} the link needs {extra_wh:+.2f} Wh of P_Com\n"
        f"({abs(extra_wh) / drawn_wh:.2%} of the {drawn_wh:.0f} Wh drawn), which moves the sweep altitudes by at most "
        f"{dz:.0f} m and P_Rad by at most {dp:.2%}:\n"
        "invisible at the scale of (a), shown as differences in (b)."
    )


def sar_power(reference: tuple[str, Schedule], others: dict[str, Schedule], caption: str, path: Path) -> Path:
    """Fig. 7: (a) P_Rad per slot; (b) each other curve minus the reference, in mW, where the effect shows."""
    ref_label, ref = reference
    fig, (ax_a, ax_b) = plt.subplots(2, 1, figsize=(7.5, 6.6), sharex=True, height_ratios=[3, 2])
    slots = np.arange(1, ref.num_slots + 1)
    ax_a.plot(slots, ref.p_rad_w, "-", color="C0", label=f"proposed, {ref_label}")
    for k, (label, schedule) in enumerate(others.items(), start=1):
        ax_a.plot(np.arange(1, schedule.num_slots + 1), schedule.p_rad_w, "--", color=f"C{k}", label=label)
        if schedule.num_slots == ref.num_slots:
            ax_b.plot(slots, 1e3 * (schedule.p_rad_w - ref.p_rad_w), "--", color=f"C{k}", label=label)
    ax_a.set_ylabel("P_Rad [W]")
    ax_a.set_title("SAR power per slot")
    ax_b.axhline(0.0, color="0.5", lw=0.8)
    ax_b.set_ylabel(f"P_Rad minus {ref_label} [mW]", fontsize=8)
    ax_b.set_xlabel("time slot n")
    for ax in (ax_a, ax_b):
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.text(0.01, 0.005, caption, fontsize=7, va="bottom")
    fig.tight_layout(rect=(0.0, 0.08, 1.0, 1.0))
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def all_figures(out_dir: Path, result, moved_bs_result, benchmarks: dict, base_station_m) -> list[Path]:
    """Figs. 4-9 from a plan, the plan with the base station moved, and the benchmarks."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    s = result.schedule
    p7 = result.search.p7
    p5_hist = result.sca_per_n[result.n_star].history_km2 if result.sca_per_n else [result.coverage_km2]
    paths = [
        convergence(p7.history, getattr(p7, "n_history", []), p5_hist, result.n_star, out_dir / "fig4_convergence.png"),
        trajectory_3d(s, base_station_m, out_dir / "fig5_trajectory_3d.png"),
    ]
    b1 = benchmarks.get("benchmark1_constant_radar")
    b2 = benchmarks.get("benchmark2_constant_comm")
    here = _bs_label(base_station_m)
    moved_label = f"proposed, {_bs_label(MOVED_BASE_STATION_M)}"
    com = {f"proposed, {here}": s.p_com_w}
    if moved_bs_result is not None:
        com[moved_label] = moved_bs_result.schedule.p_com_w
    if b1 is not None and b1.schedule is not None:
        com["Benchmark 1 (constant P_Rad)"] = b1.schedule.p_com_w
    paths.append(per_slot(com, "P_Com [W]", "Communication power per slot", out_dir / "fig6_comm_power.png"))
    others: dict[str, Schedule] = {}
    caption = "No second base-station position was solved, so the base station's effect on P_Rad is not shown."
    if moved_bs_result is not None:
        others[moved_label] = moved_bs_result.schedule
        caption = base_station_effect_caption(s, moved_bs_result.schedule, _bs_label(MOVED_BASE_STATION_M))
    if b2 is not None and b2.schedule is not None:
        others["Benchmark 2 (constant P_Com)"] = b2.schedule
    paths.append(sar_power((here, s), others, caption, out_dir / "fig7_sar_power.png"))
    paths.append(
        per_slot(
            {"P_Mot": s.p_mot_w, "P_Har": s.p_har_w},
            "power [W]",
            "Motion and harvested power",
            out_dir / "fig8_motion_harvest.png",
        )
    )
    ratio = {"proposed": s.energy_j / s.energy_initial_j}
    for name, b in (("Benchmark 1", b1), ("Benchmark 2", b2)):
        if b is not None and b.schedule is not None:
            ratio[name] = b.schedule.energy_j / b.schedule.energy_initial_j
    paths.append(per_slot(ratio, "E(n) / E_Ini", "Remaining-energy ratio", out_dir / "fig9_energy_ratio.png"))
    return paths
