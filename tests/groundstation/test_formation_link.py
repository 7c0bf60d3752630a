"""The formation executor over the ground station's link clients (groundstation/formation_link.py), without
sockets: what the clients send goes to scripted MAVLink vehicles, what those send back goes through the clients.

The vehicles are points that follow their OFFBOARD setpoints through the flight stack's own reference
prefilter (REF_TF_POS), as the reference a vehicle's cascades track would, and answer arming, take-off, mode,
landing and parameter requests as quadstack's vehicle does (COMMAND_ACK, HEARTBEAT with PX4's custom_mode,
LOCAL_POSITION_NED, SYS_STATUS, EXTENDED_SYS_STATE, PARAM_VALUE); time advances only when the test says so."""

import functools

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from flightstack.guidance.prefilter import third_order_lag
from formation.executor import SETPOINT_PERIOD_S, Finish, FormationExecutor, Phase, Setpoint
from formation.setpoints import HOLD_AT_TARGETS_S, PlanSetpoints, there_and_back
from frames.ned import enu_to_ned, ned_to_enu
from groundstation.formation_link import LinkedFormation, setpoint_message
from groundstation.link import GCS_COMPONENT_ID, GCS_SYSTEM_ID, Vehicle

PX4_AUTO, PX4_OFFBOARD = 4, 6  # PX4's main modes, and AUTO's sub-modes
PX4_TAKEOFF, PX4_LOITER, PX4_LAND = 2, 3, 6

DS = 0.8
# three vehicles standing 1 m apart below their starts; vehicles 1 and 2 swap sides at 1 m height offset
PATHS = [np.array([[0.0, -1.0, 0.0, 1.0], [4.0, 1.0, 0.0, 1.0]]),
         np.array([[0.0, 1.0, 0.0, 2.0], [4.0, -1.0, 0.0, 2.0]]),
         np.array([[0.0, 0.0, 1.0, 1.0], [4.0, 0.0, 1.0, 1.0]])]
SPAWN = [(-1.0, 0.0), (1.0, 0.0), (0.0, 1.0)]


class ScriptedVehicles:
    """Kinematic stand-ins for quadstack sitl's vehicles 1..N on one simulated clock."""

    def __init__(self, spawn):
        self.now_ms = 0
        self.pos = {k + 1: np.array([x, y, 0.08]) for k, (x, y) in enumerate(spawn)}
        self.armed = {k: False for k in self.pos}
        self.mode = {k: (PX4_AUTO, PX4_LOITER) for k in self.pos}
        self.tf_pos = {k: 0.5 for k in self.pos}
        self.target_z = {}
        self.setpoints = {k: 0 for k in self.pos}  # SET_POSITION_TARGET_LOCAL_NED received
        self.commands: list[tuple[int, int, tuple]] = []  # (system id, command, params)
        self.replies: list = []
        self.displaced: dict[int, np.ndarray] = {}  # estimate offsets added to what the vehicle reports
        self.refuse: dict[int, int] = {}  # command -> the MAV_RESULT it is refused with
        self.target: dict[int, np.ndarray] = {}  # the last OFFBOARD setpoint
        self.reference: dict[int, np.ndarray] = {}  # prefilter state (value, rate, acceleration) x (x, y, z)

    def handle(self, system_id, msg) -> None:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_READ" or kind == "PARAM_SET":
            if kind == "PARAM_SET":
                self.tf_pos[system_id] = msg.param_value
            self.replies.append((system_id, M.MAVLink_param_value_message(b"REF_TF_POS", self.tf_pos[system_id],
                                                                          M.MAV_PARAM_TYPE_REAL32, 1, 0)))
        elif kind == "COMMAND_LONG":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            self.commands.append((system_id, msg.command, p))
            self.replies.append((system_id, M.MAVLink_command_ack_message(msg.command, self.refuse.get(msg.command, 0))))
            if msg.command in self.refuse:
                return
            if msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
                self.armed[system_id] = p[0] == 1
            elif msg.command == M.MAV_CMD_NAV_TAKEOFF:
                self.mode[system_id] = (PX4_AUTO, PX4_TAKEOFF)
                self.target_z[system_id] = self.pos[system_id][2] + p[6]
            elif msg.command == M.MAV_CMD_DO_SET_MODE:
                self.mode[system_id] = (int(p[1]), int(p[2]))
                self.reference[system_id] = np.vstack([self.pos[system_id], np.zeros((2, 3))])
            elif msg.command == M.MAV_CMD_NAV_LAND:
                self.mode[system_id] = (PX4_AUTO, PX4_LAND)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            self.setpoints[system_id] += 1
            self.target[system_id] = ned_to_enu([msg.x, msg.y, msg.z])

    def advance(self, seconds: float) -> None:
        """Simulated time passes: take-offs reach their height and hold, landings touch down and disarm."""
        self.now_ms += int(round(seconds * 1000))
        for k in self.pos:
            if self.mode[k][0] == PX4_OFFBOARD and k in self.target and seconds > 0:
                a, b = _lag(self.tf_pos[k], seconds)
                self.reference[k] = a @ self.reference[k] + np.outer(b, self.target[k])
                self.pos[k] = self.reference[k][0].copy()
            elif self.mode[k] == (PX4_AUTO, PX4_TAKEOFF):
                self.pos[k][2] = self.target_z[k]
                self.mode[k] = (PX4_AUTO, PX4_LOITER)
            elif self.mode[k] == (PX4_AUTO, PX4_LAND):
                self.pos[k][2] = 0.08
                self.armed[k] = False
                self.mode[k] = (PX4_AUTO, PX4_LOITER)

    def telemetry(self):
        """(system id, message) of every vehicle's HEARTBEAT, SYS_STATUS, EXTENDED_SYS_STATE and
        LOCAL_POSITION_NED now, then the replies."""
        for k in self.pos:
            main, sub = self.mode[k]
            base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed[k] else 0)
            yield k, M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, base,
                                                 (main << 16) | (sub << 24), 4, 3)
            healthy = M.MAV_SYS_STATUS_PREARM_CHECK
            yield k, M.MAVLink_sys_status_message(healthy, healthy, healthy, 0, 12000, -1, -1, 0, 0, 0, 0, 0, 0)
            in_air = self.armed[k] and self.pos[k][2] > 0.3
            yield k, M.MAVLink_extended_sys_state_message(0, M.MAV_LANDED_STATE_IN_AIR if in_air
                                                          else M.MAV_LANDED_STATE_ON_GROUND)
            x, y, z = enu_to_ned(self.pos[k] + self.displaced.get(k, 0.0))
            yield k, M.MAVLink_local_position_ned_message(self.now_ms, x, y, z, 0.0, 0.0, 0.0)
        replies, self.replies = self.replies, []
        yield from replies


