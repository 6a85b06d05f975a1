"""Echo block <-> sensor_msgs/PointCloud2 (``/downlink/echo``, docs/interfaces.md).

One "point" per presummed pulse, little-endian, fields in this order: t_s, x_m, y_m, z_m,
range_start_m, sample_rate_hz, raw_bits (FLOAT64), block_seq, presum (UINT32), iq (FLOAT32, count 2 Ns,
interleaved I, Q). Encoding and decoding go through one numpy structured dtype (no per-pulse loops).
A received message is validated field by field; any defect raises EchoMessageError naming it.
"""

from __future__ import annotations

import numpy as np
from haps_model.echo_block import EchoBlock
from sensor_msgs.msg import PointCloud2, PointField

from .topics import MAP_FRAME

SCALAR_FIELDS = ("t_s", "x_m", "y_m", "z_m", "range_start_m", "sample_rate_hz", "raw_bits")
COUNTER_FIELDS = ("block_seq", "presum")
HEADER_BYTES = 8 * len(SCALAR_FIELDS) + 4 * len(COUNTER_FIELDS)  # offset of iq
DEFAULT_MAX_BYTES = 64 * 1024 * 1024


class EchoMessageError(ValueError):
    """A /downlink/echo message does not follow the documented layout or holds invalid values."""


def point_dtype(num_samples: int) -> np.dtype:
    """The packed little-endian record of one pulse with ``num_samples`` complex samples."""
    fields: list[tuple] = [(name, "<f8") for name in SCALAR_FIELDS] + [(name, "<u4") for name in COUNTER_FIELDS]
    fields.append(("iq", "<f4", (2 * num_samples,)))
    return np.dtype(fields)


def expected_fields(num_samples: int) -> list[tuple[str, int, int, int]]:
    """(name, offset, datatype, count) of every PointField, in order."""
    out = [(name, 8 * i, PointField.FLOAT64, 1) for i, name in enumerate(SCALAR_FIELDS)]
    out += [(name, 8 * len(SCALAR_FIELDS) + 4 * i, PointField.UINT32, 1) for i, name in enumerate(COUNTER_FIELDS)]
    out.append(("iq", HEADER_BYTES, PointField.FLOAT32, 2 * num_samples))
    return out


def block_to_msg(block: EchoBlock, block_seq: int, raw_bits_per_pulse: float, stamp) -> PointCloud2:
    """Encode one block; ``stamp`` is a builtin_interfaces/Time (delivery sim time)."""
    pulses, ns = block.iq.shape
    if not 0 <= int(block_seq) < 2**32:
        raise ValueError(f"block_seq: {block_seq!r} does not fit UINT32")
    records = np.zeros(pulses, dtype=point_dtype(ns))
    records["t_s"] = block.t_s
    records["x_m"], records["y_m"], records["z_m"] = block.apc_m[:, 0], block.apc_m[:, 1], block.apc_m[:, 2]
    records["range_start_m"] = block.range_start_m
    records["sample_rate_hz"] = block.sample_rate_hz
    records["raw_bits"] = raw_bits_per_pulse
    records["block_seq"] = int(block_seq)
    records["presum"] = int(block.presum)
    iq = np.ascontiguousarray(block.iq, dtype=np.complex64)
    records["iq"] = iq.view(np.float32).reshape(pulses, 2 * ns)
    msg = PointCloud2()
    msg.header.stamp = stamp
    msg.header.frame_id = MAP_FRAME
    msg.height = 1
    msg.width = pulses
    msg.fields = [PointField(name=n, offset=o, datatype=d, count=c) for n, o, d, c in expected_fields(ns)]
    msg.is_bigendian = False
    msg.point_step = records.dtype.itemsize
    msg.row_step = msg.point_step * pulses
    msg.data = records.tobytes()
    msg.is_dense = True
    return msg


