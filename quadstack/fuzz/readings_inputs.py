"""Hostile datagrams for the positioning service's readings wire format (positioning/readings_wire.py), pure
and seeded, between the good frames of the room's four sensor units watching two hovering vehicles.

An instant (every 20 ms of the units' clock) is the four units' good frames (sim.sensor_units, steady
tracking, seeded noise) in a random order among `hostile_per_instant` hostile datagrams, each of one of KINDS:
random bytes, a good frame with bit flips, truncated, extended, with a wrong record count, magic, version or
kind; valid frames with extreme records (NaN, +-inf, +-1e30 or off-panel pixels, areas 0 and 65535, marker
ids known and unknown, MAX_RECORDS records), unknown unit ids, stamps in the past, the near future and anywhere in
the u64 range, a good frame sent twice, and predicted-window frames (kind 2) sent to the service.
"""

import math
import random
import struct
from dataclasses import dataclass
from typing import Iterator

import numpy as np
from scipy.spatial.transform import Rotation

from positioning.readings_wire import (
    HEADER,
    MAX_RECORDS,
    READING,
    TIME_OFFSET,
    VERSION,
    MarkerReading,
    ReadingsFrame,
    Window,
    WindowsFrame,
    encode,
)
from sim.sensor_units import corner_units, thesis_vehicle

PERIOD_NS = 20_000_000  # the units' frame period
VEHICLES = {1: thesis_vehicle(0), 2: thesis_vehicle(1)}
POSES = {1: (np.array([1.0, -0.5, 2.0]), Rotation.from_euler("ZYX", [0.5, 0.1, -0.05]).as_matrix()),
         2: (np.array([-1.2, 0.8, 1.2]), Rotation.from_euler("ZYX", [-1.7, 0.0, 0.17]).as_matrix())}
PIXEL_EXTREMES = (math.nan, math.inf, -math.inf, 1e30, -1e30, 3.4028235e38, 0.0, -1.0, 320.0, 240.0, 1e-45, 1e6)
KINDS = {"random_bytes": 10, "bitflip": 10, "truncated": 8, "extended": 6, "wrong_count": 6, "bad_header": 6,
         "extreme_records": 16, "unknown_unit": 6, "past": 6, "near_future": 4, "any_time": 3, "duplicate": 6,
         "many_records": 3, "windows_frame": 4}


@dataclass(frozen=True)
class ReadingsDatagram:
    index: int  # position in the run, from 0
    kind: str  # "good" or one of KINDS
    data: bytes
    instant: int  # the instant it was sent in
    receive_ns: int  # the service's clock when it arrives


