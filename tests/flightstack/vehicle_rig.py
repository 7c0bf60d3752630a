"""A test rig for the in-process MAVLink tests: one `SitlVehicle` (world, flight stack, commander,
endpoint) and a ground station written here that packs MAVLink 2 into `endpoint.receive` and parses
`endpoint.outbox`. Time is simulated: 100 steps are 1 s."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.mavlink.params_protocol import decode_int, encode_int
from frames.rotations import euler_from_quat
from quadstack.lockstep import CONTROL_PERIOD_NS
from quadstack.sitl import SitlVehicle
from sim.world import World

#: SET_POSITION_TARGET_LOCAL_NED: position and yaw used; velocity, acceleration and yaw rate ignored.
POSITION_ONLY = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                 | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)

STEPS_PER_S = 100
GCS_ADDRESS = ("127.0.0.1", 9)  # the ground station's link (a configured one: telemetry flows from the start)


class Rig:
    """One vehicle and a ground station (system 255, component 190) talking to it through packed bytes.

    Every step: a GCS HEARTBEAT at each whole simulated second (while `heartbeats`), the `hooks` (streams
    the test adds), one control period, then the outbox parsed; `step` and `run` return those messages
    and `log` keeps all as (time s, message). Datagrams for other clients' links wait in `other_links`."""

    def __init__(self, data_dir, seed: int = 1, spawn_xy=(0.0, 0.0)):
        self.vehicle = SitlVehicle(1, seed, spawn_xy, data_dir, ("127.0.0.1", 0), [GCS_ADDRESS])
        self.gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self.heartbeats = True
        self.last_heartbeat_t: float | None = None
        self.hooks = []
        self.log: list = []
        self.other_links: dict = {}  # address -> datagrams sent to another client's link, for the test to parse

    @property
    def stack(self):
        return self.vehicle.vehicle.stack

    @property
    def commander(self):
        return self.vehicle.commander

    @property
    def world(self) -> World:
        return self.vehicle.vehicle.world

    @property
    def t(self) -> float:
        return self.vehicle.vehicle.time_ns / 1e9

    @property
    def true_pos(self) -> np.ndarray:
        return self.world.state[0:3].copy()

    @property
    def true_rpy(self) -> np.ndarray:
        return np.asarray(euler_from_quat(self.world.state[6:10]))

    def send(self, msg) -> list:
        self.vehicle.endpoint.receive(msg.pack(self.gcs), GCS_ADDRESS)
        return self.drain()

    def command(self, cmd: int, *params) -> list:
        p = list(params) + [0.0] * (7 - len(params))
        return self.send(self.gcs.command_long_encode(1, 1, cmd, 0, *p))

    def command_int(self, cmd: int, frame: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0, x=0, y=0, z=0.0) -> list:
        return self.send(self.gcs.command_int_encode(1, 1, frame, cmd, 0, 0, p1, p2, p3, p4, x, y, z))

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET, bytewise encoded (INT32 bits in the float for integer parameters); checks the echo."""
        integer = self.stack.params.declaration(name).kind is int
        wire, kind = (encode_int(value), M.MAV_PARAM_TYPE_INT32) if integer else (value, M.MAV_PARAM_TYPE_REAL32)
        reply = self.send(self.gcs.param_set_encode(1, 1, name.encode(), wire, kind))
        echoed = [m for m in reply if m.get_type() == "PARAM_VALUE" and m.param_id == name]
        assert echoed, reply
        got = decode_int(echoed[-1].param_value) if integer else echoed[-1].param_value
        assert got == pytest.approx(value, rel=1e-6)

    def drain(self) -> list:
        out = []
        for address, packet in self.vehicle.endpoint.outbox:
            if address == GCS_ADDRESS:
                out += self.gcs.parse_buffer(packet) or []
            else:
                self.other_links.setdefault(address, []).append(packet)
        self.vehicle.endpoint.outbox.clear()
        self.log += [(self.t, m) for m in out]
        return out

    def step(self, n: int = 1) -> list:
        out = []
        for _ in range(n):
            if self.heartbeats and self.vehicle.vehicle.time_ns % 1_000_000_000 < CONTROL_PERIOD_NS:
                out += self.send(self.gcs.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                           M.MAV_STATE_ACTIVE))
                self.last_heartbeat_t = self.t
            for hook in list(self.hooks):
                out += hook(self) or []
            self.vehicle.step()
            out += self.drain()
        return out

    @property
    def just_sent_heartbeat(self) -> bool:
        """A GCS heartbeat went out before the last control period."""
        return self.last_heartbeat_t is not None and self.t - self.last_heartbeat_t < 0.015

    def run(self, seconds: float) -> list:
        return self.step(int(round(seconds * STEPS_PER_S)))

    def run_until(self, condition, timeout_s: float, what: str = "condition") -> float:
        end = self.t + timeout_s
        while self.t < end:
            self.step()
            if condition():
                return self.t
        raise AssertionError(f"{what} not met within {timeout_s} s (simulated); texts: {self.texts()[-8:]}")

    def of(self, kind: str, since: float = 0.0) -> list:
        return [(t, m) for t, m in self.log if m.get_type() == kind and t >= since]

    def texts(self, since: float = 0.0) -> list[tuple[float, int, str]]:
        """STATUSTEXTs as (time, severity, text), chunked ones reassembled (by id, restarting at chunk 0)."""
        out, partial = [], {}
        for t, m in self.of("STATUSTEXT", since):
            if m.id == 0:
                out.append((t, m.severity, m.text))
                continue
            if m.chunk_seq == 0:
                partial[m.id] = (t, m.severity, "")
            start, severity, text = partial.get(m.id, (t, m.severity, ""))
            partial[m.id] = (start, severity, text + m.text)
            if len(m.text) < 50:
                out.append(partial.pop(m.id))
        return out + list(partial.values())

    def acks(self, messages, command: int) -> list[int]:
        return [m.result for m in messages if m.get_type() == "COMMAND_ACK" and m.command == command]

    def heartbeat(self):
        """The vehicle's latest HEARTBEAT."""
        return self.of("HEARTBEAT")[-1][1]

    def close(self) -> None:
        self.vehicle.link.close()


