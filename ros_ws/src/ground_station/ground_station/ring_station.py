"""The ground station's CTSSAR side without ROS: ring tiles, the flown footprint and the coverage map.

Fed message by message like ``station.GroundStation`` (which keeps the CSAR sweep): echo blocks of tile
gates (>= 1) go to the ring-tile former (ring_tiles), every ``/odom`` position to the footprint record, the
plan to the sweep windows and the planned coverage. ``finalize`` forms what is left, computes the union of the
flown -3 dB footprints (haps_model.coverage through coverage_map), judges the control targets and writes the
CTSSAR products: ``ctssar.json`` (written last, in one step), ``coverage_map.png``, ``coverage_map.tif``,
``ring_tiles.png``. One lock serialises the former and finalize (worker vs executor thread).
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from haps_model import coverage, geometry
from haps_model.echo_block import EchoBlock
from haps_model.jsonio import write_json
from haps_model.params import ModelParams
from haps_model.schedule import Schedule
from haps_model.transitions import slot_start_times_s

from . import coverage_map
from .config import GroundStationConfig
from .ring_tiles import RingTileConfig, RingTileFormer, TileResult

CTSSAR_FILES = {
    "ctssar_json": "ctssar.json",
    "coverage_map_png": "coverage_map.png",
    "coverage_map_tif": "coverage_map.tif",
    "ring_tiles_png": "ring_tiles.png",
}


class RingStation:
    def __init__(
        self,
        params: ModelParams,
        scene: Mapping[str, Any],
        config: RingTileConfig,
        output_dir: str = "",
        coverage_pixel_m: float = 25.0,
        geotiff_origin_deg: tuple[float, float] | None = None,
    ):
        self.params = params
        self.scene_values = dict(scene)
        self.former = RingTileFormer(params.radar, self.scene_values, config)
        self.output_dir = output_dir
        self.coverage_pixel_m = float(coverage_pixel_m)
        self.geotiff_origin_deg = geotiff_origin_deg  # (lat, lon): transverse Mercator there; None: map frame
        self.sweep_windows_s: list[tuple[float, float]] = []
        self.coverage_scene: coverage.CoverageScene | None = None
        self.plan_coverage_m2: float | None = None
        self.mission_end_s = math.inf
        self._odom_t: list[float] = []
        self._odom_p: list[tuple[float, float, float]] = []
        self._lock = threading.Lock()  # the former and finalize (tile formation takes ~0.5 s: not for /odom)
        self._odom_lock = threading.Lock()
        self.report: dict[str, Any] | None = None
        self.outputs: dict[str, str] = {}
        self.errors: list[str] = []

    @classmethod
    def from_config(cls, params: ModelParams, scene: Mapping[str, Any], config: GroundStationConfig) -> RingStation:
        """The ring station of a ground station's configuration (the node and the offline reprocessing)."""
        return cls(
            params, scene, config.ring_tiles, config.output_dir, config.coverage_pixel_m, config.geotiff_origin_deg
        )

    @property
    def enabled(self) -> bool:
        return bool(self.scene_values.get("tiles_enabled", True))

    def set_plan(self, schedule: Schedule) -> None:
        """Sweep windows (radar on), the planned coverage and the control targets of the plan's rings. The
        first plan fixes the tiles' and controls' layout (the ground does not move when a re-plan moves rings)."""
        starts = slot_start_times_s(self.params, schedule)
        n, span = schedule.slots_per_sweep, schedule.slots_per_sweep * schedule.slot_duration_s
        with self._lock:
            self.sweep_windows_s = [
                (float(starts[m * n]), float(starts[m * n] + span)) for m in range(schedule.num_sweeps)
            ]
            self.mission_end_s = self.sweep_windows_s[-1][1]
            self.plan_coverage_m2 = float(geometry.coverage_exact_m2(self.params.radar, schedule.sweep_altitudes_m))
            if self.coverage_scene is None:
                self.coverage_scene = coverage.coverage_scene_from_parameters(
                    self.scene_values, self.params.radar, schedule.sweep_altitudes_m
                )
            self.planned_altitudes_m = np.asarray(schedule.sweep_altitudes_m, dtype=float)

    def on_odom(self, t_s: float, position_m: tuple[float, float, float]) -> None:
        with self._odom_lock:
            self._odom_t.append(float(t_s))
            self._odom_p.append((float(position_m[0]), float(position_m[1]), float(position_m[2])))

    def ingest(self, block: EchoBlock) -> list[TileResult]:
        """A tile gate's pulses; returns the tiles whose pass is over (formed now)."""
        with self._lock:
            if self.report is not None:
                return []
            return self.former.ingest(block)

    def note_time(self, t_s: float) -> list[TileResult]:
        """Echo data of sim time ``t_s`` arrived without a tile gate: passes that ended before it are over."""
        with self._lock:
            if self.report is not None:
                return []
            return self.former.form_ready(float(t_s))

    # -------------------------------------------------------------- finalize
    def finalize(self, write_outputs: bool = True) -> tuple[dict[str, Any], list[TileResult]]:
        """Form the tiles left, the flown footprint and the report (once); returns it and the tiles formed now."""
        with self._lock:
            if self.report is not None:
                return self.report, []
            formed = self.former.flush()
            self.report = self._report()
            if write_outputs and self.output_dir:
                self.outputs = self._write(Path(self.output_dir))
                self.report["outputs"] = dict(self.outputs)
            return self.report, formed

    def _raster(self) -> coverage.FootprintRaster | None:
        with self._odom_lock:
            t, p = np.asarray(self._odom_t), np.asarray(self._odom_p)
        if t.size < 2 or not self.sweep_windows_s:
            return None
        # bridge the telemetry's own spacing (platform_sim.telemetry_period_s), not a longer outage of /odom
        gap_s = max(coverage_map.DEFAULT_MAX_GAP_S, 3.0 * float(np.median(np.diff(np.sort(t)))))
        return coverage_map.flown_footprint(
            self.params.radar, t, p, self.sweep_windows_s, pixel_m=self.coverage_pixel_m, max_gap_s=gap_s
        )

    def _report(self) -> dict[str, Any]:
        tiles = self.former.report()
        self._raster_cache = raster = self._raster()
        if raster is None or self.coverage_scene is None or self.plan_coverage_m2 is None:
            footprint: dict[str, Any] = {"measured": False, "why": "no plan or no /odom during a sweep"}
        else:
            footprint = coverage_map.coverage_report(raster, self.coverage_scene, self.plan_coverage_m2)
        return {"tiles": tiles, "coverage": footprint, "errors": list(self.errors)}

    def _write(self, directory: Path) -> dict[str, str]:
        directory.mkdir(parents=True, exist_ok=True)
        paths: dict[str, str] = {}
        raster = self._raster_cache
        images = tile_images(self.former.results())
        if raster is not None and self.coverage_scene is not None:
            paths["coverage_map_png"] = str(directory / CTSSAR_FILES["coverage_map_png"])
            coverage_map.write_coverage_png(paths["coverage_map_png"], raster, self.coverage_scene, images)
            paths["coverage_map_tif"] = str(directory / CTSSAR_FILES["coverage_map_tif"])
            lat_lon = self.geotiff_origin_deg or (None, None)
            coverage_map.write_coverage_geotiff(  # + coverage_map_gate<k>.tif per tile image
                paths["coverage_map_tif"], raster, images, origin_lat_deg=lat_lon[0], origin_lon_deg=lat_lon[1]
            )
        if images:
            paths["ring_tiles_png"] = str(directory / CTSSAR_FILES["ring_tiles_png"])
            write_tiles_png(paths["ring_tiles_png"], self.former.results())
        path = directory / CTSSAR_FILES["ctssar_json"]
        paths["ctssar_json"] = str(path)
        assert self.report is not None
        partial = path.with_name(path.name + ".partial")
        write_json(partial, {**self.report, "outputs": dict(paths)}, indent=2)
        os.replace(partial, path)  # last: it marks the CTSSAR products complete
        return paths


