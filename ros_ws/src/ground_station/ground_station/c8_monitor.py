"""Real-time check of the link constraint C8 (D_c > D_min), slot by slot (ROS-free).

Inputs: the plan (slot altitudes -> required rate D_min from haps_model.radar.raw_data_rate_bps), the link
telemetry of ``/downlink/state`` (model capacity D_c, backlog, cumulative delivered bits and drop counts)
and the received echo blocks (raw_bits they stand for, block_seq for gaps). Levels, per slot:

* ERROR: D_c < D_min, or blocks lost (a block_seq gap or a rise of the on-board drop count);
* WARN: 0 <= (D_c - D_min) / D_min < warn_fraction, or the backlog has grown for ``backlog_growth_slots``
  consecutive telemetry samples, or a block arrived out of order;
* OK otherwise.
Each status is DiagnosticArray-ready (name, level, message, key/value strings).

Per sweep (``set_sweep_windows``), C8 is also checked on the streamed echo data alone. With D_c >= D_min the
on-board buffer stays empty and a block is delivered in the step its raw window ends, so at every delivery the
raw volume D_min has generated since the sweep's start exceeds what has arrived by less than one block plus one
telemetry period of D_min; a backlog (D_c < D_min for a while) makes that shortfall grow past the bound. The
sweep holds when no shortfall exceeds it, the blocks delivered by the window's end plus one telemetry period
carry the plan's D_min volume less at most one block (the raw pulses after the last whole presummed pulse
travel in none), and no block near the sweep is missing in sequence. A sweep on which the simulator generated
no block (``platform_sim.echo_sweeps``) is reported as not checked. Resolution: one block (about 5 s of data).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from haps_model import radar as radar_model
from haps_model import schema
from haps_model.params import RadarParams
from numpy.typing import ArrayLike

OK, WARN, ERROR = 0, 1, 2  # diagnostic_msgs/DiagnosticStatus levels
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}


@dataclass
class C8Status:
    name: str
    level: int
    message: str
    slot: int
    values: dict[str, str] = field(default_factory=dict)


class C8Monitor:
    """Slot-by-slot C8 margins, backlog trend and block gaps; see the module docstring."""

    NAME = "ground_station: C8 downlink rate"

    def __init__(
        self, radar: RadarParams, slot_duration_s: float, warn_fraction: float = 0.1, backlog_growth_slots: int = 3
    ):
        schema.validate(
            {
                "ground_station.warn_fraction": warn_fraction,
                "ground_station.backlog_growth_slots": backlog_growth_slots,
            },
            "ground_station",
            partial=True,
        )
        self.radar = radar
        self.slot_duration_s = float(slot_duration_s)
        self.warn_fraction = float(warn_fraction)
        self.backlog_growth_slots = int(backlog_growth_slots)
        self.required_by_slot: np.ndarray | None = None
        self._last_seq: int | None = None
        self._last_backlog: float | None = None
        self._growth = 0
        self._last_dropped = 0.0
        self._pending_gap = 0
        self._pending_disorder = 0
        self._received_bits_by_slot: dict[int, float] = {}
        self._current_slot = 0
        self.status = C8Status(self.NAME, OK, "no link telemetry yet", 0)
        # run summary
        self.min_margin_bps = math.inf
        self.min_margin_fraction = math.inf
        self.violations = 0
        self.slots_in_violation: set[int] = set()
        self.slots_in_warning: set[int] = set()
        self.gaps = 0
        self.gap_events = 0
        # Sequence numbers count the mission's blocks from 0, so a station started (or restarted) late knows
        # what it missed before its first block: spans are inclusive (first, last) block_seq never received.
        self.first_block_seq: int | None = None
        self.missing_spans: list[tuple[int, int]] = []
        self.first_telemetry_stamp_s: float | None = None
        self.out_of_order = 0
        self.blocks_received = 0
        self.bits_received = 0.0
        self.telemetry_samples = 0
        self.dropped_blocks = 0
        # per sweep, the streamed-data check (set_sweep_windows)
        self.sweep_windows_s: list[tuple[float, float]] = []
        self.slots_per_sweep = 0
        self._blocks: list[tuple[int, float, float, float]] = []  # (seq, raw bits, stamp, latency or nan)
        self._last_stamp_s: float | None = None
        self.max_telemetry_interval_s = 0.0
        self.stream_complete = False  # every block of the mission is in (mark_complete)
        self._generated: list[tuple[float, float]] = []  # (stamp, generated_blocks) of the telemetry

    def set_plan_altitudes(self, slot_altitudes_m: ArrayLike) -> None:
        """Per-slot altitudes z(n), n = 1..MN (from /plan/schedule): D_min(n) of eq. (17)."""
        z = np.asarray(slot_altitudes_m, dtype=float)
        if z.ndim != 1 or z.size == 0 or not np.all(np.isfinite(z)):
            raise ValueError(f"plan altitudes must be a finite 1-D array, got shape {z.shape}")
        self.required_by_slot = radar_model.raw_data_rate_bps(self.radar, z)

    def set_sweep_windows(self, windows_s: list[tuple[float, float]], slots_per_sweep: int) -> None:
        """Sim-time window [start, end) of every sweep (the plan's slots): the streamed per-sweep check."""
        if slots_per_sweep < 1 or any(not (math.isfinite(a) and math.isfinite(b) and b > a) for a, b in windows_s):
            raise ValueError(f"sweep windows {windows_s!r} / slots per sweep {slots_per_sweep!r} are not valid")
        self.sweep_windows_s = [(float(a), float(b)) for a, b in windows_s]
        self.slots_per_sweep = int(slots_per_sweep)

    @property
    def last_seq(self) -> int | None:
        """Sequence number of the newest echo block accounted (None before the first)."""
        return self._last_seq

    def on_block(self, block_seq: int, raw_bits: float, stamp_s: float, window_end_s: float | None = None) -> None:
        """A received echo block: delivered volume and sequence gaps (gaps raise ERROR at the next status);
        ``window_end_s``, when the message states it, gives the block's latency (stamp - end of its raw window)."""
        latency = math.nan if window_end_s is None else float(stamp_s) - float(window_end_s)
        self._blocks.append((int(block_seq), float(raw_bits), float(stamp_s), latency))
        self.blocks_received += 1
        self.bits_received += raw_bits
        slot = self._current_slot
        self._received_bits_by_slot[slot] = self._received_bits_by_slot.get(slot, 0.0) + raw_bits
        if self._last_seq is None:
            self.first_block_seq = block_seq
            if block_seq > 0:
                self._note_gap(0, block_seq - 1)
        elif block_seq > self._last_seq + 1:
            self._note_gap(self._last_seq + 1, block_seq - 1)
        elif block_seq <= self._last_seq:
            self.out_of_order += 1
            self._pending_disorder += 1
        if self._last_seq is None or block_seq > self._last_seq:
            self._last_seq = block_seq

    def _note_gap(self, first: int, last: int) -> None:
        self.missing_spans.append((first, last))
        self.gaps += last - first + 1
        self.gap_events += 1
        self._pending_gap += last - first + 1

    def on_link_state(self, values: Mapping[str, float], stamp_s: float) -> C8Status:
        """One /downlink/state sample -> the current status (also kept in ``self.status``)."""
        self.telemetry_samples += 1
        if self._last_stamp_s is not None:
            self.max_telemetry_interval_s = max(self.max_telemetry_interval_s, float(stamp_s) - self._last_stamp_s)
        self._last_stamp_s = float(stamp_s)
        if "generated_blocks" in values:
            self._generated.append((float(stamp_s), float(values["generated_blocks"])))
        if self.first_telemetry_stamp_s is None:
            self.first_telemetry_stamp_s = float(stamp_s)
        slot = int(round(values["slot"]))
        self._current_slot = slot
        capacity = float(values["capacity_bps"])
        required, source = self._required(slot, values)
        margin = capacity - required
        fraction = margin / required if required > 0 else math.inf
        self.min_margin_bps = min(self.min_margin_bps, margin)
        self.min_margin_fraction = min(self.min_margin_fraction, fraction)
        backlog = values.get("buffer_bits")
        if backlog is not None:
            self._growth = self._growth + 1 if (self._last_backlog is not None and backlog > self._last_backlog) else 0
            self._last_backlog = backlog
        dropped = values.get("dropped_blocks", self._last_dropped)
        new_drops = max(0.0, dropped - self._last_dropped)
        self._last_dropped = dropped
        self.dropped_blocks = int(dropped)
        level, reasons = OK, []
        if capacity < required:
            level = ERROR
            reasons.append(f"C8 violated: D_c {capacity:.4g} < D_min {required:.4g} bit/s")
            self.violations += 1
            self.slots_in_violation.add(slot)
        if self._pending_gap or new_drops:
            level = ERROR
            reasons.append(f"{self._pending_gap} block(s) missing in sequence, {int(new_drops)} dropped on board")
        if level < ERROR:
            if fraction < self.warn_fraction:
                level = WARN
                reasons.append(f"margin {100 * fraction:.2f} % below {100 * self.warn_fraction:.0f} %")
            if self._growth >= self.backlog_growth_slots:
                level = WARN
                reasons.append(f"backlog growing for {self._growth} samples")
            if self._pending_disorder:
                level = WARN
                reasons.append(f"{self._pending_disorder} block(s) out of order")
        if level == WARN:
            self.slots_in_warning.add(slot)
        delivered = self._received_bits_by_slot.get(slot, 0.0) / self.slot_duration_s
        self.status = C8Status(
            self.NAME,
            level,
            "; ".join(reasons) or f"C8 holds, margin {100 * fraction:.2f} %",
            slot,
            {
                "slot": str(slot),
                "capacity_bps": f"{capacity:.12g}",
                "required_bps": f"{required:.12g}",
                "required_source": source,
                "margin_bps": f"{margin:.12g}",
                "margin_fraction": f"{fraction:.12g}",
                "delivered_rate_bps": f"{delivered:.12g}",
                "backlog_bits": f"{backlog if backlog is not None else float('nan'):.12g}",
                "missing_blocks_total": str(self.gaps),
                "dropped_blocks_total": str(self.dropped_blocks),
                "violations_total": str(self.violations),
                "stamp_s": f"{stamp_s:.3f}",
            },
        )
        self._pending_gap = 0
        self._pending_disorder = 0
        return self.status

    def _required(self, slot: int, values: Mapping[str, float]) -> tuple[float, str]:
        if self.required_by_slot is not None and 1 <= slot <= self.required_by_slot.size:
            return float(self.required_by_slot[slot - 1]), "plan"
        if "required_bps" in values:
            return float(values["required_bps"]), "telemetry"
        raise ValueError(f"/downlink/state slot {slot}: no plan altitude and no required_bps to compare D_c with")

    def sweeps_over(self) -> int:
        """How many sweeps, from the first, are over (what ``sweep_reports`` would report; cheap)."""
        if self.required_by_slot is None or not self.sweep_windows_s or self._last_stamp_s is None:
            return 0
        if self.stream_complete:
            return len(self.sweep_windows_s)
        tolerance = self.max_telemetry_interval_s
        return sum(1 for _, end in self.sweep_windows_s if tolerance > 0.0 and self._last_stamp_s >= end + tolerance)

    def sweep_reports(self) -> list[dict]:
        """The streamed-data C8 check of every sweep that is over (telemetry a period past its end, or
        ``mark_complete``); see the module docstring. Empty before ``set_sweep_windows``."""
        reports: list[dict] = []
        if self.required_by_slot is None or not self.sweep_windows_s or self._last_stamp_s is None:
            return reports
        tolerance = self.max_telemetry_interval_s
        for m, (start, end) in enumerate(self.sweep_windows_s):
            # over once the telemetry is a period past its end (a block completed at the end is delivered in the
            # step that ends it, but its message may arrive after that step's telemetry), or the stream complete
            if not self.stream_complete and not (tolerance > 0.0 and self._last_stamp_s >= end + tolerance):
                break
            reports.append(self._sweep_report(m, start, end, tolerance))
        return reports

    def _sweep_report(self, m: int, start: float, end: float, tolerance: float) -> dict:
        assert self.required_by_slot is not None
        rates = self.required_by_slot[m * self.slots_per_sweep : (m + 1) * self.slots_per_sweep]
        required_bits = float(np.sum(rates)) * self.slot_duration_s
        mine = sorted((b for b in self._blocks if start <= b[2] <= end + tolerance), key=lambda b: b[2])
        generated = self._generated_between(start, end + tolerance)
        first_slot, last_slot = m * self.slots_per_sweep + 1, (m + 1) * self.slots_per_sweep
        report: dict = {
            "sweep": m + 1,
            "window_s": [start, end],
            "blocks": len(mine),
            "blocks_generated": generated,
            "telemetry_slots_in_violation": sorted(s for s in self.slots_in_violation if first_slot <= s <= last_slot),
        }
        if generated == 0 and not mine:  # no echo stream on this sweep (platform_sim.echo_sweeps)
            return report | {"streamed_c8_holds": None, "why": "no echo block generated on this sweep"}
        stamps = np.array([b[2] for b in mine])
        delivered = np.cumsum([b[1] for b in mine])
        # the raw volume D_min generated from the sweep's start to each delivery, against what had arrived by then:
        # with D_c >= D_min a block is delivered in the step its window ends, so the shortfall stays below one
        # block plus one telemetry period of D_min; a backlog (D_c < D_min for a while) makes it grow
        elapsed = np.clip(stamps[:, None] - start - self.slot_duration_s * np.arange(rates.size)[None, :], 0.0, None)
        owed = np.minimum(elapsed, self.slot_duration_s) @ rates
        largest = max((b[1] for b in mine), default=0.0)
        shortfall_bound = largest + float(np.max(rates)) * tolerance
        shortfall = float(np.max(owed - delivered)) if mine else required_bits
        received = float(delivered[-1]) if mine else 0.0
        missing = self._missing_near(start, end + tolerance)
        latencies = [b[3] for b in mine if math.isfinite(b[3])]
        holds = bool(mine) and missing == 0 and shortfall <= shortfall_bound and received >= required_bits - largest
        return report | {
            "missing_blocks": missing,
            "raw_bits_received": received,
            "raw_bits_required": required_bits,
            "received_fraction": received / required_bits if required_bits > 0 else None,
            "largest_block_bits": largest,
            "max_shortfall_bits": shortfall,
            "shortfall_bound_bits": shortfall_bound,
            "max_latency_s": max(latencies) if latencies else None,  # from the last pulse: up to a block early
            "streamed_c8_holds": holds,
        }

    def _generated_between(self, start: float, end: float) -> int | None:
        """Blocks the simulator generated between the telemetry samples at start and end (None: not reported)."""
        inside = [g for t, g in self._generated if start - 1e-9 <= t <= end + 1e-9]
        before = [g for t, g in self._generated if t < start - 1e-9]
        if not inside:
            return None
        return int(round(max(inside) - (before[-1] if before else min(inside))))

    def _missing_near(self, start: float, end: float) -> int:
        """Blocks never received whose neighbours in sequence (the received blocks just before and after the gap)
        include one delivered within [start, end]: a block lost at the sweep's start or end counts too."""
        ordered = sorted(self._blocks, key=lambda b: b[0])
        count = 0
        for before, after in zip(ordered, ordered[1:]):
            if after[0] > before[0] + 1 and (start <= before[2] <= end or start <= after[2] <= end):
                count += after[0] - before[0] - 1
        return count

    def mark_complete(self) -> None:
        """Every block of the mission has arrived (the station saw the mission's last one): the last sweep,
        which no later telemetry follows, can be reported."""
        self.stream_complete = True

    def sweep_status(self, report: Mapping) -> C8Status:
        """One sweep's streamed check as a diagnostic status (name ``... sweep m``)."""
        values = {k: f"{v:.12g}" if isinstance(v, float) else str(v) for k, v in report.items()}
        name = f"{self.NAME} sweep {report['sweep']}"
        if report["streamed_c8_holds"] is None:
            return C8Status(name, OK, f"sweep {report['sweep']}: not checked, {report['why']}", 0, values)
        holds = report["streamed_c8_holds"] and not report["telemetry_slots_in_violation"]
        message = (
            f"sweep {report['sweep']}: streamed {100 * (report['received_fraction'] or 0):.3f} % of D_min's volume, "
            f"{report['missing_blocks']} missing, largest shortfall {report['max_shortfall_bits']:.4g} bit "
            f"(bound {report['shortfall_bound_bits']:.4g})"
        )
        return C8Status(name, OK if holds else ERROR, message, 0, values)

    def summary(self) -> dict:
        return {
            "per_sweep": self.sweep_reports(),
            "min_margin_bps": None if math.isinf(self.min_margin_bps) else self.min_margin_bps,
            "min_margin_fraction": None if math.isinf(self.min_margin_fraction) else self.min_margin_fraction,
            "violations": self.violations,
            "slots_in_violation": sorted(self.slots_in_violation),
            "slots_in_warning": sorted(self.slots_in_warning),
            "missing_blocks": self.gaps,
            "gap_events": self.gap_events,
            "first_block_seq": self.first_block_seq,
            "missing_spans": [list(span) for span in self.missing_spans],
            "first_telemetry_stamp_s": self.first_telemetry_stamp_s,
            "out_of_order_blocks": self.out_of_order,
            "dropped_blocks_on_board": self.dropped_blocks,
            "blocks_received": self.blocks_received,
            "raw_bits_received": self.bits_received,
            "telemetry_samples": self.telemetry_samples,
            "last_level": LEVEL_NAMES[self.status.level],
        }
