"""The units' datagram (positioning/readings_wire.py): its byte layout, round trips, and malformed input refused."""

import math
import struct

import numpy as np
import pytest

from positioning.readings_wire import (
    MarkerReading,
    ReadingsArrays,
    ReadingsFrame,
    Window,
    WindowsFrame,
    WireError,
    decode,
    decode_arrays,
    encode,
)

FRAME = ReadingsFrame(2, 7, 123_456_789_000, (MarkerReading(2100, 160.5, 113.0, 64), MarkerReading(2200, 3.5, 239.0, 1)))


def test_byte_layout_is_the_documented_one():
    """Header: magic QU, version 2, kind 1, unit 2, n 2 (u16), frame 7 (u32), time (u64), little-endian; then
    per reading frequency u16, u f32, v f32, area u16: 19 + 2 x 12 bytes."""
    data = encode(FRAME)
    assert len(data) == 19 + 2 * 12
    assert data[:7] == b"QU\x02\x01\x02\x02\x00"
    assert data[7:11] == (7).to_bytes(4, "little") and data[11:19] == (123_456_789_000).to_bytes(8, "little")
    assert data[19:31] == (2100).to_bytes(2, "little") + bytes.fromhex("00802043") + bytes.fromhex("0000e242") + \
        (64).to_bytes(2, "little")  # 160.5 and 113.0 as float32


def test_round_trips():
    """Half-pixel centres and areas come back exactly, also as arrays; an empty frame and a full one (4096
    readings: 100 vehicles' markers need 400) too; predicted windows to float32 precision."""
    assert decode(encode(FRAME)) == FRAME
    empty = ReadingsFrame(0, 2**32 - 1, 0, ())
    assert decode(encode(empty)) == empty
    rng = np.random.default_rng(1)
    full = ReadingsFrame(255, 1, 2**64 - 1, tuple(MarkerReading(int(f), float(u), float(v), int(a)) for f, u, v, a in
                                                  zip(rng.choice(65536, 4096, replace=False),
                                                      rng.integers(0, 640, 4096) / 2,
                                                      rng.integers(0, 480, 4096) / 2, rng.integers(1, 1025, 4096))))
    assert decode(encode(full)) == full
    arrays = decode_arrays(encode(full))
    assert isinstance(arrays, ReadingsArrays) and arrays[:3] == full[:3]
    assert arrays.records.tolist() == [tuple(r) for r in full.readings]
    windows = WindowsFrame(3, 41, 980_000_000, (Window(2300, 12.345678, 200.0001), Window(5900, 319.99, 0.0)))
    back = decode(encode(windows))
    assert isinstance(back, WindowsFrame) and back[:3] == windows[:3]
    for got, sent in zip(back.windows, windows.windows, strict=True):
        assert got.marker_id == sent.marker_id
        assert got.u == pytest.approx(sent.u, abs=1e-4) and got.v == pytest.approx(sent.v, abs=1e-4)
    none = WindowsFrame(1, 5, 100, ())
    assert decode(encode(none)) == none


@pytest.mark.parametrize("data, reason", [
    (b"", "shorter"),
    (encode(FRAME)[:18], "shorter"),
    (b"QX" + encode(FRAME)[2:], "magic"),
    (encode(FRAME)[:2] + b"\x01" + encode(FRAME)[3:], "version"),  # version 1, n a u8
    (encode(FRAME)[:3] + b"\x09" + encode(FRAME)[4:], "kind"),
    (encode(FRAME)[:-1], "expected"),
    (encode(FRAME) + b"\x00", "expected"),
    (encode(FRAME)[:5] + b"\x03" + encode(FRAME)[6:], "expected"),  # n says 3 records, 2 follow
    (encode(FRAME)[:5] + (4097).to_bytes(2, "little") + encode(FRAME)[7:], "at most 4096"),
    (encode(FRAME)[:21] + struct.pack("<f", math.nan) + encode(FRAME)[25:], "finite"),
    (encode(FRAME)[:25] + struct.pack("<f", math.inf) + encode(FRAME)[29:], "finite"),
    (encode(FRAME)[:29] + b"\x00\x00" + encode(FRAME)[31:], "area"),
    (encode(FRAME)[:21] + struct.pack("<f", -0.5) + encode(FRAME)[25:], "off the 320 x 240 panel"),
    (encode(FRAME)[:21] + struct.pack("<f", 320.5) + encode(FRAME)[25:], "off the 320 x 240 panel"),
    (encode(FRAME)[:25] + struct.pack("<f", 240.5) + encode(FRAME)[29:], "off the 320 x 240 panel"),
    (encode(FRAME)[:25] + struct.pack("<f", 3e38) + encode(FRAME)[29:], "off the 320 x 240 panel"),
    (encode(FRAME)[:31] + encode(FRAME)[19:21] + encode(FRAME)[33:], "twice"),  # reading 2 has reading 1's id
    (encode(WindowsFrame(0, 0, 0, (Window(7, 1.0, 1.0),)))[:21] + struct.pack("<f", -1e9) +
     encode(WindowsFrame(0, 0, 0, (Window(7, 1.0, 1.0),)))[25:], "off the 320 x 240 panel"),
])
def test_malformed_datagrams_are_refused(data, reason):
    with pytest.raises(WireError, match=reason):
        decode(data)


@pytest.mark.parametrize("msg", [
    ReadingsFrame(256, 0, 0, ()),  # unit id is a u8
    ReadingsFrame(0, 2**32, 0, ()),  # the frame counter wraps at 2^32: the sender's job
    ReadingsFrame(0, 0, -1, ()),
    ReadingsFrame(0, 0, 0, (MarkerReading(70000, 1.0, 1.0, 4),)),
    ReadingsFrame(0, 0, 0, (MarkerReading(2000, 1.0, 1.0, 0),)),
    ReadingsFrame(0, 0, 0, tuple(MarkerReading(2000 + k, 1.0, 1.0, 4) for k in range(4097))),
    WindowsFrame(0, 0, 0, (Window(-1, 1.0, 1.0),)),
])
def test_out_of_range_fields_are_not_encoded(msg):
    with pytest.raises(WireError):
        encode(msg)
