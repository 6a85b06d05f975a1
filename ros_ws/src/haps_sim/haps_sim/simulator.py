"""One mission flown step by step: flight, energy books, echo blocks and the downlink (ROS-free).

``MissionSimulator.step()`` flies one fixed step and returns a ``StepReport`` (what the node
publishes); ``summary()`` gives the flown energies and link figures for the mission summary.

Echo gates (docs/simulator.md "Echo blocks"): the link block grid of a sweep is the CSAR synthesiser's
(``plan_sweep_blocks``, the full-swath raw volume of the link model). A block carries the CSAR gate (0) on
the sweep whose beam looks at the scene centre (ring 1, C1) and the records of every coverage tile whose
pulses fall in its window (tile passes: ``haps_model.coverage.ring_pass_intervals_s`` on the flown ring).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from haps_model import coverage as coverage_model
from haps_model import radar, schema
from haps_model.coverage import CoverageScene, Tile
from haps_model.echo_block import EchoBlock
from haps_model.params import ModelParams, ParameterError
from haps_model.schedule import Schedule
from numpy.typing import NDArray

from .disturbances import PowerDisturbances
from .downlink import DownlinkQueue, QueuedBlock
from .echo_stream import (
    BlockSpec,
    Synthesizer,
    TileGate,
    parse_echo_sweeps,
    plan_sweep_blocks,
    tile_pass_times_s,
    tile_presum_factor,
)
from .flight import (
    LEAD_IN,
    SWEEP,
    TRANSITION,
    FlightPlan,
    FlightState,
    StepPowers,
    battery_advance,
    check_plan,
    climb_power_w,
)

ENERGY_KEYS = (
    "duration_s",
    "propulsion_j",
    "climb_j",
    "radar_j",
    "comm_j",
    "harvest_j",
    "battery_change_j",
    "curtailed_j",
)


TILE_CHUNK_PULSES = 256  # a tile's pass is synthesised in runs of this many pulses (a block holds a few of them)
COMMITTED_RING_TOL_M = 1e-6  # a new plan that moves a committed ring by more than this is not flown whole


@dataclass(frozen=True)
class SimConfig:
    """The simulator's own parameters (``platform_sim.*`` in the mission YAML)."""

    step_s: float = 1.0
    echo_sweeps: str = "all"
    pulses_per_block: int = 64
    buffer_capacity_bits: float = 8.0e9
    seed: int = 0
    transition_climb_power: bool = False
    harvest_factor: float = 1.0
    harvest_factor_start_s: float = 0.0
    harvest_factor_end_s: float = 0.0
    propulsion_factor: float = 1.0
    propulsion_factor_start_s: float = 0.0
    record_history: bool = False

    @classmethod
    def from_parameters(cls, values: Mapping[str, Any]) -> SimConfig:
        """Build from ``{key: value}`` (keys without the ``platform_sim.`` prefix); unknown keys ignored."""
        kwargs = {f: values[f] for f in cls.__dataclass_fields__ if f in values}
        config = cls(**kwargs)
        config.validate()
        return config

    def validate(self) -> None:
        """Each value within its ``platform_sim.*`` field of haps_model.schema (ParameterError naming it)."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "record_history"}
        schema.validate(schema.prefixed(values, "platform_sim"), "platform_sim", partial=True)
        try:
            self.disturbances()
        except ValueError as exc:
            raise ParameterError(str(exc)) from None

    def disturbances(self) -> PowerDisturbances:
        """The weather and efficiency faults of these settings (haps_sim.disturbances)."""
        return PowerDisturbances(
            self.harvest_factor,
            self.harvest_factor_start_s,
            self.harvest_factor_end_s,
            self.propulsion_factor,
            self.propulsion_factor_start_s,
        )


@dataclass
class Delivery:
    """A link block delivered by the downlink: publish ``blocks`` (one EchoBlock per gate, CSAR first; empty:
    no gate was in the beam) stamped ``t_s`` (haps_interfaces.echo_codec.blocks_to_msg).

    ``block`` is the CSAR gate's block (None when the block does not carry it); ``raw_bits_per_pulse`` the
    link grid's raw bits per presummed pulse and ``block_raw_bits`` the block's raw volume (the link model's,
    whatever gates it carries). Built with ``block`` only (older callers), ``blocks`` is [block] and
    ``block_raw_bits`` raw_bits_per_pulse x its pulses."""

    seq: int
    t_s: float
    block: Any  # haps_model.echo_block.EchoBlock | None
    raw_bits_per_pulse: float
    sweep: int
    blocks: list[EchoBlock] = field(default_factory=list)
    block_raw_bits: float | None = None

    def __post_init__(self) -> None:
        if not self.blocks and self.block is not None:
            self.blocks = [self.block]
        if self.block_raw_bits is None:
            pulses = self.block.num_pulses if self.block is not None else 0
            self.block_raw_bits = self.raw_bits_per_pulse * pulses

    @property
    def gates(self) -> list[int]:
        return [int(b.gate) for b in self.blocks]


@dataclass
class StepReport:
    """One flown step: the state at its end and everything the node publishes for it."""

    t_start_s: float
    t_end_s: float
    state: FlightState
    powers: StepPowers
    battery_j: float
    link: dict[str, float]
    deliveries: list[Delivery] = field(default_factory=list)
    drops: list[tuple[int, float]] = field(default_factory=list)  # (block seq, drop time s)
    brownout: str | None = None
    phase_started: str | None = None


def coverage_for_plan(params: ModelParams, schedule: Schedule, scene: Mapping[str, Any]) -> CoverageScene:
    """The coverage scene of the ``scene.*`` values for the plan's sweep altitudes (ParameterError naming the key).

    Built once, from the start-up plan: the tiles are physical targets on the ground and do not move when a
    re-plan changes the rings later (a tile a new ring no longer sees simply gets no pass)."""
    cell = scene.get("clutter_cell_m")
    return coverage_model.coverage_scene_from_parameters(
        scene, params.radar, schedule.sweep_altitudes_m, None if cell is None else float(cell)
    )


def default_tile_synthesizer(radar_params, tile: Tile, seed: int, num_samples: int | None) -> Synthesizer:
    """The real synthesiser of a tile, in the tile's frame, seeded ``seed`` (the simulator passes seed + gate),
    its presum steered to the tile centre's range history (echo.py: the tile is seen squinted)."""
    from .echo import EchoSynthesizer

    own = EchoSynthesizer(radar_params, tile.scene, seed=seed, steer_presum=True)
    if num_samples is None or num_samples == own.n_samples():
        return own
    if num_samples < own.n_samples():
        raise ParameterError(
            f"scene.tile_diameter_m: a tile of {tile.scene.diameter_m!r} m needs {own.n_samples()} fast-time "
            f"samples, more than the {num_samples} of the CSAR scene's window its gate shares a message with"
        )
    return EchoSynthesizer(radar_params, tile.scene, seed=seed, num_samples=num_samples, steer_presum=True)


