"""Rate-limited downlink: a FIFO fluid queue drained at the link capacity, with a finite buffer.

ROS-free. Raw data enters the on-board buffer as a flow (D_min while the radar runs, as C8
assumes); echo blocks are time windows of that flow, so a block's volume is exactly the raw
data it stands for. The link drains the buffer first-in first-out at D_c. Within one call of
``advance`` both rates are constant, so every event instant is computed exactly:

* a block is *complete* at the end of its window and *delivered* when the cumulative delivered
  volume reaches the cumulative admitted volume at its end (delivery >= completion);
* when the buffer is full while a block is being recorded, that block is dropped: its part
  already in the buffer is discarded (it is the tail of the FIFO) and the rest of its window is
  lost, leaving a gap in the sequence numbers;
* a full buffer during flow that belongs to no block (sweeps without synthesised echoes) loses
  the excess inflow, counted in ``dropped_bits``.

Cumulative coordinates: ``admitted_bits`` A(t) (in minus purged) and ``delivered_bits`` D(t)
(what the link has carried); backlog = A - D in [0, capacity].
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

WAITING, RECORDING, QUEUED, DELIVERED, DROPPED = "waiting", "recording", "queued", "delivered", "dropped"


@dataclass
class QueuedBlock:
    """One echo block's window on the raw flow and its fate (times in s, volumes in bits)."""

    seq: int
    start_s: float
    end_s: float
    state: str = WAITING
    head_bits: float = math.nan  # A at the window start
    tail_bits: float = math.nan  # A at the window end (complete blocks)
    delivered_s: float = math.nan
    dropped_s: float = math.nan

    @property
    def volume_bits(self) -> float:
        return self.tail_bits - self.head_bits


@dataclass
class QueueEvents:
    """What happened during one ``advance``: blocks completed, delivered and dropped, in time order."""

    completed: list[QueuedBlock] = field(default_factory=list)
    delivered: list[QueuedBlock] = field(default_factory=list)
    dropped: list[QueuedBlock] = field(default_factory=list)


