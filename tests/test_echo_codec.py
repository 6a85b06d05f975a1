"""/downlink/echo codec: round trips (one gate, several gates, the no-gate placeholder, the layout before
gates) and every rejection names its defect."""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from haps_interfaces.echo_codec import (
    NO_GATE,
    EchoMessageError,
    block_to_msg,
    blocks_to_msg,
    msg_to_block,
    msg_to_blocks,
    point_dtype,
)
from haps_model.echo_block import EchoBlock
from sensor_msgs.msg import PointCloud2, PointField

NEW_FIELDS = [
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
    "block_seq",
    "presum",
    "gate",
    "iq",
]
IQ_OFFSET = 11 * 8 + 3 * 4  # eleven FLOAT64, three UINT32


@pytest.fixture
def block():
    rng = np.random.default_rng(0)
    pulses, ns = 7, 24
    iq = (rng.standard_normal((pulses, ns)) + 1j * rng.standard_normal((pulses, ns))).astype(np.complex64)
    return EchoBlock(
        t_s=100.0 + 0.08 * np.arange(pulses),
        apc_m=rng.normal(size=(pulses, 3)) * 1e4,
        range_start_m=22000.0 + np.arange(pulses),
        sample_rate_hz=1.2e8,
        presum=81,
        iq=iq,
    )


def encode(block, seq=42, bits=3.3e6):
    return block_to_msg(block, seq, bits, Time(sec=12, nanosec=5))


def test_round_trip(block):
    msg = encode(block)
    assert msg.header.frame_id == "map" and msg.height == 1 and msg.width == 7 and msg.is_dense
    assert [f.name for f in msg.fields] == NEW_FIELDS
    assert msg.fields[-1].count == 48 and msg.fields[-1].offset == IQ_OFFSET and msg.point_step == IQ_OFFSET + 8 * 24
    decoded, seq, bits = msg_to_block(msg)
    assert seq == 42 and bits == 3.3e6
    assert np.array_equal(decoded.iq, block.iq) and np.array_equal(decoded.t_s, block.t_s)
    assert np.array_equal(decoded.apc_m, block.apc_m) and np.array_equal(decoded.range_start_m, block.range_start_m)
    assert decoded.presum == 81 and decoded.sample_rate_hz == 1.2e8
    assert decoded.gate == 0 and np.array_equal(decoded.reference_m, np.zeros(3)) and decoded.aim_m is None


def test_layout_is_the_documented_little_endian_record(block):
    msg = encode(block)
    raw = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(7, -1)
    assert raw[0, 0:8].view("<f8")[0] == block.t_s[0] and raw[0, 48:56].view("<f8")[0] == 3.3e6
    assert np.isnan(raw[0, 72:80].view("<f8")[0])  # aim not known
    assert raw[0, 88:92].view("<u4")[0] == 42 and raw[0, 92:96].view("<u4")[0] == 81
    assert raw[0, 96:100].view("<u4")[0] == 0  # gate: the CSAR scene
    assert raw[2, 100:104].view("<f4")[0] == block.iq[2, 0].real
    assert raw[2, 104:108].view("<f4")[0] == block.iq[2, 0].imag


def _with_data(msg, records):
    msg.data = records.tobytes()
    return msg


def _records(msg, ns=24):
    return np.frombuffer(bytes(msg.data), dtype=point_dtype(ns)).copy()


def mutate_field(index, **changes):
    def apply(msg):
        f = msg.fields[index]
        msg.fields[index] = PointField(
            name=changes.get("name", f.name),
            offset=changes.get("offset", f.offset),
            datatype=changes.get("datatype", f.datatype),
            count=changes.get("count", f.count),
        )
        return msg

    return apply


def set_value(name, pulse, value):
    def apply(msg):
        rec = _records(msg)
        rec[name][pulse] = value
        return _with_data(msg, rec)

    return apply