def upload_mission(rig: Rig, items) -> int:
    """MISSION_COUNT, then a MISSION_ITEM_INT for every MISSION_REQUEST_INT; returns the MISSION_ACK type.
    items: (frame, command, param1..param4, x, y, z) each."""
    pending = rig.send(rig.gcs.mission_count_encode(1, 1, len(items), M.MAV_MISSION_TYPE_MISSION))
    for _ in range(3 * STEPS_PER_S):
        replies = []
        for m in pending:
            if m.get_type() == "MISSION_REQUEST_INT":
                frame, command, p1, p2, p3, p4, x, y, z = items[m.seq]
                replies += rig.send(rig.gcs.mission_item_int_encode(1, 1, m.seq, frame, command, int(m.seq == 0), 1,
                                                                    p1, p2, p3, p4, x, y, z,
                                                                    M.MAV_MISSION_TYPE_MISSION))
            elif m.get_type() == "MISSION_ACK":
                return m.type
        pending = replies or rig.step()
    raise AssertionError("no MISSION_ACK")


def hover(rig: Rig) -> np.ndarray:
    """3 s on the floor, NAV_TAKEOFF to 1 m, HOLD; returns the true position 2 s later."""
    rig.run(3.0)
    nan = math.nan
    takeoff = rig.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan)
    assert rig.acks(takeoff, M.MAV_CMD_NAV_TAKEOFF) == [M.MAV_RESULT_ACCEPTED]
    rig.run_until(lambda: rig.commander.mode.value == "HOLD", 15, "take-off done")
    rig.run(2.0)
    return rig.true_pos
