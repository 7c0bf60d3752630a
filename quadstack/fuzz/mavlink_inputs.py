"""Hostile MAVLink 2 datagrams for a vehicle, pure and seeded: the same seed gives the same datagrams.

Messages are built generically from pymavlink's definitions (each MAVLink_*_message class's fieldnames,
fieldtypes, ordered_fieldnames and array_lengths), every field drawn from its type's extremes (NaN, +-inf,
0, -1, +-1e30, the float32 limits, a denormal, the integer type's min and max) or from plausible values;
a few field names get plausible values of their meaning (target ids, commands, parameter names, mission
sequence numbers). The message types are those the vehicle handles (its `_on_*` handlers and the PARAM,
MISSION and LOG services), the commands those of its command handler; a small share is any message of the
dialect. Each datagram is one of KINDS: valid frames with extreme fields, mutations of a valid frame (bit
flips, truncation, extension, a bad CRC, a wrong length byte, a re-framed payload of another length with a
good CRC, MAVLink 1), several frames at once, random bytes, random system and component ids (the vehicle's
own among them), sequences: a mission upload of hostile items, abandoned parameter, mission and log
downloads; and inputs aimed at a hovering vehicle: OFFBOARD (setpoints, the mode, more setpoints),
DO_REPOSITION and NAV_TAKEOFF to points in, near and far outside the room (6 x 6 x 4 m) or extreme.
"""

import math
import random
import struct
from dataclasses import dataclass
from typing import Iterator

from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.datagrams import parse_datagram
from flightstack.mavlink.endpoint import VehicleEndpoint
from flightstack.params import ParamRegistry
from frames.ned import GeoOrigin

GCS_SYSTEM, GCS_COMPONENT = 255, 190
FLOAT_EXTREMES = (math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, 1.0, 1e30, -1e30, 3.4028235e38, -3.4028235e38,
                  1e-45, 1.1754944e-38, 1e-7)
INT_RANGES = {"int8_t": (-2**7, 2**7 - 1), "uint8_t": (0, 2**8 - 1), "int16_t": (-2**15, 2**15 - 1),
              "uint16_t": (0, 2**16 - 1), "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1),
              "int64_t": (-2**63, 2**63 - 1), "uint64_t": (0, 2**64 - 1)}

#: The commands CommandHandler.command handles (the rest of the uint16 range is drawn too).
COMMANDS = (M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
            M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_MISSION_START, M.MAV_CMD_DO_SET_MISSION_CURRENT, M.MAV_CMD_DO_REPOSITION,
            M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_GET_HOME_POSITION)
#: Mission item commands the vehicle stores, and the frames it reads.
MISSION_COMMANDS = (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND, M.MAV_CMD_NAV_RETURN_TO_LAUNCH,
                    M.MAV_CMD_DO_CHANGE_SPEED)
MISSION_FRAMES = (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                  M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_MISSION)
_SERVICE_MESSAGES = ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "MISSION_COUNT", "MISSION_ITEM_INT",
                     "MISSION_ITEM", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK",
                     "MISSION_CLEAR_ALL", "MISSION_SET_CURRENT", "LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_ERASE",
                     "LOG_REQUEST_END")

#: kind -> weight of a datagram's kind.
KINDS = {"extreme": 30, "bitflip": 6, "truncated": 6, "extended": 4, "bad_crc": 5, "wrong_length": 4,
         "resized_payload": 5, "mavlink1": 3, "concatenated": 4, "random_bytes": 8, "random_ids": 8,
         "any_message": 3, "mission_upload": 2, "param_download": 1, "mission_download": 2, "log_download": 2,
         "offboard": 2, "reposition": 2, "takeoff": 2}
#: PX4 DO_SET_MODE parameters (base mode with CUSTOM_MODE_ENABLED, main mode, sub-mode) of OFFBOARD and HOLD.
OFFBOARD_MODE, HOLD_MODE = (1.0, 6.0, 0.0), (1.0, 4.0, 3.0)
POSITION_ONLY = 0b110111111000  # SET_POSITION_TARGET type_mask: position, no velocity, acceleration, yaw rate
VELOCITY_ONLY = 0b110111000111


def handled_messages() -> tuple[str, ...]:
    """The message types the vehicle handles: its `_on_<message>` handlers and its services' messages."""
    names = {name[4:].upper() for name in dir(VehicleEndpoint) if name.startswith("_on_")}
    return tuple(sorted((names & {cls.msgname for cls in M.mavlink_map.values()}) | set(_SERVICE_MESSAGES)))