def tile_images(results: list[TileResult]) -> list[coverage_map.TileImage]:
    """The formed tiles as coverage-map insets: magnitude in dB of the tile's peak, axes about its centre."""
    images = []
    for r in results:
        if r.image is None:
            continue
        n, d = r.grid.size_px, r.grid.spacing_m
        axis = (np.arange(n) - (n - 1) / 2.0) * d
        magnitude = np.abs(r.image)
        peak = float(magnitude.max()) or 1.0
        images.append(
            coverage_map.TileImage(
                gate=r.gate,
                centre_m=np.asarray(r.centre_m, dtype=float),
                east_m=axis,
                north_m=axis[::-1],  # row 0 = north edge (grid.ImageGrid)
                magnitude_db=20.0 * np.log10(np.maximum(magnitude / peak, 1e-6)),
                label="pass" if r.passed else "FAIL",
            )
        )
    return images


def write_tiles_png(path: str, results: list[TileResult]) -> None:
    """Every formed tile image (dB of its peak, 40 dB range) with its true targets marked, in gate order."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    formed = [r for r in results if r.image is not None]
    cols = min(6, max(1, len(formed)))
    rows = int(math.ceil(len(formed) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.8 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, r in zip(axes.ravel(), formed):
        assert r.image is not None
        half = 0.5 * r.grid.size_px * r.grid.spacing_m
        magnitude = np.abs(r.image)
        db = 20.0 * np.log10(np.maximum(magnitude / (magnitude.max() or 1.0), 1e-6))
        ax.imshow(db, cmap="gray", vmin=-40, vmax=0, extent=(-half, half, -half, half), origin="upper")
        local = r.targets_map_m[:, :2] - r.centre_m[:2]
        ax.plot(local[:, 0], local[:, 1], "r+", ms=6)
        ax.set_title(f"gate {r.gate} {'pass' if r.passed else 'FAIL'}", fontsize=8)
        ax.axis("on")
        ax.tick_params(labelsize=6)
    fig.suptitle("CTSSAR ring tiles (dB, east/north m about each tile centre; + true targets)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