@functools.lru_cache
def _lag(tf: float, dt: float):
    return third_order_lag(tf, dt)


def _packed(msg, system_id: int, component_id: int):
    """msg as received from (system_id, component_id): packed and parsed, as the link hands it over."""
    packed = msg.pack(M.MAVLink(None, srcSystem=system_id, srcComponent=component_id))
    return M.MAVLink(None).parse_char(packed)


class Ground:
    """The ground station's clients of each scripted vehicle, and the executor flying through them: a
    groundstation.link.GroundLink without its socket, on the vehicles' clock."""

    def __init__(self, vehicles: ScriptedVehicles, executor: FormationExecutor):
        self.scripted, self.executor = vehicles, executor
        self.sent: list = []  # (system id, message) as the vehicles received them
        mav = M.MAVLink(None, srcSystem=GCS_SYSTEM_ID, srcComponent=GCS_COMPONENT_ID)
        self.vehicles = {k: Vehicle(k, mav, lambda msg, k=k: self._to_vehicle(k, msg)) for k in vehicles.pos}
        self.flight = LinkedFormation(executor, self.vehicles)

    def _to_vehicle(self, system_id: int, msg) -> None:
        msg = _packed(msg, GCS_SYSTEM_ID, GCS_COMPONENT_ID)
        self.sent.append((system_id, msg))
        self.scripted.handle(system_id, msg)

    def step(self, seconds=SETPOINT_PERIOD_S):
        """seconds of simulated time: the vehicles report, the executor steps, the vehicles take what it sent."""
        self.scripted.advance(seconds)
        now = self.scripted.now_ms / 1000.0
        for k, msg in list(self.scripted.telemetry()):
            msg, v = _packed(msg, k, 1), self.vehicles[k]
            v.state.apply(msg, now)
            v.params.handle(msg, now) or v.commands.handle(msg, now)
        for v in self.vehicles.values():
            v.params.tick(now)
            v.commands.tick(now)
        before = len(self.sent)
        self.flight.step(now)
        return self.sent[before:]

    def run_until(self, condition, limit_s=200.0):
        t = 0.0
        while not condition() and t < limit_s:
            self.step()
            t += SETPOINT_PERIOD_S
        assert condition(), (self.executor.phase, self.executor.result)