CASES = {
    "field name": (mutate_field(3, name="z"), "fields"),
    "datatype": (mutate_field(1, datatype=PointField.FLOAT32), "field x_m"),
    "offset": (mutate_field(11, offset=60), "field block_seq"),
    "gate datatype": (mutate_field(13, datatype=PointField.FLOAT32), "field gate"),
    "odd iq count": (mutate_field(14, count=47), "even"),
    "point_step": (lambda m: setattr(m, "point_step", m.point_step + 4) or m, "point_step"),
    "row_step": (lambda m: setattr(m, "row_step", m.row_step - 1) or m, "row_step"),
    "truncated data": (lambda m: setattr(m, "data", bytes(m.data)[:-8]) or m, "data holds"),
    "big endian": (lambda m: setattr(m, "is_bigendian", True) or m, "little-endian"),
    "height": (lambda m: setattr(m, "height", 2) or m, "height"),
    "nan time": (set_value("t_s", 3, math.nan), "field t_s: non-finite"),
    "inf position": (set_value("y_m", 0, math.inf), "field y_m"),
    "nan sample": (set_value("iq", 5, math.nan), "field iq: non-finite sample in pulse 5"),
    "block_seq varies": (set_value("block_seq", 2, 43), "block_seq: differs"),
    "presum varies": (set_value("presum", 6, 80), "presum: differs"),
    "zero presum": (lambda m: _with_data(m, _set_all(_records(m), "presum", 0)), "presum: must be >= 1"),
    "times not increasing": (set_value("t_s", 4, 0.0), "not strictly increasing"),
    "negative raw bits": (lambda m: _with_data(m, _set_all(_records(m), "raw_bits", -1.0)), "raw_bits"),
    "raw bits vary": (set_value("raw_bits", 1, 1.0), "raw_bits: differs"),
    "nan reference": (set_value("ref_x_m", 2, math.nan), "field ref_x_m: non-finite value nan at record 2"),
    "reference varies": (set_value("ref_y_m", 3, 5.0), "ref_y_m: differs between pulses of gate 0"),
    "partly known aim": (set_value("aim_x_m", 1, 10.0), "aim_x_m/aim_y_m: non-finite aim"),
    "gates not grouped": (set_value("gate", 3, 5), r"not grouped by gate \(runs of gates \[0, 5, 0\]\)"),
    "placeholder among records": (set_value("gate", 0, NO_GATE), "placeholder 4294967295 among 7 records"),
}


def _set_all(records, name, value):
    records[name] = value
    return records


@pytest.mark.parametrize("case", sorted(CASES))
def test_rejections_name_the_defect(block, case):
    mutate, match = CASES[case]
    msg = mutate(copy.deepcopy(encode(block)))
    with pytest.raises(EchoMessageError, match=match):
        msg_to_block(msg)


def _gate_block(gate, pulses, ns, t0, presum, rng, aim=True):
    apc = rng.normal(size=(pulses, 3)) * 1e4
    reference = np.array([rng.normal() * 1e4, rng.normal() * 1e4, 0.0])
    iq = (rng.standard_normal((pulses, ns)) + 1j * rng.standard_normal((pulses, ns))).astype(np.complex64)
    return EchoBlock(
        t_s=t0 + 0.05 * presum * np.arange(pulses),
        apc_m=apc,
        range_start_m=30000.0 + np.arange(pulses),
        sample_rate_hz=1.2e8,
        presum=presum,
        iq=iq,
        gate=gate,
        reference_m=reference,
        aim_m=np.column_stack([rng.normal(size=(pulses, 2)) * 1e4, np.zeros(pulses)]) if aim else None,
    )


def test_several_gates_round_trip_and_share_the_raw_volume():
    rng = np.random.default_rng(1)
    # the CSAR gate and two tiles; times overlap between gates (each gate has its own grid)
    blocks = [
        _gate_block(0, 5, 16, 200.0, 81, rng),
        _gate_block(7, 3, 16, 200.1, 40, rng),
        _gate_block(3, 4, 16, 199.9, 55, rng, aim=False),
    ]
    msg = blocks_to_msg(blocks, 9, 1.2e7, Time(sec=201))
    assert msg.width == 12 and [f.name for f in msg.fields] == NEW_FIELDS
    decoded, seq, bits = msg_to_blocks(msg)
    assert seq == 9 and bits == pytest.approx(1.2e7, rel=1e-15)
    assert _records(msg, 16)["raw_bits"][0] == 1.2e7 / 12  # every record carries its share
    assert [b.gate for b in decoded] == [0, 7, 3]  # message order
    for got, sent in zip(decoded, blocks):
        for name in ("t_s", "apc_m", "range_start_m", "iq", "reference_m"):
            assert np.array_equal(getattr(got, name), getattr(sent, name)), name
        assert got.presum == sent.presum and got.sample_rate_hz == sent.sample_rate_hz
        assert (got.aim_m is None) == (sent.aim_m is None)
        if sent.aim_m is not None:
            assert np.array_equal(got.aim_m, sent.aim_m)
    with pytest.raises(EchoMessageError, match=r"holds gates \[0, 7, 3\], msg_to_block takes exactly one"):
        msg_to_block(msg)
    with pytest.raises(ValueError, match="appears more than once"):
        blocks_to_msg([blocks[0], blocks[0]], 9, 1.0, Time(sec=201))
    with pytest.raises(ValueError, match=r"\[16, 24\] samples per pulse"):
        blocks_to_msg([blocks[0], _gate_block(2, 2, 24, 0.0, 1, rng)], 9, 1.0, Time(sec=201))
    with pytest.raises(ValueError, match="not a ground point"):
        blocks_to_msg([dataclasses.replace(blocks[1], reference_m=np.array([1.0, 2.0, 3.0]))], 9, 1.0, Time(sec=1))


