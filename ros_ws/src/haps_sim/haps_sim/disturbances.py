"""What the world does to the platform's powers that the plan does not know: weather and efficiency faults.

* Weather: the solar harvest P_Har (eq. 34) scaled by ``harvest_factor`` over the sim-time interval
  [``harvest_factor_start_s``, ``harvest_factor_end_s``) (cloud, haze or a lower sun; 1 = clear, the plan's model).
* Efficiency: the propulsion power P_Mot (eq. 29) scaled by ``propulsion_factor`` from
  ``propulsion_factor_start_s`` on (a headwind to hold the ring, a degraded propeller; 1 = the plan's model).

A step that straddles an interval's edge is scaled by the fraction of the step inside it, so the energy booked
over any interval is the exact integral of the scaled power whatever the step length. ROS-free; the simulator
applies it to every step's powers (``MissionSimulator.step``), sweeps and transfers alike.

The arithmetic is ``haps_model.power_factors.PowerFactors``, the same the planner applies to its forecast
(``model.forecast``): these are the simulator's truth (``platform_sim.*``), the forecast is the planner's
knowledge; the simulator never reads the forecast.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import ClassVar

from haps_model.power_factors import PowerFactors

from .flight import StepPowers


@dataclass(frozen=True)
class PowerDisturbances(PowerFactors):
    """The simulator's weather and efficiency faults (``platform_sim.*``); messages name those parameters."""

    PREFIX: ClassVar[str] = "platform_sim"

    def apply(self, powers: StepPowers, t0_s: float, t1_s: float) -> StepPowers:
        """The step's powers with the disturbances in force over [t0, t1)."""
        if not self.active:
            return powers
        return dataclasses.replace(
            powers,
            p_har_w=powers.p_har_w * self.harvest_scale(t0_s, t1_s),
            p_mot_w=powers.p_mot_w * self.propulsion_scale(t0_s, t1_s),
        )