def addressed_commands(data: bytes, system_id: int) -> list[int]:
    """The commands of the COMMAND_LONG / COMMAND_INT frames in a datagram addressed to system_id's autopilot."""
    parser = M.MAVLink(None)
    parser.robust_parsing = True
    return [m.command for m in parse_datagram(parser, data) if m.get_type() in ("COMMAND_LONG", "COMMAND_INT")
            and m.target_system in (0, system_id) and m.target_component in (0, M.MAV_COMP_ID_AUTOPILOT1)]


@dataclass(frozen=True)
class Datagram:
    index: int  # position in the run, from 0
    kind: str  # one of KINDS
    data: bytes


def _classes_by_name() -> dict:
    return {cls.msgname: cls for cls in M.mavlink_map.values()}


class MavlinkInputs:
    """The datagrams of one seed for a vehicle with `system_id`, component 1, sent as GCS 255/190 unless
    the kind changes the ids."""

    def __init__(self, seed: int, system_id: int = 1):
        self.rng = random.Random(seed)
        self.system_id = system_id
        self.mav = M.MAVLink(None, srcSystem=GCS_SYSTEM, srcComponent=GCS_COMPONENT)
        self.classes = _classes_by_name()
        self.handled = [self.classes[name] for name in handled_messages()]
        self.every = list(M.mavlink_map.values())
        self.param_names = ParamRegistry().names()
        self.kinds, self.weights = list(KINDS), list(KINDS.values())
        self._queue: list[tuple[str, bytes]] = []
        self._index = 0

    def __iter__(self) -> Iterator[Datagram]:
        return self

    def __next__(self) -> Datagram:
        if not self._queue:
            kind = self.rng.choices(self.kinds, self.weights)[0]
            self._queue = [(kind, data) for data in getattr(self, "_" + kind)()]
        kind, data = self._queue.pop(0)
        self._index += 1
        return Datagram(self._index - 1, kind, data)

    # ----- field values -----
    def _value(self, ftype: str, name: str, length: int, extreme: bool):
        rng = self.rng
        if ftype == "char":
            return self._text(name, length, extreme)
        if length:
            return [self._scalar(ftype, name, extreme and rng.random() < 0.7) for _ in range(length)]
        return self._scalar(ftype, name, extreme)

    def _scalar(self, ftype: str, name: str, extreme: bool):
        rng = self.rng
        if ftype in ("float", "double"):
            return rng.choice(FLOAT_EXTREMES) if extreme else round(rng.uniform(-5.0, 5.0), 3)
        low, high = INT_RANGES[ftype.replace("_mavlink_version", "")]
        if extreme:
            return rng.choice([value for value in (0, -1, 1, low, high, low + 1, high - 1) if low <= value <= high])
        if name in ("target_system",):
            return rng.choice((self.system_id, self.system_id, self.system_id, 0))
        if name in ("target_component",):
            return rng.choice((M.MAV_COMP_ID_AUTOPILOT1, M.MAV_COMP_ID_AUTOPILOT1, 0))
        if name == "command":
            return rng.choice(COMMANDS)
        if name == "mission_type":
            return M.MAV_MISSION_TYPE_MISSION if rng.random() < 0.9 else rng.randint(0, 255)
        if name == "frame":
            return rng.choice(MISSION_FRAMES)
        if name == "param_type":
            return rng.choice((M.MAV_PARAM_TYPE_REAL32, M.MAV_PARAM_TYPE_INT32, rng.randint(0, 12)))
        return max(low, min(high, rng.randint(0, 10)))

    def _text(self, name: str, length: int, extreme: bool) -> bytes:
        rng = self.rng
        if name == "param_id" and not (extreme and rng.random() < 0.5):
            return self.param_names[rng.randrange(len(self.param_names))].encode()
        if not extreme:
            return bytes(rng.choice(b"ABCDEFGHIJKLMNOPQRSTUVWXYZ_0123456789") for _ in range(rng.randint(1, length)))
        return rng.choice((b"", bytes([0xFF]) * length, bytes(rng.randrange(256) for _ in range(length)),
                           b"\xc3\xa9\xe2\x82\xac", b"A" * length))

    def message(self, cls=None, extreme: bool = True):
        """One message of class cls (else a handled type, COMMAND_LONG and COMMAND_INT weighted up), each
        field extreme with probability 0.3 when `extreme`."""
        rng = self.rng
        if cls is None:
            cls = self.classes[rng.choice(("COMMAND_LONG", "COMMAND_INT"))] if rng.random() < 0.3 else rng.choice(
                self.handled)
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
        values = {name: self._value(ftype, name, lengths[name], extreme and rng.random() < 0.3)
                  for name, ftype in zip(cls.fieldnames, cls.fieldtypes)}
        return cls(**values)

    def pack(self, msg, source=(GCS_SYSTEM, GCS_COMPONENT), mavlink1: bool = False) -> bytes:
        self.mav.srcSystem, self.mav.srcComponent = source
        data = msg.pack(self.mav, force_mavlink1=mavlink1)
        self.mav.seq = (self.mav.seq + 1) % 256
        return bytes(data)

    def _frame(self) -> bytes:
        return self.pack(self.message(extreme=self.rng.random() < 0.5))

    # ----- kinds: each returns the datagrams of one draw -----
    def _extreme(self) -> list[bytes]:
        return [self.pack(self.message())]

    def _bitflip(self) -> list[bytes]:
        data = bytearray(self._frame())
        for _ in range(self.rng.randint(1, 8)):
            bit = self.rng.randrange(8 * len(data))
            data[bit // 8] ^= 1 << bit % 8
        return [bytes(data)]

    def _truncated(self) -> list[bytes]:
        data = self._frame()
        return [data[:self.rng.randrange(len(data))]]

    def _extended(self) -> list[bytes]:
        return [self._frame() + self.rng.randbytes(self.rng.randint(1, 40))]

    def _bad_crc(self) -> list[bytes]:
        data = bytearray(self._frame())
        data[-1 - self.rng.randrange(2)] ^= self.rng.randint(1, 255)
        return [bytes(data)]

    def _wrong_length(self) -> list[bytes]:
        data = bytearray(self._frame())
        data[1] = (data[1] + self.rng.randint(1, 255)) % 256
        return [bytes(data)]

    def _resized_payload(self) -> list[bytes]:
        """A frame whose payload is cut or zero-extended to another length, with a good CRC: MAVLink 2
        receivers take it (trailing zeros are dropped on the wire, a longer payload is cut)."""
        msg = self.message(extreme=self.rng.random() < 0.5)
        data = self.pack(msg)
        payload = data[10:-2]
        size = self.rng.randint(0, 255)
        payload = (payload + bytes(max(0, size - len(payload))))[:size]
        header = bytearray(data[:10])
        header[1] = len(payload)
        crc = M.x25crc(bytes(header[1:]) + payload)
        crc.accumulate(struct.pack("B", msg.crc_extra))
        return [bytes(header) + payload + struct.pack("<H", crc.crc)]

    def _mavlink1(self) -> list[bytes]:
        cls = self.rng.choice([c for c in self.handled if c.id < 256])
        return [self.pack(self.message(cls, extreme=self.rng.random() < 0.5), mavlink1=True)]

    def _concatenated(self) -> list[bytes]:
        return [b"".join(self._frame() for _ in range(self.rng.randint(2, 5)))]

    def _random_bytes(self) -> list[bytes]:
        rng = self.rng
        data = rng.randbytes(rng.randint(0, 300))
        if data and rng.random() < 0.5:  # a plausible header of a handled message, then noise
            cls = rng.choice(self.handled)
            header = struct.pack("<BBBBBBBHB", M.PROTOCOL_MARKER_V2, rng.randint(0, 255), 0, 0, rng.randint(0, 255),
                                 GCS_SYSTEM, GCS_COMPONENT, cls.id & 0xFFFF, cls.id >> 16)
            data = header + data
        return [data]

    def _random_ids(self) -> list[bytes]:
        rng = self.rng
        source = rng.choice(((self.system_id, M.MAV_COMP_ID_AUTOPILOT1), (rng.randint(0, 255), rng.randint(0, 255))))
        msg = self.message(extreme=rng.random() < 0.5)
        for name in ("target_system", "target_component"):
            if hasattr(msg, name):
                setattr(msg, name, rng.choice((0, self.system_id, M.MAV_COMP_ID_AUTOPILOT1, rng.randint(0, 255))))
        return [self.pack(msg, source)]

    def _any_message(self) -> list[bytes]:
        return [self.pack(self.message(self.rng.choice(self.every)))]

    def _mission_upload(self) -> list[bytes]:
        """MISSION_COUNT then every item in order, hostile fields and all, as a GCS that does not wait."""
        rng, target = self.rng, (self.system_id, M.MAV_COMP_ID_AUTOPILOT1)
        count = rng.randint(1, 8)
        out = [self.pack(self.mav.mission_count_encode(*target, count, M.MAV_MISSION_TYPE_MISSION))]
        for seq in range(count):
            item = self.message(self.classes["MISSION_ITEM_INT"])
            item.target_system, item.target_component, item.seq = *target, seq
            item.mission_type = M.MAV_MISSION_TYPE_MISSION
            if rng.random() < 0.8:
                item.command, item.frame = rng.choice(MISSION_COMMANDS), rng.choice(MISSION_FRAMES)
            out.append(self.pack(item))
        return out

    def _param_download(self) -> list[bytes]:
        """PARAM_REQUEST_LIST, then a few PARAM_REQUEST_READs of what went missing, then silence."""
        target = (self.system_id, M.MAV_COMP_ID_AUTOPILOT1)
        out = [self.pack(self.mav.param_request_list_encode(*target))]
        for _ in range(self.rng.randint(0, 3)):
            out.append(self.pack(self.mav.param_request_read_encode(*target, b"", self.rng.randint(-1, 300))))
        return out

    def _mission_download(self) -> list[bytes]:
        """MISSION_REQUEST_LIST and the first item's request, then silence (the vehicle times out)."""
        target = (self.system_id, M.MAV_COMP_ID_AUTOPILOT1)
        return [self.pack(self.mav.mission_request_list_encode(*target, M.MAV_MISSION_TYPE_MISSION)),
                self.pack(self.mav.mission_request_int_encode(*target, 0, M.MAV_MISSION_TYPE_MISSION))]

    def _room_value(self, low: float, high: float) -> float:
        """A coordinate (m) in a band 2 m wider than [low, high] on each side, or an extreme value."""
        return self.rng.choice(FLOAT_EXTREMES) if self.rng.random() < 0.2 else self.rng.uniform(low - 2, high + 2)

    def _offboard(self) -> list[bytes]:
        """Setpoints in NED near and outside the room (or extreme), DO_SET_MODE OFFBOARD, more setpoints."""
        rng, target = self.rng, (self.system_id, M.MAV_COMP_ID_AUTOPILOT1)

        def setpoint() -> bytes:
            mask = rng.choice((POSITION_ONLY, VELOCITY_ONLY, 0))
            x, y, z = self._room_value(-3, 3), self._room_value(-3, 3), self._room_value(-4, 0)
            v = [self._room_value(-1, 1) for _ in range(3)]
            yaw = rng.choice((0.0, 1.0, math.nan, math.inf, 1e30))
            return self.pack(self.mav.set_position_target_local_ned_encode(
                0, *target, M.MAV_FRAME_LOCAL_NED, mask, x, y, z, *v, 0, 0, 0, yaw, 0))

        out = [setpoint() for _ in range(rng.randint(1, 3))]
        out.append(self.pack(self.mav.command_long_encode(*target, M.MAV_CMD_DO_SET_MODE, 0, *OFFBOARD_MODE,
                                                          0, 0, 0, 0)))
        return out + [setpoint() for _ in range(rng.randint(1, 4))]

    def _reposition(self) -> list[bytes]:
        """DO_REPOSITION (COMMAND_INT, GLOBAL_RELATIVE_ALT_INT) to a point near or outside the room, or an
        extreme altitude or yaw."""
        rng, origin = self.rng, GeoOrigin()
        north, east = (max(-1e5, min(1e5, v)) if math.isfinite(v) else 0.0  # m; 100 km at most: int32 1e-7 deg
                       for v in (self._room_value(-3, 3), self._room_value(-3, 3)))
        lat = origin.lat_deg + north / 111_132.0
        lon = origin.lon_deg + east / (111_320.0 * math.cos(math.radians(origin.lat_deg)))
        return [self.pack(self.mav.command_int_encode(
            self.system_id, M.MAV_COMP_ID_AUTOPILOT1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_DO_REPOSITION,
            0, 0, -1.0, 0.0, 0.0, rng.choice((math.nan, 0.0, 90.0, math.inf)), round(lat * 1e7), round(lon * 1e7),
            self._room_value(0, 4)))]

    def _takeoff(self) -> list[bytes]:
        """NAV_TAKEOFF with a height (param7, relative: below home's altitude) near or outside the room."""
        return [self.pack(self.mav.command_long_encode(self.system_id, M.MAV_COMP_ID_AUTOPILOT1, M.MAV_CMD_NAV_TAKEOFF,
                                                       0, 0, 0, 0, math.nan, math.nan, math.nan,
                                                       self._room_value(0, 4)))]

    def _log_download(self) -> list[bytes]:
        """LOG_REQUEST_LIST and a request for all of log 1 (or of a random id), then silence."""
        target = (self.system_id, M.MAV_COMP_ID_AUTOPILOT1)
        log_id = self.rng.choice((1, self.rng.randint(0, 65535)))
        return [self.pack(self.mav.log_request_list_encode(*target, 0, 0xFFFF)),
                self.pack(self.mav.log_request_data_encode(*target, log_id, 0, 0xFFFFFFFF))]
