"""/downlink/echo codec: round trip and every rejection names its defect."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from haps_interfaces.echo_codec import EchoMessageError, block_to_msg, msg_to_block, point_dtype
from haps_model.echo_block import EchoBlock
from sensor_msgs.msg import PointField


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
    assert [f.name for f in msg.fields] == [
        "t_s",
        "x_m",
        "y_m",
        "z_m",
        "range_start_m",
        "sample_rate_hz",
        "raw_bits",
        "block_seq",
        "presum",
        "iq",
    ]
    assert msg.fields[-1].count == 48 and msg.fields[-1].offset == 64 and msg.point_step == 64 + 8 * 24
    decoded, seq, bits = msg_to_block(msg)
    assert seq == 42 and bits == 3.3e6
    assert np.array_equal(decoded.iq, block.iq) and np.array_equal(decoded.t_s, block.t_s)
    assert np.array_equal(decoded.apc_m, block.apc_m) and np.array_equal(decoded.range_start_m, block.range_start_m)
    assert decoded.presum == 81 and decoded.sample_rate_hz == 1.2e8


def test_layout_is_the_documented_little_endian_record(block):
    msg = encode(block)
    raw = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(7, -1)
    assert raw[0, 0:8].view("<f8")[0] == block.t_s[0]
    assert raw[0, 56:60].view("<u4")[0] == 42 and raw[0, 60:64].view("<u4")[0] == 81
    assert raw[2, 64:68].view("<f4")[0] == block.iq[2, 0].real and raw[2, 68:72].view("<f4")[0] == block.iq[2, 0].imag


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
    "offset": (mutate_field(7, offset=60), "field block_seq"),
    "odd iq count": (mutate_field(9, count=47), "even"),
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


def test_size_limit(block):
    msg = encode(block)
    with pytest.raises(EchoMessageError, match="exceeds the limit"):
        msg_to_block(msg, max_bytes=len(msg.data) - 1)
    assert msg_to_block(msg, max_bytes=len(msg.data))[1] == 42