def msg_to_block(msg: PointCloud2, max_bytes: int = DEFAULT_MAX_BYTES) -> tuple[EchoBlock, int, float]:
    """Decode and validate: (block, block_seq, raw_bits per pulse). Raises EchoMessageError."""
    num_samples = _check_layout(msg, max_bytes)
    records = np.frombuffer(msg.data, dtype=point_dtype(num_samples), count=msg.width)
    for name in SCALAR_FIELDS:
        bad = np.flatnonzero(~np.isfinite(records[name]))
        if bad.size:
            raise EchoMessageError(f"field {name}: non-finite value {records[name][bad[0]]!r} at pulse {bad[0]}")
    iq = records["iq"]
    if not np.all(np.isfinite(iq)):
        pulse = int(np.flatnonzero(~np.all(np.isfinite(iq), axis=1))[0])
        raise EchoMessageError(f"field iq: non-finite sample in pulse {pulse}")
    for name in ("block_seq", "presum", "sample_rate_hz", "raw_bits"):
        values = records[name]
        if np.any(values != values[0]):
            raise EchoMessageError(
                f"field {name}: differs between pulses of one block ({values.min()!r}..{values.max()!r})"
            )
    presum, rate, raw_bits = (
        int(records["presum"][0]),
        float(records["sample_rate_hz"][0]),
        float(records["raw_bits"][0]),
    )
    if presum < 1:
        raise EchoMessageError(f"field presum: must be >= 1, got {presum}")
    if rate <= 0.0:
        raise EchoMessageError(f"field sample_rate_hz: must be positive, got {rate!r}")
    if raw_bits < 0.0:
        raise EchoMessageError(f"field raw_bits: must be non-negative, got {raw_bits!r}")
    times = records["t_s"]
    if times.size > 1 and np.any(np.diff(times) <= 0.0):
        raise EchoMessageError("field t_s: pulse times are not strictly increasing")
    block = EchoBlock(
        t_s=times.copy(),
        apc_m=np.stack([records["x_m"], records["y_m"], records["z_m"]], axis=-1),
        range_start_m=records["range_start_m"].copy(),
        sample_rate_hz=rate,
        presum=presum,
        iq=np.ascontiguousarray(iq).view(np.complex64).reshape(msg.width, num_samples).copy(),
    )
    return block, int(records["block_seq"][0]), raw_bits


def _check_layout(msg: PointCloud2, max_bytes: int) -> int:
    """Validate geometry and fields of the cloud; returns Ns."""
    size = len(msg.data)
    if size > max_bytes:
        raise EchoMessageError(f"message of {size} bytes exceeds the limit of {max_bytes} bytes")
    if msg.is_bigendian:
        raise EchoMessageError("is_bigendian: true, the layout is little-endian")
    if msg.height != 1 or msg.width < 1:
        raise EchoMessageError(f"height x width = {msg.height} x {msg.width}, expected 1 x (pulses >= 1)")
    names = [f.name for f in msg.fields]
    wanted = list(SCALAR_FIELDS + COUNTER_FIELDS + ("iq",))
    if names != wanted:
        raise EchoMessageError(f"fields {names} are not {wanted}")
    iq_count = msg.fields[-1].count
    if iq_count < 2 or iq_count % 2:
        raise EchoMessageError(f"field iq: count {iq_count} is not a positive even number (2 Ns)")
    num_samples = iq_count // 2
    for field, (name, offset, datatype, count) in zip(msg.fields, expected_fields(num_samples)):
        if (field.offset, field.datatype, field.count) != (offset, datatype, count):
            raise EchoMessageError(
                f"field {name}: (offset, datatype, count) = ({field.offset}, {field.datatype}, "
                f"{field.count}), expected ({offset}, {datatype}, {count})"
            )
    step = point_dtype(num_samples).itemsize
    if msg.point_step != step:
        raise EchoMessageError(f"point_step {msg.point_step} != {step} for Ns = {num_samples}")
    if msg.row_step != step * msg.width:
        raise EchoMessageError(f"row_step {msg.row_step} != point_step x width = {step * msg.width}")
    if size != msg.row_step:
        raise EchoMessageError(f"data holds {size} bytes, row_step says {msg.row_step}")
    return num_samples
