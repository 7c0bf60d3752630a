"""The units' datagram (positioning/readings_wire.py): its byte layout, round trips, and malformed input refused."""

import math
import struct

import numpy as np
import pytest

from positioning.readings_wire import (
    MarkerReading,
    ReadingsFrame,
    Window,
    WindowsFrame,
    WireError,
    decode,
    encode,
)

FRAME = ReadingsFrame(2, 7, 123_456_789_000, (MarkerReading(2100, 160.5, 113.0, 64), MarkerReading(2200, 3.5, 239.0, 1)))


def test_byte_layout_is_the_documented_one():
    """Header: magic QU, version 1, kind 1, unit 2, n 2, frame 7 (u32), time (u64), little-endian; then per
    reading frequency u16, u f32, v f32, area u16: 18 + 2 x 12 bytes."""
    data = encode(FRAME)
    assert len(data) == 18 + 2 * 12
    assert data[:6] == b"QU\x01\x01\x02\x02"
    assert data[6:10] == (7).to_bytes(4, "little") and data[10:18] == (123_456_789_000).to_bytes(8, "little")
    assert data[18:30] == (2100).to_bytes(2, "little") + bytes.fromhex("00802043") + bytes.fromhex("0000e242") + \
        (64).to_bytes(2, "little")  # 160.5 and 113.0 as float32


def test_round_trips():
    """Half-pixel centres and areas come back exactly; an empty frame and a full one (255 readings) too;
    predicted windows to float32 precision."""
    assert decode(encode(FRAME)) == FRAME
    empty = ReadingsFrame(0, 2**32 - 1, 0, ())
    assert decode(encode(empty)) == empty
    rng = np.random.default_rng(1)
    full = ReadingsFrame(255, 1, 2**64 - 1, tuple(MarkerReading(int(f), float(u), float(v), int(a)) for f, u, v, a in
                                                  zip(rng.choice(65536, 255, replace=False),
                                                      rng.integers(0, 640, 255) / 2,
                                                      rng.integers(0, 480, 255) / 2, rng.integers(1, 1025, 255))))
    assert decode(encode(full)) == full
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
    (encode(FRAME)[:17], "shorter"),
    (b"QX" + encode(FRAME)[2:], "magic"),
    (encode(FRAME)[:2] + b"\x02" + encode(FRAME)[3:], "version"),
    (encode(FRAME)[:3] + b"\x09" + encode(FRAME)[4:], "kind"),
    (encode(FRAME)[:-1], "expected"),
    (encode(FRAME) + b"\x00", "expected"),
    (encode(FRAME)[:5] + b"\x03" + encode(FRAME)[6:], "expected"),  # n says 3 records, 2 follow
    (encode(FRAME)[:20] + struct.pack("<f", math.nan) + encode(FRAME)[24:], "finite"),
    (encode(FRAME)[:24] + struct.pack("<f", math.inf) + encode(FRAME)[28:], "finite"),
    (encode(FRAME)[:28] + b"\x00\x00" + encode(FRAME)[30:], "area"),
    (encode(FRAME)[:20] + struct.pack("<f", -0.5) + encode(FRAME)[24:], "off the 320 x 240 panel"),
    (encode(FRAME)[:20] + struct.pack("<f", 320.5) + encode(FRAME)[24:], "off the 320 x 240 panel"),
    (encode(FRAME)[:24] + struct.pack("<f", 240.5) + encode(FRAME)[28:], "off the 320 x 240 panel"),
    (encode(FRAME)[:24] + struct.pack("<f", 3e38) + encode(FRAME)[28:], "off the 320 x 240 panel"),
    (encode(FRAME)[:30] + encode(FRAME)[18:20] + encode(FRAME)[32:], "twice"),  # reading 2 has reading 1's id
    (encode(WindowsFrame(0, 0, 0, (Window(7, 1.0, 1.0),)))[:20] + struct.pack("<f", -1e9) +
     encode(WindowsFrame(0, 0, 0, (Window(7, 1.0, 1.0),)))[24:], "off the 320 x 240 panel"),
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
    ReadingsFrame(0, 0, 0, tuple(MarkerReading(2000, 1.0, 1.0, 4) for _ in range(256))),
    WindowsFrame(0, 0, 0, (Window(-1, 1.0, 1.0),)),
])
def test_out_of_range_fields_are_not_encoded(msg):
    with pytest.raises(WireError):
        encode(msg)
