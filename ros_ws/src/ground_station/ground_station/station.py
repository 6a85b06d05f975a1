"""The ground station without ROS: C8 monitor + image former + outputs, fed message by message.

The node (ground_station_node) and the offline MCAP reprocessing (offline) both drive this class, so the
same code forms the image live and from a recording.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from haps_model.params import ModelParams
from haps_model.schedule import Schedule
from haps_model.transitions import slot_start_times_s
from haps_sim.echo import EchoBlock, Scene
from numpy.typing import NDArray

from . import quality
from .c8_monitor import C8Monitor, C8Status
from .config import GroundStationConfig
from .imaging import ImageFormer, SubapertureResult

_log = logging.getLogger(__name__)


@dataclass
class StationResult:
    """What ``finalize`` returns: images, quality metrics and the C8 summary."""

    combined_image: NDArray  # (n, n) float magnitude on the map grid
    last_subaperture_image: NDArray | None  # (n, n) complex
    quality: dict[str, Any]
    c8: dict[str, Any]
    rejected_blocks: int
    rejections: list[str] = field(default_factory=list)
    outputs: dict[str, str] = field(default_factory=dict)


class GroundStation:
    def __init__(self, params: ModelParams, scene: Scene, config: GroundStationConfig):
        self.params = params
        self.scene = scene
        self.config = config
        self.monitor = C8Monitor(
            params.radar, params.mission.slot_duration_s, config.warn_fraction, config.backlog_growth_slots
        )
        self.former = ImageFormer(params.radar, scene, config.imaging)
        self.sweep_window_s: tuple[float, float] | None = None
        self.rejected = 0
        self.rejections: list[str] = []
        self.outside_sweep_pulses = 0
        self.sweep_complete = False
        self._result: StationResult | None = None

    # ------------------------------------------------------------------ plan
    def set_plan(self, schedule: Schedule) -> None:
        """Slot altitudes for C8 and the time window of the CSAR sweep to image."""
        self.monitor.set_plan_altitudes(schedule.z_m)
        sweep = self.config.csar_sweep
        if sweep > schedule.num_sweeps:
            raise ValueError(f"ground_station.csar_sweep: {sweep} exceeds the plan's {schedule.num_sweeps} sweeps")
        starts = slot_start_times_s(self.params, schedule)
        first = starts[(sweep - 1) * schedule.slots_per_sweep]
        self.sweep_window_s = (float(first), float(first + schedule.slots_per_sweep * schedule.slot_duration_s))

    # -------------------------------------------------------------- messages
    def reject(self, reason: str) -> None:
        self.rejected += 1
        self.rejections.append(reason)
        _log.error("rejected /downlink/echo block: %s", reason)

    def on_link_state(self, values: dict[str, float], stamp_s: float) -> C8Status:
        return self.monitor.on_link_state(values, stamp_s)

    def on_block(
        self, block: EchoBlock, block_seq: int, raw_bits_per_pulse: float, stamp_s: float
    ) -> list[SubapertureResult]:
        """Account the block on the link, image it if it belongs to the CSAR sweep."""
        self.monitor.on_block(block_seq, raw_bits_per_pulse * block.num_pulses, stamp_s)
        if self._result is not None:
            return []
        if self.sweep_window_s is not None:
            lo, hi = self.sweep_window_s
            inside = (block.t_s >= lo) & (block.t_s < hi)
            self.outside_sweep_pulses += int(np.count_nonzero(~inside))
            if block.t_s[0] >= hi:
                self.sweep_complete = True
            if not inside.any():
                return []
            if not inside.all():
                block = EchoBlock(
                    block.t_s[inside],
                    block.apc_m[inside],
                    block.range_start_m[inside],
                    block.sample_rate_hz,
                    block.presum,
                    block.iq[inside],
                )
        try:
            return self.former.ingest(block)
        except ValueError as exc:
            self.reject(str(exc))
            return []

    # -------------------------------------------------------------- finalize
    def finalize(self) -> StationResult:
        """Form what is left, combine, measure, write outputs (once; later calls return the same result)."""
        if self._result is not None:
            return self._result
        self.former.flush()
        report = self.former.report()
        report["rejected_blocks"] = self.rejected
        report["pulses_outside_csar_sweep"] = self.outside_sweep_pulses
        last = self.former.last_image
        self._result = StationResult(
            combined_image=self.former.combined_magnitude(),
            last_subaperture_image=None if last is None else last.image,
            quality=report,
            c8=self.monitor.summary(),
            rejected_blocks=self.rejected,
            rejections=list(self.rejections),
        )
        if self.config.output_dir:
            self._result.outputs = self.write_outputs(Path(self.config.output_dir))
        return self._result

    def write_outputs(self, directory: Path) -> dict[str, str]:
        directory.mkdir(parents=True, exist_ok=True)
        result = self._result
        grid = self.former.grid
        paths = {"quality_json": str(directory / "quality.json")}
        quality.write_json(
            paths["quality_json"],
            {
                "imaging": result.quality,
                "c8": result.c8,
                "rejected_blocks": result.rejected_blocks,
                "rejections": result.rejections,
            },
        )
        if self.former.results:
            paths["final_image_png"] = str(directory / "final_image.png")
            quality.write_png(
                paths["final_image_png"],
                result.combined_image,
                grid,
                self.scene.positions_m,
                f"CSAR non-coherent combination of {len(self.former.results)} sub-apertures",
            )
            last = self.former.last_image
            paths["subaperture_png"] = str(directory / "subaperture.png")
            quality.write_png(
                paths["subaperture_png"],
                last.image,
                grid,
                self.scene.positions_m,
                f"sub-aperture {last.index} (azimuth {math.degrees(last.centre_azimuth_rad):.0f} deg, PFA)",
            )
        return paths
