"""The sensor units' wire format: one UDP datagram per unit and frame (what the real units' CAN frames of one
exposure carry), and the central unit's predicted windows back to a unit. Pure encode / decode.

Every datagram is a 19-byte header followed by n fixed-size records; little-endian, no padding, no
alignment. A receiver rejects (WireError) anything that is not exactly this.

Header (19 bytes)

| offset | size | type  | field                                                                              |
|-------:|-----:|-------|------------------------------------------------------------------------------------|
| 0      | 2    | bytes | magic `QU` (0x51 0x55)                                                             |
| 2      | 1    | u8    | version, 2 (version 1 had n as a u8: 255 records, 63 vehicles' markers)            |
| 3      | 1    | u8    | kind: 1 readings (unit -> central unit), 2 predicted windows (central unit -> unit) |
| 4      | 1    | u8    | unit id: the unit's index in the calibration file (0-based; sim.sensor_units' id)   |
| 5      | 2    | u16   | n, the records that follow (0..4096)                                               |
| 7      | 4    | u32   | frame counter of the unit, wrapping at 2^32; kind 2: the readings frame it answers |
| 11     | 8    | u64   | exposure instant, ns, on the system's shared clock (the SITL: simulation time); kind 2: the answered frame's |

Readings record (kind 1, 12 bytes): one marker the unit tracks in this frame

| offset | size | type | field                                                         |
|-------:|-----:|------|---------------------------------------------------------------|
| 0      | 2    | u16  | marker id: the LED's PWM frequency, Hz (it names the vehicle) |
| 2      | 4    | f32  | u, window centre, px: column, to the right (half pixels)      |
| 6      | 4    | f32  | v, window centre, px: row, downwards                          |
| 10     | 2    | u16  | window area, px^2, >= 1                                       |

A frame reports each marker at most once. Window centres (u, v) of both kinds lie on the 320 x 240 panel:
0 <= u <= 320, 0 <= v <= 240.

Predicted window record (kind 2, 10 bytes): where the central unit expects a marker the unit does not report
(back-projection of the reconstructed pose, 3.5.1); the unit applies it at its next frame. The central unit
answers every readings frame with one kind 2 frame, n = 0 when it predicts nothing.

| offset | size | type | field              |
|-------:|-----:|------|--------------------|
| 0      | 2    | u16  | marker id, Hz      |
| 2      | 4    | f32  | u, px              |
| 6      | 4    | f32  | v, px              |

A datagram is at most 19 + 4096 x 12 = 49171 bytes, within UDP's 65507 (a unit reading 100 vehicles' markers
sends 4819: on loopback one packet, on Ethernet IP fragments). UDP's checksum stands in for the CAN CRC.
"""

import struct
from typing import NamedTuple

import numpy as np

from positioning.camera import IMAGE_SIZE_PX

MAGIC = b"QU"
VERSION = 2
KIND_READINGS, KIND_WINDOWS = 1, 2
HEADER = struct.Struct("<2sBBBHIQ")
TIME_OFFSET = 11  # of the header's exposure instant
READING = struct.Struct("<HffH")
WINDOW = struct.Struct("<Hff")
READING_DTYPE = np.dtype([("marker_id", "<u2"), ("u", "<f4"), ("v", "<f4"), ("area", "<u2")])  # READING's layout
WINDOW_DTYPE = np.dtype([("marker_id", "<u2"), ("u", "<f4"), ("v", "<f4")])
MAX_RECORDS = 4096


class WireError(ValueError):
    """A datagram that is not a valid frame of this format."""


class MarkerReading(NamedTuple):
    marker_id: int  # PWM frequency, Hz
    u: float  # px, column
    v: float  # px, row
    area: int  # px^2


class ReadingsFrame(NamedTuple):
    """One unit's readings at one instant."""

    unit_id: int
    frame: int  # the unit's frame counter
    time_ns: int  # exposure instant, ns
    readings: tuple  # MarkerReading, ...


class ReadingsArrays(NamedTuple):
    """One unit's readings at one instant, its records as they came (decode_arrays)."""

    unit_id: int
    frame: int
    time_ns: int
    records: np.ndarray  # (n,) READING_DTYPE: marker_id (Hz), u, v (px), area (px^2)