def test_a_block_without_gates_is_one_placeholder_record():
    msg = blocks_to_msg([], 17, 5.5e6, Time(sec=300, nanosec=500_000_000))
    assert msg.width == 1 and msg.fields[-1].count == 2
    records = _records(msg, 1)
    assert records["gate"][0] == NO_GATE == 0xFFFFFFFF and records["t_s"][0] == 300.5
    assert np.all(records["iq"] == 0.0)
    assert msg_to_blocks(msg) == ([], 17, 5.5e6)
    with pytest.raises(EchoMessageError, match=r"holds gates \[4294967295\]"):
        msg_to_block(msg)
    records["iq"][0, 1] = 1.0
    with pytest.raises(EchoMessageError, match="placeholder .* holds non-zero samples"):
        msg_to_blocks(_with_data(msg, records))


def _old_layout_msg(block, seq, bits):
    """A message as written before the gates (fields written out here, not from the codec)."""
    pulses, ns = block.iq.shape
    names = ["t_s", "x_m", "y_m", "z_m", "range_start_m", "sample_rate_hz", "raw_bits"]
    dtype = np.dtype([(n, "<f8") for n in names] + [("block_seq", "<u4"), ("presum", "<u4"), ("iq", "<f4", (2 * ns,))])
    rec = np.zeros(pulses, dtype=dtype)
    rec["t_s"], rec["range_start_m"], rec["sample_rate_hz"] = block.t_s, block.range_start_m, block.sample_rate_hz
    rec["x_m"], rec["y_m"], rec["z_m"] = block.apc_m.T
    rec["raw_bits"], rec["block_seq"], rec["presum"] = bits, seq, block.presum
    rec["iq"] = block.iq.view(np.float32).reshape(pulses, 2 * ns)
    msg = PointCloud2(height=1, width=pulses, is_bigendian=False, point_step=dtype.itemsize, is_dense=True)
    msg.row_step = dtype.itemsize * pulses
    offsets = [8 * i for i in range(7)] + [56, 60]
    kinds = [PointField.FLOAT64] * 7 + [PointField.UINT32] * 2
    msg.fields = [
        PointField(name=n, offset=o, datatype=k, count=1)
        for n, o, k in zip(names + ["block_seq", "presum"], offsets, kinds)
    ]
    msg.fields.append(PointField(name="iq", offset=64, datatype=PointField.FLOAT32, count=2 * ns))
    msg.data = rec.tobytes()
    return msg


def test_the_layout_before_gates_still_decodes(block):
    msg = _old_layout_msg(block, 5, 2.5e6)
    decoded, seq, bits = msg_to_block(msg)
    assert seq == 5 and bits == 2.5e6
    assert decoded.gate == 0 and np.array_equal(decoded.reference_m, np.zeros(3)) and decoded.aim_m is None
    assert np.array_equal(decoded.iq, block.iq) and np.array_equal(decoded.apc_m, block.apc_m)
    blocks, seq, total = msg_to_blocks(msg)
    assert len(blocks) == 1 and total == 2.5e6 * 7
    rec = np.frombuffer(bytes(msg.data), dtype=point_dtype(24, old=True)).copy()
    rec["presum"][2] = 3
    with pytest.raises(EchoMessageError, match="presum: differs between pulses of gate 0"):
        msg_to_blocks(_with_data(msg, rec))


def test_size_limit(block):
    msg = encode(block)
    with pytest.raises(EchoMessageError, match="exceeds the limit"):
        msg_to_block(msg, max_bytes=len(msg.data) - 1)
    assert msg_to_block(msg, max_bytes=len(msg.data))[1] == 42
