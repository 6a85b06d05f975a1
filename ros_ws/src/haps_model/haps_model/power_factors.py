"""Factors on the solar harvest and the propulsion power over sim-time intervals: weather and efficiency.

* Weather: the solar harvest P_Har (eq. 34) scaled by ``harvest_factor`` over the sim-time interval
  [``harvest_factor_start_s``, ``harvest_factor_end_s``) (cloud, haze or a lower sun; 1 = clear sky, eq. 34
  as it stands); ``harvest_factor_end_s`` = 0 means to the end of the mission.
* Efficiency: the propulsion power P_Mot (eq. 29) scaled by ``propulsion_factor`` from
  ``propulsion_factor_start_s`` on (a headwind to hold the ring, a degraded propeller; 1 = eq. 29).

Over an interval [t0, t1) the factor in force is averaged by its overlap with the fault's interval
(``mean_factor``), so the energy booked over any interval is the exact integral of the scaled power while
the unscaled power is constant on it, whatever the length of the interval.

One arithmetic, two users: the simulator's truth (``haps_sim.disturbances.PowerDisturbances``,
``platform_sim.*``) applies it to every step it flies, and the planner's knowledge of the world
(``model.forecast``, ``ModelParams.forecast``) applies it to every slot and transfer of the plan
(``haps_model.schedule.build_schedule``, ``haps_model.transitions``). ROS-free, numpy only.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .schema import ParameterError

FIELDS = (
    "harvest_factor",
    "harvest_factor_start_s",
    "harvest_factor_end_s",
    "propulsion_factor",
    "propulsion_factor_start_s",
)


@dataclass(frozen=True)
class PowerFactors:
    """The five settings; ``PREFIX`` names them in messages (``model.forecast`` here, ``platform_sim`` in the
    simulator's subclass). Every method is elementwise over numpy arrays of interval ends."""

    PREFIX: ClassVar[str] = "model.forecast"

    harvest_factor: float = 1.0
    harvest_factor_start_s: float = 0.0
    harvest_factor_end_s: float = 0.0  # 0: to the end of the mission
    propulsion_factor: float = 1.0
    propulsion_factor_start_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("harvest_factor", "propulsion_factor"):
            value = getattr(self, name)
            if not (isinstance(value, numbers.Real) and math.isfinite(value) and float(value) >= 0.0):
                raise ParameterError(f"{self.PREFIX}.{name}={value!r}: must be a finite factor >= 0")
        for name in ("harvest_factor_start_s", "harvest_factor_end_s", "propulsion_factor_start_s"):
            value = getattr(self, name)
            if not (isinstance(value, numbers.Real) and math.isfinite(value)):
                raise ParameterError(f"{self.PREFIX}.{name}={value!r}: must be a finite sim time (s)")
        end = self.harvest_factor_end_s
        if end != 0.0 and end <= self.harvest_factor_start_s:
            raise ParameterError(
                f"{self.PREFIX}.harvest_factor_end_s={end!r} must be 0 (to the end) or after "
                f"{self.PREFIX}.harvest_factor_start_s={self.harvest_factor_start_s!r}"
            )

    @property
    def active(self) -> bool:
        """Some factor differs from 1 (otherwise every scale is exactly 1)."""
        return self.harvest_factor != 1.0 or self.propulsion_factor != 1.0

    @property
    def harvest_window_s(self) -> tuple[float, float]:
        """[start, end) of the harvest factor, end = inf for 'to the end'."""
        end = self.harvest_factor_end_s if self.harvest_factor_end_s > 0.0 else math.inf
        return self.harvest_factor_start_s, end

    @property
    def propulsion_window_s(self) -> tuple[float, float]:
        return self.propulsion_factor_start_s, math.inf

    def harvest_scale(self, t0_s: float, t1_s: float) -> float:
        """Mean factor on P_Har over [t0, t1)."""
        return mean_factor(self.harvest_factor, *self.harvest_window_s, t0_s, t1_s)

    def propulsion_scale(self, t0_s: float, t1_s: float) -> float:
        """Mean factor on P_Mot over [t0, t1)."""
        return mean_factor(self.propulsion_factor, *self.propulsion_window_s, t0_s, t1_s)

    def harvest_scales(self, t0_s: ArrayLike, t1_s: ArrayLike) -> NDArray:
        """``harvest_scale`` elementwise over arrays of interval ends."""
        return mean_factors(self.harvest_factor, *self.harvest_window_s, t0_s, t1_s)

    def propulsion_scales(self, t0_s: ArrayLike, t1_s: ArrayLike) -> NDArray:
        """``propulsion_scale`` elementwise over arrays of interval ends."""
        return mean_factors(self.propulsion_factor, *self.propulsion_window_s, t0_s, t1_s)

    def harvest_scale_range(self, start_lo_s: NDArray, start_hi_s: NDArray, length_s: ArrayLike) -> tuple:
        """Least and largest mean harvest factor over [T, T + length) for T in [start_lo, start_hi]."""
        return factor_range(self.harvest_factor, *self.harvest_window_s, start_lo_s, start_hi_s, length_s)

    def propulsion_scale_range(self, start_lo_s: NDArray, start_hi_s: NDArray, length_s: ArrayLike) -> tuple:
        """Least and largest mean propulsion factor over [T, T + length) for T in [start_lo, start_hi]."""
        return factor_range(self.propulsion_factor, *self.propulsion_window_s, start_lo_s, start_hi_s, length_s)

    def as_dict(self) -> dict[str, float]:
        return {name: float(getattr(self, name)) for name in FIELDS}


def overlap_s(start_s: float, end_s: float, t0_s: ArrayLike, t1_s: ArrayLike) -> NDArray:
    """Length of [t0, t1) inside [start, end), elementwise (0 when they do not meet)."""
    return np.maximum(0.0, np.minimum(t1_s, end_s) - np.maximum(t0_s, start_s))


def mean_factor(factor: float, start_s: float, end_s: float, t0_s: float, t1_s: float) -> float:
    """1 outside [start, end), ``factor`` inside, averaged over [t0, t1) by the overlap (1 for an empty
    interval; exactly 1.0 when ``factor`` is 1)."""
    if factor == 1.0 or t1_s <= t0_s:
        return 1.0
    overlap = max(0.0, min(t1_s, end_s) - max(t0_s, start_s))
    return 1.0 + (factor - 1.0) * overlap / (t1_s - t0_s)


def mean_factors(factor: float, start_s: float, end_s: float, t0_s: ArrayLike, t1_s: ArrayLike) -> NDArray:
    """``mean_factor`` elementwise over arrays of interval ends (the same arithmetic)."""
    t0a, t1a = np.broadcast_arrays(np.asarray(t0_s, dtype=float), np.asarray(t1_s, dtype=float))
    if factor == 1.0:
        return np.ones(t0a.shape)
    length = t1a - t0a
    safe = np.where(length > 0.0, length, 1.0)
    return np.where(length > 0.0, 1.0 + (factor - 1.0) * overlap_s(start_s, end_s, t0a, t1a) / safe, 1.0)


def factor_range(
    factor: float, start_s: float, end_s: float, lo_s: NDArray, hi_s: NDArray, length_s: ArrayLike
) -> tuple[NDArray, NDArray]:
    """Least and largest mean factor over [T, T + L) for every T in [lo, hi] (elementwise, L > 0).

    The overlap of [T, T + L) with [start, end) is a trapezoid in T (0, rising, flat, falling, 0): concave where
    it is positive, so its least value on [lo, hi] is at an end and its largest at an end or at one of the
    trapezoid's corners T = start - L, start, end - L, end that lie inside; the factor is affine in the overlap.
    """
    lo, hi = np.asarray(lo_s, dtype=float), np.asarray(hi_s, dtype=float)
    length = np.broadcast_to(np.asarray(length_s, dtype=float), np.broadcast(lo, hi).shape)
    if factor == 1.0:
        ones = np.ones(length.shape)
        return ones, ones.copy()
    ends = [overlap_s(start_s, end_s, t, t + length) for t in (lo, hi)]
    least = np.minimum(*ends)
    largest = np.maximum(*ends)
    for corner in (start_s - length, np.full(length.shape, start_s), end_s - length, np.full(length.shape, end_s)):
        if not np.all(np.isfinite(corner)):
            corner = np.where(np.isfinite(corner), corner, lo)
        t = np.clip(corner, lo, hi)
        largest = np.maximum(largest, overlap_s(start_s, end_s, t, t + length))
    a = 1.0 + (factor - 1.0) * least / length
    b = 1.0 + (factor - 1.0) * largest / length
    return np.minimum(a, b), np.maximum(a, b)
