"""Ground image grids and the k-space support of a sub-aperture (ROS-free).

Map-grid convention (every published image): square grid centred on the scene centre (map origin),
``size_px`` x ``size_px`` pixels of ``spacing_m``; array index [row, col]; columns run west to east,
rows run north to south (row 0 is the north edge, so the array displays north-up like a map):
east(col) = (col - (n - 1) / 2) d, north(row) = ((n - 1) / 2 - row) d.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import windows


@dataclass(frozen=True)
class ImageGrid:
    size_px: int
    spacing_m: float

    def __post_init__(self) -> None:
        if isinstance(self.size_px, bool) or int(self.size_px) != self.size_px or self.size_px < 8:
            raise ValueError(f"image size_px: must be an integer >= 8, got {self.size_px!r}")
        if not (math.isfinite(self.spacing_m) and self.spacing_m > 0.0):
            raise ValueError(f"image spacing_m: must be positive, got {self.spacing_m!r}")

    @property
    def extent_m(self) -> float:
        return self.size_px * self.spacing_m

    @property
    def axis_m(self) -> NDArray:
        """Offsets of pixel centres from the grid centre, ascending (m)."""
        return (np.arange(self.size_px) - (self.size_px - 1) / 2.0) * self.spacing_m

    def east_north(self) -> tuple[NDArray, NDArray]:
        """(east, north) of every pixel, arrays of shape (n, n) indexed [row, col]."""
        axis = self.axis_m
        return np.meshgrid(axis, axis[::-1], indexing="xy")

    def to_index(self, east_m: NDArray, north_m: NDArray) -> tuple[NDArray, NDArray]:
        """Fractional (row, col) of map positions."""
        half = (self.size_px - 1) / 2.0
        return half - np.asarray(north_m) / self.spacing_m, half + np.asarray(east_m) / self.spacing_m


@dataclass(frozen=True)
class KSupport:
    """The processed rectangle in the sub-aperture frame (u toward the platform, v 90 deg anticlockwise).

    ``ku`` (Nu,) and ``kv`` (Nv,) are the sample positions (rad/m); the effective extents Nu dk, Nv dk set
    the resolution; ``azimuth_rad`` is the direction of u in the map frame (anticlockwise from east).
    """

    azimuth_rad: float
    ku: NDArray
    kv: NDArray
    window: str

    @property
    def dk(self) -> float:
        return float(self.ku[1] - self.ku[0]) if self.ku.size > 1 else float(self.kv[1] - self.kv[0])

    @property
    def extent_u(self) -> float:
        return self.ku.size * self.dk

    @property
    def extent_v(self) -> float:
        return self.kv.size * self.dk

    @property
    def centre(self) -> tuple[float, float]:
        return float(self.ku.mean()), float(self.kv.mean())

    def carrier_map(self) -> NDArray:
        """c (k_east, k_north) such that an image formed with the true phase (backprojection) is
        baseband x exp(j c . x): the negated centre of the support, rotated to the map frame."""
        ku, kv = self.centre
        cos, sin = math.cos(self.azimuth_rad), math.sin(self.azimuth_rad)
        return -np.array([ku * cos - kv * sin, ku * sin + kv * cos])

    def weights(self) -> tuple[NDArray, NDArray]:
        """Separable window over ku and kv."""
        return window_samples(self.window, self.ku.size), window_samples(self.window, self.kv.size)


def window_samples(name: str, count: int) -> NDArray:
    """'rect' or 'taylor' (nbar 4, -35 dB peak sidelobe), peak 1."""
    if name == "rect":
        return np.ones(count)
    if name == "taylor":
        return windows.taylor(count, nbar=4, sll=35.0, norm=True, sym=True)
    raise ValueError(f"ground_station.window: must be 'rect' or 'taylor', got {name!r}")


def rotation(azimuth_rad: float) -> NDArray:
    """Matrix taking (east, north) to (u, v)."""
    c, s = math.cos(azimuth_rad), math.sin(azimuth_rad)
    return np.array([[c, s], [-s, c]])
