"""The ground station without ROS: C8 monitor + image former + outputs, fed message by message.

The node (ground_station_node) and the offline MCAP reprocessing (offline) both drive this class, so the
same code forms the image live and from a recording. An echo block is handled in two parts:
``account_block`` (link accounting for C8: cheap, for the thread that receives the messages) and
``image_block`` (range compression and PFA: seconds per sub-aperture, for a worker thread); ``on_block``
does both in sequence. Imaging and ``finalize`` are serialised by one lock, the C8 monitor and the
rejection counts each by their own, so the two threads may share one station (and either may finalize).
The station does not log: it counts rejections and keeps their reasons (``rejected``, ``rejections``);
the caller logs them its own way. The coherent full-circle image (coherent.py) is formed in the imaging
call, or, after ``start_coherent_worker``, on a thread of its own (``finalize`` waits for it). With
``output_dir`` set, every sub-aperture's complex images are written as they are formed and the coherent
image at ``finalize`` (products.py: .npy + JSON sidecar).
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from haps_model.echo_block import EchoBlock
from haps_model.jsonio import write_json
from haps_model.params import ModelParams
from haps_model.scene import Scene
from haps_model.schedule import Schedule
from haps_model.transitions import slot_start_times_s
from numpy.typing import NDArray

from . import coherent, quality
from .c8_monitor import C8Monitor, C8Status
from .coherent import SectorImage
from .config import GroundStationConfig
from .imaging import ImageFormer, SubapertureResult
from .products import write_complex

#: the station's products in output_dir (the keys of StationResult.outputs); quality.json is written last, so
#: once it exists the others are complete (the process runner waits for it)
OUTPUT_FILES = {
    "quality_json": "quality.json",
    "final_image_png": "final_image.png",
    "subaperture_png": "subaperture.png",
    "subapertures_json": "subapertures.json",
    "coherent_npy": "coherent_image.npy",
    "coherent_json": "coherent_image.json",
    "coherent_png": "coherent_image.png",
    "coherent_chips_png": "coherent_chips.png",
}

MAP_CONVENTION = (
    "rows north to south (row 0 = north edge), columns west to east, centred on the map origin: "
    "east = (col - (n - 1) / 2) d, north = ((n - 1) / 2 - row) d"
)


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
    ctssar: dict[str, Any] | None = None  # ring_station.RingStation's report (ring tiles, flown coverage)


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
        # echo blocks generated minus dropped on board by the first telemetry at or after the sweep's end
        self.blocks_expected_by_sweep_end: int | None = None
        self._result: StationResult | None = None
        self._outputs_written = False  # output_dir's products (finalize)
        self._imaging_lock = threading.Lock()  # image_block vs finalize (worker vs executor thread)
        self._reject_lock = threading.Lock()  # reject is called from both threads
        self._monitor_lock = threading.Lock()  # account_block / on_link_state vs the summary in finalize
        self.subaperture_files: list[dict[str, Any]] = []  # complex products written so far (output_dir)
        self.sector_files: dict[int, str] = {}
        self.coherent_errors: list[str] = []
        self._coherent_pool: ThreadPoolExecutor | None = None
        self._coherent_jobs: list[Future] = []
        self._on_sectors: Callable[[list[SectorImage]], None] | None = None

    # -------------------------------------------------------------- coherent
    def start_coherent_worker(self, on_sectors: Callable[[list[SectorImage]], None] | None = None) -> None:
        """Form the coherent image on a thread of its own: ``image_block`` then returns without waiting for
        it (the flow acknowledgement follows the sub-apertures only); ``on_sectors`` is called from that
        thread after each addition (the node publishes the coherent image). ``finalize`` waits for it."""
        coherent = self.former.coherent
        if coherent is None or self._coherent_pool is not None:
            return
        coherent.deferred = True
        self._on_sectors = on_sectors
        self._coherent_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ground-station-coherent")

    def _coherent_step(self) -> None:
        coherent = self.former.coherent
        assert coherent is not None  # only scheduled with the coherent image on
        try:
            while coherent.pending:  # one image per sub-aperture for the viewer
                sector = coherent.process_next()
                if sector is None:  # it failed: coherent.errors says why
                    continue
                self._save_sectors([sector])
                if self._on_sectors is not None:
                    self._on_sectors([sector])
        except Exception as exc:  # noqa: BLE001 - the coherent image must not stop the station; say why
            self.coherent_errors.append(f"{type(exc).__name__}: {exc}")

    def _schedule_coherent(self, results: list[SubapertureResult]) -> None:
        if self._coherent_pool is not None and results:
            self._coherent_jobs.append(self._coherent_pool.submit(self._coherent_step))
        elif results:
            self._save_sectors([r.sector for r in results if r.sector is not None])

    def wait_coherent(self) -> None:
        """Until the coherent thread has added every sub-aperture formed so far."""
        jobs, self._coherent_jobs = self._coherent_jobs, []
        for job in jobs:
            job.result()

    def close(self) -> None:
        """Stop the coherent thread (after what it was given)."""
        if self._coherent_pool is not None:
            self._coherent_pool.shutdown(wait=True)

    # ------------------------------------------------------------------ plan
    def set_plan(self, schedule: Schedule) -> None:
        """Slot altitudes for C8 and the time window of the CSAR sweep to image."""
        with self._monitor_lock:
            self.monitor.set_plan_altitudes(schedule.z_m)
        sweep = self.config.csar_sweep
        if sweep > schedule.num_sweeps:
            raise ValueError(f"ground_station.csar_sweep: {sweep} exceeds the plan's {schedule.num_sweeps} sweeps")
        starts = slot_start_times_s(self.params, schedule)
        n, span = schedule.slots_per_sweep, schedule.slots_per_sweep * schedule.slot_duration_s
        with self._monitor_lock:
            self.monitor.set_sweep_windows(
                [(float(starts[m * n]), float(starts[m * n] + span)) for m in range(schedule.num_sweeps)], n
            )
        first = starts[(sweep - 1) * schedule.slots_per_sweep]
        slots = slice((sweep - 1) * schedule.slots_per_sweep, sweep * schedule.slots_per_sweep)
        self.former.set_radar_plan(
            float(np.mean(schedule.p_rad_w[slots])),
            float(np.mean(schedule.z_m[slots])),
            float(np.mean(schedule.speed_mps[slots])),
        )
        self.sweep_window_s = (float(first), float(first + schedule.slots_per_sweep * schedule.slot_duration_s))

    # -------------------------------------------------------------- messages
    def reject(self, reason: str) -> None:
        """Count a /downlink/echo block that cannot be used and keep the reason (no logging here)."""
        with self._reject_lock:
            self.rejected += 1
            self.rejections.append(reason)

    def on_link_state(self, values: dict[str, float], stamp_s: float) -> C8Status:
        with self._monitor_lock:
            status = self.monitor.on_link_state(values, stamp_s)
        if (
            self.sweep_window_s is not None
            and self.blocks_expected_by_sweep_end is None
            and stamp_s >= self.sweep_window_s[1]
            and "generated_blocks" in values
        ):
            generated, dropped = values["generated_blocks"], values.get("dropped_blocks", 0.0)
            self.blocks_expected_by_sweep_end = int(round(generated - dropped))
        return status

    def sweep_over(self, blocks_arrived: int) -> bool:
        """True once the CSAR sweep is over: a block from after it arrived, or telemetry from after its end
        was seen and ``blocks_arrived`` (accepted or rejected) reached the blocks generated by then. The second
        rule is what ends the sweep when no later sweep carries echoes (``platform_sim.echo_sweeps: "1"``)."""
        expected = self.blocks_expected_by_sweep_end
        return self.sweep_complete or (expected is not None and blocks_arrived >= expected)

    def on_block(
        self, block: EchoBlock, block_seq: int, raw_bits_per_pulse: float, stamp_s: float
    ) -> list[SubapertureResult]:
        """Account the block on the link, then image it if it belongs to the CSAR sweep."""
        self.account_block(block_seq, raw_bits_per_pulse * block.num_pulses, stamp_s)
        return self.image_block(block, block_seq, raw_bits_per_pulse, stamp_s)

    def account_block(self, block_seq: int, bits: float, stamp_s: float, window_end_s: float | None = None) -> None:
        """C8 link accounting of a received block (``bits``: its raw bits; ``window_end_s`` the end of its raw
        window when the message states it); cheap, no imaging."""
        with self._monitor_lock:
            self.monitor.on_block(block_seq, bits, stamp_s, window_end_s)

    def account_message(self, blocks: list[EchoBlock], block_seq: int, block_bits: float, stamp_s: float) -> None:
        """The link accounting of one /downlink/echo message (its gates ``blocks``, possibly none): its raw
        volume, and the end of its raw window estimated from its last presummed pulse (mean raw time + half a
        presum span; C8's latency), then ``mark_time`` with its earliest pulse."""
        prf = self.params.radar.prf_hz
        ends = [float(b.t_s[-1]) + b.presum / (2.0 * prf) for b in blocks]
        self.account_block(block_seq, block_bits, stamp_s, max(ends) if ends else None)
        if blocks:
            self.mark_time(min(float(b.t_s[0]) for b in blocks))

    def mark_time(self, t_s: float) -> None:
        """Echo data of sim time ``t_s`` arrived (any gate): at or after the CSAR window's end the sweep is over."""
        if self.sweep_window_s is not None and t_s >= self.sweep_window_s[1]:
            self.sweep_complete = True

    def mark_stream_complete(self) -> None:
        """Every echo block of the mission is in: the per-sweep C8 check can judge the last sweep too."""
        with self._monitor_lock:
            self.monitor.mark_complete()

    def sweep_statuses(self, already: int = 0) -> list[C8Status]:
        """Diagnostic statuses of the per-sweep streamed C8 check for the sweeps that are over, after the first
        ``already`` of them (called at every telemetry sample: nothing is computed until a new sweep is over)."""
        with self._monitor_lock:
            if self.monitor.sweeps_over() <= already:
                return []
            return [self.monitor.sweep_status(r) for r in self.monitor.sweep_reports()[already:]]

    def _c8_summary(self) -> dict[str, Any]:
        with self._monitor_lock:
            return self.monitor.summary()

    def image_block(
        self, block: EchoBlock, block_seq: int, raw_bits_per_pulse: float, stamp_s: float
    ) -> list[SubapertureResult]:
        """Image the block's pulses inside the CSAR sweep; returns the sub-apertures it completed (their
        images stay valid until the next call). A block the former refuses is rejected, never raised.
        ``raw_bits_per_pulse`` and ``stamp_s`` belong to the link accounting and are not used here."""
        with self._imaging_lock:
            if self._result is not None:
                return []
            inside = self._inside_sweep(block)
            if inside is None:
                return []
            try:
                results = self.former.ingest(inside)
            except ValueError as exc:
                self.reject(f"echo block {block_seq}: {exc}")
                return []
            self._schedule_coherent(self._save_subapertures(results))
            return results

    def _inside_sweep(self, block: EchoBlock) -> EchoBlock | None:
        """The block's pulses within the CSAR sweep's time window (all without a plan), None if none;
        counts the others and notes when the sweep is over."""
        if self.sweep_window_s is None:
            return block if block.num_pulses else None
        lo, hi = self.sweep_window_s
        inside = (block.t_s >= lo) & (block.t_s < hi)
        self.outside_sweep_pulses += int(np.count_nonzero(~inside))
        if block.num_pulses and float(np.min(block.t_s)) >= hi:
            self.sweep_complete = True
        if not inside.any():
            return None
        if inside.all():
            return block
        return EchoBlock(
            block.t_s[inside],
            block.apc_m[inside],
            block.range_start_m[inside],
            block.sample_rate_hz,
            block.presum,
            block.iq[inside],
        )

    # -------------------------------------------------------------- finalize
    def flush(self) -> list[SubapertureResult]:
        """Form the sub-apertures still buffered (end of the sweep), so the caller can publish them before
        ``finalize`` combines; a second call forms nothing more."""
        with self._imaging_lock:
            if self._result is not None:
                return []
            results = self._save_subapertures(self.former.flush())
            self._schedule_coherent(results)
            return results

    def finalize(self, write_outputs: bool = True) -> StationResult:
        """Form what is left, combine, measure, write outputs (once; later calls return the same images and
        quality, with the C8 summary brought up to date, since the monitor keeps running after the sweep).
        Whatever arrived (nothing at all included) gives a result: with no sub-aperture formed the combined
        image is all zero and the report says so (``subapertures_formed`` 0, ``combined`` None).
        ``write_outputs=False`` leaves the files to a later call (the node publishes the final image first)."""
        with self._imaging_lock:
            result = self._finalize()
            if write_outputs and self.config.output_dir and not self._outputs_written:
                self._outputs_written = True
                result.outputs = self.write_outputs(Path(self.config.output_dir))
            return result

    def _finalize(self) -> StationResult:
        if self._result is not None:
            c8 = self._c8_summary()
            if c8 != self._result.c8:
                self._result.c8 = c8
                if self._outputs_written:
                    self._write_quality(Path(self.config.output_dir))
            return self._result
        self._schedule_coherent(self._save_subapertures(self.former.flush()))
        self.wait_coherent()
        report = self.former.report()
        report["coherent_errors"] = list(self.coherent_errors)
        report["pulses_outside_csar_sweep"] = self.outside_sweep_pulses
        last = self.former.last_image
        with self._reject_lock:
            rejected, rejections = self.rejected, list(self.rejections)
        report["rejected_blocks"] = rejected
        self._result = StationResult(
            combined_image=self.former.combined_magnitude(),
            last_subaperture_image=None if last is None else last.image,
            quality=report,
            c8=self._c8_summary(),
            rejected_blocks=rejected,
            rejections=rejections,
        )
        return self._result

    def _save_subapertures(self, results: list[SubapertureResult]) -> list[SubapertureResult]:
        """Write each new sub-aperture's complex images (while the former still holds them) to output_dir."""
        if not self.config.output_dir:
            return results
        directory = Path(self.config.output_dir) / "subapertures"
        grid = self.former.grid
        for result in results:
            assert result.image is not None  # valid until the former's next call
            entry: dict[str, Any] = {
                "index": result.index,
                "centre_azimuth_deg": math.degrees(result.centre_azimuth_rad),
                "t_start_s": result.t_start_s,
                "t_end_s": result.t_end_s,
                "num_pulses": result.num_pulses,
            }
            base = {"size_px": grid.size_px, "pixel_spacing_m": grid.spacing_m, "convention": MAP_CONVENTION}
            pfa_geometry = {
                **base,
                **entry,
                "product": "PFA sub-aperture image, inscribed k-space rectangle, baseband (as published)",
                "k_support_centre_rad_m": list(result.support.centre),
                "support_azimuth_deg": math.degrees(result.support.azimuth_rad),
            }
            entry["pfa_file"] = write_complex(
                directory / f"subaperture_{result.index:03d}.npy", result.image, pfa_geometry
            )[0]
            self.subaperture_files.append(entry)
        return results

    def _save_sectors(self, sectors: list[SectorImage]) -> None:
        """Write each sector image of the coherent sum (with its carrier) to output_dir/subapertures."""
        if not self.config.output_dir:
            return
        directory = Path(self.config.output_dir) / "subapertures"
        grid = self.former.grid
        for sector in sectors:
            geometry = {
                "size_px": grid.size_px,
                "pixel_spacing_m": grid.spacing_m,
                "convention": MAP_CONVENTION,
                **sector.geometry(),
                "product": "sector sub-aperture image for the coherent sum: backprojection-convention image "
                "= array x exp(j (carrier_east x east + carrier_north x north)); upsampled (band-limited) "
                "and summed with weights k_samples it gives coherent_image.npy",
            }
            path = directory / f"sector_{sector.index:03d}.npy"
            self.sector_files[sector.index] = write_complex(path, sector.image, geometry)[0]

    def _write_quality(self, directory: Path) -> str:
        """quality.json, replaced in one step (a reader never sees half a file)."""
        path = directory / OUTPUT_FILES["quality_json"]
        result = self._result
        assert result is not None, "finalize() first"
        report = {
            "imaging": result.quality,
            "c8": result.c8,
            "rejected_blocks": result.rejected_blocks,
            "rejections": result.rejections,
        }
        partial = path.with_name(path.name + ".partial")
        write_json(partial, report, indent=2)
        os.replace(partial, path)
        return str(path)

    def write_outputs(self, directory: Path) -> dict[str, str]:
        directory.mkdir(parents=True, exist_ok=True)
        result = self._result
        assert result is not None, "finalize() first"
        grid = self.former.grid
        paths = self._write_coherent(directory)
        if self.former.results:
            paths["final_image_png"] = str(directory / OUTPUT_FILES["final_image_png"])
            quality.write_png(
                paths["final_image_png"],
                result.combined_image,
                grid,
                self.scene.positions_m,
                f"CSAR non-coherent combination of {len(self.former.results)} sub-apertures",
            )
            last = self.former.last_image
            assert last is not None and last.image is not None  # the newest image is kept
            paths["subaperture_png"] = str(directory / OUTPUT_FILES["subaperture_png"])
            quality.write_png(
                paths["subaperture_png"],
                last.image,
                grid,
                self.scene.positions_m,
                f"sub-aperture {last.index} (azimuth {math.degrees(last.centre_azimuth_rad):.0f} deg, PFA)",
            )
        paths["quality_json"] = self._write_quality(directory)  # last: it marks the products complete
        return paths

    def _write_coherent(self, directory: Path) -> dict[str, str]:
        """coherent_image.npy + .json + .png, and subapertures.json listing the sub-aperture files."""
        paths: dict[str, str] = {}
        if self.subaperture_files:
            paths["subapertures_json"] = str(directory / OUTPUT_FILES["subapertures_json"])
            entries = [{**e, "sector_file": self.sector_files.get(e["index"])} for e in self.subaperture_files]
            write_json(paths["subapertures_json"], {"subapertures": entries}, indent=2)
        former = self.former.coherent
        image = None if former is None else former.image()
        if former is None or image is None:
            return paths
        report = self._result.quality.get("coherent") if self._result is not None else None
        geometry = {**former.geometry(), "product": "coherent full-circle CSAR image", "report": report}
        paths["coherent_npy"], paths["coherent_json"] = write_complex(
            directory / OUTPUT_FILES["coherent_npy"], image, geometry
        )
        paths["coherent_png"] = str(directory / OUTPUT_FILES["coherent_png"])
        display, fine = former.display(), former.grid
        assert display is not None and fine is not None  # a sub-aperture was added
        quality.write_png(
            paths["coherent_png"],
            display,
            self.former.grid,
            self.scene.positions_m,
            f"coherent CSAR, {former.count} sub-apertures (max of {fine.factor}x{fine.factor} fine px)",
        )
        paths["coherent_chips_png"] = str(directory / OUTPUT_FILES["coherent_chips_png"])
        coherent.write_chips_png(paths["coherent_chips_png"], former, self.scene.positions_m)
        return paths
