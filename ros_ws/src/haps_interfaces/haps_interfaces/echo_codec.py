"""Echo blocks <-> sensor_msgs/PointCloud2 (``/downlink/echo``, docs/interfaces.md).

One message is one link block: one "point" (record) per presummed pulse of every gate the block carries,
little-endian, fields in this order: t_s, x_m, y_m, z_m, range_start_m, sample_rate_hz, raw_bits,
ref_x_m, ref_y_m, aim_x_m, aim_y_m (FLOAT64), block_seq, presum, gate (UINT32), iq (FLOAT32, count 2 Ns,
interleaved I, Q). Records are grouped by gate (each gate one contiguous run; 0 = the CSAR scene at the map
origin, k >= 1 = coverage tile k - 1); within a gate t_s is strictly increasing and presum, sample rate,
reference point are constant. raw_bits of every record is the block's raw volume over its record count, so
the records sum to the raw bits the block stands for on the link. A block with no gate is one placeholder
record with gate ``NO_GATE`` and zero iq. aim_x_m / aim_y_m are NaN on every record of a gate whose aim is
not known (EchoBlock.aim_m None). Encoding and decoding go through one numpy structured dtype (no per-pulse
loops). Decoding also accepts the layout before the gates (no ref/aim/gate fields, one gate: 0, the origin,
aim not known), so older recordings replay. A received message is validated field by field; any defect
raises EchoMessageError naming it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from haps_model.echo_block import EchoBlock
from sensor_msgs.msg import PointCloud2, PointField

from .topics import MAP_FRAME

SCALAR_FIELDS = (
    "t_s",
    "x_m",
    "y_m",
    "z_m",
    "range_start_m",
    "sample_rate_hz",
    "raw_bits",
    "ref_x_m",
    "ref_y_m",
    "aim_x_m",
    "aim_y_m",
)
COUNTER_FIELDS = ("block_seq", "presum", "gate")
HEADER_BYTES = 8 * len(SCALAR_FIELDS) + 4 * len(COUNTER_FIELDS)  # offset of iq
# the layout before issue 12 (decoded, never written)
OLD_SCALAR_FIELDS = ("t_s", "x_m", "y_m", "z_m", "range_start_m", "sample_rate_hz", "raw_bits")
OLD_COUNTER_FIELDS = ("block_seq", "presum")
NO_GATE = 0xFFFFFFFF  # gate of the placeholder record of a block that carries no gate
DEFAULT_MAX_BYTES = 64 * 1024 * 1024


class EchoMessageError(ValueError):
    """A /downlink/echo message does not follow the documented layout or holds invalid values."""


def point_dtype(num_samples: int, old: bool = False) -> np.dtype:
    """The packed little-endian record of one pulse with ``num_samples`` complex samples (``old``: the
    layout without ref/aim/gate)."""
    scalars, counters = (OLD_SCALAR_FIELDS, OLD_COUNTER_FIELDS) if old else (SCALAR_FIELDS, COUNTER_FIELDS)
    fields: list[tuple] = [(name, "<f8") for name in scalars] + [(name, "<u4") for name in counters]
    fields.append(("iq", "<f4", (2 * num_samples,)))
    return np.dtype(fields)


def expected_fields(num_samples: int, old: bool = False) -> list[tuple[str, int, int, int]]:
    """(name, offset, datatype, count) of every PointField, in order."""
    scalars, counters = (OLD_SCALAR_FIELDS, OLD_COUNTER_FIELDS) if old else (SCALAR_FIELDS, COUNTER_FIELDS)
    out = [(name, 8 * i, PointField.FLOAT64, 1) for i, name in enumerate(scalars)]
    out += [(name, 8 * len(scalars) + 4 * i, PointField.UINT32, 1) for i, name in enumerate(counters)]
    out.append(("iq", 8 * len(scalars) + 4 * len(counters), PointField.FLOAT32, 2 * num_samples))
    return out


# --------------------------------------------------------------------------- encoding


def blocks_to_msg(blocks: Sequence[EchoBlock], block_seq: int, block_raw_bits: float, stamp) -> PointCloud2:
    """Encode one link block holding ``blocks`` (one per gate, any order of distinct gates; none: a placeholder
    record). ``block_raw_bits`` is the raw volume the block stands for; ``stamp`` a builtin_interfaces/Time
    (delivery sim time). ValueError names what cannot be encoded."""
    count = sum(b.num_pulses for b in blocks)
    bits = float(block_raw_bits)
    if not (np.isfinite(bits) and bits >= 0.0):
        raise ValueError(f"block_raw_bits: must be finite and >= 0, got {block_raw_bits!r}")
    return _encode(blocks, block_seq, bits / max(count, 1), stamp)


def block_to_msg(block: EchoBlock, block_seq: int, raw_bits_per_pulse: float, stamp) -> PointCloud2:
    """Encode one block of one gate with ``raw_bits_per_pulse`` on every record (exactly)."""
    return _encode([block], block_seq, float(raw_bits_per_pulse), stamp)


def _encode(blocks: Sequence[EchoBlock], block_seq: int, bits_per_record: float, stamp) -> PointCloud2:
    if not 0 <= int(block_seq) < 2**32:
        raise ValueError(f"block_seq: {block_seq!r} does not fit UINT32")
    gates = [int(b.gate) for b in blocks]
    if len(set(gates)) != len(gates):
        raise ValueError(f"gates {gates}: a gate appears more than once in one block")
    sizes = {int(b.iq.shape[1]) for b in blocks}
    if len(sizes) > 1:
        raise ValueError(f"gates {gates} have {sorted(sizes)} samples per pulse: one message holds one Ns")
    ns = sizes.pop() if sizes else 1
    parts = [_records(b, ns) for b in blocks if b.num_pulses] or [_placeholder(stamp)]
    records = np.concatenate(parts)
    records["raw_bits"] = bits_per_record
    records["block_seq"] = int(block_seq)
    msg = PointCloud2()
    msg.header.stamp = stamp
    msg.header.frame_id = MAP_FRAME
    msg.height = 1
    msg.width = records.size
    msg.fields = [PointField(name=n, offset=o, datatype=d, count=c) for n, o, d, c in expected_fields(ns)]
    msg.is_bigendian = False
    msg.point_step = records.dtype.itemsize
    msg.row_step = msg.point_step * records.size
    msg.data = records.tobytes()
    msg.is_dense = True
    return msg


def _records(block: EchoBlock, ns: int) -> np.ndarray:
    pulses = block.num_pulses
    gate = int(block.gate)
    if not 0 <= gate < NO_GATE:
        raise ValueError(f"gate: {gate!r} outside 0..{NO_GATE - 1} (UINT32, {NO_GATE} is the no-gate placeholder)")
    reference = np.asarray(block.reference_m, dtype=float).reshape(-1)
    if reference.shape != (3,) or reference[2] != 0.0:
        raise ValueError(f"gate {gate}: reference_m {reference.tolist()} is not a ground point (x, y, 0)")
    records = np.zeros(pulses, dtype=point_dtype(ns))
    records["t_s"] = block.t_s
    records["x_m"], records["y_m"], records["z_m"] = block.apc_m[:, 0], block.apc_m[:, 1], block.apc_m[:, 2]
    records["range_start_m"] = block.range_start_m
    records["sample_rate_hz"] = block.sample_rate_hz
    records["ref_x_m"], records["ref_y_m"] = reference[0], reference[1]
    if block.aim_m is None:
        records["aim_x_m"] = records["aim_y_m"] = np.nan
    else:
        aim = np.asarray(block.aim_m, dtype=float)
        if aim.shape != (pulses, 3) or np.any(aim[:, 2] != 0.0):
            raise ValueError(f"gate {gate}: aim_m must be ({pulses}, 3) ground points (z = 0), got shape {aim.shape}")
        records["aim_x_m"], records["aim_y_m"] = aim[:, 0], aim[:, 1]
    records["presum"] = int(block.presum)
    records["gate"] = gate
    iq = np.ascontiguousarray(block.iq, dtype=np.complex64)
    records["iq"] = iq.view(np.float32).reshape(pulses, 2 * ns)
    return records


def _placeholder(stamp) -> np.ndarray:
    """The one record of a block without a gate: stamped at the delivery time, zero iq and geometry."""
    records = np.zeros(1, dtype=point_dtype(1))
    records["t_s"] = float(stamp.sec) + 1e-9 * float(stamp.nanosec)
    records["gate"] = NO_GATE
    return records


# --------------------------------------------------------------------------- decoding


def msg_to_blocks(msg: PointCloud2, max_bytes: int = DEFAULT_MAX_BYTES) -> tuple[list[EchoBlock], int, float]:
    """Decode and validate: (one EchoBlock per gate in message order, block_seq, the block's raw bits).
    A placeholder (no gate) gives []. Raises EchoMessageError naming the defect."""
    blocks, seq, bits_per_record, records = _decode(msg, max_bytes)
    return blocks, seq, bits_per_record * records


def msg_to_block(msg: PointCloud2, max_bytes: int = DEFAULT_MAX_BYTES) -> tuple[EchoBlock, int, float]:
    """Decode a message of exactly one gate: (block, block_seq, raw_bits per pulse). Raises EchoMessageError
    (also for a message of several gates or none: use ``msg_to_blocks``)."""
    blocks, seq, bits_per_record, _ = _decode(msg, max_bytes)
    if len(blocks) != 1:
        gates = [b.gate for b in blocks] or [NO_GATE]
        raise EchoMessageError(f"field gate: message holds gates {gates}, msg_to_block takes exactly one")
    return blocks[0], seq, bits_per_record


def _decode(msg: PointCloud2, max_bytes: int) -> tuple[list[EchoBlock], int, float, int]:
    """(blocks, block_seq, raw bits per record, records)."""
    num_samples, old = _check_layout(msg, max_bytes)
    records = np.frombuffer(msg.data, dtype=point_dtype(num_samples, old), count=msg.width)
    for name in OLD_SCALAR_FIELDS + (() if old else ("ref_x_m", "ref_y_m")):
        bad = np.flatnonzero(~np.isfinite(records[name]))
        if bad.size:
            raise EchoMessageError(
                f"field {name}: non-finite value {records[name][bad[0]].item()!r} at record {bad[0]}"
            )
    iq = records["iq"]
    if not np.all(np.isfinite(iq)):
        pulse = int(np.flatnonzero(~np.all(np.isfinite(iq), axis=1))[0])
        raise EchoMessageError(f"field iq: non-finite sample in pulse {pulse}")
    for name in ("block_seq", "raw_bits"):
        _constant(records[name], name, "records of one block")
    seq, bits = int(records["block_seq"][0]), float(records["raw_bits"][0])
    if bits < 0.0:
        raise EchoMessageError(f"field raw_bits: must be non-negative, got {bits!r}")
    gates = np.zeros(records.size, dtype=np.int64) if old else records["gate"].astype(np.int64)
    if np.any(gates == NO_GATE):
        if records.size != 1:
            raise EchoMessageError(
                f"field gate: the no-gate placeholder {NO_GATE} among {records.size} records (it must be alone)"
            )
        if np.any(iq != 0.0):
            raise EchoMessageError(f"field iq: the no-gate placeholder (gate {NO_GATE}) holds non-zero samples")
        return [], seq, bits, 1
    starts = np.concatenate([[0], np.flatnonzero(np.diff(gates)) + 1])
    run_gates = gates[starts]
    if np.unique(run_gates).size != run_gates.size:
        raise EchoMessageError(f"field gate: records are not grouped by gate (runs of gates {run_gates.tolist()})")
    bounds = np.append(starts, records.size)
    blocks = [
        _gate_block(records[a:b], int(gate), num_samples, old) for gate, a, b in zip(run_gates, bounds[:-1], bounds[1:])
    ]
    return blocks, seq, bits, int(records.size)


def _constant(values: np.ndarray, name: str, where: str) -> None:
    if np.any(values != values[0]):
        raise EchoMessageError(
            f"field {name}: differs between {where} ({values.min().item()!r}..{values.max().item()!r})"
        )


def _gate_block(records: np.ndarray, gate: int, num_samples: int, old: bool) -> EchoBlock:
    where = f"pulses of gate {gate}"
    for name in ("presum", "sample_rate_hz") + (() if old else ("ref_x_m", "ref_y_m")):
        _constant(records[name], name, where)
    presum, rate = int(records["presum"][0]), float(records["sample_rate_hz"][0])
    if presum < 1:
        raise EchoMessageError(f"field presum: must be >= 1, got {presum} (gate {gate})")
    if rate <= 0.0:
        raise EchoMessageError(f"field sample_rate_hz: must be positive, got {rate!r} (gate {gate})")
    times = records["t_s"]
    if times.size > 1 and np.any(np.diff(times) <= 0.0):
        raise EchoMessageError(f"field t_s: pulse times of gate {gate} are not strictly increasing")
    reference, aim = np.zeros(3), None
    if not old:
        reference = np.array([records["ref_x_m"][0], records["ref_y_m"][0], 0.0])
        aim_xy = np.stack([records["aim_x_m"], records["aim_y_m"]], axis=-1)
        known = np.isfinite(aim_xy)
        if not np.all(known):
            if np.any(known) or not np.all(np.isnan(aim_xy)):
                bad = int(np.flatnonzero(~np.all(known, axis=1))[0])
                raise EchoMessageError(
                    f"field aim_x_m/aim_y_m: non-finite aim {aim_xy[bad].tolist()} at pulse {bad} of gate {gate} "
                    "(NaN on every pulse of a gate = aim not known; nothing else)"
                )
        else:
            aim = np.column_stack([aim_xy, np.zeros(times.size)])
    return EchoBlock(
        t_s=times.copy(),
        apc_m=np.stack([records["x_m"], records["y_m"], records["z_m"]], axis=-1),
        range_start_m=records["range_start_m"].copy(),
        sample_rate_hz=rate,
        presum=presum,
        iq=np.ascontiguousarray(records["iq"]).view(np.complex64).reshape(times.size, num_samples).copy(),
        gate=gate,
        reference_m=reference,
        aim_m=aim,
    )


def _check_layout(msg: PointCloud2, max_bytes: int) -> tuple[int, bool]:
    """Validate geometry and fields of the cloud; returns (Ns, whether it is the old layout)."""
    size = len(msg.data)
    if size > max_bytes:
        raise EchoMessageError(f"message of {size} bytes exceeds the limit of {max_bytes} bytes")
    if msg.is_bigendian:
        raise EchoMessageError("is_bigendian: true, the layout is little-endian")
    if msg.height != 1 or msg.width < 1:
        raise EchoMessageError(f"height x width = {msg.height} x {msg.width}, expected 1 x (records >= 1)")
    names = [f.name for f in msg.fields]
    wanted = list(SCALAR_FIELDS + COUNTER_FIELDS + ("iq",))
    old = names == list(OLD_SCALAR_FIELDS + OLD_COUNTER_FIELDS + ("iq",))
    if names != wanted and not old:
        raise EchoMessageError(f"fields {names} are not {wanted} (nor the layout before gates)")
    iq_count = msg.fields[-1].count
    if iq_count < 2 or iq_count % 2:
        raise EchoMessageError(f"field iq: count {iq_count} is not a positive even number (2 Ns)")
    num_samples = iq_count // 2
    for field, (name, offset, datatype, count) in zip(msg.fields, expected_fields(num_samples, old)):
        if (field.offset, field.datatype, field.count) != (offset, datatype, count):
            raise EchoMessageError(
                f"field {name}: (offset, datatype, count) = ({field.offset}, {field.datatype}, "
                f"{field.count}), expected ({offset}, {datatype}, {count})"
            )
    step = point_dtype(num_samples, old).itemsize
    if msg.point_step != step:
        raise EchoMessageError(f"point_step {msg.point_step} != {step} for Ns = {num_samples}")
    if msg.row_step != step * msg.width:
        raise EchoMessageError(f"row_step {msg.row_step} != point_step x width = {step * msg.width}")
    if size != msg.row_step:
        raise EchoMessageError(f"data holds {size} bytes, row_step says {msg.row_step}")
    return num_samples, old