class Window(NamedTuple):
    marker_id: int  # PWM frequency, Hz
    u: float  # px
    v: float  # px


class WindowsFrame(NamedTuple):
    """The central unit's predicted windows for one unit's next frame."""

    unit_id: int
    frame: int  # the readings frame they were predicted from
    time_ns: int  # that frame's instant, ns
    windows: tuple  # Window, ...


def _header(kind: int, msg, n: int) -> bytes:
    if n > MAX_RECORDS:
        raise WireError(f"{n} records: at most {MAX_RECORDS} fit a frame")
    try:
        return HEADER.pack(MAGIC, VERSION, kind, msg.unit_id, n, msg.frame, msg.time_ns)
    except struct.error as err:
        raise WireError(f"header field out of range: {err}") from None


def encode(msg: ReadingsFrame | WindowsFrame) -> bytes:
    """The datagram of a readings frame or a predicted-windows frame."""
    try:
        if isinstance(msg, ReadingsFrame):
            if any(r.area < 1 for r in msg.readings):
                raise WireError("a window's area is at least 1 px^2")
            body = b"".join(READING.pack(r.marker_id, r.u, r.v, r.area) for r in msg.readings)
            return _header(KIND_READINGS, msg, len(msg.readings)) + body
        if isinstance(msg, WindowsFrame):
            body = b"".join(WINDOW.pack(w.marker_id, w.u, w.v) for w in msg.windows)
            return _header(KIND_WINDOWS, msg, len(msg.windows)) + body
    except struct.error as err:
        raise WireError(f"record field out of range: {err}") from None
    raise TypeError(f"cannot encode {type(msg).__name__}")


def decode(data: bytes) -> ReadingsFrame | WindowsFrame:
    """The frame in a datagram; WireError if it is short, long, of another format or version, or holds a
    window centre off the panel (or not finite), an empty window or a marker twice."""
    msg = decode_arrays(data)
    if isinstance(msg, ReadingsArrays):
        return ReadingsFrame(msg.unit_id, msg.frame, msg.time_ns, tuple(MarkerReading(*row) for row in msg.records.tolist()))
    return msg


def decode_arrays(data: bytes) -> ReadingsArrays | WindowsFrame:
    """decode, a readings frame's records left as an array (what the service takes: no object per reading)."""
    if len(data) < HEADER.size:
        raise WireError(f"{len(data)} bytes: shorter than the {HEADER.size}-byte header")
    magic, version, kind, unit_id, n, frame, time_ns = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise WireError(f"magic {magic!r} is not {MAGIC!r}")
    if version != VERSION:
        raise WireError(f"version {version} unsupported (this is {VERSION})")
    record = {KIND_READINGS: READING_DTYPE, KIND_WINDOWS: WINDOW_DTYPE}.get(kind)
    if record is None:
        raise WireError(f"kind {kind} unknown")
    if n > MAX_RECORDS:
        raise WireError(f"{n} records: at most {MAX_RECORDS} fit a frame")
    if len(data) != HEADER.size + n * record.itemsize:
        raise WireError(f"{len(data)} bytes for {n} records of {record.itemsize}: expected "
                        f"{HEADER.size + n * record.itemsize}")
    rows = np.frombuffer(data, record, n, HEADER.size)
    u, v = rows["u"], rows["v"]
    if not (np.isfinite(u).all() and np.isfinite(v).all()):
        raise WireError("a window centre is not finite")
    width, height = IMAGE_SIZE_PX  # the panel's columns x rows
    off = np.flatnonzero(~((u >= 0.0) & (u <= width) & (v >= 0.0) & (v <= height)))
    if len(off):
        raise WireError(f"window centre ({float(u[off[0]]):g}, {float(v[off[0]]):g}) px is off the {width:g} x "
                        f"{height:g} panel")
    if len(np.unique(rows["marker_id"])) < n:
        raise WireError("a marker id appears twice in one frame")
    if kind == KIND_READINGS:
        if (rows["area"] < 1).any():
            raise WireError("a window's area is 0")
        return ReadingsArrays(unit_id, frame, time_ns, rows)
    return WindowsFrame(unit_id, frame, time_ns, tuple(Window(*row) for row in rows.tolist()))
