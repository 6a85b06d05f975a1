"""One downlink block of presummed raw SAR echoes: what the simulator synthesises, ``/downlink/echo`` carries
(haps_interfaces.echo_codec) and the ground station images. Plain numpy, no ROS."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class EchoBlock:
    """Presummed pulses of one downlink block (docs/interfaces.md ``/downlink/echo``)."""

    t_s: NDArray  # (P,) pulse times (sim time, s): mean time of the raw pulses averaged
    apc_m: NDArray  # (P, 3) antenna phase centre per pulse, map frame
    range_start_m: NDArray  # (P,) slant range of fast-time sample 0
    sample_rate_hz: float
    presum: int
    iq: NDArray  # (P, Ns) complex64 baseband samples
    # which scene the gate holds: 0 the CSAR scene at the map origin, k >= 1 coverage tile k - 1
    # (haps_model.coverage.CSAR_GATE, Tile.gate)
    gate: int = 0
    # the gate's reference point (the tile centre; the origin for the CSAR scene), map frame: a ground station
    # images the block in the frame of this point (antenna positions minus it)
    reference_m: NDArray = field(default_factory=lambda: np.zeros(3))
    # (P, 3) boresight aim point per pulse (ground); None when not known (recordings before issue 12)
    aim_m: NDArray | None = None

    @property
    def num_pulses(self) -> int:
        return int(self.t_s.size)

    @property
    def num_samples(self) -> int:
        return int(self.iq.shape[1])
