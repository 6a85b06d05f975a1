"""Re-planning the rest of the mission from a measured flight state (issue 15 point 1), ROS-free.

Model (docs/planner.md "Re-planning from a flight state"): N stays that of the plan in force (its
slot grid is flown). The sweeps already flown, the sweep in progress and, during a transfer (or at
its end), the sweep being transferred to are committed: their altitudes are fixed (lo = hi in both
solvers); the other sweeps' altitudes are free. The new plan takes over at the adoption slot, the
first slot boundary at or after the state's time; the slots before it keep the plan in force's
columns (P_Com included: after a base-station move the flown slots met C8 with the old station, so
their rows are not constraints of the re-plan), the slots from it on get the least powers of the
re-plan's parameters.

Battery: the solvers book it from the state's measured level (``haps_model.flight_state``): the rest
of the slot or transfer in progress and the committed remainder at their known powers give the level
at the booking start (``feasibility.BookingStart``); C14 counts only the checkpoints after the state.
This is the E_Ini' equivalence made exact: while no level of the model from E_Ini' reaches the
capacity on the flown part, the model from E_Ini' = battery - (model change over the flown part)
passes through the measured level, and booking from the state is the same problem; when a flown
level would clip, booking from the state is still exact. E_Ini' and that condition are reported.

Backlog drain (``backlog_bits``, the closed loop's link-outage trigger, docs/planner.md "Closed loop"): an
on-board backlog B left by a link outage drains over the drain window, the slots from the adoption slot (or,
with ``drain_after_s``, the first slot that starts after it: the node passes the sim time at which the
simulator holds for the re-plan, up to one flow window past the state, so the window starts where the simulator
adopts) to the end of the sweep it lies in, a committed sweep: its altitude is fixed, so the window's powers do
not depend on the free rings. Its P_Com(n) carries (1 + rate_margin) D_min + B / W (W the window's duration):
``haps_model.schedule.least_powers`` with ``extra_rate_bps``, eq. (27) inverted at the slot's largest
distance, so the link carries at least B over the window on top of the raw data (C8's margin included). A slot
that would need more than P_Com^max is capped there (C11); the backlog the capped slots cannot carry is
reported as the predicted residual (``Drain.residual_bits``) and left to a later re-plan. The transfer after
the sweep flies the last slot's P_Com (haps_model.transitions), so it is booked at the drain power too. The
committed part of the booking (``battery_from_state_j``, the booking start) includes the extra energy, and the
free rings are re-optimised with what is left. A window start in a free sweep (the last slot of the sweep is
in progress, or the simulator is past it) leaves the window empty: nothing is drained, the residual is B. B is
the backlog measured at the state; until the window the plan in force carries at least D_min, so it does not
grow.

Certification is the start-up plan's: the exact search (``exact.solve_exact`` with the bounds and the
booking start) certifies the optimum of the restricted problem, the SCA (warm-started from the plan
in force) gives the plan and its gap to that optimum, and the check of record books the chosen
plan's battery from the state (``flight_state.battery_from_state_j``) and evaluates every constraint of
(P1) on the slots from the adoption slot on with ``haps_model.evaluate``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
from haps_model import energy as energy_model
from haps_model import link as link_model
from haps_model.flight_state import FlightState, battery_from_state_j, equivalent_initial_j, locate
from haps_model.params import ModelParams
from haps_model.schedule import Schedule, build_schedule, evaluate, least_powers
from haps_model.transitions import slot_start_times_s
from numpy.typing import NDArray

from .algorithm1 import PlanInfeasibleError, PlannerSettings
from .exact import ExactResult, least_energy_j, solve_exact
from .feasibility import BookingStart, Restriction, coverage_km2
from .sca import ScaResult, run_p5

#: equality/inequality checks of the restricted plan, relative (as the start-up plan's evaluate check)
CHECK_RTOL = 1e-9
#: constraints of evaluate() that the check books from the state instead (battery from E_Ini in the paper's form)
BATTERY_ROWS = ("C9", "C13", "C14", "E_capacity")


@dataclass(frozen=True)
class Drain:
    """The drain of an on-board backlog planned by a re-plan from a state (module docstring). Slots 0-based."""

    backlog_bits: float  # B, measured at the state
    first_slot: int  # the adoption slot (or the first after ``drain_after_s``)
    last_slot: int  # the last slot of the sweep the adoption slot lies in (first_slot - 1: empty window)
    start_s: float  # the window's start and end (sim time, s, of the re-plan's timeline)
    end_s: float
    extra_rate_bps: float  # B / W on every slot of the window (0 for an empty window)
    capped_slots: tuple[int, ...]  # slots whose P_Com was capped at P_Com^max (C11)
    residual_bits: float  # predicted backlog left at the window's end: B less the least the link carries
    extra_energy_j: float  # comm energy of the window and of the transfer after it above the raw-rate P_Com

    @property
    def window_s(self) -> float:
        return self.end_s - self.start_s

    @property
    def num_slots(self) -> int:
        return self.last_slot - self.first_slot + 1


@dataclass
class ReplanResult:
    """A re-plan from a flight state (module docstring). Energies in J, times in s."""

    schedule: Schedule
    adoption_slot: int  # 0-based index of the first slot flown with the new plan
    adoption_time_s: float
    committed_sweeps: int
    coverage_km2: float  # the full mission's (flown rings counted)
    exact: ExactResult | None
    sca: ScaResult | None
    sca_gap_rel: float  # 1 - SCA coverage / exact coverage (nan when either is missing)
    equivalent_initial_j: float  # E_Ini'
    equivalent_clip_free: bool  # the affine equivalence holds on the flown part
    lowest_battery_j: float  # predicted lowest level as flown from the state
    reserve_margin_j: float  # lowest_battery_j - reserve
    status: str = ""
    timings_s: dict[str, float] = field(default_factory=dict)
    drain: Drain | None = None  # with backlog_bits > 0

    @property
    def exact_status(self) -> str:
        return self.exact.status if self.exact is not None else "not run (no free sweep)"

    @property
    def sca_status(self) -> str:
        return self.sca.status if self.sca is not None else "not run (no free sweep)"


def replan_from_state(
    params: ModelParams,
    schedule_in_force: Schedule,
    state: FlightState,
    settings: PlannerSettings | None = None,
    backlog_bits: float = 0.0,
    drain_after_s: float | None = None,
) -> ReplanResult:
    """The rest of the mission re-planned from ``state`` (module docstring); ``settings`` defaults to
    ``PlannerSettings()``. ``backlog_bits`` > 0: the on-board backlog at the state, drained over the drain
    window (module docstring "Backlog drain"; ``ReplanResult.drain``). ``drain_after_s``: the window starts at
    the first slot that starts after this sim time if that is later than the adoption slot (the simulator's
    time when it holds for the re-plan: the slots it flies before adopting keep the plan in force).

    Raises PlanInfeasibleError naming the binding constraint and the energy missing when the remaining
    mission cannot be flown.
    """
    t0 = time.perf_counter()
    if settings is None:
        settings = PlannerSettings()
    p, plan = params, schedule_in_force
    n, m = plan.slots_per_sweep, plan.num_sweeps
    if m != p.mission.num_sweeps:
        raise ValueError(f"schedule_in_force has {m} sweeps, the parameters say {p.mission.num_sweeps}")
    if state.battery_j > p.energy.battery_capacity_j * (1.0 + 1e-12):
        raise ValueError(
            f"FlightState.battery_j={state.battery_j!r} exceeds the capacity {p.energy.battery_capacity_j:g} J"
        )
    if not (math.isfinite(backlog_bits) and backlog_bits >= 0.0):
        raise ValueError(f"backlog_bits={backlog_bits!r}: must be a finite number of bits >= 0")
    pos = locate(p, plan, state.sim_time_s)
    a, k = pos.adoption_slot, pos.committed_sweeps
    if a >= plan.num_slots:
        raise ValueError(
            f"FlightState.sim_time_s={state.sim_time_s!r}: the last slot is in progress, nothing to re-plan"
        )
    # the drain window: from the adoption slot (or the first slot after drain_after_s) to the end of its sweep,
    # if that sweep is committed
    d0 = a
    if drain_after_s is not None:
        d0 = max(a, int(np.searchsorted(slot_start_times_s(p, plan), drain_after_s, side="right")))
    drain_last = (d0 // n + 1) * n - 1 if backlog_bits > 0.0 and d0 < plan.num_slots and d0 // n < k else d0 - 1
    extra_rate = np.zeros(plan.num_slots)
    if drain_last >= d0:
        extra_rate[d0 : drain_last + 1] = backlog_bits / ((drain_last - d0 + 1) * p.mission.slot_duration_s)
    z_plan = plan.sweep_altitudes_m
    lower = np.full(m, p.mission.altitude_min_m)
    upper = np.full(m, p.mission.altitude_max_m)
    lower[:k], upper[:k] = z_plan[:k], z_plan[:k]

    def schedule_at(z: NDArray) -> Schedule:
        p_com = least_powers(p, z, n, extra_rate_bps=extra_rate)["p_com_w"].copy()
        p_com[d0 : drain_last + 1] = np.minimum(p_com[d0 : drain_last + 1], p.link.power_max_w)  # C11
        p_com[:d0] = plan.p_com_w[:d0]  # the slots flown before the simulator adopts keep the plan in force
        return build_schedule(p, z, n, comm_power_w=p_com)

    def check(z: NDArray) -> bool:
        return not restricted_violations(p, schedule_at(z), state, a)

    e = p.energy
    reserve_tol = 1e-9 * e.battery_initial_j
    base = schedule_at(z_plan)
    flown = battery_from_state_j(p, base, state)
    booking, start_params = _booking_start(p, base, flown, n, m, pos, state)
    committed_low = flown.levels_j[: _booking_index(flown, n, m, pos) + 1]
    if float(np.min(committed_low)) < e.battery_reserve_j - reserve_tol:
        missing = e.battery_reserve_j - float(np.min(committed_low))
        raise PlanInfeasibleError(
            f"C14: from the state (t={state.sim_time_s:g} s, battery {state.battery_j / 3600.0:.1f} Wh) the committed "
            f"part of the mission reaches {float(np.min(committed_low)) / 3600.0:.1f} Wh, below the reserve "
            f"{e.battery_reserve_wh:g} Wh: {missing / 3600.0:.1f} Wh missing"
        )
    timings: dict[str, float] = {}
    sca = exact = None
    if k >= m:  # nothing free: the plan in force, powers re-derived from the adoption slot
        z_new, status = z_plan.copy(), "no free sweep: altitudes of the plan in force, powers re-derived"
        if not check(z_new):
            raise _infeasible(p, base, state, a, "the committed sweeps")
    else:
        restriction = Restriction(lower, upper, booking, check)
        t = time.perf_counter()
        sca = run_p5(
            start_params,
            n,
            settings=settings.sca,
            start_m=z_plan,
            transitions=settings.reserve_transitions,
            restriction=restriction,
        )
        timings["sca"] = time.perf_counter() - t
        t = time.perf_counter()
        exact = solve_exact(
            start_params,
            n,
            settings=settings.exact,
            start_m=sca.altitudes_m if sca.feasible else z_plan,
            transitions=settings.reserve_transitions,
            lower_m=lower,
            upper_m=upper,
            booking=booking,
        )
        timings["exact"] = time.perf_counter() - t
        candidates = []
        if settings.method == "algorithm1" and sca.feasible and sca.altitudes_m is not None:
            candidates.append((sca.altitudes_m, "sca"))
        if exact.feasible and exact.altitudes_m is not None:
            candidates.append((exact.altitudes_m, "exact"))
        if sca.feasible and sca.altitudes_m is not None and settings.method != "algorithm1":
            candidates.append((sca.altitudes_m, "sca"))
        chosen = next(((z, how) for z, how in candidates if check(z)), None)
        if chosen is None:
            raise _infeasible_remaining(start_params, base, state, a, n, settings, lower, upper, booking, exact)
        z_new, status = np.asarray(chosen[0], dtype=float), f"{chosen[1]} plan ({settings.method})"
    new = schedule_at(z_new)
    e_ini, clip_free = equivalent_initial_j(p, new, state)
    surplus = new.p_har_w - new.p_mot_w - new.p_rad_w - new.p_com_w
    energy_j = _trajectory_from(e, e_ini, surplus, p.mission.slot_duration_s)
    new = dataclasses.replace(new, energy_j=energy_j, energy_initial_j=e_ini)
    lowest = battery_from_state_j(p, new, state).lowest_j
    cov = coverage_km2(p, z_new)
    gap = math.nan
    if sca is not None and exact is not None and sca.feasible and exact.feasible and exact.coverage_km2 > 0:
        gap = 1.0 - sca.coverage_km2 / exact.coverage_km2
    drain = _drain(p, new, z_new, d0, drain_last, backlog_bits, extra_rate) if backlog_bits > 0.0 else None
    if drain is not None and drain.residual_bits > 0.0:
        status += f"; the drain window leaves {drain.residual_bits:.4g} bits of the backlog"
    timings["total"] = time.perf_counter() - t0
    return ReplanResult(
        schedule=new,
        adoption_slot=a,
        adoption_time_s=pos.adoption_time_s,
        committed_sweeps=k,
        coverage_km2=cov,
        exact=exact,
        sca=sca,
        sca_gap_rel=gap,
        equivalent_initial_j=e_ini,
        equivalent_clip_free=clip_free,
        lowest_battery_j=lowest,
        reserve_margin_j=lowest - e.battery_reserve_j,
        status=status,
        timings_s=timings,
        drain=drain,
    )


def _drain(p: ModelParams, new: Schedule, z: NDArray, a: int, last: int, backlog: float, extra: NDArray) -> Drain:
    """What the re-plan's drain window does with the backlog (module docstring "Backlog drain")."""
    n, dt = new.slots_per_sweep, p.mission.slot_duration_s
    starts = slot_start_times_s(p, new)
    start_s = float(starts[a]) if a < new.num_slots else float(starts[-1] + dt)
    if last < a:  # empty window
        return Drain(backlog, a, last, start_s, start_s, 0.0, (), backlog, 0.0)
    window = slice(a, last + 1)
    least = least_powers(p, z, n)
    drained = least_powers(p, z, n, extra_rate_bps=extra)
    capped = tuple(int(j) for j in np.flatnonzero(drained["p_com_w"][window] > p.link.power_max_w) + a)
    # the least the link carries above the raw data at the flown P_Com, at the slot's largest distance
    carried = link_model.capacity_bps(p.link, new.p_com_w[window], drained["com_distance_m"][window])
    carried_bits = float(np.sum(carried - drained["data_rate_bps"][window]) * dt)
    extra_w = new.p_com_w[window] - least["p_com_w"][window]
    extra_j = float(np.sum(extra_w) * dt)
    if (last + 1) % n == 0 and last + 1 < new.num_slots:  # the transfer after the sweep flies the last slot's P_Com
        transfer_s = float(starts[last + 1] - starts[last] - dt)
        extra_j += float(extra_w[-1]) * transfer_s
    return Drain(
        backlog_bits=backlog,
        first_slot=a,
        last_slot=last,
        start_s=start_s,
        end_s=float(starts[last] + dt),
        extra_rate_bps=float(extra[a]),
        capped_slots=capped,
        residual_bits=max(0.0, backlog - carried_bits),
        extra_energy_j=extra_j,
    )