class DownlinkQueue:
    """FIFO fluid queue with a finite buffer; see the module docstring for the model."""

    def __init__(self, buffer_capacity_bits: float, start_time_s: float = 0.0, record_history: bool = False):
        if not (buffer_capacity_bits > 0 and math.isfinite(buffer_capacity_bits)):
            raise ValueError(
                f"platform_sim.buffer_capacity_bits: must be a positive number, got {buffer_capacity_bits!r}"
            )
        self.buffer_capacity_bits = float(buffer_capacity_bits)
        self.time_s = float(start_time_s)
        self.admitted_bits = 0.0
        self.delivered_bits = 0.0
        self.dropped_bits = 0.0
        self.generated_blocks = 0
        self.delivered_blocks = 0
        self.dropped_blocks = 0
        self.max_backlog_bits = 0.0
        self._upcoming: deque[QueuedBlock] = deque()
        self._recording: QueuedBlock | None = None
        self._queued: deque[QueuedBlock] = deque()
        # (t, D) breakpoints of the delivered-volume curve and (t0, t1, capacity) per advance.
        self.history: list[tuple[float, float]] | None = [(self.time_s, 0.0)] if record_history else None
        self.capacity_history: list[tuple[float, float, float]] | None = [] if record_history else None

    @property
    def backlog_bits(self) -> float:
        return max(self.admitted_bits - self.delivered_bits, 0.0)

    def schedule_block(self, seq: int, start_s: float, end_s: float) -> QueuedBlock:
        """Announce a block window (in time order, not overlapping, not in the past)."""
        last_end = (
            self._upcoming[-1].end_s if self._upcoming else (self._recording.end_s if self._recording else self.time_s)
        )
        if not end_s > start_s:
            raise ValueError(f"block {seq}: window end {end_s!r} s is not after its start {start_s!r} s")
        if start_s < max(last_end, self.time_s) - 1e-9:
            raise ValueError(
                f"block {seq}: window start {start_s!r} s overlaps the previous window or the past "
                f"(queue time {self.time_s!r} s, previous end {last_end!r} s)"
            )
        block = QueuedBlock(seq, float(start_s), float(end_s))
        self._upcoming.append(block)
        return block

    def abandon(self) -> list[QueuedBlock]:
        """Stop the queue (brown-out or end): recorded blocks not yet delivered are lost; returns them.

        Windows not yet started are simply cancelled (nothing was recorded for them).
        """
        lost = list(self._queued)
        if self._recording is not None and self._recording.state == RECORDING:
            lost.append(self._recording)
        self._queued.clear()
        self._upcoming.clear()
        self._recording = None
        return lost

    def advance(self, until_s: float, inflow_bps: float, capacity_bps: float) -> QueueEvents:
        """Run the queue to ``until_s`` with constant inflow and capacity (bit/s)."""
        for name, value in (("inflow_bps", inflow_bps), ("capacity_bps", capacity_bps)):
            if not (value >= 0 and math.isfinite(value)):
                raise ValueError(f"downlink {name}: must be a finite non-negative rate, got {value!r}")
        if until_s < self.time_s:
            raise ValueError(f"downlink advance to {until_s!r} s is before the queue time {self.time_s!r} s")
        if self.capacity_history is not None and until_s > self.time_s:
            self.capacity_history.append((self.time_s, until_s, float(capacity_bps)))
        events = QueueEvents()
        while True:
            self._start_due_block()
            boundary = until_s
            if self._recording is not None:
                boundary = min(boundary, self._recording.end_s)
            elif self._upcoming:
                boundary = min(boundary, self._upcoming[0].start_s)
            self._flow(boundary, inflow_bps, capacity_bps, events)
            if self._recording is not None and self.time_s >= self._recording.end_s:
                self._close_block(events)
            if self.time_s >= until_s:
                self._start_due_block()
                return events

    # ------------------------------------------------------------------ internals

    def _tolerance(self) -> float:
        return 1e-12 * max(self.admitted_bits, self.buffer_capacity_bits) + 1e-6

    def _start_due_block(self) -> None:
        if self._recording is None and self._upcoming and self._upcoming[0].start_s <= self.time_s:
            block = self._upcoming.popleft()
            block.state, block.head_bits = RECORDING, self.admitted_bits
            self._recording = block

    def _close_block(self, events: QueueEvents) -> None:
        block, self._recording = self._recording, None
        assert block is not None  # called while a block is recording
        self.generated_blocks += 1
        if block.state == RECORDING:
            block.state, block.tail_bits = QUEUED, self.admitted_bits
            self._queued.append(block)
            events.completed.append(block)
            self._deliver(self.time_s, self.time_s, self.delivered_bits, 0.0, events)

    def _drop_recording(self, events: QueueEvents) -> None:
        block = self._recording
        assert block is not None  # called while a block is recording
        purge = min(self.admitted_bits - block.head_bits, self.backlog_bits)
        self.admitted_bits -= purge
        self.dropped_bits += purge
        block.state, block.dropped_s = DROPPED, self.time_s
        self.dropped_blocks += 1
        events.dropped.append(block)

    def _flow(self, until_s: float, inflow_bps: float, capacity_bps: float, events: QueueEvents) -> None:
        """Constant rates up to ``until_s``, split where the buffer fills or empties."""
        cap, c = self.buffer_capacity_bits, capacity_bps
        while self.time_s < until_s:
            t0, d0, remaining = self.time_s, self.delivered_bits, until_s - self.time_s
            discarding = self._recording is not None and self._recording.state == DROPPED
            a = 0.0 if discarding else inflow_bps
            q, tol = self.backlog_bits, self._tolerance()
            if a > c and cap - q <= tol:  # full and filling
                if self._recording is not None and self._recording.state == RECORDING:
                    self._drop_recording(events)
                    continue
                dt, rate_out = remaining, c
                self.dropped_bits += (a - c) * dt
                self.delivered_bits += c * dt
                self.admitted_bits = self.delivered_bits + cap
            elif a > c:
                dt = min(remaining, (cap - q) / (a - c))
                rate_out = c
                self.delivered_bits += c * dt
                self.admitted_bits = (self.delivered_bits + cap) if dt < remaining else self.admitted_bits + a * dt
            elif q > tol:  # draining (or holding when a == c)
                dt = min(remaining, q / (c - a)) if a < c else remaining
                rate_out = c
                self.admitted_bits += a * dt
                self.delivered_bits = self.admitted_bits if dt < remaining else self.delivered_bits + c * dt
            else:  # empty: the link streams the inflow as it comes
                dt, rate_out = remaining, a
                self.admitted_bits += a * dt
                self.delivered_bits = self.admitted_bits
            self.time_s = until_s if dt >= remaining else t0 + dt
            if discarding:
                self.dropped_bits += inflow_bps * dt  # the rest of a dropped block's window is lost
            self.max_backlog_bits = max(self.max_backlog_bits, self.backlog_bits)
            if self.history is not None:
                self.history.append((self.time_s, self.delivered_bits))
            self._deliver(t0, self.time_s, d0, rate_out, events)

    def _deliver(self, t0: float, t1: float, d0: float, rate_bps: float, events: QueueEvents) -> None:
        """Deliver queued blocks whose tail the delivered volume passed during [t0, t1]."""
        tol = self._tolerance()
        while self._queued and self._queued[0].tail_bits <= self.delivered_bits + tol:
            block = self._queued.popleft()
            when = t0 + (block.tail_bits - d0) / rate_bps if rate_bps > 0 else t0
            block.delivered_s = min(max(when, t0, block.end_s), max(t1, block.end_s))
            block.state = DELIVERED
            self.delivered_blocks += 1
            events.delivered.append(block)
