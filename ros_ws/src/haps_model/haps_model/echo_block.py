"""One downlink block of presummed raw SAR echoes: what the simulator synthesises, ``/downlink/echo`` carries
(haps_interfaces.echo_codec) and the ground station images. Plain numpy, no ROS."""

from __future__ import annotations

from dataclasses import dataclass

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

    @property
    def num_pulses(self) -> int:
        return int(self.t_s.size)

    @property
    def num_samples(self) -> int:
        return int(self.iq.shape[1])
