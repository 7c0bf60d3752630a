"""Ground side of the PARAM microservice for one vehicle: download all with progress, set with
confirmation. Time is passed in (wall-clock seconds of the ground station); no sockets here.

A set counts as confirmed only when the vehicle echoes the new value in PARAM_VALUE (the page shows it
so); an echo of another value, or a PARAM_ERROR, is a refusal. Bytewise encoding for integer types, as the
vehicle (PX4 identity) uses.
"""

import math
import struct
from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import common as M

from groundstation.vehicle_state import mavlink_text

INT_TYPES = {M.MAV_PARAM_TYPE_INT8, M.MAV_PARAM_TYPE_UINT8, M.MAV_PARAM_TYPE_INT16, M.MAV_PARAM_TYPE_UINT16,
             M.MAV_PARAM_TYPE_INT32, M.MAV_PARAM_TYPE_UINT32}
RETRY_S = 0.5  # without news, missing indices are re-requested (10 at a time) / a set is re-sent
MAX_RETRIES = 5


def decode_value(wire: float, param_type: int) -> float:
    if param_type in INT_TYPES:
        return float(struct.unpack("<i", struct.pack("<f", wire))[0])
    return float(wire)


def encode_value(value: float, param_type: int) -> float:
    if param_type in INT_TYPES:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


@dataclass
class ParamValue:
    name: str
    value: float
    param_type: int
    index: int


@dataclass
class PendingSet:
    name: str
    value: float
    param_type: int
    sent_s: float
    retries: int = 0
    done: Callable[[bool, str], None] | None = None  # (confirmed, reason)


class ParamClient:
    def __init__(self, mav: M.MAVLink, send: Callable, system_id: int, component_id: int = 1):
        self.mav, self.send, self.system_id, self.component_id = mav, send, system_id, component_id
        self.values: dict[str, ParamValue] = {}
        self.count: int | None = None
        self.downloading = False
        self.failed = False
        self._last_news_s = 0.0
        self._retries = 0
        self.pending: dict[str, PendingSet] = {}

    @property
    def progress(self) -> float:
        """0..1 of the download."""
        if not self.count:
            return 0.0
        return min(1.0, len({v.index for v in self.values.values()}) / self.count)

    @property
    def complete(self) -> bool:
        return self.count is not None and len({v.index for v in self.values.values()}) >= self.count

    def download(self, now_s: float) -> None:
        self.downloading, self.failed, self._retries, self._last_news_s = True, False, 0, now_s
        self.send(self.mav.param_request_list_encode(self.system_id, self.component_id))

    def set(self, name: str, value: float, now_s: float, done: Callable[[bool, str], None] | None = None) -> None:
        """Send PARAM_SET; `done(confirmed, reason)` is called when the vehicle answers or gives up."""
        known = self.values.get(name)
        param_type = known.param_type if known else M.MAV_PARAM_TYPE_REAL32
        self.pending[name] = PendingSet(name, float(value), param_type, now_s, 0, done)
        self._send_set(self.pending[name])

    def _send_set(self, p: PendingSet) -> None:
        self.send(self.mav.param_set_encode(self.system_id, self.component_id, p.name.encode("ascii"),
                                            encode_value(p.value, p.param_type), p.param_type))

    def handle(self, msg, now_s: float) -> bool:
        kind = msg.get_type()
        if kind == "PARAM_VALUE":
            name = mavlink_text(msg.param_id)
            value = decode_value(msg.param_value, msg.param_type)
            self.values[name] = ParamValue(name, value, msg.param_type, msg.param_index)
            self.count = msg.param_count
            self._last_news_s = now_s
            if self.downloading and self.complete:
                self.downloading = False
            pending = self.pending.pop(name, None)
            if pending is not None:
                same = math.isclose(value, pending.value, rel_tol=1e-6, abs_tol=1e-9)
                if pending.done:
                    pending.done(same, "" if same else f"vehicle kept {value:g}")
            return True
        if kind == "PARAM_ERROR":
            name = mavlink_text(msg.param_id)
            pending = self.pending.pop(name, None)
            if pending is not None and pending.done:
                pending.done(False, f"error {msg.error}")
            return True
        return False

    def tick(self, now_s: float) -> None:
        if self.downloading and now_s - self._last_news_s > RETRY_S:
            if self._retries >= MAX_RETRIES:
                self.downloading, self.failed = False, True
            elif self.count is None:
                self._retries += 1
                self._last_news_s = now_s
                self.send(self.mav.param_request_list_encode(self.system_id, self.component_id))
            else:
                self._retries += 1
                self._last_news_s = now_s
                have = {v.index for v in self.values.values()}
                for index in [i for i in range(self.count) if i not in have][:10]:
                    self.send(self.mav.param_request_read_encode(self.system_id, self.component_id, b"", index))
        for p in list(self.pending.values()):
            if now_s - p.sent_s > RETRY_S:
                if p.retries >= MAX_RETRIES:
                    del self.pending[p.name]
                    if p.done:
                        p.done(False, "no answer")
                else:
                    p.retries += 1
                    p.sent_s = now_s
                    self._send_set(p)