class MissionSimulator:
    """Fly ``schedule`` under ``params``; echo blocks come from ``synthesizer`` (None: volumes only).

    ``coverage`` (with a synthesizer): the coverage tiles whose passes the sweeps of ``echo_sweeps`` carry as
    extra gates; build it once from the start-up plan (``coverage_for_plan``: the targets do not move when a
    re-plan changes rings). Tile k's synthesiser is ``tile_synthesizer(radar, tile, seed + tile.gate, Ns)``
    (default ``default_tile_synthesizer``; Ns: the CSAR synthesiser's ``n_samples()`` when it has one, so
    every gate of a message has one window length)."""

    def __init__(
        self,
        params: ModelParams,
        schedule: Schedule,
        config: SimConfig | None = None,
        synthesizer: Synthesizer | None = None,
        coverage: CoverageScene | None = None,
        tile_synthesizer: Callable[[Any, Tile, int, int | None], Synthesizer] | None = None,
    ):
        self.params, self.schedule = params, schedule
        self.config = config or SimConfig()
        self.config.validate()
        check_plan(params, schedule)
        self.flight = FlightPlan(params, schedule, self.config.step_s, self.config.transition_climb_power)
        self.disturbances = self.config.disturbances()
        self.echo_sweeps = parse_echo_sweeps(self.config.echo_sweeps, schedule.num_sweeps) if synthesizer else ()
        self.synthesizer = synthesizer
        self.coverage = coverage if synthesizer is not None else None
        self.tile_synthesizers: dict[int, Synthesizer] = {}
        # (sweep, gate) -> its passes and their runs' first pulse indices (and the pass length)
        self._tile_passes: dict[tuple[int, int], list[tuple[TileGate, NDArray]]] = {}
        self._tile_chunks: dict[tuple[int, int, int, int], EchoBlock] = {}  # (sweep, gate, pass, chunk)
        if self.coverage is not None:
            factory = tile_synthesizer or default_tile_synthesizer
            n_samples = getattr(synthesizer, "n_samples", None)
            ns = int(n_samples()) if callable(n_samples) else None
            self.tile_synthesizers = {
                t.gate: factory(params.radar, t, self.config.seed + t.gate, ns) for t in self.coverage.tiles
            }
        self.queue = DownlinkQueue(self.config.buffer_capacity_bits, 0.0, self.config.record_history)
        self.raw_rate_bps = np.asarray(radar.raw_data_rate_bps(params.radar, self.flight.altitudes_m), dtype=float)
        self.step_index = 0
        self.battery_j = params.energy.battery_initial_j
        self.battery_min_j = self.battery_j
        self.floor_j = params.energy.battery_reserve_j
        self.brownout: dict[str, Any] | None = None
        self.finished = False
        self.books = {p.name: dict.fromkeys(ENERGY_KEYS, 0.0) for p in self.flight.phases}
        self.min_margin_bps = math.inf  # C8 at every step end of the sweeps (every telemetry instant among them)
        self.min_margin_fraction = math.inf
        self.c8_samples = 0
        self.c8_violations = 0
        self.c8_slots_in_violation: set[int] = set()
        self.max_latency_s = 0.0
        self.undelivered_blocks = 0
        self._specs: dict[int, BlockSpec] = {}
        self._ready: dict[int, Any] = {}
        self._next_seq = 0
        self.link_outage_slots: tuple[int, int] | None = None  # (first, last) 1-based plan slots, capacity 0
        self.plan_adoptions: list[dict[str, Any]] = []
        self.base_station_moves: list[dict[str, Any]] = []
        self.history: dict[str, list[float]] | None = (
            {
                k: []
                for k in (
                    "t0_s",
                    "t1_s",
                    "p_mot_w",
                    "p_climb_w",
                    "p_rad_w",
                    "p_com_w",
                    "p_har_w",
                    "battery_j",
                    "curtailed_j",
                    "capacity_bps",
                    "required_bps",
                    "slot",
                )
            }
            if self.config.record_history
            else None
        )

    # ------------------------------------------------------------------ stepping

    @property
    def time_s(self) -> float:
        return self.queue.time_s

    @property
    def end_time_s(self) -> float:
        return self.flight.end_time_s

    @property
    def phase_name(self) -> str:
        """Name of the phase the next step flies (the last phase once the mission is over)."""
        return self.flight.phase_of_step(min(self.step_index, self.flight.end_step - 1)).name

    def slot_window_s(self, first_slot: int, last_slot: int) -> tuple[float, float]:
        """Sim time from the start of plan slot ``first_slot`` to the end of ``last_slot`` (1-based, s)."""
        starts = self.flight.slot_start_s
        return float(starts[first_slot - 1]), float(starts[last_slot - 1] + self.flight.slot_duration_s)

    def step(self) -> StepReport | None:
        """Fly one step; None once the mission is over (end of plan or brown-out)."""
        if self.finished:
            return None
        k = self.step_index
        phase = self.flight.phase_of_step(k)
        t0, t1 = self.flight.step_interval_s(k)
        h = t1 - t0
        started = None
        if k == phase.first_step:
            started = phase.name
            if phase.kind == SWEEP and phase.index in self.echo_sweeps:
                self._schedule_sweep_blocks(phase.index)
        mid = self.flight.state_at(0.5 * (t0 + t1), phase)
        powers = self.disturbances.apply(self.flight.step_powers(mid), t0, t1)
        if phase.kind == LEAD_IN:
            flown, exhausted, curtailed = h, False, 0.0
        else:
            result = battery_advance(self.params.energy, self.battery_j, powers.surplus_w, h, self.floor_j)
            flown, exhausted, curtailed = result.duration_s, result.exhausted, result.curtailed_j
            self._book(phase.name, powers, flown, result.level_j - self.battery_j, curtailed)
            self.battery_j = result.level_j
            self.battery_min_j = min(self.battery_min_j, self.battery_j)
        t_stop = t0 + flown
        # The queue drains at the step's midpoint capacity; C8 is checked, and reported in the telemetry, at the
        # step's end instant (the telemetry stamp) with the true distance there. P_Com = 0 in the lead-in.
        capacity, _ = self.flight.link_capacity_bps(mid, powers.p_com_w)
        state = self.flight.state_at(t_stop, phase)
        capacity_now, distance_now = self.flight.link_capacity_bps(state, powers.p_com_w)
        if self._in_outage(phase.kind, powers.slot):
            capacity = capacity_now = 0.0  # link lost (fault injection): P_Com is still drawn, nothing is carried
        required = float(self.raw_rate_bps[phase.index]) if phase.kind == SWEEP else 0.0
        if phase.kind == SWEEP:
            self._check_c8(capacity_now, required, powers.slot)
        events = self.queue.advance(t_stop, required, capacity)
        for block in events.completed:
            self._synthesize(block)
        deliveries = [self._delivery(block) for block in events.delivered]
        for block in events.dropped:
            self._specs.pop(block.seq, None)
        if self.history is not None:
            self._record(t0, t_stop, powers, curtailed, capacity, required)
        brownout = None
        self.step_index += 1
        if exhausted:
            brownout = self._brown_out(t_stop, phase.name, powers)
        elif self.step_index >= self.flight.end_step:
            self.finished = True
            self.undelivered_blocks = len(self.queue.abandon())
        link_state = {
            "slot": float(powers.slot + 1),
            "capacity_bps": capacity_now,
            "required_bps": required,
            "distance_m": distance_now,
            "p_com_w": powers.p_com_w,
            "buffer_bits": self.queue.backlog_bits,
            "buffer_capacity_bits": self.queue.buffer_capacity_bits,
            "delivered_bits": self.queue.delivered_bits,
            "dropped_blocks": float(self.queue.dropped_blocks),
            "generated_blocks": float(self.queue.generated_blocks),
        }
        return StepReport(
            t0,
            t_stop,
            state,
            powers,
            self.battery_j,
            link_state,
            deliveries,
            [(b.seq, b.dropped_s) for b in events.dropped],
            brownout,
            started,
        )

    def run(self) -> list[StepReport]:
        """Fly to the end (convenience for tests and offline use)."""
        reports = []
        while (report := self.step()) is not None:
            reports.append(report)
        return reports

    def _check_c8(self, capacity_bps: float, required_bps: float, slot: int) -> None:
        """C8 (D_c >= D_min) at one instant of a sweep; counted per step, so at least at the telemetry rate."""
        margin = capacity_bps - required_bps
        self.c8_samples += 1
        self.min_margin_bps = min(self.min_margin_bps, margin)
        self.min_margin_fraction = min(self.min_margin_fraction, margin / required_bps)
        if margin < 0.0:
            self.c8_violations += 1
            self.c8_slots_in_violation.add(slot + 1)

    # ------------------------------------------------------------------ faults and re-planning

    def set_link_outage(self, first_slot: int, num_slots: int) -> None:
        """Force the link capacity to 0 on plan slots first_slot .. first_slot + num_slots - 1 (1-based)."""
        total = self.schedule.num_slots
        if isinstance(first_slot, bool) or not isinstance(first_slot, int) or not 1 <= first_slot <= total:
            raise ValueError(f"link outage start_slot: must be an integer in [1, {total}], got {first_slot!r}")
        room = total - first_slot + 1
        if isinstance(num_slots, bool) or not isinstance(num_slots, int) or not 1 <= num_slots <= room:
            raise ValueError(
                f"link outage num_slots: must be an integer in [1, {room}] (plan has {total} slots), got {num_slots!r}"
            )
        self.link_outage_slots = (first_slot, first_slot + num_slots - 1)

    def _in_outage(self, kind: str, slot: int) -> bool:
        outage = self.link_outage_slots
        return kind == SWEEP and outage is not None and outage[0] <= slot + 1 <= outage[1]

    def move_base_station(self, position_m: tuple[float, float, float]) -> None:
        """The base station is at ``position_m`` from now on: link distances (and D_c) use it."""
        self.params = self.params.replace(link={"base_station_m": tuple(float(v) for v in position_m)})
        self.flight.params = self.params
        self.base_station_moves.append({"time_s": self.time_s, "position_m": list(self.params.link.base_station_m)})

    def committed_sweeps(self) -> int:
        """How many rings, from ring 1, the platform is committed to: those flown, the one in progress, and the
        next one during the transfer to it (the lead-in flies onto ring 1)."""
        phase = self.flight.phase_of_step(min(self.step_index, self.flight.end_step - 1))
        if phase.kind == SWEEP:
            return phase.index + 1
        if phase.kind == LEAD_IN:
            return 1
        return phase.index + 2  # transfer from sweep index to index + 1

    def adopt_plan(self, schedule: Schedule) -> dict[str, Any]:
        """Take a new plan from the first slot that starts at or after the current sim time (never mid-slot).

        If the new plan keeps the altitudes of every committed ring (``committed_sweeps``: flown, in progress,
        or being transferred to) it is adopted whole from that slot: powers, the remaining rings and the
        transfers to them, the flight re-derived (``kind`` "full"). The flown slots keep their rows. Otherwise
        the flown geometry cannot follow it and only its P_Com is taken (``kind`` "p_com_only"; the caller
        warns: C8 is not assured). The plans must have the same M, N and Delta (ValueError otherwise).
        Returns the adoption record (also kept in ``plan_adoptions``); ``version`` counts adoptions from 1.
        """
        old = self.schedule
        shape_old = (old.num_sweeps, old.slots_per_sweep, old.slot_duration_s)
        shape_new = (schedule.num_sweeps, schedule.slots_per_sweep, schedule.slot_duration_s)
        if shape_new != shape_old:
            raise ValueError(
                f"new plan has (M, N, Delta) = {shape_new}, the flown plan {shape_old}: "
                "its powers cannot be mapped onto the flown slots"
            )
        first = int(np.searchsorted(self.flight.slot_start_s, self.time_s - 1e-9 * max(self.time_s, 1.0)))
        if first >= old.num_slots:
            raise ValueError(f"new plan arrived at t = {self.time_s:.1f} s, after the last slot started")
        committed = self.committed_sweeps()
        ring_change_m = np.abs(schedule.sweep_altitudes_m - old.sweep_altitudes_m)
        geometry_m = float(
            np.max(
                np.abs(np.stack([schedule.x_m - old.x_m, schedule.y_m - old.y_m, schedule.z_m - old.z_m])[:, first:])
            )
        )
        full = bool(np.all(ring_change_m[:committed] <= COMMITTED_RING_TOL_M))
        if full:
            table = old.columns().copy()
            table[first:] = schedule.columns()[first:]
            merged = Schedule.from_columns(
                table, old.slots_per_sweep, old.num_sweeps, old.slot_duration_s, old.energy_initial_j
            )
            check_plan(self.params, merged)
            flight = FlightPlan(self.params, merged, self.config.step_s, self.config.transition_climb_power)
            done = self.step_index
            flown_bounds = self.flight.step_bounds_s[: done + 1]
            if not np.allclose(flight.step_bounds_s[: done + 1], flown_bounds, rtol=0.0, atol=1e-9):
                raise ValueError("new plan changes the steps already flown")  # committed rings kept: cannot happen
            self.schedule, self.flight = merged, flight
            self.raw_rate_bps = np.asarray(radar.raw_data_rate_bps(self.params.radar, flight.altitudes_m), dtype=float)
        else:
            p_com = old.p_com_w.copy()
            p_com[first:] = schedule.p_com_w[first:]
            self.schedule = self.flight.schedule = dataclasses.replace(old, p_com_w=p_com)
        record = {
            "version": len(self.plan_adoptions) + 1,
            "time_s": self.time_s,
            "first_slot": first + 1,
            "kind": "full" if full else "p_com_only",
            "committed_sweeps": committed,
            "committed_ring_change_max_m": float(np.max(ring_change_m[:committed])),
            "p_com_change_max_w": float(np.max(np.abs(schedule.p_com_w[first:] - old.p_com_w[first:]))),
            "geometry_difference_max_m": geometry_m,
        }
        self.plan_adoptions.append(record)
        return record

    # ------------------------------------------------------------------ internals

    def _schedule_sweep_blocks(self, m: int) -> None:
        flight = self.flight
        assert self.synthesizer is not None  # echo sweeps exist only with a synthesizer
        presum = int(
            self.synthesizer.presum_factor(
                float(flight.radii_m[m]), float(flight.altitudes_m[m]), flight.sweep_duration_s
            )
        )
        specs = plan_sweep_blocks(
            m,
            float(flight.sweep_start_s[m]),
            flight.sweep_duration_s,
            self.params.radar.prf_hz,
            presum,
            self.config.pulses_per_block,
            float(self.raw_rate_bps[m]),
            self._next_seq,
        )
        csar = self.sweep_sees_centre(m)
        passes = self.tile_passes(m)
        for key in [k for k in self._tile_chunks if k[0] != m]:
            del self._tile_chunks[key]  # the earlier sweeps' blocks are all synthesised by now
        for part in passes:
            self._tile_passes.setdefault((m, part.gate), []).append((part, self._runs(m, part.pulse_times_s)))
        specs = [
            dataclasses.replace(spec, csar=csar, tiles=_tiles_in_window(passes, spec.start_s, spec.end_s))
            for spec in specs
        ]
        for spec in specs:
            self.queue.schedule_block(spec.seq, spec.start_s, spec.end_s)
            self._specs[spec.seq] = spec
        self._next_seq += len(specs)

    def sweep_sees_centre(self, m: int) -> bool:
        """Whether sweep m's beam holds the CSAR scene centre (the map origin): ring 1 under C1, whose boresight
        meets the ground there; the CSAR gate is synthesised on that sweep only."""
        apc = self.flight.circle_positions_m(m, np.array([float(self.flight.sweep_start_s[m])]))
        return bool(coverage_model.in_beam(self.params.radar, apc, self.flight.boresight_aim_m(m, apc), np.zeros(3))[0])

    def tile_passes(self, m: int) -> list[TileGate]:
        """Every coverage tile's presummed pulses on sweep m (the flown ring): one TileGate per pass interval of
        ``ring_pass_intervals_s`` (a pass that wraps through the sweep start gives two), presum from
        ``tile_presum_factor`` over all its passes of the sweep (one presum per tile and sweep)."""
        if self.coverage is None:
            return []
        flight, radar_params = self.flight, self.params.radar
        radius, altitude = float(flight.radii_m[m]), float(flight.altitudes_m[m])
        start, duration = float(flight.sweep_start_s[m]), flight.sweep_duration_s
        out = []
        for tile in self.coverage.tiles:
            intervals = coverage_model.ring_pass_intervals_s(
                radar_params, radius, altitude, start, duration, tile.centre_m
            )
            if not intervals:
                continue
            samples = np.concatenate([np.linspace(a, b, 65) for a, b in intervals])
            apc, velocity, _ = flight.circle_state(m, samples)
            presum = tile_presum_factor(self.tile_synthesizers[tile.gate], apc, velocity, tile.centre_m)
            for a, b in intervals:
                times = tile_pass_times_s(a, b, start, radar_params.prf_hz, presum)
                if times.size:
                    out.append(TileGate(tile.gate, times, presum))
        return out

    def _synthesize(self, block: QueuedBlock) -> None:
        spec = self._specs[block.seq]
        slot = self.flight.slot_index(0.5 * (spec.start_s + spec.end_s), spec.sweep)
        power = float(self.schedule.p_rad_w[slot])
        assert self.synthesizer is not None  # echo blocks exist only with a synthesizer
        blocks = []
        if spec.csar:
            blocks.append(self._synthesize_gate(self.synthesizer, spec.sweep, spec.pulse_times_s, spec.presum, power))
        assert self.coverage is not None or not spec.tiles
        for part in spec.tiles:
            blocks.append(self._tile_records(spec.sweep, part))
        self._ready[block.seq] = blocks

    def _runs(self, m: int, times: NDArray) -> NDArray:
        """First pulse index of each synthesis run of a pass (a new run at every plan slot and after
        TILE_CHUNK_PULSES pulses), then the pass length."""
        slots = np.array([self.flight.slot_index(float(t), m) for t in times])
        starts = [0]
        for i in range(1, times.size):
            if slots[i] != slots[i - 1] or i - starts[-1] >= TILE_CHUNK_PULSES:
                starts.append(i)
        return np.array([*starts, times.size])

    def _tile_records(self, m: int, part: TileGate) -> EchoBlock:
        """A tile's pulses of one block, cut from runs of its pass synthesised at once (a block holds only a few
        tile pulses; a synthesis call per block would pay its overhead each time). A run lies in one plan slot
        and is synthesised at that slot's radar power when the first block that needs it completes."""
        pieces = []
        wanted = part.pulse_times_s
        for index, (whole, runs) in enumerate(self._tile_passes[(m, part.gate)]):
            times = whole.pulse_times_s
            lo = int(np.searchsorted(times, wanted[0]))
            if lo >= times.size or times[lo] > wanted[-1]:
                continue
            hi = int(np.searchsorted(times, wanted[-1])) + 1
            for run in range(
                int(np.searchsorted(runs, lo, side="right")) - 1, int(np.searchsorted(runs, hi - 1, side="right"))
            ):
                key = (m, part.gate, index, run)
                a, b = int(runs[run]), int(runs[run + 1])
                if key not in self._tile_chunks:
                    for old in [k for k in self._tile_chunks if k[:3] == key[:3] and k[3] < run]:
                        del self._tile_chunks[old]  # blocks come in time order: earlier runs are done
                    tile = self.coverage.tile_by_gate(part.gate)  # type: ignore[union-attr]
                    power = float(self.schedule.p_rad_w[self.flight.slot_index(float(times[a]), m)])
                    self._tile_chunks[key] = self._synthesize_gate(
                        self.tile_synthesizers[part.gate], m, times[a:b], whole.presum, power, tile
                    )
                pieces.append((self._tile_chunks[key], max(lo - a, 0), min(hi, b) - a))
        out = _join(pieces)
        if not np.array_equal(out.t_s, part.pulse_times_s):
            raise RuntimeError(f"tile gate {part.gate}: block pulses do not match the pass grid")  # cannot happen
        return out

    def _synthesize_gate(
        self, synthesizer: Synthesizer, m: int, t_s, presum: int, power_w: float, tile: Tile | None = None
    ) -> EchoBlock:
        """One gate's pulses, synthesised in the gate's frame (antenna and aim minus its reference point: the
        map origin for CSAR, the tile centre for a tile), returned with apc and aim in the map frame."""
        apc, velocity, acceleration = self.flight.circle_state(m, t_s)
        aim = self.flight.boresight_aim_m(m, apc)
        reference = np.zeros(3) if tile is None else np.asarray(tile.centre_m, dtype=float)
        out = synthesizer.synthesize(
            t_s,
            apc - reference,
            power_w,
            presum,
            velocity_mps=velocity,
            acceleration_mps2=acceleration,
            aim_m=aim - reference,
        )
        gate = coverage_model.CSAR_GATE if tile is None else tile.gate
        return dataclasses.replace(out, apc_m=apc, aim_m=aim, reference_m=reference.copy(), gate=gate)

    def _delivery(self, block: QueuedBlock) -> Delivery:
        spec = self._specs.pop(block.seq)
        self.max_latency_s = max(self.max_latency_s, block.delivered_s - block.end_s)
        blocks = self._ready.pop(block.seq)
        csar = blocks[0] if spec.csar else None
        return Delivery(
            block.seq, block.delivered_s, csar, spec.raw_bits_per_pulse, spec.sweep, blocks, spec.block_raw_bits
        )

    def _book(self, name: str, powers: StepPowers, dt: float, battery_change: float, curtailed: float) -> None:
        book = self.books[name]
        book["duration_s"] += dt
        book["propulsion_j"] += powers.p_mot_w * dt
        book["climb_j"] += powers.p_climb_w * dt
        book["radar_j"] += powers.p_rad_w * dt
        book["comm_j"] += powers.p_com_w * dt
        book["harvest_j"] += powers.p_har_w * dt
        book["battery_change_j"] += battery_change
        book["curtailed_j"] += curtailed

    def _record(
        self, t0: float, t1: float, powers: StepPowers, curtailed: float, capacity: float, required: float
    ) -> None:
        h = self.history
        assert h is not None  # called only when recording history
        for key, value in (
            ("t0_s", t0),
            ("t1_s", t1),
            ("p_mot_w", powers.p_mot_w),
            ("p_climb_w", powers.p_climb_w),
            ("p_rad_w", powers.p_rad_w),
            ("p_com_w", powers.p_com_w),
            ("p_har_w", powers.p_har_w),
            ("battery_j", self.battery_j),
            ("curtailed_j", curtailed),
            ("capacity_bps", capacity),
            ("required_bps", required),
            ("slot", powers.slot),
        ):
            h[key].append(value)

    def _brown_out(self, t_s: float, phase: str, powers: StepPowers) -> str:
        self.undelivered_blocks = len(self.queue.abandon())
        self.finished = True
        message = (
            f"brown-out at t = {t_s:.3f} s during {phase}: battery reached the reserve "
            f"{self.floor_j:.1f} J (draw {powers.draw_w:.1f} W > harvest {powers.p_har_w:.1f} W); "
            f"radar and downlink stopped, {self.undelivered_blocks} echo blocks lost on board"
        )
        self.brownout = {"time_s": t_s, "phase": phase, "message": message}
        return message

    # ------------------------------------------------------------------ results

    def transition_checks(self) -> list[dict[str, Any]]:
        """Speed of every ring transfer against V_max and the stall speed at both ends."""
        from haps_model.energy import stall_speed_mps

        p, out = self.params, []
        for m in range(self.schedule.num_sweeps - 1):
            _, _, duration, speed = self.flight.transition_geometry(m)
            z = self.flight.altitudes_m[m : m + 2]
            stall = float(np.max(stall_speed_mps(p.platform, p.atmosphere, z)))
            climb_j = climb_power_w(p.platform, max(float(z[1] - z[0]), 0.0) / duration) * duration
            out.append(
                {
                    "name": f"transition_{m + 1}_{m + 2}",
                    "speed_mps": speed,
                    "duration_s": duration,
                    "speed_max_mps": p.platform.speed_max_mps,
                    "stall_speed_mps": stall,
                    "ok": stall <= speed <= p.platform.speed_max_mps,
                    "climb_shaft_energy_j": climb_j,
                    "climb_energy_booked": self.config.transition_climb_power,
                }
            )
        return out

    def summary(self) -> dict[str, Any]:
        """Flown energies per phase, battery and link figures, brown-out (JSON-ready)."""

        def total(kind: str) -> dict[str, float]:
            names = [p.name for p in self.flight.phases if p.kind == kind]
            return {key: float(sum(self.books[n][key] for n in names)) for key in ENERGY_KEYS}

        e = self.params.energy
        plan_final = float(self.schedule.energy_j[-1])
        return {
            "time_s": self.time_s,
            "end_time_s": self.end_time_s,
            "finished": self.finished,
            "completed": self.finished and self.brownout is None,
            "brownout": self.brownout,
            "battery": {
                "initial_j": e.battery_initial_j,
                "final_j": self.battery_j,
                "min_j": self.battery_min_j,
                "capacity_j": e.battery_capacity_j,
                "final_ratio": self.battery_j / e.battery_capacity_j,
                "plan_final_j": plan_final,
            },
            "energy": {
                name: {k: float(v) for k, v in book.items()}
                for name, book in self.books.items()
                if not name.startswith(LEAD_IN)
            },
            "energy_totals": {"sweeps": total(SWEEP), "transitions": total(TRANSITION)},
            "transitions": self.transition_checks(),
            "link": {
                "min_margin_bps": self.min_margin_bps if math.isfinite(self.min_margin_bps) else None,
                "min_margin_fraction": self.min_margin_fraction if math.isfinite(self.min_margin_fraction) else None,
                "c8_samples": self.c8_samples,
                "c8_violations": self.c8_violations,
                "c8_slots_in_violation": sorted(self.c8_slots_in_violation),
                "delivered_bits": self.queue.delivered_bits,
                "dropped_bits": self.queue.dropped_bits,
                "dropped_blocks": self.queue.dropped_blocks,
                "generated_blocks": self.queue.generated_blocks,
                "delivered_blocks": self.queue.delivered_blocks,
                "undelivered_blocks": self.undelivered_blocks,
                "max_backlog_bits": self.queue.max_backlog_bits,
                "max_latency_s": self.max_latency_s,
                "buffer_capacity_bits": self.queue.buffer_capacity_bits,
            },
            "echo_sweeps": [m + 1 for m in self.echo_sweeps],
            "link_outage_slots": list(self.link_outage_slots) if self.link_outage_slots else None,
            "plan_adoptions": list(self.plan_adoptions),
            "base_station_moves": list(self.base_station_moves),
        }


