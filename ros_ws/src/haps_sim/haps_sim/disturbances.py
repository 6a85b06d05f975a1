"""What the world does to the platform's powers that the plan does not know: weather and efficiency faults.

* Weather: the solar harvest P_Har (eq. 34) scaled by ``harvest_factor`` over the sim-time interval
  [``harvest_factor_start_s``, ``harvest_factor_end_s``) (cloud, haze or a lower sun; 1 = clear, the plan's model).
* Efficiency: the propulsion power P_Mot (eq. 29) scaled by ``propulsion_factor`` from
  ``propulsion_factor_start_s`` on (a headwind to hold the ring, a degraded propeller; 1 = the plan's model).

A step that straddles an interval's edge is scaled by the fraction of the step inside it, so the energy booked
over any interval is the exact integral of the scaled power whatever the step length. ROS-free; the simulator
applies it to every step's powers (``MissionSimulator.step``), sweeps and transfers alike.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .flight import StepPowers


@dataclass(frozen=True)
class PowerDisturbances:
    harvest_factor: float = 1.0
    harvest_factor_start_s: float = 0.0
    harvest_factor_end_s: float = 0.0  # 0 with a factor != 1: to the end of the mission
    propulsion_factor: float = 1.0
    propulsion_factor_start_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("harvest_factor", "propulsion_factor"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"platform_sim.{name}={value!r}: must be a finite factor >= 0")
        end = self.harvest_factor_end_s
        if end != 0.0 and end <= self.harvest_factor_start_s:
            raise ValueError(
                f"platform_sim.harvest_factor_end_s={end!r} must be 0 (to the end) or after "
                f"platform_sim.harvest_factor_start_s={self.harvest_factor_start_s!r}"
            )

    @property
    def active(self) -> bool:
        return self.harvest_factor != 1.0 or self.propulsion_factor != 1.0

    def harvest_scale(self, t0_s: float, t1_s: float) -> float:
        """Mean factor on P_Har over the step [t0, t1)."""
        end = self.harvest_factor_end_s if self.harvest_factor_end_s > 0.0 else math.inf
        return _mean_factor(self.harvest_factor, self.harvest_factor_start_s, end, t0_s, t1_s)

    def propulsion_scale(self, t0_s: float, t1_s: float) -> float:
        """Mean factor on P_Mot over the step [t0, t1)."""
        return _mean_factor(self.propulsion_factor, self.propulsion_factor_start_s, math.inf, t0_s, t1_s)

    def apply(self, powers: StepPowers, t0_s: float, t1_s: float) -> StepPowers:
        """The step's powers with the disturbances in force over [t0, t1)."""
        if not self.active:
            return powers
        return dataclasses.replace(
            powers,
            p_har_w=powers.p_har_w * self.harvest_scale(t0_s, t1_s),
            p_mot_w=powers.p_mot_w * self.propulsion_scale(t0_s, t1_s),
        )


def _mean_factor(factor: float, start_s: float, end_s: float, t0_s: float, t1_s: float) -> float:
    """1 outside [start, end), ``factor`` inside, averaged over [t0, t1) by the overlap."""
    if factor == 1.0 or t1_s <= t0_s:
        return 1.0
    overlap = max(0.0, min(t1_s, end_s) - max(t0_s, start_s))
    return 1.0 + (factor - 1.0) * overlap / (t1_s - t0_s)