def test_a_whole_flight_on_scripted_vehicles():
    vehicles = ScriptedVehicles(SPAWN)
    ex = FormationExecutor(PATHS, [1, 2, 3], DS, margin=0.15, tf_pos=0.2)
    ground = Ground(vehicles, ex)
    ground.run_until(lambda: ex.phase is Phase.PLAN)
    assert all(vehicles.armed.values()) and vehicles.tf_pos == pytest.approx({1: 0.2, 2: 0.2, 3: 0.2})
    takeoffs = {k: p[6] for k, c, p in vehicles.commands if c == M.MAV_CMD_NAV_TAKEOFF}
    assert takeoffs == pytest.approx({1: 0.92, 2: 1.92, 3: 0.92})  # relative to the floor stance at 0.08 m
    rates = {(k, p[0], p[1]) for k, c, p in vehicles.commands if c == M.MAV_CMD_SET_MESSAGE_INTERVAL}
    assert rates == {(k, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000.0) for k in (1, 2, 3)}
    ground.run_until(lambda: ex.finished)
    assert ex.phase is Phase.DONE and not ex.result.aborted
    assert vehicles.tf_pos == pytest.approx({1: 0.5, 2: 0.5, 3: 0.5})  # restored
    assert not any(vehicles.armed.values())
    out = ex.result.as_json(DS)
    assert out["finished"] and out["all_arrived"] and out["max_arrival_error_m"] < 1e-6
    # the scripted vehicles' references are the plan: their least distance is the plan's there and back
    program = PlanSetpoints(there_and_back(PATHS, HOLD_AT_TARGETS_S))
    times = np.linspace(0.0, program.makespan, 2001)
    planned = np.array([program.all_planned(t) for t in times])
    least = min(np.linalg.norm(planned[:, a] - planned[:, b], axis=1).min() for a, b in ((0, 1), (0, 2), (1, 2)))
    assert ex.result.min_estimated_distance_m == pytest.approx(least, abs=0.02)
    # every setpoint went out stamped with the vehicle's own time
    stamps = [msg.time_boot_ms for _, msg in ground.sent if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert stamps and all(0 < t <= vehicles.now_ms for t in stamps) and stamps == sorted(stamps)


def test_estimates_too_close_put_every_vehicle_in_hold():
    vehicles = ScriptedVehicles(SPAWN)
    ex = FormationExecutor(PATHS, [1, 2, 3], DS, margin=0.15, finish=Finish.HOLD)
    ground = Ground(vehicles, ex)
    ground.run_until(lambda: ex.flight_time() is not None and ex.flight_time() > 3.0)
    # vehicle 3's estimate jumps to 0.6 m from vehicle 1's: below ds - margin = 0.65 m
    vehicles.displaced[3] = vehicles.pos[1] + np.array([0.6, 0.0, 0.0]) - vehicles.pos[3]
    sent = ground.step()
    assert ex.phase is Phase.ABORTED and "vehicles 1 and 3" in ex.result.reason
    holds = {k for k, msg in sent if msg.get_type() == "COMMAND_LONG" and msg.command == M.MAV_CMD_DO_SET_MODE
             and (msg.param2, msg.param3) == (PX4_AUTO, PX4_LOITER)}
    assert holds == {1, 2, 3}
    assert not any(msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED" for _, msg in sent)
    streamed = dict(vehicles.setpoints)
    for _ in range(100):
        ground.step()
    assert vehicles.setpoints == streamed and all(m == (PX4_AUTO, PX4_LOITER) for m in vehicles.mode.values())
    assert not ex.pending and ex.finished


def test_a_refused_offboard_holds_everyone():
    vehicles = ScriptedVehicles(SPAWN)
    vehicles.refuse[M.MAV_CMD_DO_SET_MODE] = M.MAV_RESULT_DENIED
    ex = FormationExecutor(PATHS, [1, 2, 3], DS)
    ground = Ground(vehicles, ex)
    ground.run_until(lambda: ex.finished)
    assert ex.result.aborted and "refused OFFBOARD (denied)" in ex.result.reason


def test_setpoint_message_is_ned_position_and_velocity():
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    msg = setpoint_message(mav, Setpoint(4, np.array([1.0, 2.0, 1.5]), np.array([0.1, -0.2, 0.3])), 1234)
    decoded = mav.decode(bytearray(msg.pack(mav)))
    assert (decoded.target_system, decoded.coordinate_frame, decoded.time_boot_ms) == (4, M.MAV_FRAME_LOCAL_NED, 1234)
    assert (decoded.x, decoded.y, decoded.z) == pytest.approx((2.0, 1.0, -1.5))  # north = y, east = x, down
    assert (decoded.vx, decoded.vy, decoded.vz) == pytest.approx((-0.2, 0.1, -0.3))
    assert decoded.type_mask & 0b111111 == 0 and decoded.type_mask & M.POSITION_TARGET_TYPEMASK_YAW_IGNORE