class ReadingsInputs:
    """The datagrams of one seed: `instant` after instant, each the units' good frames among hostile ones."""

    def __init__(self, seed: int, hostile_per_instant: int = 8):
        self.rng = random.Random(seed)
        self.noise = np.random.default_rng(seed)
        self.hostile_per_instant = hostile_per_instant
        self.units = corner_units()
        self.marker_ids = [m for v in VEHICLES.values() for m in v.marker_ids]
        self.kinds, self.weights = list(KINDS), list(KINDS.values())
        self._index = 0
        self._instant = 0
        self._good: list[bytes] = []

    def __iter__(self) -> Iterator[ReadingsDatagram]:
        return self.instants()

    def good_frames(self, instant: int) -> list[bytes]:
        """Every unit's frame of both vehicles at `instant`."""
        out = []
        for unit in self.units:
            readings = []
            for sid, vehicle in VEHICLES.items():
                found, _ = unit.observe(None, vehicle, *POSES[sid], self.noise)
                readings += [MarkerReading(r.marker_id, r.u, r.v, r.area) for r in found]
            out.append(encode(ReadingsFrame(unit.unit_id, instant, instant * PERIOD_NS, tuple(readings))))
        return out

    def instants(self) -> Iterator[ReadingsDatagram]:
        """Datagrams forever, instant after instant; ticks of the service belong after each instant's last."""
        while True:
            t = self._instant
            self._good = self.good_frames(t)
            batch = [("good", data) for data in self._good]
            for _ in range(self.hostile_per_instant):
                kind = self.rng.choices(self.kinds, self.weights)[0]
                batch.append((kind, getattr(self, "_" + kind)(t)))
            self.rng.shuffle(batch)
            for kind, data in batch:
                yield ReadingsDatagram(self._index, kind, data, t, t * PERIOD_NS)
                self._index += 1
            self._instant += 1

    # ----- kinds -----
    def _a_good_frame(self) -> bytes:
        return self.rng.choice(self._good)

    def _reading(self) -> MarkerReading:
        rng = self.rng
        marker = rng.choice(self.marker_ids) if rng.random() < 0.7 else rng.randint(0, 65535)
        u, v = (rng.choice(PIXEL_EXTREMES) if rng.random() < 0.5 else rng.uniform(0, 320) for _ in range(2))
        area = rng.choice((0, 1, 65535, rng.randint(1, 400)))
        return MarkerReading(marker, u, v, area)

    def _frame(self, unit: int, t: int, readings) -> bytes:
        """A readings frame packed as the wire lays it out (also what encode refuses: NaN, area 0)."""
        body = b"".join(READING.pack(r.marker_id, r.u, r.v, r.area) for r in readings)
        return HEADER.pack(b"QU", VERSION, 1, unit, len(readings), t & 0xFFFFFFFF, (t * PERIOD_NS) & (2**64 - 1)) + body

    def _random_bytes(self, t: int) -> bytes:
        data = self.rng.randbytes(self.rng.randint(0, 400))
        return b"QU" + bytes((VERSION, 1)) + data if self.rng.random() < 0.5 else data

    def _bitflip(self, t: int) -> bytes:
        data = bytearray(self._a_good_frame())
        for _ in range(self.rng.randint(1, 8)):
            bit = self.rng.randrange(8 * len(data))
            data[bit // 8] ^= 1 << bit % 8
        return bytes(data)

    def _truncated(self, t: int) -> bytes:
        data = self._a_good_frame()
        return data[:self.rng.randrange(len(data))]

    def _extended(self, t: int) -> bytes:
        return self._a_good_frame() + self.rng.randbytes(self.rng.randint(1, 40))

    def _wrong_count(self, t: int) -> bytes:
        data = bytearray(self._a_good_frame())
        data[5] = (data[5] + self.rng.randint(1, 255)) % 256
        return bytes(data)

    def _bad_header(self, t: int) -> bytes:
        data = bytearray(self._a_good_frame())
        offset = self.rng.choice((0, 1, 2, 3))
        data[offset] = (data[offset] + self.rng.randint(1, 255)) % 256
        return bytes(data)

    def _extreme_records(self, t: int) -> bytes:
        unit = self.rng.randrange(len(self.units))
        return self._frame(unit, t, [self._reading() for _ in range(self.rng.randint(1, 12))])

    def _unknown_unit(self, t: int) -> bytes:
        return self._frame(self.rng.randint(len(self.units), 255), t, [self._reading() for _ in range(4)])

    def _stamped(self, stamp_ns: int) -> bytes:
        data = bytearray(self._a_good_frame())
        struct.pack_into("<Q", data, TIME_OFFSET, stamp_ns % 2**64)
        return bytes(data)

    def _past(self, t: int) -> bytes:
        return self._stamped(max(0, t - self.rng.randint(1, 50)) * PERIOD_NS)

    def _near_future(self, t: int) -> bytes:
        return self._stamped((t + self.rng.randint(1, 3)) * PERIOD_NS)

    def _any_time(self, t: int) -> bytes:
        return self._stamped(self.rng.choice((2**64 - 1, 2**63, self.rng.randrange(2**64))))

    def _duplicate(self, t: int) -> bytes:
        return self._a_good_frame()

    def _many_records(self, t: int) -> bytes:
        return self._frame(self.rng.randrange(len(self.units)), t, [self._reading() for _ in range(MAX_RECORDS)])

    def _windows_frame(self, t: int) -> bytes:
        windows = tuple(Window(self.rng.choice(self.marker_ids), self.rng.uniform(0, 320), self.rng.uniform(0, 240))
                        for _ in range(self.rng.randint(0, 4)))
        return encode(WindowsFrame(self.rng.randrange(len(self.units)), t, t * PERIOD_NS, windows))