def _trajectory_from(energy, e_ini: float, surplus: NDArray, dt: float) -> NDArray:
    """C9 slot by slot from E_Ini' (the schedule's energy_j column: the paper's form, transfers left out)."""
    out, level = np.empty_like(surplus), e_ini
    for i, s in enumerate(surplus):
        level = float(energy_model.battery_update_j(energy, level, s, dt))
        out[i] = level
    return out


def _booking_index(flown, n: int, m: int, pos) -> int:
    """Index in ``flown`` of the booking start (end of the sweep in progress, or start of the committed sweep)."""
    if pos.committed_sweeps >= m:
        return len(flown.levels_j) - 1
    k = pos.committed_sweeps
    if pos.transfer is not None or (pos.slot is None and pos.adoption_slot % n == 0 and pos.adoption_slot > 0):
        # the committed sweep k - 1 (0-based) is booked by the solvers from its start
        hit = np.flatnonzero(flown.transfer == k - 2)
        return int(hit[0]) if hit.size else 0
    if k == 0:
        return 0
    hit = np.flatnonzero(flown.slot == k * n - 1)  # the end of the sweep in progress
    return int(hit[0]) if hit.size else 0


def _booking_start(p: ModelParams, base: Schedule, flown, n: int, m: int, pos, state: FlightState):
    """The solvers' booking start and parameters: at the mission start, the start-up problem with the
    measured battery as E_Ini; otherwise a ``BookingStart`` from the known level."""
    k = pos.committed_sweeps
    if k == 0:  # nothing flown: the start-up problem with E_Ini = the measured battery
        return None, p.replace(energy={"battery_initial_wh": state.battery_j / 3600.0})
    if k >= m:
        return None, p
    level = float(flown.levels_j[_booking_index(flown, n, m, pos)])
    if pos.transfer is not None or (pos.slot is None and pos.adoption_slot % n == 0):
        # in the transfer to sweep k (1-based), or at its start: that sweep is committed and booked from its start
        return BookingStart(first_sweep=k - 1, level_j=level), p
    # mid-sweep k (1-based): booked from its end, the transfer after it with its last slot's P_Com
    return (
        BookingStart(first_sweep=k, level_j=level, from_transfer=True, transfer_comm_w=float(base.p_com_w[k * n - 1])),
        p,
    )


