"""The PARAM microservice over the one parameter registry (https://mavlink.io/en/services/parameter.html).

Encoding: bytewise, as PX4 does and as MAVSDK and MAVProxy expect from a vehicle that says it is PX4:
an INT32 parameter's bits travel in PARAM_VALUE.param_value's float. Floats are REAL32. Indices are the
registry's declaration order and never change.

A full list (PARAM_REQUEST_LIST) goes to the asker as a paced transfer, `bulk(key, source)`: its link pulls
one PARAM_VALUE at a time within its data-rate budget, each value read when it is sent (PX4 sends one per
loop iteration); a new request from the same link restarts it. PARAM_REQUEST_READ is answered to the asker;
an accepted PARAM_SET is echoed to every link (a change is meant for all, as PX4 broadcasts it).
A refused PARAM_SET leaves the value, echoes the real value in PARAM_VALUE (the spec: a PARAM_SET is
always answered), and says why in a STATUSTEXT and a PARAM_ERROR (MAVSDK reports the latter's reason).
"""

import math
import struct
from typing import Callable, Hashable

from pymavlink.dialects.v20 import common as mavlink

from flightstack.params import ParamError, ParamRegistry

REAL32 = mavlink.MAV_PARAM_TYPE_REAL32
INT32 = mavlink.MAV_PARAM_TYPE_INT32
_INT_TYPES = {mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_UINT8, mavlink.MAV_PARAM_TYPE_INT16,
              mavlink.MAV_PARAM_TYPE_UINT16, mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT32}


def encode_int(value: int) -> float:
    """The float whose bytes are the int32 `value` (bytewise encoding)."""
    return struct.unpack("<f", struct.pack("<i", int(value)))[0]


def decode_int(wire: float) -> int:
    return struct.unpack("<i", struct.pack("<f", wire))[0]


def _name(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\x00", 1)[0]


class ParamProtocol:
    """Vehicle side: answers PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET."""

    def __init__(self, registry: ParamRegistry, mav: mavlink.MAVLink, send: Callable, statustext: Callable[[int, str], None],
                 in_flight: Callable[[], bool], on_change: Callable[[str, float], None],
                 bulk: Callable[[Hashable, Callable[[int], object | None]], None]):
        """send(msg, target_system, target_component) (target 0: every link); statustext(severity, text);
        in_flight() -> bool; on_change(name, value) after an accepted change (e.g. to save the file);
        bulk(key, source) starts a paced transfer to the asker, source(now_ns) giving its next message or None."""
        self.registry = registry
        self.mav = mav
        self.send = send
        self.statustext = statustext
        self.in_flight = in_flight
        self.on_change = on_change
        self.bulk = bulk
        self._names = registry.names()

    def _value_msg(self, name: str):
        p = self.registry.declaration(name)
        value = self.registry[name]
        wire, kind = (encode_int(value), INT32) if p.kind is int else (float(value), REAL32)
        return self.mav.param_value_encode(name.encode("ascii"), wire, kind, len(self._names), self._names.index(name))

    def _for_us(self, msg) -> bool:
        return msg.target_system in (0, self.mav.srcSystem) and msg.target_component in (0, self.mav.srcComponent)

    def handle(self, msg) -> bool:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST" and self._for_us(msg):
            self.bulk("param list", self._list_source())
            return True
        asker = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "PARAM_REQUEST_READ" and self._for_us(msg):
            if msg.param_index >= 0:
                if msg.param_index < len(self._names):
                    self.send(self._value_msg(self._names[msg.param_index]), *asker)
                else:
                    self._error(msg, "", msg.param_index, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            else:
                name = _name(msg.param_id)
                if name in self._names:
                    self.send(self._value_msg(name), *asker)
                else:
                    self._error(msg, name, -1, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            return True
        if kind == "PARAM_SET" and self._for_us(msg):
            self._set(msg)
            return True
        return False

    def _list_source(self) -> Callable[[int], object | None]:
        names = iter(self._names)
        return lambda now_ns: next((self._value_msg(name) for name in names), None)

    def _set(self, msg) -> None:
        name = _name(msg.param_id)
        if name not in self._names:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, f"param {name}: no such parameter")
            self._error(msg, name, -1, mavlink.MAV_PARAM_ERROR_DOES_NOT_EXIST)
            return
        p = self.registry.declaration(name)
        if msg.param_type in _INT_TYPES:
            value = float(decode_int(msg.param_value))
        else:
            value = float(msg.param_value)
        error = mavlink.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
        try:
            if not math.isfinite(value):
                raise ParamError(f"{name}: {value} is not a number")
            if p.kind is int and msg.param_type not in _INT_TYPES and value != int(value):
                raise ParamError(f"{name}: must be an integer")
            if (self.in_flight() or self.registry.armed) and not p.in_flight:
                error = mavlink.MAV_PARAM_ERROR_PERMISSION_DENIED
            new = self.registry.set(name, value, in_flight=self.in_flight())
        except ParamError as err:
            self.statustext(mavlink.MAV_SEVERITY_WARNING, f"param refused: {err}")
            self._error(msg, name, self._names.index(name), error)
            self.send(self._value_msg(name), msg.get_srcSystem(), msg.get_srcComponent())
            return
        self.send(self._value_msg(name), 0, 0)
        self.on_change(name, new)

    def _error(self, msg, name: str, index: int, error: int) -> None:
        """PARAM_ERROR; a name that is not ASCII (no parameter has one) goes back with '?' for its other bytes."""
        self.send(self.mav.param_error_encode(msg.get_srcSystem(), msg.get_srcComponent(),
                                              name.encode("ascii", errors="replace")[:16], index, error),
                  msg.get_srcSystem(), msg.get_srcComponent())