def _tiles_in_window(passes: list[TileGate], start_s: float, end_s: float) -> tuple[TileGate, ...]:
    """The tile pulses of ``passes`` with start_s <= t < end_s, one TileGate per gate (a gate's passes joined)."""
    by_gate: dict[int, list[TileGate]] = {}
    for part in passes:
        inside = part.pulse_times_s[(part.pulse_times_s >= start_s) & (part.pulse_times_s < end_s)]
        if inside.size:
            by_gate.setdefault(part.gate, []).append(TileGate(part.gate, inside, part.presum))
    return tuple(
        TileGate(gate, np.concatenate([p.pulse_times_s for p in parts]), parts[0].presum)
        for gate, parts in sorted(by_gate.items())
    )


def _join(pieces: list[tuple[EchoBlock, int, int]]) -> EchoBlock:
    """The pulses [a, b) of each block, in order, as one block (same gate, presum and reference)."""
    first = pieces[0][0]
    cut = [(b, slice(lo, hi)) for b, lo, hi in pieces]
    aims = [b.aim_m[s] for b, s in cut if b.aim_m is not None]
    return dataclasses.replace(
        first,
        t_s=np.concatenate([b.t_s[s] for b, s in cut]),
        apc_m=np.concatenate([b.apc_m[s] for b, s in cut]),
        range_start_m=np.concatenate([b.range_start_m[s] for b, s in cut]),
        iq=np.concatenate([b.iq[s] for b, s in cut]),
        aim_m=np.concatenate(aims) if len(aims) == len(cut) else None,
    )