def restricted_violations(params: ModelParams, schedule: Schedule, state: FlightState, adoption_slot: int) -> dict:
    """Constraints of (P1) violated by a re-plan: ``evaluate`` on the slots from the adoption slot on (the flown
    ones were met with the parameters of their time), and C14 with the battery booked from the state."""
    rep = evaluate(params, schedule)
    slots = schedule.num_slots
    out = {}
    for name, slack in rep.slack.items():
        if name in BATTERY_ROWS:
            continue
        rel = slack / rep.scale[name]
        if rel.size == slots:
            rel = rel[adoption_slot:]
        if rel.size == 0:
            continue
        v = float(np.max(np.abs(rel))) if name in rep.equality else float(max(0.0, -np.min(rel)))
        if v > CHECK_RTOL:
            out[name] = v
    e = params.energy
    lowest = battery_from_state_j(params, schedule, state).lowest_j
    if lowest < e.battery_reserve_j - CHECK_RTOL * e.battery_initial_j:
        out["C14"] = (e.battery_reserve_j - lowest) / e.battery_initial_j
    return out


def _infeasible(p, schedule, state, a, what: str) -> PlanInfeasibleError:
    bad = restricted_violations(p, schedule, state, a)
    name = max(bad, key=bad.__getitem__)
    return PlanInfeasibleError(f"{name}: {what} violate it from the state (relative {bad[name]:.3e})")


def _infeasible_remaining(p, base, state, a, n, settings, lower, upper, booking, exact) -> PlanInfeasibleError:
    """The binding constraint and the energy missing for the remaining mission from the state."""
    e = p.energy
    used, _ = least_energy_j(
        p, n, samples=9, transitions=settings.reserve_transitions, lower_m=lower, upper_m=upper, booking=booking
    )
    lowest = e.battery_initial_j - used
    binding = ", ".join(exact.binding) if exact is not None and exact.binding else "C14"
    if math.isfinite(used) and lowest < e.battery_reserve_j:
        return PlanInfeasibleError(
            f"C14: the remaining mission from the state (t={state.sim_time_s:g} s, battery "
            f"{state.battery_j / 3600.0:.1f} Wh) cannot be flown: its least-energy plan reaches "
            f"{lowest / 3600.0:.1f} Wh, {(e.battery_reserve_j - lowest) / 3600.0:.1f} Wh below the reserve "
            f"{e.battery_reserve_wh:g} Wh (binding: {binding})"
        )
    return PlanInfeasibleError(
        f"{binding}: no plan of the remaining mission from the state (t={state.sim_time_s:g} s, battery "
        f"{state.battery_j / 3600.0:.1f} Wh) meets the constraints"
    )
